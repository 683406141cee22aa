//! `darl collect`: D4RL layout on disk, reuse without --force, resumable SAC runs, and an
//! atomic writer (a write killed midway leaves nothing under the final name).
use std::process::Command;

use super::common::*;

const TASK: &str = "darl/PointMass-v0";
/// The small SAC runs' evaluation and checkpoint cadence (env steps) and episodes.
const SAC_EVERY_100: [&str; 6] = ["--eval-every", "100", "--eval-episodes", "2", "--checkpoint-every", "100"];

#[test]
fn random_hopper_dataset_passes_the_state_check_and_loads_like_d4rl() {
    let dir = scratch("collect-hopper");
    let out = dir.join("hopper-random.hdf5").display().to_string();
    let r = darl(&["collect", "--task", "hopper", "--level", "random", "--size", "3000", "--out", &out]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let c = darl(&["dataset", "check", &out, "--task", "hopper-random-v2", "--json"]);
    assert_eq!(c.code, 0, "{}", c.stderr);
    assert_eq!(c.json()["pass"], true);
    let v = darl(&["dataset", "info", &out, "--task", "hopper-random-v2", "--json"]).json();
    assert_eq!(v["rows"], 3000);
    assert_eq!(v["has_qpos_qvel"], true);
    let s = v["score_mean"].as_f64().unwrap();
    assert!((-2.0..=5.0).contains(&s), "random hopper score {s} outside D4RL's band");
    // A finished file is reused, never regenerated silently; a different size is refused.
    let again = darl(&["collect", "--task", "hopper", "--level", "random", "--size", "3000", "--out", &out]);
    assert!(again.stderr.contains("reusing"), "{}", again.stderr);
    assert!(again.stdout.contains("3000 rows"), "{}", again.stdout);
    let other = darl(&["collect", "--task", "hopper", "--level", "random", "--size", "10", "--out", &out]);
    assert_eq!(other.code, 1, "{}", other.stderr);
    assert!(other.stderr.contains("3000 rows (asked: --size 10)"), "{}", other.stderr);
}

#[test]
fn sac_run_resumes_where_it_stopped() {
    let data = scratch("collect-resume").display().to_string();
    let mut common = vec!["--task", TASK, "--level", "expert", "--size", "500", "--warmup", "100", "--data-dir", &data];
    common.extend_from_slice(&SAC_EVERY_100);
    let mut a = vec!["collect", "--steps", "300"];
    a.extend_from_slice(&common);
    let r = darl(&a);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stderr.contains("stopped at env step 300"), "{}", r.stderr);
    let mut b = vec!["collect", "--steps", "500", "--force"];
    b.extend_from_slice(&common);
    let r = darl(&b);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stderr.contains("resuming SAC run") && r.stderr.contains("at env step 300"), "{}", r.stderr);
    assert!(r.stderr.contains("stopped at env step 500"), "{}", r.stderr);
    let curve = std::fs::read_to_string(format!("{data}/policies/darl_pointmass-v0-sac-s0/curve.csv")).unwrap();
    assert_eq!(curve.lines().count(), 1 + 5, "{curve}");
    assert!(std::path::Path::new(&format!("{data}/policies/darl_pointmass-v0-expert/actor.pt")).exists());
    // The SAC run's TensorBoard stream, rewritten at the resume, is its curve.csv: the five
    // evaluations and SAC's losses, each step once.
    let tb = super::reliability::read_tensorboard_csv(
        std::path::Path::new(&format!("{data}/policies/darl_pointmass-v0-sac-s0")),
        "curve.csv",
    );
    let none = (serde_json::json!([]), serde_json::json!([]), serde_json::json!({}), serde_json::json!([]));
    assert_eq!((tb["missing"].clone(), tb["extra"].clone(), tb["dups"].clone(), tb["mismatch"].clone()), none, "{tb}");
    let header: Vec<&str> = curve.lines().next().unwrap().split(',').collect();
    let last: Vec<&str> = curve.lines().last().unwrap().split(',').collect();
    for col in ["eval_return_sampled", "critic_loss", "alpha", "entropy"] {
        let i = header.iter().position(|h| *h == col).unwrap_or_else(|| panic!("{col} not in curve.csv: {curve}"));
        assert!(last[i].parse::<f64>().is_ok(), "{col} has no value in the last evaluation: {curve}");
    }
    assert!(tb["points"].as_u64().unwrap() >= 5 * 4, "{tb}");
    // The SAC run continues only under the settings it was started with.
    let mut c = vec!["collect", "--steps", "600", "--force", "--critic-lr", "0.01"];
    c.extend_from_slice(&common);
    let r = darl(&c);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(r.stderr.contains("other settings") && r.stderr.contains("critic_lr"), "{}", r.stderr);
    let st =
        std::fs::read_to_string(format!("{data}/policies/darl_pointmass-v0-sac-s0/checkpoint/state.json")).unwrap();
    assert!(!st.contains("0.01"), "state.json must keep the settings the run has: {st}");
}

