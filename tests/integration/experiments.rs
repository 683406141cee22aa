//! `darl ood` (both .npz layouts, the shared Thyroid file, bad files) and `darl toy` (Fig. 1:
//! DARL's AUROC, the files it writes), at sizes that run in seconds.
use std::path::Path;

use super::common::*;

#[test]
fn ood_finds_separated_anomalies_in_both_layouts() {
    for f in ["ood_xy.npz", "ood_kdd.npz"] {
        let r = darl(&["ood", "--data", &fixture(f), "--splits", "3", "--json"]);
        assert_eq!(r.code, 0, "{f}: {}", r.stderr);
        let v = r.json();
        assert_eq!(v["splits"], 3);
        assert_eq!(v["rows"], 600);
        assert_eq!(v["features"], 4);
        assert!((v["anomaly_share"].as_f64().unwrap() - 0.1).abs() < 1e-9);
        assert!(v["f1_mean"].as_f64().unwrap() > 0.97, "{f}: {v}");
        for k in ["precision_mean", "recall_mean", "f1_std"] {
            assert!(v[k].is_number(), "{k}");
        }
    }
}

#[test]
fn ood_on_the_shared_thyroid_file_writes_the_paper_table() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/ood/thyroid_odds.npz");
    // The project's shared data sit beside the checkout (CI copies them there too): a missing
    // file is a broken set-up, not a reason to pass.
    assert!(data.exists(), "{} is missing: the Thyroid test needs the shared OOD data", data.display());
    let md = scratch("ood").join("thyroid.md");
    let r = darl(&["ood", "--data", data.to_str().unwrap(), "--splits", "2", "--out", md.to_str().unwrap(), "--json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let v = r.json();
    assert_eq!(v["rows"], 3772);
    let f1 = v["f1_mean"].as_f64().unwrap();
    assert!(f1 > 0.5 && f1 <= 1.0, "{f1}");
    let table = std::fs::read_to_string(&md).unwrap();
    assert!(table.contains("| GOAD (paper, published) | - | - | 0.745 |"), "{table}");
    assert!(table.contains("**darl (measured)**"), "{table}");
}

#[test]
fn ood_bad_files_are_clear_errors() {
    for (f, phrase) in [
        ("ood_bad.npz", "needs arrays `x` and `y`, or `kdd`"),
        ("ood_labels.npz", "labels must be 0 (normal) or 1 (anomaly)"),
        ("corrupt.hdf5", "not a readable .npz file"),
    ] {
        let r = darl(&["ood", "--data", &fixture(f)]);
        assert_eq!(r.code, 1, "{f}: {}", r.stderr);
        assert!(r.stderr.contains(phrase) && !r.stderr.contains("Traceback"), "{f}: {}", r.stderr);
    }
}

#[test]
fn toy_separates_near_from_far_for_darl() {
    let out = scratch("toy");
    let r = darl(&["toy", "--out", out.to_str().unwrap(), "--steps", "300", "--json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let v = r.json();
    let darl_auroc = v["auroc"]["darl"].as_f64().unwrap();
    assert!(darl_auroc >= 0.95, "darl AUROC {darl_auroc}");
    for k in ["mc_dropout", "ensemble", "vae"] {
        let a = v["auroc"][k].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&a), "{k}: {a}");
    }
    assert!(out.join("toy_uncertainty.png").exists());
    let csv = std::fs::read_to_string(out.join("toy_grid.csv")).unwrap();
    assert!(csv.starts_with("state,action,region,darl,mc_dropout,ensemble,vae"), "{}", &csv[..80]);
    assert_eq!(csv.lines().count(), 1 + 101 * 61);
}

/// Without --out, toy and noise write under the current directory, and refuse to default onto
/// the project's committed results/toy and results/noise.
#[test]
fn toy_and_noise_never_default_onto_the_committed_figures() {
    let results = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("results");
    let before = std::fs::read(results.join("toy/toy_uncertainty.png")).ok();
    for args in [vec!["toy", "--steps", "1"], vec!["noise", "--dataset", "missing.hdf5"]] {
        let o = std::process::Command::new(bin())
            .args(&args)
            .current_dir(&results)
            .env("PATH", "/usr/bin:/bin")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains("committed figures") && err.contains("--out"), "{args:?}: {err}");
    }
    assert_eq!(std::fs::read(results.join("toy/toy_uncertainty.png")).ok(), before, "results/toy was touched");
}

/// Counts of zero are refused with exit 1 and a message naming the flag (not a config file),
/// before any work.
#[test]
fn zero_counts_and_empty_inputs_are_errors() {
    let smoke = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/sweeps/smoke.yaml").display().to_string();
    let empty = scratch("empty-runs");
    let missing_run = scratch("no-run").join("r").display().to_string();
    let xy = fixture("ood_xy.npz");
    let pm = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/pointmass/darl.yaml").display().to_string();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["ood", "--data", &xy, "--k", "0"], "--k"),
        (vec!["ood", "--data", &xy, "--splits", "0"], "--splits"),
        (vec!["sweep", &smoke, "--jobs", "0", "--dry-run"], "--jobs"),
        (vec!["rollout", "--checkpoint", &missing_run, "--episodes", "0"], "--episodes"),
        (vec!["plot", empty.to_str().unwrap()], "no eval.json"),
        (vec!["plot", empty.to_str().unwrap(), "--drops"], "no eval.json"),
        (vec!["sweep", &smoke, "--only", "nothing-*", "--dry-run"], "no run"),
        (
            vec!["train", "--config", &pm, "--steps", "0", "--out", &missing_run],
            "--steps 0: must be ≥ 1, got 0 (Gradient steps.)",
        ),
    ];
    for (args, phrase) in cases {
        let r = darl(&args);
        assert_eq!(r.code, 1, "{args:?}: {}", r.stderr);
        assert!(r.stderr.contains(phrase), "{args:?}: {}", r.stderr);
        assert!(!r.stderr.contains("panicked"), "{args:?}: {}", r.stderr);
    }
}
