//! `darl dataset info|check` on files the tests write: D4RL's qlearning_dataset rule, float64,
//! Minari, and every kind of bad input (exit 1 with the file and key named, never a panic).
use super::common::*;

fn info(name: &str, extra: &[&str]) -> serde_json::Value {
    let p = fixture(name);
    let mut args = vec!["dataset", "info", p.as_str(), "--json"];
    args.extend_from_slice(extra);
    let r = darl(&args);
    assert_eq!(r.code, 0, "{name}: {}", r.stderr);
    r.json()
}

#[test]
fn qlearning_rule_on_a_written_file() {
    let v = info("good.hdf5", &[]);
    assert_eq!(v["rows"], 7);
    // Rows 0..4 kept; row 5 (time-out) and row 6 (last) dropped.
    assert_eq!(v["transitions"], 5);
    assert_eq!(v["episodes"], 3);
    assert_eq!(v["terminals"], 1);
    assert_eq!(v["timeouts"], 1);
    assert_eq!(v["obs_dim"], 2);
    assert_eq!(v["act_dim"], 1);
    assert_eq!(v["dtype"], "float32");
    // Episode returns 30, 120, 60.
    assert!((v["return_mean"].as_f64().unwrap() - 70.0).abs() < 1e-9);
    assert!(v["score_mean"].is_null());
    let keep = info("good.hdf5", &["--keep-timeouts"]);
    assert_eq!(keep["transitions"], 7);
}

#[test]
fn float64_and_column_vectors_load_the_same() {
    let a = info("good.hdf5", &[]);
    let b = info("f64.hdf5", &[]);
    let c = info("col_rewards.hdf5", &[]);
    assert_eq!(b["dtype"], "float64");
    for k in ["transitions", "episodes", "terminals", "return_mean"] {
        assert_eq!(a[k], b[k], "{k}");
        assert_eq!(a[k], c[k], "{k}");
    }
}

#[test]
fn minari_layout_loads() {
    let v = info("minari.hdf5", &[]);
    assert_eq!(v["format"], "minari");
    assert_eq!(v["rows"], 7);
    assert_eq!(v["episodes"], 2);
    // The truncated last step of episode 1 is dropped; true next observations are used.
    assert_eq!(v["transitions"], 6);
    assert_eq!(v["terminals"], 1);
}

fn bad(name: &str, expect: &[&str]) {
    let p = fixture(name);
    let r = darl(&["dataset", "info", p.as_str()]);
    assert_eq!(r.code, 1, "{name}: exit {} stderr {}", r.code, r.stderr);
    assert!(!r.stderr.contains("panicked"), "{name}: {}", r.stderr);
    for e in expect {
        assert!(r.stderr.contains(e), "{name}: expected '{e}' in: {}", r.stderr);
    }
}

#[test]
fn bad_inputs_name_the_file_and_key() {
    bad("missing_key.hdf5", &["missing_key.hdf5", "actions: missing key"]);
    bad("len_mismatch.hdf5", &["rewards: has 6 rows, but observations has 7"]);
    bad("nan.hdf5", &["observations: has a non-finite value (NaN) at row 3"]);
    bad("inf.hdf5", &["rewards: has a non-finite value (inf) at row 4"]);
    bad("wrong_dtype.hdf5", &["observations: has dtype |S1"]);
    bad("int_obs.hdf5", &["observations: has dtype int64"]);
    bad("bad_shape.hdf5", &["rewards: has shape [7, 2]"]);
    bad("truncated.hdf5", &["truncated.hdf5"]);
    bad("corrupt.hdf5", &["corrupt.hdf5: <file>: not a readable HDF5 file"]);
    bad("empty.hdf5", &["empty.hdf5: <file>: not a readable HDF5 file"]);
    bad("does_not_exist.hdf5", &["dataset '", "does_not_exist.hdf5' not found"]);
}

#[test]
fn dims_must_match_the_task() {
    let p = fixture("good.hdf5");
    let r = darl(&["dataset", "info", p.as_str(), "--task", "hopper-medium-v2"]);
    assert_eq!(r.code, 1);
    assert!(r.stderr.contains("observations: has dim 2, but the task's environment has obs_dim 11"), "{}", r.stderr);
}

#[test]
fn task_scores_the_returns() {
    let p = fixture("hopper_states.hdf5");
    let r = darl(&["dataset", "info", p.as_str(), "--task", "hopper-medium-v2", "--json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let v = r.json();
    let (m, s) = (v["return_mean"].as_f64().unwrap(), v["score_mean"].as_f64().unwrap());
    assert!((s - 100.0 * (m + 20.272305) / (3234.3 + 20.272305)).abs() < 1e-9);
}

#[test]
fn state_replay_check_passes_on_real_states_and_fails_on_tampered() {
    let p = fixture("hopper_states.hdf5");
    let r = darl(&["dataset", "check", p.as_str(), "--task", "hopper-medium-v2", "--json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let v = r.json();
    assert_eq!(v["rows_checked"], 120);
    assert!(v["obs_max_err"].as_f64().unwrap() < 1e-5, "{v}");
    assert!(v["step_frac_1e5"].as_f64().unwrap() > 0.99, "{v}");
    assert_eq!(v["next_source"], "observations[i+1]");
    assert_eq!(v["pass"], true);
    // With next_observations every row's step is checked (episode ends too).
    let n = fixture("hopper_next.hdf5");
    let r = darl(&["dataset", "check", n.as_str(), "--task", "hopper-medium-v2", "--json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let v = r.json();
    assert_eq!(v["next_source"], "next_observations");
    assert_eq!(v["steps_checked"], 120, "{v}");
    assert!(v["step_frac_1e3"].as_f64().unwrap() == 1.0, "{v}");
    // Actions shifted by one row: states replay, steps do not, and the check fails on the steps.
    let m = fixture("hopper_misaligned.hdf5");
    let r = darl(&["dataset", "check", m.as_str(), "--task", "hopper-medium-v2"]);
    assert_eq!(r.code, 1, "{}", r.stdout);
    assert!(r.stderr.contains("stepping the actions reproduced only"), "{}", r.stderr);
    assert!(!r.stderr.contains("state replay reproduced only"), "{}", r.stderr);
    let t = fixture("hopper_tampered.hdf5");
    let r = darl(&["dataset", "check", t.as_str(), "--task", "hopper-medium-v2"]);
    assert_eq!(r.code, 1);
    assert!(r.stderr.contains("state replay reproduced only 0.00 %"), "{}", r.stderr);
    let g = fixture("good.hdf5");
    let r = darl(&["dataset", "check", g.as_str(), "--task", "Swimmer-v4"]);
    assert_eq!(r.code, 1);
    assert!(r.stderr.contains("obs_dim 8"), "{}", r.stderr);
}
