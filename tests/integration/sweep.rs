//! `darl sweep` with the local launcher on configs/sweeps/smoke.yaml (3 point-mass runs):
//! killed midway (the whole process group, SIGKILL), rerun to completion (the interrupted run
//! resumes, finished ones are skipped), aggregated by `darl table`; a rerun is a no-op.
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use super::common::*;

fn smoke() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/sweeps/smoke.yaml").display().to_string()
}

#[test]
fn local_sweep_survives_a_kill_and_aggregates() {
    let out = scratch("sweep").join("smoke");
    let outs = out.display().to_string();
    let dry = darl(&["sweep", &smoke(), "--out", &outs, "--dry-run"]);
    assert_eq!(dry.code, 0, "{}", dry.stderr);
    assert_eq!(dry.stdout.lines().count(), 3, "{}", dry.stdout);
    assert!(dry.stdout.contains("darl-darl_PointMass-v0-s0") && dry.stdout.contains("--resume"), "{}", dry.stdout);

    // First attempt: killed with the runs it started once the first run is under way.
    let mut c = Command::new(bin());
    c.args(["sweep", &smoke(), "--out", &outs, "--jobs", "1"]).stdout(Stdio::null()).stderr(Stdio::null());
    c.env("PATH", "/usr/bin:/bin").process_group(0);
    let mut child = c.spawn().unwrap();
    let metrics = out.join("runs/darl-darl_PointMass-v0-s0/metrics.csv");
    let t0 = Instant::now();
    while std::fs::read_to_string(&metrics).map_or(0, |s| s.lines().count()) < 8 {
        assert!(t0.elapsed() < Duration::from_secs(600), "the sweep made no progress in 600 s");
        std::thread::sleep(Duration::from_millis(5));
    }
    let pgid = child.id() as i32;
    assert!(pgid > 1);
    // SAFETY: kill(2) of the sweep's own process group (the sweep and the runs it started).
    // (Not `/bin/kill -KILL -PGID`: Debian 12's procps kill can take that for "all processes".)
    assert_eq!(unsafe { libc::kill(-pgid, libc::SIGKILL) }, 0);
    child.wait().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let st = darl(&["sweep", "status", &smoke(), "--out", &outs]);
    assert_eq!(st.code, 0, "{}", st.stderr);
    assert!(st.stdout.contains("0 of 3 runs done"), "{}", st.stdout);
    assert!(st.stdout.contains("train.steps = 2000 (the sweep file's configs)"), "{}", st.stdout);
    assert!(st.stdout.contains("pending"), "{}", st.stdout);

    // Rerun: everything finishes; the killed run resumed from its checkpoint.
    let r = darl(&["sweep", &smoke(), "--out", &outs, "--jobs", "2"]);
    assert_eq!(r.code, 0, "{}\n{}", r.stdout, r.stderr);
    assert!(r.stdout.contains("3 of 3 runs done"), "{}", r.stdout);
    let log = std::fs::read_to_string(out.join("logs/darl-darl_PointMass-v0-s0.log")).unwrap();
    assert!(log.contains("resuming from step") || log.contains("starting from step 0"), "{log}");
    // A run that had never started logs no checkpoint warning.
    let fresh = std::fs::read_to_string(out.join("logs/bc-darl_PointMass-v0-s0.log")).unwrap();
    assert!(!fresh.contains("no valid checkpoint") && !fresh.contains("warning"), "{fresh}");
    let st = darl(&["sweep", "status", &smoke(), "--out", &outs, "--json"]);
    let v = st.json();
    assert_eq!(v.as_array().unwrap().len(), 3);
    assert!(v.as_array().unwrap().iter().all(|r| r["status"] == "done"), "{v}");
    // One TensorBoard logdir: OUT/runs holds each run's stream under its stable name, and the
    // killed-and-resumed run's stream is its metrics.csv, each step once.
    for name in ["darl-darl_PointMass-v0-s0", "bc-darl_PointMass-v0-s0"] {
        let tb = super::reliability::read_tensorboard(&out.join("runs").join(name));
        let none = (serde_json::json!([]), serde_json::json!({}), serde_json::json!([]));
        assert_eq!((tb["missing"].clone(), tb["dups"].clone(), tb["mismatch"].clone()), none, "{name}: {tb}");
    }

    // Idempotent: a third call starts nothing.
    let again = darl(&["sweep", &smoke(), "--out", &outs]);
    assert_eq!(again.code, 0, "{}", again.stderr);
    assert_eq!(again.stdout.matches("done (skipped)").count(), 3, "{}", again.stdout);
    assert!(!again.stdout.contains("started"), "{}", again.stdout);

    // The table aggregates the sweep's output directory directly.
    let t = darl(&["table", &outs, "--format", "csv"]);
    assert_eq!(t.code, 0, "{}", t.stderr);
    let header = t.stdout.lines().next().unwrap_or_default().to_string();
    for a in ["darl", "td3bc", "bc"] {
        assert!(header.contains(a), "{header}");
    }
    assert!(t.stdout.contains("darl/PointMass-v0"), "{}", t.stdout);
    // One seed per cell: `--compare` ranks nothing.
    let c = darl(&["table", &outs, "--compare", "darl"]);
    assert_eq!(c.code, 0, "{}", c.stderr);
    assert!(c.stdout.starts_with("| task | darl vs bc | darl vs td3bc |"), "{}", c.stdout);
    assert_eq!(c.stdout.matches("n < 3 (Δ").count(), 2, "{}", c.stdout);
    let bad = darl(&["table", &outs, "--compare", "sac"]);
    assert_eq!(bad.code, 1, "{}", bad.stderr);
    assert!(
        bad.stderr.contains("--compare sac: no such column") && bad.stderr.contains("bc, td3bc, darl"),
        "{}",
        bad.stderr
    );
    let one = out.join("runs/darl-darl_PointMass-v0-s0").display().to_string();
    let alone = darl(&["table", &one, "--compare", "darl"]);
    assert_eq!(alone.code, 1, "{}", alone.stdout);
    assert!(alone.stderr.contains("no other column to compare with"), "{}", alone.stderr);
    // Several directories are one set of runs: two run dirs give two columns, and a run named
    // twice (directly and through the sweep's directory) is counted once.
    let bc = out.join("runs/bc-darl_PointMass-v0-s0").display().to_string();
    let two = darl(&["table", &one, &bc, "--compare", "darl"]);
    assert_eq!(two.code, 0, "{}", two.stderr);
    assert!(two.stdout.starts_with("| task | darl vs bc |"), "{}", two.stdout);
    let csv = darl(&["table", &one, &bc, &outs, &one, "--format", "csv"]);
    assert_eq!(csv.code, 0, "{}", csv.stderr);
    let (head, row) = (csv.stdout.lines().next().unwrap(), csv.stdout.lines().nth(1).unwrap());
    let seeds = head.split(',').position(|h| h == "darl_seeds").expect("a darl_seeds column");
    assert_eq!(row.split(',').nth(seeds), Some("1"), "{}", csv.stdout);
    assert_eq!(csv.stdout, t.stdout, "the sweep's own table");
    // A copied run dir is the same seed twice: `table` and `plot` refuse the cell, naming both
    // dirs; `--dedupe` keeps the newer and gives the table of the runs without the copy.
    let copy = out.join("runs/darl-copy");
    let st = std::process::Command::new("cp").args(["-r", &one, copy.to_str().unwrap()]).status().unwrap();
    assert!(st.success());
    for cmd in [&["table", &outs][..], &["plot", &outs, "--out", &out.join("p").display().to_string()][..]] {
        let r = darl(cmd);
        assert_eq!(r.code, 1, "{cmd:?}: {}", r.stdout);
        assert!(
            r.stderr.contains("seed 0 2 times") && r.stderr.contains("darl-copy") && r.stderr.contains(&one),
            "{}",
            r.stderr
        );
    }
    let dd = darl(&["table", &outs, "--format", "csv", "--dedupe"]);
    assert_eq!(dd.code, 0, "{}", dd.stderr);
    assert!(dd.stderr.contains("--dedupe") && dd.stderr.contains("dropped"), "{}", dd.stderr);
    assert_eq!(dd.stdout, t.stdout, "the table without the copy");
    std::fs::remove_dir_all(&copy).unwrap();
}