/// A SAC run stopped mid-episode, once inside the warm-up and twice after it, and resumed each
/// time, ends where the uninterrupted run ends: the same evaluations, weights, optimiser state
/// and replay buffer, byte for byte. (Before the in-flight episode was replayed on resume, the
/// resumed run cut that episode and drew a new one, and went its own way from there.)
#[test]
fn resumed_sac_run_equals_the_uninterrupted_one() {
    let run = |name: &str, legs: &[&str]| {
        let data = scratch(name).display().to_string();
        for steps in legs {
            // medium-replay: the buffer itself, without the expert level's 50-episode checks.
            let mut a = vec!["collect", "--task", TASK, "--level", "medium-replay", "--warmup", "50", "--threads", "1"];
            a.extend_from_slice(&SAC_EVERY_100);
            a.extend_from_slice(&["--steps", steps, "--force", "--data-dir", &data]);
            let r = darl(&a);
            assert_eq!(r.code, 0, "{}", r.stderr);
            assert!(r.stderr.contains(&format!("stopped at env step {steps}")), "{}", r.stderr);
            assert!(!r.stderr.contains("did not reproduce"), "{}", r.stderr);
        }
        let sac = format!("{data}/policies/darl_pointmass-v0-sac-s0");
        let read = |f: &str| std::fs::read(format!("{sac}/{f}")).unwrap_or_else(|e| panic!("{sac}/{f}: {e}"));
        (read("curve.csv"), read("checkpoint/model.pt"), read("checkpoint/state.json"))
    };
    // 30 is inside the warm-up, 190 and 260 inside episodes (50 steps each, barring early ends).
    let whole = run("collect-resume-whole", &["300"]);
    let legs = run("collect-resume-legs", &["30", "190", "260", "300"]);
    assert!(legs.1 == whole.1, "the checkpoint's weights / optimiser state / buffer differ after the resumes");
    // Each stop evaluates its last step too (30, 190, 260): the curves agree on every other row,
    // to the last digit (the evaluations kept in state.json round-trip exactly).
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    let extra = |l: &&str| !["30,", "190,", "260,"].iter().any(|p| l.starts_with(p));
    let (w, l) = (text(&whole.0), text(&legs.0));
    assert_eq!(l.lines().filter(extra).collect::<Vec<_>>(), w.lines().collect::<Vec<_>>(), "curve.csv differs");
    assert_eq!(l.lines().count(), w.lines().count() + 3, "{l}");
    let state = |b: &[u8]| {
        let mut v: serde_json::Value = serde_json::from_slice(b).unwrap();
        v.as_object_mut().unwrap().remove("evals");
        v
    };
    assert_eq!(state(&legs.2), state(&whole.2), "state.json (step, episodes, streams) differs");
}

