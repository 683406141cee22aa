//! `darl collect` + `darl train` + `darl eval --checkpoint` end to end on the pure-Rust point
//! mass (no MuJoCo): every algorithm trains, runs are deterministic, the run dir is complete.
use std::sync::OnceLock;

use super::common::*;

fn sha256_hex(bytes: &[u8]) -> String {
    darl::hash::sha256_hex(bytes)
}

const TASK: &str = "darl/PointMass-v0";

/// A small random dataset of the point mass, made once by `darl collect`.
pub fn point_mass_dataset() -> &'static str {
    static P: OnceLock<String> = OnceLock::new();
    P.get_or_init(|| {
        let out = scratch("pm").join("pm-random.hdf5");
        let o = out.display().to_string();
        let r = darl(&["collect", "--task", TASK, "--level", "random", "--size", "3000", "--seed", "1", "--out", &o]);
        assert_eq!(r.code, 0, "{}", r.stderr);
        assert!(r.stdout.contains("3000 rows"), "{}", r.stdout);
        o
    })
}

fn config(algo: &str) -> String {
    let train = "steps: 120, batch_size: 32, eval_every: 60, eval_episodes: 3, log_every: 20, checkpoint_every: 60";
    config_with(algo, 32, train, &scratch("cfg"))
}

/// A point-mass config of `algo` with `hidden`-wide layers and the given `train:` fields,
/// written into `dir`; returns its path.
fn config_with(algo: &str, hidden: usize, train: &str, dir: &std::path::Path) -> String {
    let critic = match algo {
        "td3bc" | "iql" | "cql" => format!("critic: {{n_critics: 2, n_quantiles: 1, hidden: [{hidden}, {hidden}]}}\n"),
        "bc" => String::new(),
        _ => format!("critic: {{n_critics: 3, n_quantiles: 5, hidden: [{hidden}, {hidden}]}}\n"),
    };
    let trunc = match algo {
        "darl" => "truncation: {eta: 10.0, c_min: 1, c_max: 8}\nuncertainty: {k: 3, reference_samples: 500}\n",
        "tqc" => "truncation: {c_min: 2, c_max: 2}\n",
        _ => "",
    };
    let y = format!(
        "algo: {algo}\ntask: {TASK}\nseed: 3\ntrain: {{{train}}}\nactor: {{hidden: [{hidden}, {hidden}]}}\n{critic}{trunc}"
    );
    let p = dir.join(format!("{algo}.yaml"));
    std::fs::write(&p, y).unwrap();
    p.display().to_string()
}

fn train(algo: &str, out: &str, extra: &[&str]) -> Run {
    let cfg = config(algo);
    let ds = point_mass_dataset();
    let mut args = vec!["train", "--config", cfg.as_str(), "--dataset", ds, "--out", out, "--json"];
    args.extend_from_slice(extra);
    darl(&args)
}