/// `darl sweep --pack 2` trains each algorithm's two seeds in one process, and the packed
/// runs equal the same runs trained one per process.
#[test]
fn packed_sweep_runs_equal_unpacked_ones() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/sweeps/smoke-packed.yaml").display().to_string();
    let packed = scratch("sweep").join("packed").display().to_string();
    let r = darl(&["sweep", &file, "--out", &packed, "--pack", "2", "--jobs", "2", "--threads", "1"]);
    assert_eq!(r.code, 0, "{}\n{}", r.stdout, r.stderr);
    assert!(r.stdout.contains("4 of 4 runs done"), "{}", r.stdout);
    assert_eq!(r.stdout.matches("started, packed:").count(), 2, "{}", r.stdout);
    let one = scratch("sweep").join("one").display().to_string();
    let r = darl(&["sweep", &file, "--out", &one, "--only", "darl-*-s1", "--threads", "1"]);
    assert_eq!(r.code, 0, "{}\n{}", r.stdout, r.stderr);
    assert!(!r.stdout.contains("started, packed:"), "{}", r.stdout);
    let m = |o: &str| std::fs::read(format!("{o}/runs/darl-darl_PointMass-v0-s1/metrics.csv")).unwrap();
    assert_eq!(m(&packed), m(&one), "packed and unpacked darl s1 differ");
    let again = darl(&["sweep", &file, "--out", &packed, "--pack", "2"]);
    assert_eq!(again.stdout.matches("done (skipped)").count(), 4, "{}", again.stdout);
}

