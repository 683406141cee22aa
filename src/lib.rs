//! darl: DARL ("Distance-Aware Uncertainty Estimation for Offline RL") and its baselines, end
//! to end — datasets, environments, training, evaluation and the paper's tables.
//!
//! Modules in dependency order: `fsx` (path-naming file calls), `python` (embedded interpreter), `config`, `scores`, `data`,
//! `env`, `nets`, `uncertainty`, `agents`, `eval`, `checkpoint`, `train`, `collect`, `report`,
//! `sweep`, `cli`.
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
pub mod provenance;
pub mod python;
pub mod report;
pub mod scores;
pub mod sweep;
pub mod tensorboard;
pub mod train;
pub mod uncertainty;