#[test]
fn every_algorithm_trains_and_writes_a_complete_run_dir() {
    for algo in ["darl", "n-darl", "tqc", "td3bc", "bc", "iql", "cql"] {
        let out = scratch("runs").join(algo).display().to_string();
        let r = train(algo, &out, &[]);
        assert_eq!(r.code, 0, "{algo}: {}", r.stderr);
        let v = r.json();
        assert_eq!(v["algo"], algo);
        assert_eq!(v["steps"], 120);
        assert_eq!(v["evals"].as_array().unwrap().len(), 2, "{algo}: evaluations at 60 and 120");
        assert!(v["final_score"].is_null(), "the point mass has no D4RL reference");
        for f in [
            "config.yaml",
            "metrics.csv",
            "eval.json",
            "checkpoints/step-0000000120/model.pt",
            "checkpoints/step-0000000120/state.json",
            "checkpoints/step-0000000060/manifest.json",
        ] {
            assert!(std::path::Path::new(&out).join(f).exists(), "{algo}: missing {f}");
        }
        let csv = std::fs::read_to_string(format!("{out}/metrics.csv")).unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert!(lines[0].starts_with("step,critic_loss,actor_loss,q_mean"), "{}", lines[0]);
        assert_eq!(lines.len(), 1 + 6, "{algo}: rows at 20, 40, …, 120");
        if algo == "darl" {
            // U columns and the number of dropped atoms are filled for darl only.
            let head: Vec<&str> = lines[0].split(',').collect();
            for line in &lines[1..] {
                let row: Vec<&str> = line.split(',').collect();
                let col = |name: &str| -> f64 {
                    let i = head.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"));
                    row[i].parse().unwrap_or_else(|_| panic!("{name} = {:?}", row[i]))
                };
                let drop = col("drop_mean");
                assert!((1.0..=8.0).contains(&drop), "drop_mean {drop}");
                let q = [col("drop_p05"), col("drop_p50"), col("drop_p95"), col("drop_max")];
                assert!(q[0] >= 1.0 && q.windows(2).all(|w| w[0] <= w[1]) && q[3] <= 8.0, "drop quantiles {q:?}");
                let (at_min, at_max) = (col("drop_at_min"), col("drop_at_max"));
                assert!((0.0..=1.0).contains(&at_min) && (0.0..=1.0).contains(&at_max) && at_min + at_max <= 1.0);
                assert!(col("u_p99") >= col("u_p95") && col("u_p95") >= col("u_p50"));
            }
        }
        // The resolved config is written and parses again.
        let yaml = std::fs::read_to_string(format!("{out}/config.yaml")).unwrap();
        assert!(yaml.contains(&format!("algo: {algo}")));
        // Provenance: the config's and the dataset's hashes, the build, the settings.
        let p = &v["provenance"];
        assert_eq!(p["config_sha256"], sha256_hex(yaml.as_bytes()), "{algo}: {p}");
        let ds = std::fs::read(point_mass_dataset()).unwrap();
        assert_eq!(p["dataset_sha256"], sha256_hex(&ds), "{algo}: {p}");
        let content = p["dataset_content_sha256"].as_str().unwrap_or_default();
        assert!(content.len() == 64 && content != p["dataset_sha256"], "{algo}: the arrays' hash, not the file's: {p}");
        assert_eq!(p["device"], "cpu");
        assert_eq!(p["precision"], "fp32");
        assert!(p["threads"].as_i64().unwrap() >= 1 && p["libtorch"].as_str().unwrap().starts_with("2."), "{p}");
        let commit = p["git_commit"].as_str().unwrap();
        assert!(commit.len() == 40 && commit.chars().all(|c| c.is_ascii_hexdigit()), "{p}");
        assert!(p["git_dirty"].is_boolean());
        // The checkpoint evaluates through `darl eval --checkpoint`.
        let e = darl(&["eval", "--checkpoint", &out, "--episodes", "2", "--json"]);
        assert_eq!(e.code, 0, "{algo}: {}", e.stderr);
        assert_eq!(e.json()["episodes"], 2);
    }
}

#[test]
fn same_seed_gives_identical_metrics() {
    let a = scratch("det").join("a").display().to_string();
    let b = scratch("det").join("b").display().to_string();
    assert_eq!(train("darl", &a, &[]).code, 0);
    assert_eq!(train("darl", &b, &[]).code, 0);
    let ma = std::fs::read(format!("{a}/metrics.csv")).unwrap();
    let mb = std::fs::read(format!("{b}/metrics.csv")).unwrap();
    assert_eq!(ma, mb, "same seed, same bytes");
    let c = scratch("det").join("c").display().to_string();
    assert_eq!(train("darl", &c, &["--seed", "4"]).code, 0);
    assert_ne!(ma, std::fs::read(format!("{c}/metrics.csv")).unwrap());
}