/// `darl context` (what `make run` prints under its table) reads every line from files: the
/// budget from the runs' eval.json and the full config, one verdict line per set from the
/// committed `results/table3-gen/compare.md`, the curves from disk. A verdict changed in a copy
/// of compare.md changes the printed line.
#[test]
fn context_lines_come_from_the_committed_files() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let runs = root.join("results/sweeps/table3-gen/runs");
    let (d, t) = (runs.join("darl-hopper-random-gen-v2-s0"), runs.join("td3bc-hopper-random-gen-v2-s0"));
    let compare = root.join("results/table3-gen/compare.md");
    let full = root.join("configs/darl/hopper-random-gen-v2.yaml");
    let s = |p: &Path| p.display().to_string();
    // `darl context` on the two runs with these verdicts and extra flags.
    let run_ctx = |verdicts: &Path, extra: &[&str]| {
        let (d, t, full, v) = (s(&d), s(&t), s(&full), s(verdicts));
        let mut a = vec!["context", &d, &t, "--full-config", &full, "--verdicts", &v];
        a.extend_from_slice(extra);
        darl(&a)
    };
    let curves = s(&root.join("results/table3-gen"));
    let ctx = |verdicts: &Path| {
        let r = run_ctx(verdicts, &["--curves", &curves]);
        assert_eq!(r.code, 0, "{}", r.stderr);
        r.stdout
    };
    let out = ctx(&compare);
    let steps = |p: &Path| -> u64 {
        let j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(p.join("eval.json")).unwrap()).unwrap();
        j["steps"].as_u64().unwrap()
    };
    let share = 100.0 * steps(&d) as f64 / 1_000_000.0;
    assert!(out.contains(&format!("= {share:.1} % of the full 1,000,000 (train.steps of {})", s(&full))), "{out}");
    // One line per row of the committed table's "darl vs td3bc" column, as written there.
    let text = std::fs::read_to_string(&compare).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().trim_matches('|').split('|').map(str::trim).collect();
    let col = header.iter().position(|h| *h == "darl vs td3bc").expect("committed compare.md has darl vs td3bc");
    let mut rows = 0;
    for line in text.lines().skip(2).take_while(|l| l.starts_with('|')) {
        let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
        assert!(out.contains(&format!("  {}: {}", cells[0], cells[col])), "{} missing:\n{out}", cells[0]);
        rows += 1;
    }
    assert!(rows >= 1 && out.contains("hopper-random-gen-v2: ") && out.contains("<- this run's set"), "{out}");
    assert!(out.contains("curves (hopper-random-gen-v2): this run"), "{out}");
    // A changed verdict in a copy changes the printed line.
    let dir = scratch("context");
    let copy = dir.join("compare.md");
    let changed: String = text
        .lines()
        .map(|l| {
            if l.starts_with("| hopper-random-gen-v2 |") {
                l.replace("beats (Δ +8.3", "loses (Δ -8.3")
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    assert_ne!(changed, text.trim_end(), "the committed hopper random verdict is the one this test edits");
    std::fs::write(&copy, changed).unwrap();
    let out2 = ctx(&copy);
    let line = |o: &str| o.lines().find(|l| l.starts_with("  hopper-random-gen-v2:")).map(str::to_string);
    assert_ne!(line(&out), line(&out2));
    assert!(line(&out2).unwrap().contains("loses (Δ -8.3"), "{out2}");
    // A table with no column pairing the runs' algorithms is one clear error naming the file.
    std::fs::write(&copy, "| task | tqc vs bc |\n| --- | --- |\n| x | ties |\n").unwrap();
    let r = run_ctx(&copy, &[]);
    assert!(r.code != 0 && r.stderr.contains("compare.md") && r.stderr.contains("td3bc, darl"), "{}", r.stderr);
    // A --campaign directory with no finished run is refused, naming it (it was taken silently).
    let empty = dir.join("empty-campaign");
    std::fs::create_dir_all(&empty).unwrap();
    let r = run_ctx(&compare, &["--campaign", &s(&empty)]);
    assert!(r.code != 0 && r.stderr.contains("--campaign") && r.stderr.contains("empty-campaign"), "{}", r.stderr);
}

/// Every table a results folder's `run.sh` writes from its runs (its `$B table …` lines) is what
/// the runs in the tree make now, byte for byte: a committed cell whose run directories were
/// left out of the commit (or a table not regenerated after runs moved) fails here. A line whose
/// input folder is not in the tree (bf16-gen's `compare/`, links that run.sh makes) is skipped.
/// In a working tree where a campaign has finished runs not yet tabulated, it fails until the
/// run.sh table lines are run again: the guard that a finished cell reaches its table.
#[test]
fn committed_tables_are_made_from_committed_runs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out_dir = scratch("committed-tables");
    let mut checked = 0;
    let mut scripts: Vec<_> = std::fs::read_dir(root.join("results")).unwrap().map(|e| e.unwrap().path()).collect();
    scripts.sort();
    for script in scripts.iter().map(|d| d.join("run.sh")).filter(|p| p.is_file()) {
        let text = std::fs::read_to_string(&script).unwrap();
        let vars: Vec<&str> = text
            .lines()
            .filter(|l| {
                let (k, v) = l.split_once('=').unwrap_or(("", ""));
                !k.is_empty() && k.chars().all(|c| c.is_ascii_uppercase()) && !v.contains(['"', ' ', '(']) && k != "B"
            })
            .collect();
        for line in text.lines().map(|l| l.split(" #").next().unwrap().trim()).filter(|l| l.starts_with("$B table ")) {
            let words: Vec<&str> = line.split_whitespace().collect();
            let i = words.iter().position(|w| *w == "--out").expect("a table line names --out");
            let fresh = out_dir.join(format!("{checked}-{}", words[i + 1].rsplit('/').next().unwrap()));
            let mut cmd = words.clone();
            let fresh_s = fresh.display().to_string();
            cmd[i + 1] = &fresh_s;
            let inputs = words[2..].iter().take_while(|w| !w.starts_with("--")).copied().collect::<Vec<_>>().join(" ");
            let sh = format!(
                "set -e\ncd '{}'\nB='{}'\n{}\nfor d in {inputs}; do [ -e \"$d\" ] || {{ echo skip; exit 0; }}; done\necho {}\n{}\n",
                root.display(),
                bin(),
                vars.join("\n"),
                words[i + 1],
                cmd.join(" ")
            );
            let o = Command::new("bash").arg("-c").arg(&sh).env_remove("VIRTUAL_ENV").output().unwrap();
            let stdout = String::from_utf8_lossy(&o.stdout);
            assert!(o.status.success(), "{}: {line}\n{stdout}{}", script.display(), String::from_utf8_lossy(&o.stderr));
            let committed = stdout.lines().next().unwrap_or("");
            if committed == "skip" {
                eprintln!("skipped (input not in the tree): {}: {line}", script.display());
                continue;
            }
            let want = std::fs::read_to_string(root.join(committed)).unwrap_or_else(|e| panic!("{committed}: {e}"));
            let got = std::fs::read_to_string(&fresh).unwrap();
            assert!(
                same_up_to_rounding(&got, &want),
                "{committed} is not what `{line}` makes from the runs in the tree:\n--- committed\n{want}\n--- made now\n{got}"
            );
            checked += 1;
        }
    }
    assert!(checked >= 15, "only {checked} table lines checked");
}

/// Equal text, but for full-precision numbers that differ in their last bits (a std over seeds
/// summed in another order when the table was made): relative 1e-9.
fn same_up_to_rounding(a: &str, b: &str) -> bool {
    let split = |s: &str| s.split([',', ' ', '\n', '|']).map(str::to_string).collect::<Vec<_>>();
    let (x, y) = (split(a), split(b));
    x.len() == y.len()
        && x.iter().zip(&y).all(|(u, v)| {
            u == v
                || matches!((u.parse::<f64>(), v.parse::<f64>()), (Ok(p), Ok(q)) if (p - q).abs() <= 1e-9 * p.abs().max(q.abs()))
        })
}
