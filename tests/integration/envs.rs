//! Baseline evaluation through the real gymnasium/MuJoCo: scores, seeding, vectorisation.
use super::common::*;

fn eval(task: &str, episodes: usize, seed: u64, extra: &[&str]) -> serde_json::Value {
    let (e, s) = (episodes.to_string(), seed.to_string());
    let mut args = vec!["eval", "--task", task, "--policy", "random", "--episodes", &e, "--seed", &s, "--json"];
    args.extend_from_slice(extra);
    let r = darl(&args);
    assert_eq!(r.code, 0, "{}", r.stderr);
    r.json()
}

#[test]
fn random_policy_scores_near_zero_on_locomotion() {
    // D4RL's REF_MIN is the return of a uniform random policy: scores must be ≈ 0.
    for task in ["hopper-random-v2", "halfcheetah-random-v2", "walker2d-random-v2"] {
        let v = eval(task, 50, 0, &[]);
        let s = v["score_mean"].as_f64().unwrap();
        assert!(s.abs() <= 2.0, "{task}: score_mean {s}");
        assert_eq!(v["returns"].as_array().unwrap().len(), 50);
        for k in ["task", "env_id", "policy", "episodes", "seed", "lengths", "return_mean", "return_std", "score_std"] {
            assert!(v.get(k).is_some(), "{task}: missing {k}");
        }
    }
}

#[test]
fn same_seed_same_returns_different_seed_different() {
    let a = eval("hopper-random-v2", 6, 3, &[]);
    let b = eval("hopper-random-v2", 6, 3, &["--num-envs", "1"]);
    let c = eval("hopper-random-v2", 6, 4, &[]);
    assert_eq!(a["returns"], b["returns"], "same seed, other batch size");
    assert_ne!(a["returns"], c["returns"]);
}

#[test]
fn time_limit_ends_episodes_at_1000_steps() {
    // HalfCheetah never terminates: every episode is truncated at the time limit.
    let v = eval("halfcheetah-random-v2", 2, 0, &[]);
    for l in v["lengths"].as_array().unwrap() {
        assert_eq!(l.as_u64(), Some(1000));
    }
}

#[test]
fn adroit_random_returns_match_d4rl_references() {
    // Checks the D4RL reward/termination fix-ups: a random policy scores ≈ 0 (REF_MIN is
    // D4RL's random return). Pen's spread is wide (bonus of +50 near the goal).
    for (task, tol) in
        [("door-human-v1", 2.0), ("hammer-human-v1", 2.0), ("relocate-human-v1", 2.0), ("pen-human-v1", 5.0)]
    {
        let v = eval(task, 30, 0, &[]);
        let s = v["score_mean"].as_f64().unwrap();
        assert!(s.abs() <= tol, "{task}: score_mean {s}");
    }
    let pen = eval("pen-human-v1", 3, 0, &[]);
    for l in pen["lengths"].as_array().unwrap() {
        assert!(l.as_u64().unwrap() <= 100, "pen episodes are 100 steps in D4RL");
    }
}

#[test]
fn raw_gym_ids_report_null_scores() {
    let v = eval("InvertedDoublePendulum-v4", 2, 0, &[]);
    assert!(v["score_mean"].is_null());
    assert!(v["return_mean"].as_f64().is_some());
}

#[test]
fn unknown_and_mujoco_py_ids_are_clear_errors() {
    let r = darl(&["eval", "--task", "ant-medium-v7", "--episodes", "1"]);
    assert_eq!(r.code, 1);
    assert!(r.stderr.contains("unknown task 'ant-medium-v7'") && r.stderr.contains("hopper-{"), "{}", r.stderr);
    let r = darl(&["eval", "--task", "Walker2d-v3", "--episodes", "1"]);
    assert_eq!(r.code, 1);
    assert!(r.stderr.contains("use Walker2d-v4"), "{}", r.stderr);
}