#[test]
fn bad_train_inputs_fail_cleanly() {
    let out = scratch("bad").join("r").display().to_string();
    let r = train("darl", &out, &["--device", "cuda"]);
    if r.code != 0 {
        assert_eq!(r.code, 1, "{}", r.stderr);
        assert!(r.stderr.contains("CUDA is not usable"), "{}", r.stderr);
        assert!(!std::path::Path::new(&out).join("metrics.csv").exists(), "nothing started");
    } else {
        // Where CUDA works, the run trained on it and says so in its resolved config.
        let cfg = std::fs::read_to_string(format!("{out}/config.yaml")).unwrap();
        assert!(cfg.contains("device: cuda"), "{cfg}");
        assert!(std::path::Path::new(&out).join("eval.json").exists());
    }
    let p = scratch("bad").join("unknown.yaml");
    std::fs::write(&p, "algo: darl\ntask: darl/PointMass-v0\ntruncation: {etaa: 1}\n").unwrap();
    let r = darl(&["train", "--config", p.to_str().unwrap(), "--dataset", point_mass_dataset(), "--out", &out]);
    assert_eq!(r.code, 1);
    assert!(r.stderr.contains("unknown field `etaa`") && r.stderr.contains("unknown.yaml"), "{}", r.stderr);
    // A run that fails before writing anything leaves no (empty) run directory behind.
    let gone = scratch("bad").join("never").display().to_string();
    let r = darl(&["train", "--config", &config("darl"), "--dataset", "/nonexistent/x.hdf5", "--out", &gone]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(!std::path::Path::new(&gone).exists(), "{gone} was left behind");
    // A damaged model.pt is one clear error naming the file, not libtorch's C++ frames.
    let ok = scratch("bad").join("ok").display().to_string();
    assert_eq!(train("td3bc", &ok, &[]).code, 0);
    let ck = format!("{ok}/checkpoints/step-0000000120");
    let copy = scratch("bad").join("damaged");
    std::fs::create_dir_all(&copy).unwrap();
    for f in ["model.pt", "state.json"] {
        std::fs::copy(format!("{ck}/{f}"), copy.join(f)).unwrap();
    }
    std::fs::write(copy.join("model.pt"), b"PK\x03\x04 not a torch archive").unwrap();
    let r = darl(&["eval", "--checkpoint", copy.to_str().unwrap(), "--episodes", "1"]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(r.stderr.contains("model.pt") && r.stderr.contains("not a readable checkpoint"), "{}", r.stderr);
    assert!(!r.stderr.contains("frame #") && r.stderr.lines().count() <= 3, "{}", r.stderr);
    // rollout --video into a directory that does not exist fails before rolling out.
    let r = darl(&["rollout", "--checkpoint", &ok, "--video", "/nonexistent-dir/x.gif", "--episodes", "1"]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(
        r.stderr.contains("--video /nonexistent-dir/x.gif") && !r.stdout.contains("episode 0"),
        "{}\n{}",
        r.stdout,
        r.stderr
    );
}

/// `--seeds` and `--member` train runs as one packed model; each member's run directory is
/// byte-for-byte (metrics.csv) the single run with the same config and seed, including the
/// start (seeded init), the minibatch streams and the evaluations. A packed member also
/// resumes alone.
#[test]
fn packed_runs_equal_single_runs() {
    let parent = scratch("packed").join("seeds");
    let ps = parent.display().to_string();
    let r = train("darl", &ps, &["--seeds", "3,4"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(r.json().as_array().map(|a| a.len()), Some(2), "{}", r.stdout);
    for seed in ["3", "4"] {
        let single = scratch("packed").join(format!("single-{seed}")).display().to_string();
        assert_eq!(train("darl", &single, &["--seed", seed]).code, 0);
        let member = parent.join(format!("darl-darl_PointMass-v0-s{seed}"));
        let got = std::fs::read(member.join("metrics.csv")).unwrap();
        assert_eq!(got, std::fs::read(format!("{single}/metrics.csv")).unwrap(), "seed {seed}: metrics differ");
        let evals = |p: &std::path::Path| -> serde_json::Value {
            serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(p.join("eval.json")).unwrap()).unwrap()
                ["evals"]
                .clone()
        };
        assert_eq!(evals(&member), evals(std::path::Path::new(&single)), "seed {seed}: evaluations differ");
    }
    // A darl and a tqc run (different algorithms and drop counts) in one process.
    let (cd, ct) = (config("darl"), config("tqc"));
    let m1 = scratch("packed").join("mixed-darl").display().to_string();
    let m2 = scratch("packed").join("mixed-tqc").display().to_string();
    let ds = point_mass_dataset();
    let r = darl(&["train", "--dataset", ds, "--member", &format!("{cd}={m1}"), "--member", &format!("{ct}={m2}")]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let single = scratch("packed").join("single-tqc").display().to_string();
    assert_eq!(train("tqc", &single, &[]).code, 0);
    assert_eq!(
        std::fs::read(format!("{m2}/metrics.csv")).unwrap(),
        std::fs::read(format!("{single}/metrics.csv")).unwrap()
    );
    // The packed members' checkpoints are single-run checkpoints: one resumes (and evaluates) alone.
    let e = darl(&["eval", "--checkpoint", &m1, "--episodes", "2", "--json"]);
    assert_eq!(e.code, 0, "{}", e.stderr);
    // Runs that cannot share a model are refused before anything is written, naming the key.
    let cb = config("td3bc");
    let bad = scratch("packed").join("bad").display().to_string();
    let r =
        darl(&["train", "--dataset", ds, "--member", &format!("{cd}={bad}-a"), "--member", &format!("{cb}={bad}-b")]);
    assert_eq!(r.code, 1);
    assert!(
        r.stderr.contains("cannot train in one process") && r.stderr.contains("critic.n_quantiles"),
        "{}",
        r.stderr
    );
    assert!(!std::path::Path::new(&format!("{bad}-a")).join("metrics.csv").exists());
    // An algorithm that trains one run per process is refused by the same plan-time check,
    // before any directory is made.
    let bcs = scratch("packed").join("bc-seeds").display().to_string();
    let r = train("bc", &bcs, &["--seeds", "0-1"]);
    assert_eq!(r.code, 1);
    assert!(r.stderr.contains("bc runs cannot be packed"), "{}", r.stderr);
    assert!(!std::path::Path::new(&bcs).exists(), "{bcs} was created");
    let r = train("darl", &ps, &["--seeds", "1-x"]);
    assert_eq!(r.code, 1);
    assert!(r.stderr.contains("--seeds 1-x"), "{}", r.stderr);
}

/// `darl table` / `plot` refuse to average runs of different budgets as seeds of one cell,
/// naming the key; `--mixed` overrides.
#[test]
fn table_refuses_cells_that_mix_budgets() {
    let dir = scratch("mix");
    let (a, b) = (dir.join("long").display().to_string(), dir.join("short").display().to_string());
    assert_eq!(train("bc", &a, &[]).code, 0);
    assert_eq!(train("bc", &b, &["--steps", "60", "--seed", "4"]).code, 0);
    let d = dir.display().to_string();
    let r = darl(&["table", &d]);
    assert_eq!(r.code, 1, "{}", r.stdout);
    assert!(r.stderr.contains("train.steps") && r.stderr.contains("--mixed"), "{}", r.stderr);
    let r = darl(&["plot", &d, "--out", &dir.join("plots").display().to_string()]);
    assert_eq!(r.code, 1, "{}", r.stdout);
    let r = darl(&["table", &d, "--mixed"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stdout.contains("(n=2)"), "{}", r.stdout);
}

/// Learning, not plumbing: on the point mass, from a uniform-random behaviour dataset (20,000
/// rows; its episodes average a return of about 0, and cloning it stays near the start), td3bc,
/// tqc, darl and cql trained 3,000 steps must each beat bc's evaluation return by at least 15 (here
/// they reach ~44 against bc's ~10 of a maximum near 50; cql ~37). Checked by hand: flipping
/// the sign of the TD target, or of λ in the actor loss, makes this test fail. IQL is not in
/// the list: on this uniform-random set it ends below bc (return about −15 against 11 after
/// 3,000 steps, and the same in the PyTorch peer of `bench/peer_offline.py`, so it is the
/// method, not darl's code); its learning test is the bandit in `src/agents/iql.rs`.
#[test]
fn offline_rl_beats_behaviour_cloning_on_the_point_mass() {
    let dir = scratch("learn");
    let ds = dir.join("pm-random-20k.hdf5").display().to_string();
    let r = darl(&["collect", "--task", TASK, "--level", "random", "--size", "20000", "--seed", "1", "--out", &ds]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let final_return = |algo: &str| -> f64 {
        let train =
            "steps: 3000, batch_size: 64, eval_every: 3000, eval_episodes: 5, log_every: 500, checkpoint_every: 3000";
        let cfg = config_with(algo, 64, train, &dir);
        let out = dir.join(algo).display().to_string();
        let r = darl(&["train", "--config", &cfg, "--dataset", &ds, "--out", &out, "--json", "--seed", "0"]);
        assert_eq!(r.code, 0, "{algo}: {}", r.stderr);
        r.json()["final_return"].as_f64().unwrap()
    };
    let bc = final_return("bc");
    for algo in ["td3bc", "tqc", "darl", "cql"] {
        let ret = final_return(algo);
        assert!(ret > bc + 15.0, "{algo}: return {ret:.1} does not beat bc's {bc:.1} by 15");
    }
}

/// `--algo A --task T` trains from the algorithm's defaults without a YAML; `--set KEY=VALUE`
/// overrides any field, validated like the file (a typo is named with the nearest key).
#[test]
fn train_without_yaml_and_with_set_overrides() {
    let out = scratch("noyaml").join("td3bc").display().to_string();
    let r = darl(&[
        "train",
        "--algo",
        "td3bc",
        "--task",
        TASK,
        "--dataset",
        point_mass_dataset(),
        "--out",
        &out,
        "--json",
        "--set",
        "train.steps=40",
        "--set",
        "train.eval_every=20",
        "--set",
        "actor.hidden=[16, 16]",
        "--set",
        "critic.hidden=[16, 16]",
        "--set",
        "train.eval_episodes=2",
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(r.json()["steps"], 40);
    let cfg = darl::config::Config::from_file(&std::path::Path::new(&out).join("config.yaml")).unwrap();
    assert_eq!((cfg.critic.n_critics, cfg.critic.n_quantiles), (2, 1), "td3bc's own defaults");
    assert_eq!(cfg.actor.hidden, vec![16, 16]);
    // --set on top of a config file.
    let out2 = scratch("noyaml").join("set").display().to_string();
    let r = train("bc", &out2, &["--set", "train.steps=60"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(r.json()["steps"], 60);
    let bad = scratch("noyaml").join("bad").display().to_string();
    let r = train("darl", &bad, &["--set", "truncation.etaa=1"]);
    assert_eq!(r.code, 1);
    assert!(r.stderr.contains("unknown field `etaa`") && r.stderr.contains("did you mean `eta`"), "{}", r.stderr);
    let r = train("darl", &bad, &["--set", "no-equals-sign"]);
    assert_eq!(r.code, 1);
    assert!(r.stderr.contains("expected KEY=VALUE"), "{}", r.stderr);
}

/// `--member` refuses an empty config or run dir and a (config, seed) given twice, as `--seeds
/// 0,0` is refused; a bf16 run on a CPU without native bf16 matmuls is refused up front unless
/// `--allow-slow-bf16` (on a CPU with them it starts as before). Nothing is written by a refusal.
#[test]
fn member_and_precision_inputs_are_checked() {
    let (cd, ds) = (config("td3bc"), point_mass_dataset());
    let dir = scratch("member-checks");
    let a = dir.join("a").display().to_string();
    for (m, want) in [(format!("{cd}="), "empty RUN_DIR"), (format!("={a}"), "empty CONFIG")] {
        let r = darl(&["train", "--dataset", ds, "--member", &m]);
        assert_eq!(r.code, 1, "--member {m}: {}", r.stdout);
        assert!(r.stderr.contains(want), "--member {m}: {}", r.stderr);
    }
    let b = dir.join("b").display().to_string();
    let r = darl(&["train", "--dataset", ds, "--member", &format!("{cd}={a}"), "--member", &format!("{cd}={b}")]);
    assert_eq!(r.code, 1, "{}", r.stdout);
    assert!(r.stderr.contains("same config with the same seed") && r.stderr.contains("(td3bc s"), "{}", r.stderr);
    let r = darl(&["train", "--config", &cd, "--dataset", ds, "--member", &format!("{cd}={b}"), "--out", &a]);
    assert_eq!(r.code, 1, "--config C --member C=DIR2 trains seed 0 twice: {}", r.stdout);
    assert!(!std::path::Path::new(&a).exists() && !std::path::Path::new(&b).exists());
    let native = std::fs::read_to_string("/proc/cpuinfo")
        .is_ok_and(|s| s.split_whitespace().any(|w| w == "amx_bf16" || w == "avx512_bf16"));
    let bf = dir.join("bf16").display().to_string();
    let args =
        ["train", "--config", &cd, "--dataset", ds, "--set", "train.precision=bf16", "--steps", "20", "--out", &bf];
    let r = darl(&args);
    if native {
        assert_eq!(r.code, 0, "native bf16: {}", r.stderr);
    } else {
        assert_eq!(r.code, 1, "{}", r.stdout);
        assert!(r.stderr.contains("no native bf16") && r.stderr.contains("--allow-slow-bf16"), "{}", r.stderr);
        assert!(!std::path::Path::new(&bf).exists(), "a refused run writes nothing");
        let mut allowed = args.to_vec();
        allowed.push("--allow-slow-bf16");
        let r = darl(&allowed);
        assert_eq!(r.code, 0, "--allow-slow-bf16: {}", r.stderr);
    }
}

/// `--force` does what the refusal says: after a hand edit of RUN/config.yaml, `--resume RUN`
/// refuses naming the keys and `--resume RUN --force` resumes (in any flag order); an existing
/// `--seeds` run's hint names `--continue` (which `--seeds` takes), not `--resume`.
#[test]
fn force_resumes_a_hand_edited_config_and_seeds_hint_continue() {
    let out = scratch("force").join("run").display().to_string();
    assert_eq!(train("td3bc", &out, &[]).code, 0);
    let cfg = format!("{out}/config.yaml");
    let text = std::fs::read_to_string(&cfg).unwrap();
    assert!(text.contains("lr: 0.0003"), "{text}");
    std::fs::write(&cfg, text.replace("lr: 0.0003", "lr: 0.0001")).unwrap();
    let r = darl(&["train", "--resume", &out]);
    assert_eq!(r.code, 1, "{}", r.stdout);
    assert!(r.stderr.contains("actor.lr") && r.stderr.contains("--force"), "{}", r.stderr);
    for args in [["train", "--resume", &out, "--force"], ["train", "--force", "--resume", &out]] {
        let r = darl(&args);
        assert_eq!(r.code, 0, "{args:?}: {}", r.stderr);
        assert!(r.stderr.contains("--force: resuming"), "{}", r.stderr);
    }
    let (cd, ds) = (config("td3bc"), point_mass_dataset());
    let parent = scratch("force").join("seeds").display().to_string();
    let seeds = ["train", "--config", &cd, "--dataset", ds, "--seeds", "0-1", "--out", &parent];
    assert_eq!(darl(&seeds).code, 0);
    let r = darl(&seeds);
    assert_eq!(r.code, 1, "{}", r.stdout);
    assert!(r.stderr.contains("--continue") && !r.stderr.contains("pass --resume"), "{}", r.stderr);
}

/// The vague errors of issue 38, each now one clear line: a bad `--set` value names the `--set`
/// argument (not a line of the merged YAML), `eval --checkpoint … --episodes 0` is refused by
/// the CLI (not a Python IndexError), and `collect --out DIR` says DIR is a directory.
#[test]
fn vague_errors_name_the_argument() {
    let (cd, ds) = (config("td3bc"), point_mass_dataset());
    let out = scratch("vague").join("r").display().to_string();
    for (set, want) in [("actor.alpha=abc", "invalid type"), ("critic.gamma=2", "(0, 1]")] {
        let r = darl(&["train", "--config", &cd, "--dataset", ds, "--set", set, "--out", &out]);
        assert_eq!(r.code, 1, "{set}: {}", r.stdout);
        assert!(r.stderr.contains(&format!("--set {set}:")) && r.stderr.contains(want), "{set}: {}", r.stderr);
        assert!(!r.stderr.contains(" at line "), "{}", r.stderr);
    }
    assert_eq!(train("td3bc", &out, &[]).code, 0);
    let r = darl(&["eval", "--checkpoint", &out, "--episodes", "0"]);
    assert_eq!(r.code, 1, "{}", r.stdout);
    assert!(r.stderr.contains("--episodes must be at least 1") && !r.stderr.contains("IndexError"), "{}", r.stderr);
    let dir = scratch("vague").join("a-dir");
    std::fs::create_dir_all(&dir).unwrap();
    let r = darl(&[
        "collect",
        "--task",
        "darl/PointMass-v0",
        "--level",
        "random",
        "--size",
        "100",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 1, "{}", r.stdout);
    assert!(r.stderr.contains("is a directory") && r.stderr.lines().count() <= 2, "{}", r.stderr);
}
