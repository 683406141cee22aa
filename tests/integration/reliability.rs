//! Exact resume after SIGKILL / SIGTERM (byte-identical metrics and weights), fallback past a
//! damaged checkpoint, and `darl train` on every kind of bad input: exit 1, the key phrase, no
//! panic, and nothing already written is touched.
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use super::common::*;
use super::train::point_mass_dataset;

const STEPS: u64 = 3000;

fn config_text(extra: &str) -> String {
    format!(
        "algo: darl\ntask: darl/PointMass-v0\nseed: 5\n\
         train: {{steps: {STEPS}, batch_size: 32, eval_every: 1000, eval_episodes: 2, log_every: 10, checkpoint_every: 100}}\n\
         actor: {{hidden: [32, 32]}}\ncritic: {{n_critics: 3, n_quantiles: 5, hidden: [32, 32]}}\n\
         truncation: {{eta: 10.0, c_min: 1, c_max: 8}}\nuncertainty: {{k: 3, reference_samples: 500}}\n{extra}"
    )
}

fn write_config(name: &str, text: &str) -> String {
    let p = scratch("rel-cfg").join(name);
    std::fs::write(&p, text).unwrap();
    p.display().to_string()
}

fn train_args(cfg: &str, out: &str) -> Vec<String> {
    ["train", "--config", cfg, "--dataset", point_mass_dataset(), "--out", out].iter().map(|s| s.to_string()).collect()
}

/// The uninterrupted reference run, made once.
fn reference() -> &'static Path {
    static P: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    P.get_or_init(|| {
        let out = scratch("rel").join("reference");
        let cfg = write_config("ref.yaml", &config_text(""));
        let args = train_args(&cfg, out.to_str().unwrap());
        let r = darl(&args.iter().map(String::as_str).collect::<Vec<_>>());
        assert_eq!(r.code, 0, "{}", r.stderr);
        out
    })
}

fn final_model(run: &Path) -> Vec<u8> {
    std::fs::read(run.join(format!("checkpoints/step-{STEPS:010}/model.pt"))).expect("final checkpoint")
}

fn metrics_rows(p: &Path) -> usize {
    std::fs::read_to_string(p.join("metrics.csv")).map(|s| s.lines().count().saturating_sub(1)).unwrap_or(0)
}

/// A pseudo-random number from the clock (the kill point should not be fixed).
fn clock_rand(lo: usize, hi: usize) -> usize {
    let n = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().subsec_nanos() as usize;
    lo + n % (hi - lo)
}

/// Starts a run, waits until it has written `rows` metrics rows, sends `signal`, returns the
/// exit status and stderr.
fn interrupt(name: &str, signal: &str, rows: usize) -> (PathBuf, Option<i32>, String) {
    interrupt_n(name, signal, rows, 1, &[])
}

/// [`interrupt`] with `times` signals 5 ms apart, and `extra` arguments to `darl train`.
fn interrupt_n(name: &str, signal: &str, rows: usize, times: usize, extra: &[&str]) -> (PathBuf, Option<i32>, String) {
    let cfg = write_config("ref.yaml", &config_text(""));
    interrupt_cfg(name, &cfg, signal, rows, times, extra)
}

/// [`interrupt_n`] of the run the config file `cfg` describes.
fn interrupt_cfg(
    name: &str,
    cfg: &str,
    signal: &str,
    rows: usize,
    times: usize,
    extra: &[&str],
) -> (PathBuf, Option<i32>, String) {
    let out = scratch("rel").join(name);
    let mut c = Command::new(bin());
    c.args(train_args(cfg, out.to_str().unwrap())).args(extra).stdout(Stdio::null()).stderr(Stdio::piped());
    c.env("PATH", "/usr/bin:/bin").env_remove("PYTHONPATH").env_remove("LD_LIBRARY_PATH");
    let mut child = c.spawn().expect("spawn darl train");
    let t0 = Instant::now();
    while metrics_rows(&out) < rows {
        assert!(child.try_wait().unwrap().is_none(), "{name}: training ended before row {rows}; make STEPS larger");
        // A hang, not a slow machine: on a 2-core AVX2 EPYC beside a SAC run and a second test
        // thread, the first rows took over 120 s (four signal tests failed so at 120 s).
        assert!(t0.elapsed() < Duration::from_secs(600), "{name}: no progress in 600 s");
        std::thread::sleep(Duration::from_millis(2));
    }
    let sig = if signal == "KILL" { libc::SIGKILL } else { libc::SIGTERM };
    for i in 0..times {
        if i > 0 {
            std::thread::sleep(Duration::from_millis(5));
        }
        // SAFETY: kill(2) of our own child.
        assert_eq!(unsafe { libc::kill(child.id() as i32, sig) }, 0);
    }
    let o = child.wait_with_output().unwrap();
    (out, o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned())
}

fn resume_and_compare(out: &Path) -> Run {
    let r = darl(&["train", "--resume", out.to_str().unwrap()]);
    assert_eq!(r.code, 0, "resume: {}", r.stderr);
    let reference = reference();
    assert_eq!(
        std::fs::read(out.join("metrics.csv")).unwrap(),
        std::fs::read(reference.join("metrics.csv")).unwrap(),
        "metrics.csv differs from the uninterrupted run"
    );
    assert!(final_model(out) == final_model(reference), "final weights differ from the uninterrupted run");
    r
}

