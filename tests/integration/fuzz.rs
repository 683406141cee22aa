//! Fuzz-style robustness of the loaders, in process: ≥ 1,000 randomly corrupted small HDF5
//! files (through the embedded h5py) and ≥ 1,000 corrupted YAML configs. Every call must
//! return Ok or Err — no panic, no hang (a watchdog bounds the whole test).
use std::sync::mpsc;
use std::time::Duration;

use super::common::*;

/// xorshift64*: a fixed-seed generator, so a failure names a reproducible case.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// One random corruption: flipped bytes, a truncation, a zeroed span, or a copied span.
fn corrupt(rng: &mut Rng, base: &[u8]) -> Vec<u8> {
    let mut b = base.to_vec();
    match rng.below(4) {
        0 => {
            for _ in 0..1 + rng.below(16) {
                let i = rng.below(b.len());
                b[i] ^= 1 << rng.below(8);
            }
        }
        1 => b.truncate(rng.below(b.len())),
        2 => {
            let i = rng.below(b.len());
            let n = 1 + rng.below(64);
            for x in b.iter_mut().skip(i).take(n) {
                *x = 0;
            }
        }
        _ => {
            let (i, j) = (rng.below(b.len()), rng.below(b.len()));
            let n = (1 + rng.below(32)).min(b.len() - i.max(j));
            let src: Vec<u8> = b[i..i + n].to_vec();
            b[j..j + n].copy_from_slice(&src);
        }
    }
    b
}

fn with_watchdog(name: &str, secs: u64, f: impl FnOnce() -> (usize, usize) + Send + 'static) -> (usize, usize) {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let r = f();
        let _ = tx.send(r);
    });
    match rx.recv_timeout(Duration::from_secs(secs)) {
        Ok(r) => r,
        Err(e) => panic!("{name}: loader fuzzing did not finish in {secs} s ({e}): a hang or a panic"),
    }
}

#[test]
fn corrupted_hdf5_files_load_or_fail_cleanly() {
    let bases: Vec<Vec<u8>> =
        ["good.hdf5", "minari.hdf5", "hopper_states.hdf5"].iter().map(|n| std::fs::read(fixture(n)).unwrap()).collect();
    let dir = scratch("fuzz-h5");
    let (ok, err) = with_watchdog("hdf5", 600, move || {
        let mut rng = Rng(0x5eed_0001);
        let (mut ok, mut err) = (0, 0);
        for i in 0..1200 {
            let base = &bases[i % bases.len()];
            let p = dir.join(format!("case-{i}.hdf5"));
            std::fs::write(&p, corrupt(&mut rng, base)).unwrap();
            match darl::data::load(&p) {
                Ok(d) => {
                    // A file that still parses must still be internally consistent.
                    let _ = d.transitions(darl::config::TimeLimits::Drop, 1000);
                    ok += 1
                }
                Err(e) => {
                    assert!(!e.to_string().is_empty(), "case {i}: empty error");
                    err += 1
                }
            }
            std::fs::remove_file(&p).unwrap();
        }
        (ok, err)
    });
    assert_eq!(ok + err, 1200);
    assert!(err > 600, "most corruptions must be caught: {ok} loaded, {err} refused");
}

#[test]
fn corrupted_yaml_configs_parse_or_fail_cleanly() {
    let base =
        std::fs::read(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/darl/hopper-medium-v2.yaml"))
            .expect("configs/darl/hopper-medium-v2.yaml");
    let (ok, err) = with_watchdog("yaml", 120, move || {
        let mut rng = Rng(0x5eed_0002);
        let (mut ok, mut err) = (0, 0);
        for i in 0..2000 {
            let bytes = corrupt(&mut rng, &base);
            let text = String::from_utf8_lossy(&bytes);
            match darl::config::Config::from_yaml(&text, std::path::Path::new("fuzz.yaml")) {
                Ok(c) => {
                    // Whatever parses is valid and round-trips.
                    let again = darl::config::Config::from_yaml(&c.to_yaml(), std::path::Path::new("again.yaml"));
                    assert!(again.is_ok(), "case {i}: a parsed config does not round-trip: {again:?}");
                    ok += 1
                }
                Err(e) => {
                    assert!(e.to_string().contains("fuzz.yaml"), "case {i}: error without the file: {e}");
                    err += 1
                }
            }
        }
        (ok, err)
    });
    assert_eq!(ok + err, 2000);
    assert!(err > 200, "{ok} parsed, {err} refused");
}
