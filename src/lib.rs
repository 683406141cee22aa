//! darl: DARL ("Distance-Aware Uncertainty Estimation for Offline RL") and its baselines, end
//! to end — datasets, environments, training, evaluation and the paper's tables.
//!
//! Modules in dependency order (each uses only those before it):
//! - foundations: `fsx` (path-naming file calls), `hash` (SHA-256, the one home of hashing), `profile` (stage timers for the bench), `python` (embedded interpreter), `config`
//!   (the typed, validated config), `scores` (D4RL normalisation), `provenance`, `checkpoint`
//!   (sealed run state), `tensorboard` (event files);
//! - data and worlds: `data` (D4RL / Minari files, transitions, minibatches), `env` (gymnasium
//!   through pyo3, and a pure-Rust point mass), `eval` (rollouts of any batched policy, the
//!   evaluation report);
//! - learning: `nets` (packed MLPs, ensembles, fused Adam), `uncertainty` (DARL's distance-aware
//!   estimator: feature net, k-d tree), `agents` (DARL and its baselines, the truncation rule,
//!   the losses, SAC, the actor as an evaluation policy), `runs` (the run record: `eval.json`,
//!   `metrics.csv` and checkpoint-state schemas);
//! - training: `train` (planning a request into member runs, the loop, run dirs, resume,
//!   signals), `collect` (D4RL-recipe datasets, and what a dataset file holds);
//! - results: `report` (tables, comparisons, plots, README blocks), `experiments` (the paper's
//!   uncertainty experiments), `sweep` (grids, local and Slurm), `bench`;
//! - `cli` (parses and dispatches).
// `!(x > 0.0)` is how the validators reject NaN along with the out-of-range values; rewriting it
// as `x <= 0.0` would let NaN through.
#![allow(clippy::neg_cmp_op_on_partial_ord, reason = "negated comparisons reject NaN on purpose")]
pub mod agents;
pub mod bench;
pub mod checkpoint;
pub mod cli;
pub mod collect;
pub mod config;
pub mod data;
pub mod env;
pub mod eval;
pub mod experiments;
pub mod fsx;
pub mod hash;
pub mod nets;
pub mod profile;
pub mod provenance;
pub mod python;
pub mod report;
pub mod runs;
pub mod scores;
pub mod sweep;
pub mod tensorboard;
pub mod train;
pub mod uncertainty;

/// The modules in dependency order: each may use only itself and those before it
/// (`docs/architecture.md` draws it; `modules_use_only_the_ones_before_them` holds the code to it).
pub const MODULE_ORDER: [&str; 23] = [
    "fsx",
    "hash",
    "profile",
    "python",
    "config",
    "scores",
    "provenance",
    "checkpoint",
    "tensorboard",
    "data",
    "env",
    "eval",
    "nets",
    "uncertainty",
    "agents",
    "runs",
    "train",
    "collect",
    "report",
    "experiments",
    "sweep",
    "bench",
    "cli",
];

#[cfg(test)]
mod layers {
    use super::MODULE_ORDER;
    use std::path::Path;

    /// The top-level modules a source text names through `crate::` (paths and `use crate::{…}`
    /// groups, nested groups included: only each group's first segment counts).
    fn crate_refs(text: &str) -> Vec<String> {
        let mut out = Vec::new();
        let mut rest = text;
        while let Some(i) = rest.find("crate::") {
            rest = &rest[i + "crate::".len()..];
            if let Some(group) = rest.strip_prefix('{') {
                let (mut depth, mut end) = (1usize, group.len());
                for (j, c) in group.char_indices() {
                    match c {
                        '{' => depth += 1,
                        '}' => depth -= 1,
                        _ => {}
                    }
                    if depth == 0 {
                        end = j;
                        break;
                    }
                }
                let (mut d, mut item) = (0usize, String::new());
                for c in group[..end].chars().chain([',']) {
                    match c {
                        '{' => d += 1,
                        '}' => d -= 1,
                        ',' if d == 0 => {
                            let first = item.trim().split("::").next().unwrap_or("").trim().to_string();
                            out.push(first);
                            item.clear();
                            continue;
                        }
                        _ => {}
                    }
                    item.push(c);
                }
            } else {
                out.push(rest.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect());
            }
        }
        out
    }

    /// No module uses one listed after it in [`MODULE_ORDER`], and the list is exactly lib.rs's
    /// modules. (This failed on `provenance` using `checkpoint`'s hash helpers before `hash`
    /// became their one home.)
    #[test]
    fn modules_use_only_the_ones_before_them() {
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        let lib = std::fs::read_to_string(src.join("lib.rs")).unwrap();
        let mut declared: Vec<&str> =
            lib.lines().filter_map(|l| l.strip_prefix("pub mod ")?.strip_suffix(';')).collect();
        declared.sort();
        let mut listed = MODULE_ORDER.to_vec();
        listed.sort();
        assert_eq!(declared, listed, "MODULE_ORDER must list exactly lib.rs's modules");
        let rank = |m: &str| MODULE_ORDER.iter().position(|x| *x == m);
        let files = crate::fsx::files_under(&src, &|p| p.extension().is_some_and(|x| x == "rs"));
        let mut bad = Vec::new();
        for f in &files {
            let rel = f.strip_prefix(&src).unwrap();
            let top = rel.iter().next().unwrap().to_string_lossy().trim_end_matches(".rs").to_string();
            let Some(own) = rank(&top) else { continue }; // lib.rs, main.rs
            let text = std::fs::read_to_string(f).unwrap();
            for r in crate_refs(&text) {
                if rank(&r).is_some_and(|i| i > own) {
                    bad.push(format!("{} uses {r}", rel.display()));
                }
            }
        }
        bad.sort();
        bad.dedup();
        assert!(bad.is_empty(), "modules using ones after them in MODULE_ORDER: {bad:?}");
        // The parser sees both forms.
        assert_eq!(crate_refs("use crate::{a::B, c::{d, e}, f};\nlet x = crate::g::h();"), ["a", "c", "f", "g"]);
    }
}
