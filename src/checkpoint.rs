//! The checkpoint directory of a run: `checkpoints/step-<N>/` written atomically (temp dir,
//! fsync, rename), the last two kept, each sealed by a manifest of SHA-256 sums; finding the
//! newest valid one (falling back past a corrupt or partial newest); and cutting `metrics.csv`
//! back to a checkpoint's step on resume.
use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tch::Tensor;

use crate::hash::sha256_hex;

/// Checkpoints kept in `checkpoints/` (older ones are removed after a new one is sealed).
pub const KEEP: usize = 2;
const MANIFEST: &str = "manifest.json";
const FILES: [&str; 2] = ["model.pt", "state.json"];

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
    #[error("{path}: invalid checkpoint: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("{dir}: no valid checkpoint ({detail})")]
    NoneValid { dir: PathBuf, detail: String },
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> CheckpointError + '_ {
    move |e| CheckpointError::Io { path: path.to_path_buf(), message: e.to_string() }
}

#[derive(Debug, Serialize, Deserialize)]
struct Manifest {
    step: u64,
    /// File name → hex SHA-256.
    sha256: BTreeMap<String, String>,
}

/// Writes `bytes` to `path` and fsyncs it. A failed write (a full disk) is one error naming
/// the path and the OS's reason.
pub fn write_synced(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let mut f = File::create(path).map_err(io(path))?;
    f.write_all(bytes).map_err(io(path))?;
    f.sync_all().map_err(io(path))
}

/// Writes `bytes` to `path` atomically: a sibling temp file, fsync, rename. On failure the
/// temp file is removed and `path` keeps its old contents.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    let r = write_synced(&tmp, bytes).and_then(|()| std::fs::rename(&tmp, path).map_err(io(path)));
    if r.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    r
}

/// Serialises named tensors into memory (PyTorch's C++ archive format, what
/// `Tensor::save_multi` writes). libtorch's file writer throws from a destructor when the disk
/// fills, which aborts the process; writing the bytes ourselves turns that into an error.
pub fn tensors_to_bytes(tensors: &[(String, Tensor)], path: &Path) -> Result<Vec<u8>, CheckpointError> {
    #[derive(Clone, Default)]
    struct Shared(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);
    impl Write for Shared {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.lock().map_err(|_| std::io::Error::other("poisoned buffer"))?.extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let buf = Shared::default();
    let named: Vec<(&str, &Tensor)> = tensors.iter().map(|(k, t)| (k.as_str(), t)).collect();
    Tensor::save_multi_to_stream(&named, buf.clone())
        .map_err(|e| CheckpointError::Io { path: path.to_path_buf(), message: e.to_string() })?;
    let bytes = std::mem::take(
        &mut *buf
            .0
            .lock()
            .map_err(|_| CheckpointError::Io { path: path.to_path_buf(), message: "poisoned buffer".into() })?,
    );
    Ok(bytes)
}

fn sync_dir(dir: &Path) -> Result<(), CheckpointError> {
    File::open(dir).and_then(|f| f.sync_all()).map_err(io(dir))
}

pub fn checkpoints_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoints")
}

fn step_dir_name(step: u64) -> String {
    format!("step-{step:010}")
}

/// Sealed checkpoint directories of a run, newest first (by step; temp dirs are ignored).
pub fn list(run_dir: &Path) -> Vec<(u64, PathBuf)> {
    let mut v: Vec<(u64, PathBuf)> = std::fs::read_dir(checkpoints_dir(run_dir))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let step = name.strip_prefix("step-")?.parse::<u64>().ok()?;
            Some((step, e.path()))
        })
        .collect();
    v.sort_by_key(|e| std::cmp::Reverse(e.0));
    v
}

