//! The run record: the schemas of what a run directory holds and other modules read —
//! `eval.json` ([`EvalSummary`], its [`EvalRecord`]s), `metrics.csv` ([`metrics_header`],
//! [`metrics_line`]) and a checkpoint's `state.json` ([`CheckpointState`]). Training writes them;
//! report, sweep and calibration read them from here.
use serde::{Deserialize, Serialize};

use crate::agents::UpdateStats;
use crate::data::StateNorm;

/// `metrics.csv`'s header: `step`, [`UpdateStats::COLUMNS`], then the evaluation's return and
/// score (empty on rows without an evaluation).
/// Built once: the TensorBoard mirror reads it at every logged row.
pub fn metrics_header() -> &'static str {
    static HEADER: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    HEADER.get_or_init(|| format!("step,{},eval_return,eval_score", UpdateStats::COLUMNS.join(",")))
}

fn fmt(x: f64) -> String {
    if x.is_finite() {
        format!("{x}")
    } else {
        String::new()
    }
}

/// One `metrics.csv` row (with its newline): the step, the update's stats, the evaluation's
/// return and score when the row has one; a non-finite value is an empty cell.
pub fn metrics_line(step: u64, s: &UpdateStats, eval: Option<&EvalRecord>) -> String {
    let (er, es) = match eval {
        Some(e) => (fmt(e.return_mean), e.score_mean.map(fmt).unwrap_or_default()),
        None => (String::new(), String::new()),
    };
    let stats: Vec<String> = s.values().into_iter().map(fmt).collect();
    format!("{step},{},{er},{es}\n", stats.join(","))
}

/// One evaluation during training.
#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct EvalRecord {
    pub step: u64,
    pub return_mean: f64,
    pub score_mean: Option<f64>,
}

/// `eval.json` of a run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalSummary {
    pub task: String,
    pub algo: String,
    pub seed: u64,
    pub steps: u64,
    pub dataset: String,
    pub final_score: Option<f64>,
    pub last10_score: Option<f64>,
    pub best_score: Option<f64>,
    pub final_return: f64,
    pub last10_return: f64,
    pub best_return: f64,
    pub evals: Vec<EvalRecord>,
    /// Training wall time (evaluations included), summed over every process that trained the
    /// run; `steps_per_s` is the steps it covers over it.
    pub wall_s: f64,
    pub steps_per_s: f64,
    /// The step `wall_s` counts from: absent (0) when it covers the whole run; set only when
    /// the run was resumed from a checkpoint that had no wall time recorded. (`eval.json` files
    /// written before wall times summed over resumes time only their last process.)
    #[serde(default, skip_serializing_if = "is_zero")]
    pub wall_from_step: u64,
    /// Code, libraries, device, threads, precision, config and dataset hashes (absent in runs
    /// written before provenance existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<crate::provenance::Provenance>,
}

/// `skip_serializing_if` for counters whose zero means "absent".
pub(crate) fn is_zero(v: &u64) -> bool {
    *v == 0
}

impl EvalSummary {
    /// A run's summary after `steps` steps; `wall_s` timed the steps after `wall_from_step`.
    pub fn from_evals(
        cfg: &crate::config::Config,
        dataset: &str,
        evals: &[EvalRecord],
        steps: u64,
        wall_s: f64,
        wall_from_step: u64,
    ) -> Self {
        let rets: Vec<f64> = evals.iter().map(|e| e.return_mean).collect();
        let scores: Option<Vec<f64>> = evals.iter().map(|e| e.score_mean).collect();
        let last10 = |v: &[f64]| crate::scores::mean_std(&v[v.len().saturating_sub(10)..]).0;
        let best = |v: &[f64]| v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        EvalSummary {
            task: cfg.task.clone(),
            algo: cfg.label().to_string(),
            seed: cfg.seed,
            steps,
            dataset: dataset.to_string(),
            final_score: scores.as_ref().and_then(|s| s.last().copied()),
            last10_score: scores.as_ref().filter(|s| !s.is_empty()).map(|s| last10(s)),
            best_score: scores.as_ref().filter(|s| !s.is_empty()).map(|s| best(s)),
            final_return: rets.last().copied().unwrap_or(f64::NAN),
            last10_return: if rets.is_empty() { f64::NAN } else { last10(&rets) },
            best_return: if rets.is_empty() { f64::NAN } else { best(&rets) },
            evals: evals.to_vec(),
            wall_s,
            steps_per_s: steps.saturating_sub(wall_from_step) as f64 / wall_s.max(1e-9),
            wall_from_step,
            provenance: None,
        }
    }

    /// The run in one line for a person (`darl train`'s closing line per run).
    pub fn line(&self, run_dir: &std::path::Path) -> String {
        let sc = |v: Option<f64>| v.map(|x| format!("{x:.1}")).unwrap_or_else(|| "n/a".into());
        let timed = match self.wall_from_step {
            0 => String::new(),
            from => format!(" (timed from step {from})"),
        };
        format!(
            "{} on {} (seed {}): {} steps in {:.0} s{timed} ({:.0} steps/s); score final {} last10 {} best {}; return final {:.1}; run dir {}",
            self.algo,
            self.task,
            self.seed,
            self.steps,
            self.wall_s,
            self.steps_per_s,
            sc(self.final_score),
            sc(self.last10_score),
            sc(self.best_score),
            self.final_return,
            run_dir.display()
        )
    }
}

/// `state.json` of a checkpoint: everything that is not a tensor.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CheckpointState {
    pub step: u64,
    pub rng_seed: [u8; 32],
    pub rng_stream: u64,
    pub rng_word_pos: String,
    pub norm: StateNorm,
    pub config_yaml: String,
    /// SHA-256 of `config_yaml`: a resume under another config is refused.
    pub config_sha256: String,
    pub evals: Vec<EvalRecord>,
    pub max_action: f64,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// Training wall time up to this checkpoint, summed over every process that trained the
    /// run (the work a killed process did after its last checkpoint is redone, and counted,
    /// once). Absent in checkpoints written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_s: Option<f64>,
    /// The step `wall_s` counts from: 0 unless the run was once resumed from a checkpoint
    /// without `wall_s`.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub wall_from_step: u64,
}

impl CheckpointState {
    /// A resumed run's clock: the wall time already spent and the step it counts from. A
    /// checkpoint from before wall times were recorded gives (0, its step): the time before
    /// it is unknown, so the new process times only the steps after it.
    pub fn wall_so_far(&self) -> (f64, u64) {
        match self.wall_s {
            Some(w) => (w, self.wall_from_step),
            None => (0.0, self.step),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The header is the one every committed run's metrics.csv has (a resume checks it), and
    /// a line has one field per column.
    #[test]
    fn the_metrics_header_is_unchanged_and_lines_match_it() {
        assert_eq!(
            metrics_header(),
            "step,critic_loss,actor_loss,q_mean,lambda,u_mean,u_p50,u_p95,u_p99,u_raw_mean,drop_mean,drop_p05,\
drop_p50,drop_p95,drop_max,drop_at_min,drop_at_max,eval_return,eval_score"
        );
        let mut s = UpdateStats::nan();
        s.critic_loss = 1.5;
        s.drop_at_max = 0.25;
        let line = metrics_line(7, &s, None);
        assert_eq!(line.trim_end().split(',').count(), metrics_header().split(',').count(), "{line}");
        assert!(line.starts_with("7,1.5,") && line.ends_with(",0.25,,\n"), "{line}");
    }
}
