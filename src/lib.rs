//! darl: DARL ("Distance-Aware Uncertainty Estimation for Offline RL") and its baselines, end
//! to end — datasets, environments, training, evaluation and the paper's tables.
//!
//! Modules in dependency order (each uses only those before it):
//! - foundations: `fsx` (path-naming file calls), `profile` (stage timers for the bench), `python` (embedded interpreter), `config`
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
