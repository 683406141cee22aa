//! What a run prints: the progress bar, and the plain progress lines for logs that are not a
//! terminal (the `metrics.csv` schema is in [`crate::runs`]).
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};

use super::Member;
use crate::runs::EvalRecord;

/// Progress as plain lines (one every 30 s and at each evaluation) for logs that are not a
/// terminal: step, steps/s since the start of this process, ETA and the latest score.
pub struct PlainProgress {
    prefix: String,
    enabled: bool,
    t0: Instant,
    last: Instant,
    start_step: u64,
}

impl PlainProgress {
    pub fn new(prefix: String, start_step: u64, enabled: bool) -> Self {
        let now = Instant::now();
        PlainProgress { prefix, enabled, t0: now, last: now, start_step }
    }

    /// Whether a line is due now (and if so, restarts the 30 s clock).
    pub fn due(&mut self, evaluated: bool) -> bool {
        if !self.enabled || !(evaluated || self.last.elapsed().as_secs_f64() >= 30.0) {
            return false;
        }
        self.last = Instant::now();
        true
    }

    pub fn line(&self, step: u64, total: u64, eval: Option<&EvalRecord>) -> String {
        let rate = (step - self.start_step) as f64 / self.t0.elapsed().as_secs_f64().max(1e-9);
        let eta = (total - step) as f64 / rate.max(1e-9);
        let score = match eval {
            Some(e) => match e.score_mean {
                Some(s) => format!(", score {s:.1} at step {}", e.step),
                None => format!(", return {:.1} at step {}", e.return_mean, e.step),
            },
            None => String::new(),
        };
        format!("{}: step {step}/{total}, {rate:.1} steps/s, ETA {:.0} min{score}", self.prefix, eta / 60.0)
    }
}

/// `darl,tqc hopper-… s0,1`: the labels (consecutive repeats once), the task and the seeds.
pub(super) fn run_name(members: &[Member]) -> String {
    let seeds: Vec<String> = members.iter().map(|m| m.cfg.seed.to_string()).collect();
    let mut labels: Vec<&str> = members.iter().map(|m| m.cfg.label()).collect();
    labels.dedup();
    format!("{} {} s{}", labels.join(","), members[0].cfg.task, seeds.join(","))
}

pub(super) fn progress_bar(show: bool, name: &str, start: u64, steps: u64) -> ProgressBar {
    let pb = if show { ProgressBar::new(steps) } else { ProgressBar::hidden() };
    pb.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {per_sec} ETA {eta} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb.set_prefix(name.to_string());
    pb.set_position(start);
    pb
}

pub(super) fn eval_message(evals: &[Option<EvalRecord>]) -> String {
    let parts: Vec<String> = evals
        .iter()
        .flatten()
        .map(|rec| match rec.score_mean {
            Some(sc) => format!("{sc:.1}"),
            None => format!("return {:.1}", rec.return_mean),
        })
        .collect();
    parts.join(" / ")
}