#[test]
fn sigkill_at_a_random_step_then_resume_is_byte_identical() {
    reference();
    // A row every 10 steps, a checkpoint every 100, and the row of step 110 is written after
    // the checkpoint of step 100 is sealed: from row 11 on (steps 110 … 2000) a resume point
    // always exists. (Rows 5–9 let the kill land before any checkpoint, 1 run in 40: the
    // resume then started from step 0 and this test failed in CI.)
    let rows = clock_rand(11, 200);
    let (out, code, _) = interrupt("kill9", "KILL", rows);
    assert_eq!(code, None, "killed by a signal");
    let r = resume_and_compare(&out);
    // The newest sealed checkpoint is a multiple of checkpoint_every, at least 100 and at most
    // the step of the last row seen.
    let from: u64 = r
        .stderr
        .split("resuming from step ")
        .nth(1)
        .and_then(|t| t.split(|c: char| !c.is_ascii_digit()).next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no 'resuming from step': {}", r.stderr));
    assert!(from >= 100 && from.is_multiple_of(100), "resumed from step {from}: {}", r.stderr);
    // TensorBoard's view of the killed-and-resumed run (read by the real `tensorboard`
    // package) is its metrics.csv: every column with values, at the same steps, each the
    // float32 of the file's value, no step twice, and the config and provenance as text.
    let tb = read_tensorboard(&out);
    assert_eq!(tb["missing"], serde_json::json!([]), "{tb}");
    assert_eq!(tb["extra"], serde_json::json!([]), "{tb}");
    assert_eq!(tb["dups"], serde_json::json!({}), "a step twice after the kill: {tb}");
    assert_eq!(tb["mismatch"], serde_json::json!([]), "{tb}");
    let rows = metrics_rows(&out) as u64;
    assert!(tb["points"].as_u64().unwrap() > rows * 10, "{rows} rows: {tb}");
    assert!(tb["texts"]["config"].as_str().unwrap().contains("algo: darl"), "{tb}");
    assert!(tb["texts"]["provenance"].as_str().unwrap().contains("git_commit"), "{tb}");
    let metrics = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let header: Vec<&str> = metrics.lines().next().unwrap().split(',').collect();
    assert!(header.contains(&"eval_score") && header.contains(&"critic_loss") && header.contains(&"drop_mean"));
}

/// IQL and CQL resume exactly too: each killed (SIGKILL) at a random row after its first
/// checkpoint and resumed gives the uninterrupted run's metrics.csv and final weights, byte for
/// byte (their extra state: IQL's value net, its optimiser and the cosine schedule's step;
/// CQL's entropy temperature and, with `lagrange`, α′ and their optimisers).
#[test]
fn iql_and_cql_resume_exactly_after_sigkill() {
    for (algo, extra) in [("iql", "iql: {expectile: 0.8}\n"), ("cql", "cql: {lagrange: true, n_actions: 4}\n")] {
        let text = format!(
            "algo: {algo}\ntask: darl/PointMass-v0\nseed: 5\n\
             train: {{steps: {STEPS}, batch_size: 32, eval_every: 1000, eval_episodes: 2, log_every: 10, checkpoint_every: 100}}\n\
             actor: {{hidden: [32, 32]}}\ncritic: {{n_critics: 2, n_quantiles: 1, hidden: [32, 32]}}\n{extra}"
        );
        let cfg = write_config(&format!("{algo}.yaml"), &text);
        let reference = scratch("rel").join(format!("{algo}-reference"));
        let args = train_args(&cfg, reference.to_str().unwrap());
        let r = darl(&args.iter().map(String::as_str).collect::<Vec<_>>());
        assert_eq!(r.code, 0, "{algo}: {}", r.stderr);
        let (out, code, _) = interrupt_cfg(&format!("{algo}-kill9"), &cfg, "KILL", clock_rand(11, 250), 1, &[]);
        assert_eq!(code, None, "{algo}: killed by a signal");
        let r = darl(&["train", "--resume", out.to_str().unwrap()]);
        assert_eq!(r.code, 0, "{algo} resume: {}", r.stderr);
        assert!(r.stderr.contains("resuming from step "), "{algo}: {}", r.stderr);
        assert_eq!(
            std::fs::read(out.join("metrics.csv")).unwrap(),
            std::fs::read(reference.join("metrics.csv")).unwrap(),
            "{algo}: metrics.csv differs from the uninterrupted run"
        );
        assert!(final_model(&out) == final_model(&reference), "{algo}: final weights differ");
    }
}

/// `tests/fixtures/read_tb.py` on a run dir: its TensorBoard events against its metrics.csv.
pub fn read_tensorboard(run: &Path) -> serde_json::Value {
    read_tensorboard_csv(run, "metrics.csv")
}

/// [`read_tensorboard`] against `DIR/csv`.
pub fn read_tensorboard_csv(dir: &Path, csv: &str) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/read_tb.py");
    let o = Command::new(PYTHON).arg(&script).arg(dir).arg(csv).output().expect("run read_tb.py");
    assert!(o.status.success(), "read_tb.py: {}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_str(&String::from_utf8_lossy(&o.stdout)).expect("read_tb.py prints JSON")
}

/// `--no-tensorboard` writes no event files, and a resume with TensorBoard on
/// (`--set train.tensorboard=true`, a key no config comparison counts) builds the whole stream
/// from metrics.csv; neither changes a number the run computes.
#[test]
fn tensorboard_can_be_turned_off_and_on_at_resume() {
    reference();
    let (out, code, stderr) = interrupt_n("no-tb", "TERM", clock_rand(11, 150), 1, &["--no-tensorboard"]);
    assert_eq!(code, Some(130), "{stderr}");
    assert!(!out.join("tb").exists(), "--no-tensorboard wrote tb/");
    let r = darl(&["train", "--resume", out.to_str().unwrap(), "--set", "train.tensorboard=true"]);
    assert_eq!(r.code, 0, "resume with TensorBoard on: {}", r.stderr);
    assert_eq!(
        std::fs::read(out.join("metrics.csv")).unwrap(),
        std::fs::read(reference().join("metrics.csv")).unwrap(),
        "metrics differ from the uninterrupted run"
    );
    let tb = read_tensorboard(&out);
    let none = (serde_json::json!([]), serde_json::json!({}), serde_json::json!([]));
    assert_eq!((tb["missing"].clone(), tb["dups"].clone(), tb["mismatch"].clone()), none, "{tb}");
    assert!(tb["points"].as_u64().unwrap() > 0, "{tb}");
}

/// A resume replaces only darl's own event files in `tb/` (a user's file there stays), and a
/// resume with `--no-tensorboard` removes the stream that would otherwise stop at an earlier
/// step while the run goes on, and says so.
#[test]
fn a_resume_touches_only_darls_own_tensorboard_files() {
    reference();
    let (out, code, stderr) = interrupt_n("tb-own", "TERM", clock_rand(13, 150), 1, &[]);
    assert_eq!(code, Some(130), "{stderr}");
    let tb = out.join("tb");
    let mine = tb.join("my-notes.txt");
    std::fs::write(&mine, "a user's file").unwrap();
    let darl_files = || -> Vec<String> {
        std::fs::read_dir(&tb)
            .unwrap()
            .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
            .filter(|n| n.ends_with(".darl"))
            .collect()
    };
    assert_eq!(darl_files().len(), 1, "{:?}", darl_files());
    let r = darl(&["train", "--resume", out.to_str().unwrap(), "--no-tensorboard"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(darl_files().is_empty(), "the stale stream is still there: {:?}", darl_files());
    assert!(r.stderr.contains("removed its stale stream"), "{}", r.stderr);
    assert_eq!(std::fs::read_to_string(&mine).unwrap(), "a user's file", "the user's file was touched");
    // With TensorBoard on again, the stream is rebuilt beside the user's file.
    let (out2, code, stderr) = interrupt_n("tb-own-2", "TERM", clock_rand(14, 150), 1, &[]);
    assert_eq!(code, Some(130), "{stderr}");
    std::fs::write(out2.join("tb/my-notes.txt"), "kept").unwrap();
    let r = darl(&["train", "--resume", out2.to_str().unwrap()]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(std::fs::read_to_string(out2.join("tb/my-notes.txt")).unwrap(), "kept");
    let tbv = read_tensorboard(&out2);
    assert_eq!(tbv["dups"], serde_json::json!({}), "{tbv}");
    // A tb/ that cannot take a stream (here a file where the directory should be) is refused
    // before config.yaml is rewritten (it used to be refused after, so the next plain --resume
    // refused too).
    let (out3, code, stderr) = interrupt_n("tb-own-3", "TERM", clock_rand(13, 150), 1, &[]);
    assert_eq!(code, Some(130), "{stderr}");
    std::fs::remove_dir_all(out3.join("tb")).unwrap();
    std::fs::write(out3.join("tb"), "not a directory").unwrap();
    let cfg_before = std::fs::read(out3.join("config.yaml")).unwrap();
    let r = darl(&["train", "--resume", out3.to_str().unwrap(), "--force", "--set", "train.eval_episodes=1"]);
    assert!(r.code != 0 && r.stderr.contains("tb/"), "{}: {}", r.code, r.stderr);
    assert_eq!(
        std::fs::read(out3.join("config.yaml")).unwrap(),
        cfg_before,
        "config.yaml rewritten by a refused resume"
    );
}

#[test]
fn sigterm_writes_a_checkpoint_and_says_how_to_resume() {
    reference();
    let rows = clock_rand(5, 200);
    let (out, code, stderr) = interrupt("term", "TERM", rows);
    assert_eq!(code, Some(130), "{stderr}");
    assert!(stderr.contains("Resume with: darl train --resume"), "{stderr}");
    // The checkpoint is at the step the run stopped at, not the last periodic one.
    let stopped: u64 = stderr.split("after step ").nth(1).unwrap().split(';').next().unwrap().parse().unwrap();
    assert!(out.join(format!("checkpoints/step-{stopped:010}/manifest.json")).exists(), "{stderr}");
    let json =
        |p: PathBuf| -> serde_json::Value { serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap() };
    let before = json(out.join(format!("checkpoints/step-{stopped:010}/state.json")))["wall_s"]
        .as_f64()
        .expect("the checkpoint records the wall time so far");
    assert!(before > 0.0, "{before}");
    let t = Instant::now();
    let r = resume_and_compare(&out);
    let resume_s = t.elapsed().as_secs_f64();
    assert!(r.stderr.contains(&format!("resuming from step {stopped}")), "{}", r.stderr);
    // eval.json's wall time is the whole run's: the first process's seconds up to its
    // checkpoint plus the resumed one's (at most the resume command's own wall time).
    let ev = json(out.join("eval.json"));
    let wall = ev["wall_s"].as_f64().unwrap();
    assert!(wall >= before && wall - before <= resume_s, "wall_s {wall}, before {before}, resume {resume_s}");
    assert!(ev.get("wall_from_step").is_none(), "the whole run is timed: {ev}");
    assert!((ev["steps_per_s"].as_f64().unwrap() - STEPS as f64 / wall).abs() < 1e-6, "{ev}");
}

/// Ctrl-C in a terminal reaches `darl sweep` and its runs, and the sweep passes it on: two
/// signals a few ms apart are one request, so the run still checkpoints where it stopped
/// (it used to take the second as "exit now" and lose everything since the last periodic
/// checkpoint).
#[test]
fn two_signals_in_quick_succession_still_checkpoint() {
    reference();
    let rows = clock_rand(5, 200);
    let (out, code, stderr) = interrupt_n("term2", "TERM", rows, 2, &[]);
    assert_eq!(code, Some(130), "{stderr}");
    let stopped: u64 = stderr
        .split("after step ")
        .nth(1)
        .unwrap_or_else(|| panic!("no checkpoint message: {stderr}"))
        .split(';')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(out.join(format!("checkpoints/step-{stopped:010}/manifest.json")).exists(), "{stderr}");
    resume_and_compare(&out);
}

#[test]
fn a_damaged_newest_checkpoint_falls_back_to_the_previous_one() {
    let reference = reference();
    let out = scratch("rel").join("damaged");
    let _ = std::fs::remove_dir_all(&out);
    Command::new("cp").arg("-r").arg(reference).arg(&out).status().unwrap();
    let newest = out.join(format!("checkpoints/step-{STEPS:010}/model.pt"));
    let mut b = std::fs::read(&newest).unwrap();
    let n = b.len();
    b[n / 3] ^= 0x5a;
    std::fs::write(&newest, b).unwrap();
    // `eval --checkpoint` falls back too, and says so.
    let e = darl(&["eval", "--checkpoint", out.to_str().unwrap(), "--episodes", "1", "--json"]);
    assert_eq!(e.code, 0, "{}", e.stderr);
    assert!(e.stderr.contains("warning") && e.stderr.contains("skipping checkpoint"), "{}", e.stderr);
    let r = resume_and_compare(&out);
    assert!(r.stderr.contains("skipping checkpoint") && r.stderr.contains("does not match"), "{}", r.stderr);
    assert!(r.stderr.contains(&format!("resuming from step {}", STEPS - 100)), "{}", r.stderr);
}

/// A packed run whose checkpoints cannot fit is refused before anything is written: 16 members
/// (~100 KB each, 3 held at once: ~4.8 MB) on a private 2 MiB tmpfs; one error naming the need
/// and the free space, and no run directory left. (One member, ~0.3 MB, fits.)
#[test]
fn a_packed_run_whose_checkpoints_cannot_fit_is_refused_before_writing() {
    let root = scratch("rel").join("no-space");
    let _ = std::fs::remove_dir_all(&root);
    let (mnt, out) = (root.join("mnt"), root.join("out"));
    std::fs::create_dir_all(&mnt).unwrap();
    std::fs::create_dir_all(&out).unwrap();
    let cfg = write_config("nospace.yaml", &config_text(""));
    let script = format!(
        "mount -t tmpfs -o size=2m tmpfs {m} || exit 3; {b} train --config {c} --dataset {d} --seeds 0-15 --steps 10 --out {m}/p > {o}/stdout 2> {o}/stderr; echo $? > {o}/rc; ls -A {m} > {o}/left",
        m = mnt.display(),
        b = bin(),
        c = cfg,
        d = point_mass_dataset(),
        o = out.display()
    );
    // SAFETY: geteuid(2) has no preconditions.
    let ns = if unsafe { libc::geteuid() } == 0 { "-m" } else { "-rm" };
    let st = Command::new("unshare").args([ns, "sh", "-c", &script]).env("PATH", "/usr/bin:/bin").status();
    assert!(st.expect("unshare(1) is needed for this test (util-linux)").success());
    let read = |f: &str| std::fs::read_to_string(out.join(f)).unwrap_or_default();
    let stderr = read("stderr");
    assert_eq!(read("rc").trim(), "1", "{stderr}");
    assert!(
        stderr.contains("not enough disk space") && stderr.contains("16 member(s)") && stderr.contains("MB free"),
        "{stderr}"
    );
    assert_eq!(read("left").trim(), "", "the refused run left files: {}", read("left"));
}

/// `calibrate --distances --set uncertainty.net=authors` measures d in the authors' feature net on
/// the run's own policy (the report names the net, and the distances differ from darl's net on the
/// same run); a key outside uncertainty.* / truncation.* is refused before anything is loaded.
#[test]
fn calibrate_measures_under_another_feature_net_and_refuses_other_keys() {
    let run = reference().to_str().unwrap();
    let report = |extra: &[&str]| {
        let mut a = vec!["calibrate", "--checkpoint", run, "--samples", "50", "--distances", "--json"];
        a.extend_from_slice(extra);
        let r = darl(&a);
        assert_eq!(r.code, 0, "{extra:?}: {}", r.stderr);
        serde_json::from_str::<serde_json::Value>(&r.stdout).expect("JSON report")
    };
    let (own, authors) = (report(&[]), report(&["--set", "uncertainty.net=authors"]));
    assert_eq!((own["feature_net"].as_str(), authors["feature_net"].as_str()), (Some("darl"), Some("authors")));
    assert!(own["quantiles"].as_array().is_some_and(|q| q.len() == 3), "{own}");
    assert_ne!(own["quantiles"], authors["quantiles"], "the override must change the feature net");
    let r = darl(&["calibrate", "--checkpoint", run, "--set", "actor.lr=1"]);
    assert!(r.code == 1 && r.stderr.contains("uncertainty.* and truncation.*"), "{}: {}", r.code, r.stderr);
    // A bad value names the --set argument, not a line past the end of the run's config.yaml.
    let r = darl(&["calibrate", "--checkpoint", run, "--set", "uncertainty.k=lots"]);
    assert!(r.code == 1 && r.stderr.contains("--set uncertainty.k=lots"), "{}: {}", r.code, r.stderr);
    assert!(!r.stderr.contains(" at line "), "{}", r.stderr);
}

/// `calibrate` on a run that never truncated adaptively (bc) says so above its drop tables,
/// `--distances` included (it printed them with no note); a darl run's report has no note.
#[test]
fn calibrate_notes_a_run_without_adaptive_truncation() {
    let out = scratch("rel").join("bc-run");
    let _ = std::fs::remove_dir_all(&out);
    let cfg = write_config("bc.yaml", &config_text("").replace("algo: darl", "algo: bc"));
    let args = train_args(&cfg, out.to_str().unwrap());
    let r = darl(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(r.code, 0, "{}", r.stderr);
    let run = out.to_str().unwrap();
    for extra in [&[][..], &["--distances"][..]] {
        let mut a = vec!["calibrate", "--checkpoint", run, "--samples", "50"];
        a.extend_from_slice(extra);
        let r = darl(&a);
        assert_eq!(r.code, 0, "{extra:?}: {}", r.stderr);
        assert!(r.stdout.contains("note: a bc run has no adaptive truncation"), "{extra:?}: {}", r.stdout);
    }
    let r = darl(&["calibrate", "--checkpoint", reference().to_str().unwrap(), "--samples", "50", "--distances"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(!r.stdout.contains("note:"), "{}", r.stdout);
}

/// Every `--checkpoint` form checks the seal: a `checkpoints/step-N` directory given directly,
/// with a bit flipped in model.pt, is refused by eval, rollout and calibrate (exit 1, naming the
/// file and the manifest); with +inf weights under a valid seal, each names the tensor, and so
/// does `train --resume`, before it writes anything.
#[test]
fn a_step_directory_is_verified_and_non_finite_weights_are_refused() {
    let out = scratch("rel").join("step-dir");
    let _ = std::fs::remove_dir_all(&out);
    Command::new("cp").arg("-r").arg(reference()).arg(&out).status().unwrap();
    let step = out.join(format!("checkpoints/step-{STEPS:010}"));
    let s = step.to_str().unwrap();
    let forms: [&[&str]; 3] = [
        &["eval", "--checkpoint", s, "--episodes", "1"],
        &["rollout", "--checkpoint", s, "--episodes", "1"],
        &["calibrate", "--checkpoint", s, "--samples", "50"],
    ];
    // (rollout cannot make the point-mass env, so only eval and calibrate run to the end on
    // the intact checkpoint; rollout checks the checkpoint before it makes an env.)
    for f in [forms[0], forms[2]] {
        let r = darl(f);
        assert_eq!(r.code, 0, "{f:?} on the intact checkpoint: {}", r.stderr);
    }
    let model = step.join("model.pt");
    let intact = std::fs::read(&model).unwrap();
    let mut b = intact.clone();
    let n = b.len();
    b[n / 2] ^= 0x01;
    std::fs::write(&model, &b).unwrap();
    for f in forms {
        let r = darl(f);
        assert_eq!(r.code, 1, "{f:?} on a damaged model.pt: {}", r.stdout);
        assert!(
            r.stderr.contains("model.pt") && r.stderr.contains("does not match the manifest"),
            "{f:?}: {}",
            r.stderr
        );
    }
    // +inf in one actor weight, re-sealed: the seal is valid, the weights are not.
    std::fs::write(&model, &intact).unwrap();
    let mut t: Vec<(String, tch::Tensor)> = tch::Tensor::load_multi(&model).unwrap();
    let key = "actor.actor.l0.weight";
    let w = t.iter_mut().find(|(k, _)| k == key).map(|(_, w)| w).expect("actor weight");
    let _ = w.get(0).get(0).fill_(f64::INFINITY);
    let named: Vec<(&str, &tch::Tensor)> = t.iter().map(|(k, v)| (k.as_str(), v)).collect();
    tch::Tensor::save_multi(&named, &model).unwrap();
    let manifest = step.join("manifest.json");
    let mut m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
    m["sha256"]["model.pt"] = serde_json::Value::String(darl::hash::sha256_hex(&std::fs::read(&model).unwrap()));
    std::fs::write(&manifest, serde_json::to_string_pretty(&m).unwrap()).unwrap();
    for f in forms {
        let r = darl(f);
        assert_eq!(r.code, 1, "{f:?} on +inf weights: {}", r.stdout);
        assert!(r.stderr.contains(key) && r.stderr.contains("non-finite"), "{f:?}: {}", r.stderr);
    }
    // `train --resume` runs the same check before it writes anything (it used to train on from
    // the infinite weights and then call that checkpoint intact).
    let before: Vec<(std::path::PathBuf, Vec<u8>)> = ["config.yaml", "metrics.csv"]
        .iter()
        .map(|f| (out.join(f), std::fs::read(out.join(f)).unwrap_or_default()))
        .collect();
    let r = darl(&["train", "--resume", out.to_str().unwrap()]);
    assert_eq!(r.code, 1, "resume on +inf weights: {} {}", r.stdout, r.stderr);
    assert!(r.stderr.contains(key) && r.stderr.contains("non-finite"), "{}", r.stderr);
    for (f, b) in before {
        assert_eq!(std::fs::read(&f).unwrap_or_default(), b, "{} was changed by a refused resume", f.display());
    }
}

/// A disk that fills during a checkpoint (a private 2 MiB tmpfs in a mount namespace, filled
/// by tests/fixtures/disk_full.sh once two checkpoints are sealed): one error line naming the
/// file and the OS's "No space left on device", exit 1, no libtorch abort; the sealed
/// checkpoints stay valid, no temp dir is left, and once there is space `--resume` finishes
/// byte-identically to the uninterrupted run.
#[test]
fn a_full_disk_during_a_checkpoint_is_one_clear_error_and_resume_is_exact() {
    let reference = reference();
    let root = scratch("rel").join("disk-full");
    let _ = std::fs::remove_dir_all(&root);
    let (mnt, out) = (root.join("mnt"), root.join("out"));
    std::fs::create_dir_all(&mnt).unwrap();
    std::fs::create_dir_all(&out).unwrap();
    let cfg = write_config("ref.yaml", &config_text(""));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/disk_full.sh");
    // Root mounts in a plain mount namespace; anyone else needs a user namespace too.
    // SAFETY: geteuid(2) has no preconditions.
    let ns = if unsafe { libc::geteuid() } == 0 { "-m" } else { "-rm" };
    let st = Command::new("unshare")
        .arg(ns)
        .arg("sh")
        .arg(&script)
        .args([&mnt, &out])
        .arg(bin())
        .arg(&cfg)
        .arg(point_mass_dataset())
        .env("PATH", "/usr/bin:/bin")
        .status()
        .expect("unshare(1) is needed for this test (util-linux)");
    let error = std::fs::read_to_string(out.join("error")).unwrap_or_default();
    assert!(st.success() && error.is_empty(), "disk_full.sh: {st}: {error}");
    let read = |f: &str| std::fs::read_to_string(out.join(f)).unwrap_or_default();
    let stderr = read("fill.stderr");
    assert_eq!(read("fill.rc").trim(), "1", "{stderr}");
    let last = stderr.lines().last().unwrap_or("");
    assert!(last.starts_with("darl: error: ") && last.contains("No space left on device"), "{stderr}");
    assert!(last.contains("/run/") && (last.contains("model.pt") || last.contains("metrics.csv")), "{stderr}");
    assert!(!stderr.contains("terminate called") && !stderr.contains("c10::Error"), "{stderr}");
    // What the failed run left: sealed checkpoints that verify, no temp dir.
    let failed = out.join("after-fail");
    let sealed = darl::checkpoint::list(&failed);
    assert!(sealed.len() == 2 && sealed[0].0 >= 500, "{sealed:?}");
    for (step, dir) in &sealed {
        assert_eq!(darl::checkpoint::verify(dir).unwrap(), *step);
    }
    let names: Vec<String> = std::fs::read_dir(failed.join("checkpoints"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.starts_with(".tmp-")), "{names:?}");
    // A resume onto a completely full disk: one clear error, before its first write (the disk
    // estimate: no room for one more checkpoint) or at it (the OS's), and nothing lost.
    let full = read("full.stderr");
    assert_eq!(read("full.rc").trim(), "1", "{full}");
    let last = full.lines().last().unwrap_or("");
    let clear = last.contains("No space left on device") || last.contains("not enough disk space");
    assert!(last.starts_with("darl: error: ") && clear, "{full}");
    assert!(last.contains("/mnt/run"), "the error names the run's file or directory: {full}");
    assert!(!full.contains("terminate called"), "{full}");
    let after = out.join("after-full");
    assert_eq!(
        darl::checkpoint::list(&after).iter().map(|c| c.0).collect::<Vec<_>>(),
        sealed.iter().map(|c| c.0).collect::<Vec<_>>()
    );
    for (step, dir) in darl::checkpoint::list(&after) {
        assert_eq!(darl::checkpoint::verify(&dir).unwrap(), step);
    }
    for f in ["metrics.csv", "config.yaml"] {
        assert_eq!(std::fs::read(after.join(f)).unwrap(), std::fs::read(failed.join(f)).unwrap(), "{f} was changed");
    }
    assert_eq!(read("resume.rc").trim(), "0", "{}", read("resume.stderr"));
    let resumed = out.join("resumed");
    assert_eq!(
        std::fs::read(resumed.join("metrics.csv")).unwrap(),
        std::fs::read(reference.join("metrics.csv")).unwrap(),
        "metrics.csv differs from the uninterrupted run"
    );
    assert!(final_model(&resumed) == final_model(reference), "final weights differ from the uninterrupted run");
}

/// Bytes of every file under a directory, to prove it was left alone.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut v = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            if e.path().is_dir() {
                stack.push(e.path());
            } else {
                v.push((e.path(), std::fs::read(e.path()).unwrap()));
            }
        }
    }
    v.sort();
    v
}

/// A finished run that bad commands must not touch, and a fresh out dir for them.
fn guarded(name: &str) -> (PathBuf, Vec<(PathBuf, Vec<u8>)>, String) {
    let good = scratch("rel-guard").join(name);
    if !good.exists() {
        Command::new("cp").arg("-r").arg(reference()).arg(&good).status().unwrap();
    }
    let snap = snapshot(&good);
    let fresh = scratch("rel-guard").join(format!("{name}-new")).display().to_string();
    (good, snap, fresh)
}

fn expect_error(args: &[&str], env: &[(&str, &str)], phrases: &[&str]) -> Run {
    let r = darl_env(args, env);
    assert_eq!(r.code, 1, "{args:?}: exit {}; stderr {}", r.code, r.stderr);
    assert!(r.stderr.starts_with("darl: error: "), "{}", r.stderr);
    assert!(!r.stderr.contains("panicked") && !r.stderr.contains("Traceback"), "{}", r.stderr);
    for p in phrases {
        assert!(r.stderr.contains(p), "expected '{p}' in: {}", r.stderr);
    }
    r
}

fn check_untouched(good: &Path, snap: &[(PathBuf, Vec<u8>)], fresh: &str) {
    assert!(snapshot(good) == snap, "{}: an earlier run was modified", good.display());
    assert!(!Path::new(fresh).join("metrics.csv").exists(), "a failed start left a metrics.csv");
}

#[test]
fn bad_configs_name_the_key_and_the_file() {
    let (good, snap, fresh) = guarded("cfg");
    for (name, extra, phrases) in [
        ("unknown.yaml", "device: cpu\nunknown_key: 1\n", vec!["unknown.yaml", "unknown field `unknown_key`"]),
        ("typo.yaml", "", vec!["typo.yaml", "unknown field `etta`", "did you mean `eta`?"]),
        ("type.yaml", "", vec!["type.yaml", "invalid type"]),
        ("k0.yaml", "", vec!["k0.yaml", "uncertainty.k", "must be ≥ 1"]),
        ("cmax.yaml", "", vec!["cmax.yaml", "truncation.c_max", "must be < n_critics·n_quantiles = 15"]),
        ("eta.yaml", "", vec!["eta.yaml", "truncation.eta", "must be ≥ 0"]),
    ] {
        let text = match name {
            "typo.yaml" => config_text("").replace("eta: 10.0", "etta: 10.0"),
            "type.yaml" => config_text("").replace("batch_size: 32", "batch_size: many"),
            "k0.yaml" => config_text("").replace("k: 3", "k: 0"),
            "cmax.yaml" => config_text("").replace("c_max: 8", "c_max: 15"),
            "eta.yaml" => config_text("").replace("eta: 10.0", "eta: -1.0"),
            _ => config_text(extra),
        };
        let cfg = write_config(name, &text);
        for out in [fresh.as_str(), good.to_str().unwrap()] {
            let args = train_args(&cfg, out);
            expect_error(&args.iter().map(String::as_str).collect::<Vec<_>>(), &[], &phrases);
        }
    }
    check_untouched(&good, &snap, &fresh);
}

#[test]
fn bad_datasets_are_refused_before_anything_is_written() {
    let (good, snap, fresh) = guarded("data");
    let cfg = write_config("ok.yaml", &config_text(""));
    let missing = scratch("rel").join("nope.hdf5").display().to_string();
    for (ds, phrases) in [
        (missing.clone(), vec!["nope.hdf5' not found"]),
        (fixture("corrupt.hdf5"), vec!["corrupt.hdf5", "not a readable HDF5 file"]),
        (fixture("truncated.hdf5"), vec!["truncated.hdf5"]),
        (fixture("missing_key.hdf5"), vec!["missing_key.hdf5", "actions: missing key"]),
        (fixture("nan.hdf5"), vec!["observations: has a non-finite value (NaN)"]),
        (fixture("good.hdf5"), vec!["good.hdf5", "has dim 2", "obs_dim 3"]),
    ] {
        let args = ["train", "--config", &cfg, "--dataset", &ds, "--out", &fresh];
        expect_error(&args, &[], &phrases);
    }
    check_untouched(&good, &snap, &fresh);
}

#[test]
fn bad_devices_envs_and_directories_fail_cleanly() {
    let (good, snap, fresh) = guarded("misc");
    let cfg = write_config("ok.yaml", &config_text(""));
    let ds = point_mass_dataset();
    // --device cuda: a clear error without CUDA; where CUDA works, a short run on it.
    let cuda = darl(&["info", "--json"]).json()["cuda_available"].as_bool().expect("info --json: cuda_available");
    let cuda_args = ["train", "--config", &cfg, "--dataset", ds, "--out", &fresh, "--device", "cuda"];
    if !cuda {
        expect_error(&cuda_args, &[], &["--device cuda", "CUDA is not usable"]);
    } else {
        let mut args = cuda_args.to_vec();
        args.extend(["--steps", "200", "--eval-every", "100"]);
        let r = darl(&args);
        assert_eq!(r.code, 0, "--device cuda where CUDA works: {}", r.stderr);
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(Path::new(&fresh).join("eval.json")).unwrap()).unwrap();
        assert_eq!(v["provenance"]["device"], "cuda:0", "{v}");
        std::fs::remove_dir_all(&fresh).unwrap();
    }
    // An environment id the installed gymnasium lacks.
    let no_env = write_config("noenv.yaml", &config_text("").replace("darl/PointMass-v0", "NoSuchEnv-v9"));
    expect_error(
        &["train", "--config", &no_env, "--dataset", ds, "--out", &fresh],
        &[],
        &["unknown task 'NoSuchEnv-v9'", "not registered in the installed gymnasium"],
    );
    // A Python exception inside an env step: Python's own message, no traceback dump.
    let fixtures_py = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let raising =
        write_config("raise.yaml", &config_text("").replace("darl/PointMass-v0", "darl_test_envs:Raising-v0"));
    expect_error(
        &[
            "train",
            "--config",
            &raising,
            "--dataset",
            ds,
            "--out",
            &format!("{fresh}-raise"),
            "--steps",
            "20",
            "--eval-every",
            "10",
        ],
        &[("PYTHONPATH", fixtures_py.to_str().unwrap())],
        &["raised in step", "RuntimeError: simulated simulator failure at step 7"],
    );
    // A results directory that cannot be written (its parent is a file).
    let file = scratch("rel").join("a-file");
    std::fs::write(&file, "x").unwrap();
    let under = file.join("run").display().to_string();
    expect_error(
        &["train", "--config", &cfg, "--dataset", ds, "--out", &under],
        &[],
        &["cannot write to the run directory", "a-file/run"],
    );
    // Other outputs under a file: each error names the path (not a bare "File exists (os error 17)").
    let ds_out = file.join("x.hdf5").display().to_string();
    let pm = ["collect", "--task", "darl/PointMass-v0", "--level", "random", "--size", "50", "--out", &ds_out];
    expect_error(&pm, &[], &["a-file: cannot create the directory", "is a file"]);
    let plot_out = file.join("plots").display().to_string();
    let runs = scratch("rel-plot");
    if !runs.join("ref").exists() {
        Command::new("cp").arg("-r").arg(reference()).arg(runs.join("ref")).status().unwrap();
    }
    let runs = runs.display().to_string();
    expect_error(&["plot", &runs, "--out", &plot_out], &[], &["a-file/plots: cannot create the directory"]);
    let toy_out = file.join("toy").display().to_string();
    expect_error(&["toy", "--out", &toy_out], &[], &["a-file/toy: cannot create the directory"]);
    // A fresh start over a finished run, and a resume under a different config.
    let g = good.to_str().unwrap();
    expect_error(&["train", "--config", &cfg, "--dataset", ds, "--out", g], &[], &["already holds a run", "--resume"]);
    expect_error(&["train", "--resume", g, "--steps", "4000"], &[], &["different config", "train.steps", "--force"]);
    let other = write_config("other.yaml", &config_text("").replace("eta: 10.0", "eta: 3.0"));
    expect_error(&["train", "--resume", g, "--config", &other], &[], &["different config", "truncation.eta"]);
    check_untouched(&good, &snap, &fresh);
}

#[test]
fn a_diverging_run_stops_naming_the_step_and_the_tensor() {
    // Rewards of 3e38 are finite in f32, but their squared TD error is not.
    let ds = scratch("rel").join("huge-rewards.hdf5");
    let script = format!(
        "import h5py, numpy as np\nn = 500\ng = np.random.default_rng(0)\nwith h5py.File({:?}, 'w') as f:\n    f['observations'] = g.normal(size=(n, 3)).astype(np.float32)\n    f['actions'] = g.uniform(-1, 1, (n, 2)).astype(np.float32)\n    f['rewards'] = np.full(n, 3e38, np.float32)\n    f['terminals'] = np.zeros(n, bool)\n    f['timeouts'] = (np.arange(n) % 50 == 49)\n",
        ds.display().to_string()
    );
    let o = Command::new(PYTHON).arg("-c").arg(&script).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cfg = write_config(
        "diverge.yaml",
        "algo: td3bc\ntask: darl/PointMass-v0\ntrain: {steps: 200, batch_size: 32, eval_every: 100, eval_episodes: 2, log_every: 5, checkpoint_every: 3}\nactor: {hidden: [16]}\ncritic: {n_critics: 2, n_quantiles: 1, hidden: [16]}\n",
    );
    let out = scratch("rel").join("diverged");
    let r = darl(&["train", "--config", &cfg, "--dataset", ds.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(r.stderr.contains("training diverged at step "), "{}", r.stderr);
    assert!(r.stderr.contains("is not finite") && r.stderr.contains("no checkpoint had been written"), "{}", r.stderr);
    // Named: the loss (logged step) or the first non-finite checkpointed tensor.
    assert!(r.stderr.contains("critic loss") || r.stderr.contains("tensor "), "{}", r.stderr);
    // No checkpoint holding NaN/Inf was written.
    for e in std::fs::read_dir(out.join("checkpoints")).into_iter().flatten().flatten() {
        assert!(
            !e.file_name().to_string_lossy().starts_with("step-"),
            "a checkpoint of a diverged run: {:?}",
            e.path()
        );
    }
}