/// An existing dataset file is reused only when its metadata matches what is asked for.
#[test]
fn collect_refuses_to_reuse_a_different_set() {
    let out = scratch("collect-reuse").join("pm.hdf5").display().to_string();
    let base = ["collect", "--task", TASK, "--level", "random", "--out", &out];
    let with = |extra: &[&str]| {
        let mut a = base.to_vec();
        a.extend_from_slice(extra);
        darl(&a)
    };
    assert_eq!(with(&["--size", "500", "--seed", "1"]).code, 0);
    let r = with(&["--size", "500", "--seed", "1"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stderr.contains("reusing it"), "{}", r.stderr);
    let r = with(&["--size", "400", "--seed", "1"]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(r.stderr.contains("500 rows (asked: --size 400)") && r.stderr.contains("--force"), "{}", r.stderr);
    let r = with(&["--size", "500", "--seed", "2"]);
    assert_eq!(r.code, 1);
    assert!(r.stderr.contains("seed 1 (asked: 2)"), "{}", r.stderr);
    let r = with(&["--size", "400", "--seed", "2", "--force"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
}

#[test]
fn a_killed_write_leaves_no_file_under_the_final_name() {
    let dir = scratch("atomic");
    let fin = dir.join("final.hdf5");
    // Kill the writer with SIGKILL after its first dataset is written.
    let code = format!(
        "import sys, os, signal, numpy as np\nsys.path.insert(0, {py:?})\nimport h5py, darl_io\norig = h5py.Group.create_dataset\ndef boom(self, *a, **k):\n    r = orig(self, *a, **k); self.file.flush(); os.kill(os.getpid(), signal.SIGKILL)\nh5py.Group.create_dataset = boom\ndarl_io.write_d4rl({fin:?}, {{'observations': np.zeros((1000, 3), np.float32), 'actions': np.zeros((1000, 1), np.float32)}}, {{}})\n",
        py = concat!(env!("CARGO_MANIFEST_DIR"), "/py"),
        fin = fin.display().to_string()
    );
    let st = Command::new(PYTHON).arg("-c").arg(&code).status().unwrap();
    assert!(!st.success(), "the writer was supposed to die");
    assert!(!fin.exists(), "a half-written file appeared under the final name");
    let leftovers: Vec<_> = std::fs::read_dir(&dir).unwrap().filter_map(|e| e.ok()).map(|e| e.file_name()).collect();
    assert!(leftovers.iter().all(|n| n.to_string_lossy().contains(".tmp-")), "{leftovers:?}");
}

#[test]
fn recipe_makes_missing_sets_once_and_records_them() {
    let dir = scratch("collect-recipe");
    let recipe = dir.join("datasets.yaml");
    std::fs::write(
        &recipe,
        format!(
            "sets:\n  - {{name: darl_pointmass-v0-random-gen-v2, task: {TASK}, level: random, size: 500, seed: 2}}\n"
        ),
    )
    .unwrap();
    let (data, recs) = (dir.join("data"), dir.join("records"));
    let args = [
        "collect",
        "--recipe",
        recipe.to_str().unwrap(),
        "--data-dir",
        data.to_str().unwrap(),
        "--records-dir",
        recs.to_str().unwrap(),
    ];
    let r = darl(&args);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(data.join("darl_pointmass-v0-random-gen-v2.hdf5").exists());
    let read = || -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(recs.join("datasets.json")).unwrap()).unwrap()
    };
    let v = read();
    assert_eq!(v[0]["name"], "darl_pointmass-v0-random-gen-v2");
    assert_eq!(v[0]["rows"], 500);
    assert_eq!(v[0]["recipe"]["seed"], 2);
    let wall = v[0]["wall_s"].as_f64().expect("a made set records its time");
    assert!(std::fs::read_to_string(recs.join("datasets.md"))
        .unwrap()
        .contains("| darl_pointmass-v0-random-gen-v2 | "));
    // A rerun reuses the file and keeps the recorded time.
    let again = darl(&args);
    assert_eq!(again.code, 0, "{}", again.stderr);
    assert!(again.stderr.contains("exists"), "{}", again.stderr);
    assert_eq!(read()[0]["wall_s"].as_f64(), Some(wall));
    // --force has no meaning in recipe mode (it used to be accepted and ignored): refused.
    let forced = darl(&[&args[..], &["--force"]].concat());
    assert_eq!(forced.code, 1, "{}", forced.stderr);
    assert_eq!(forced.stderr.trim().lines().count(), 1, "one line: {}", forced.stderr);
    assert!(forced.stderr.contains("--force") && forced.stderr.contains("--recipe"), "{}", forced.stderr);
    // The record names the recipe file it came from (and datasets.md says so) and keeps the
    // set's content hash; the same set found again raises no warning.
    assert_eq!(read()[0]["recipe_file"], recipe.to_str().unwrap());
    assert!(read()[0]["content_sha256"].as_str().is_some_and(|h| h.len() == 64));
    let md = std::fs::read_to_string(recs.join("datasets.md")).unwrap();
    assert!(md.contains(&format!("--recipe {}`", recipe.display())), "{md}");
    assert!(!again.stderr.contains("differs from its record"), "{}", again.stderr);
    // A record that does not match the file (tampered here: as a set made on another CPU
    // would differ) is reported in one warning naming the set, recorded vs made.
    let mut v = read();
    v[0]["episodes"] = serde_json::json!(v[0]["episodes"].as_u64().unwrap() + 7);
    v[0]["content_sha256"] = serde_json::json!("0".repeat(64));
    std::fs::write(recs.join("datasets.json"), serde_json::to_string_pretty(&v).unwrap()).unwrap();
    let tampered = darl(&args);
    assert_eq!(tampered.code, 0, "{}", tampered.stderr);
    let w = tampered.stderr.lines().find(|l| l.contains("differs from its record")).unwrap_or_default().to_string();
    assert!(
        w.contains("darl_pointmass-v0-random-gen-v2") && w.contains("recorded") && w.contains("not comparable"),
        "{}",
        tampered.stderr
    );
    // A set whose name is not the file collect makes is refused, naming both.
    std::fs::write(&recipe, format!("sets:\n  - {{name: wrong-name, task: {TASK}, level: random, size: 500}}\n"))
        .unwrap();
    let bad = darl(&args);
    assert_eq!(bad.code, 1);
    assert!(
        bad.stderr.contains("wrong-name") && bad.stderr.contains("darl_pointmass-v0-random-gen-v2"),
        "{}",
        bad.stderr
    );
}