/// Writes `checkpoints/step-<step>/` with `model.pt` (tensors) and `state.json` (`state`),
/// atomically, then removes all but the newest [`KEEP`].
pub fn save(run_dir: &Path, step: u64, tensors: &[(String, Tensor)], state: &[u8]) -> Result<PathBuf, CheckpointError> {
    let root = checkpoints_dir(run_dir);
    std::fs::create_dir_all(&root).map_err(io(&root))?;
    let tmp = root.join(format!(".tmp-{}", step_dir_name(step)));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    // A failed write (a full disk) leaves the sealed checkpoints alone and frees its temp dir.
    if let Err(e) = write_unsealed(&tmp, step, tensors, state) {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    let fin = root.join(step_dir_name(step));
    if fin.exists() {
        std::fs::remove_dir_all(&fin).map_err(io(&fin))?;
    }
    std::fs::rename(&tmp, &fin).map_err(io(&fin))?;
    sync_dir(&root)?;
    for (_, old) in list(run_dir).into_iter().skip(KEEP) {
        std::fs::remove_dir_all(&old).map_err(io(&old))?;
    }
    // Temp dirs of interrupted saves.
    for e in std::fs::read_dir(&root).into_iter().flatten().flatten() {
        if e.file_name().to_string_lossy().starts_with(".tmp-") {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
    Ok(fin)
}

/// The files of `checkpoints/.tmp-step-<N>/`, the manifest last.
fn write_unsealed(tmp: &Path, step: u64, tensors: &[(String, Tensor)], state: &[u8]) -> Result<(), CheckpointError> {
    let model = tmp.join("model.pt");
    let model_bytes = tensors_to_bytes(tensors, &model)?;
    write_synced(&model, &model_bytes)?;
    write_synced(&tmp.join("state.json"), state)?;
    let mut sha256 = BTreeMap::new();
    sha256.insert(FILES[0].to_string(), sha256_hex(&model_bytes));
    sha256.insert(FILES[1].to_string(), sha256_hex(state));
    let manifest = serde_json::to_vec_pretty(&Manifest { step, sha256 }).unwrap_or_default();
    write_synced(&tmp.join(MANIFEST), &manifest)?;
    sync_dir(tmp)
}

/// Checks a checkpoint directory against its manifest; returns its step.
pub fn verify(dir: &Path) -> Result<u64, CheckpointError> {
    let bad = |message: String| CheckpointError::Invalid { path: dir.to_path_buf(), message };
    let mp = dir.join(MANIFEST);
    let text = std::fs::read(&mp).map_err(|e| bad(format!("{MANIFEST}: {e} (an interrupted save?)")))?;
    let m: Manifest = serde_json::from_slice(&text).map_err(|e| bad(format!("{MANIFEST}: {e}")))?;
    for f in FILES {
        let want = m.sha256.get(f).ok_or_else(|| bad(format!("{MANIFEST} lists no {f}")))?;
        let bytes = std::fs::read(dir.join(f)).map_err(|e| bad(format!("{f}: {e}")))?;
        let got = sha256_hex(&bytes);
        if &got != want {
            return Err(bad(format!("{f}: SHA-256 {got} does not match the manifest's {want} (file damaged)")));
        }
    }
    Ok(m.step)
}

/// The newest checkpoint that verifies, with a warning line for each newer one that did not.
pub fn newest_valid(run_dir: &Path) -> Result<(u64, PathBuf, Vec<String>), CheckpointError> {
    let mut warnings = Vec::new();
    for (_, dir) in list(run_dir) {
        match verify(&dir) {
            Ok(step) => return Ok((step, dir, warnings)),
            Err(e) => warnings.push(format!("skipping checkpoint: {e}")),
        }
    }
    let detail = if warnings.is_empty() { "none written yet".to_string() } else { warnings.join("; ") };
    Err(CheckpointError::NoneValid { dir: checkpoints_dir(run_dir), detail })
}

/// Resolves what a user passes as a checkpoint: a checkpoint dir itself, or a run dir (its
/// newest valid checkpoint; a pre-0.2 `checkpoint/` dir is accepted too).
pub fn resolve(p: &Path) -> Result<PathBuf, CheckpointError> {
    if p.join("model.pt").exists() {
        return Ok(p.to_path_buf());
    }
    if p.join("checkpoints").is_dir() {
        return newest_valid(p).map(|(_, d, _)| d);
    }
    if p.join("checkpoint/model.pt").exists() {
        return Ok(p.join("checkpoint"));
    }
    Err(CheckpointError::NoneValid { dir: p.to_path_buf(), detail: "not a run or checkpoint directory".into() })
}

/// Cuts `metrics.csv` back to its header and the rows with step ≤ `step`, dropping a torn last
/// line; the file is rewritten atomically. Returns the rows kept.
pub fn truncate_metrics(path: &Path, header: &str, step: u64) -> Result<usize, CheckpointError> {
    let text = match std::fs::read(path) {
        Ok(b) => String::from_utf8_lossy(&b).into_owned(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(io(path)(e)),
    };
    let mut out = format!("{header}\n");
    let mut kept = 0;
    // Only complete lines count: the part after the last '\n' is a torn write.
    let complete = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    for line in complete.lines().skip(1) {
        let row_step = line.split(',').next().and_then(|s| s.parse::<u64>().ok());
        match row_step {
            Some(s) if s <= step => {
                out.push_str(line);
                out.push('\n');
                kept += 1;
            }
            _ => break,
        }
    }
    write_atomic(path, out.as_bytes())?;
    Ok(kept)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tensors(v: f32) -> Vec<(String, Tensor)> {
        vec![("a.w".to_string(), Tensor::from_slice(&[v, 2.0 * v]))]
    }

    #[test]
    fn keeps_two_and_falls_back_past_a_damaged_newest() {
        let d = tempfile::tempdir().unwrap();
        for s in [10u64, 20, 30] {
            save(d.path(), s, &tensors(s as f32), format!("{{\"step\":{s}}}").as_bytes()).unwrap();
        }
        let steps: Vec<u64> = list(d.path()).iter().map(|x| x.0).collect();
        assert_eq!(steps, vec![30, 20], "only the last two are kept");
        assert_eq!(newest_valid(d.path()).unwrap().0, 30);
        // Damage the newest model: the previous one is used, with a warning naming the file.
        let p = checkpoints_dir(d.path()).join("step-0000000030/model.pt");
        let mut b = std::fs::read(&p).unwrap();
        let n = b.len();
        b[n / 2] ^= 0xff;
        std::fs::write(&p, b).unwrap();
        let (step, _, warn) = newest_valid(d.path()).unwrap();
        assert_eq!(step, 20);
        assert!(warn[0].contains("model.pt") && warn[0].contains("does not match"), "{warn:?}");
        // A partial save (no manifest) is skipped too.
        std::fs::remove_file(checkpoints_dir(d.path()).join("step-0000000020/manifest.json")).unwrap();
        let e = newest_valid(d.path()).unwrap_err().to_string();
        assert!(e.contains("no valid checkpoint") && e.contains("interrupted save"), "{e}");
    }

    #[test]
    fn metrics_are_cut_to_the_checkpoint_and_torn_lines_dropped() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("metrics.csv");
        std::fs::write(&p, "step,x\n10,1\n20,2\n30,3\n40,4").unwrap();
        assert_eq!(truncate_metrics(&p, "step,x", 30).unwrap(), 3);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "step,x\n10,1\n20,2\n30,3\n");
        std::fs::write(&p, "step,x\n10,1\n2").unwrap();
        assert_eq!(truncate_metrics(&p, "step,x", 30).unwrap(), 1);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "step,x\n10,1\n");
        assert_eq!(truncate_metrics(&d.path().join("none.csv"), "step,x", 5).unwrap(), 0);
    }
}
