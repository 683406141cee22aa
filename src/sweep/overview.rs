//! `darl sweep status`: each run's state as the sweep, Slurm and the `reuse:` sweeps see it.
use std::collections::HashMap;
use std::path::PathBuf;

use super::{project_path, reusable, slurm, status, Layout, RunSpec, RunStatus, SweepError, SweepSpec};

/// (run name, state) for each run in order: done, running or queued in Slurm (only where this
/// sweep was submitted there), pending but reusable from a `reuse:` sweep, or the run dir's
/// own state.
pub fn status_rows(spec: &SweepSpec, layout: &Layout, runs: &[RunSpec]) -> Result<Vec<(String, String)>, SweepError> {
    let queued = if slurm::submissions(layout)?.is_empty() { Default::default() } else { slurm::queued(layout)? };
    // Pending runs that the next `darl sweep` copies from a `reuse:` sweep instead of training.
    let reuse: Vec<PathBuf> = spec.reuse.iter().map(|d| project_path(d)).collect();
    let reusable: HashMap<String, PathBuf> =
        reusable(layout, runs, &reuse)?.into_iter().map(|(r, src, _)| (r.name.clone(), src)).collect();
    let other: HashMap<String, String> =
        super::done_on_other_data(layout, runs).into_iter().map(|(n, c)| (n, c.text().to_string())).collect();
    let row = |r: &RunSpec| match (status(layout, r), queued.get(&r.name), reusable.get(&r.name)) {
        (RunStatus::Done, _, _) => match other.get(&r.name) {
            Some(why) => format!("done, {why}"),
            None => "done".to_string(),
        },
        (RunStatus::Running, Some(q), _) => format!("running (slurm {q})"),
        (_, Some(q), _) => format!("queued (slurm {q})"),
        (_, None, Some(src)) => format!("pending: reusable from {}", src.display()),
        (s, None, None) => s.to_string(),
    };
    Ok(runs.iter().map(|r| (r.name.clone(), row(r))).collect())
}

/// The rows for a person, then how many are done and what "done" means (the budgets, and
/// whether they come from a `--steps` override or the sweep file's configs).
pub fn status_text(rows: &[(String, String)], layout: &Layout, runs: &[RunSpec], steps_override: bool) -> String {
    let mut out: String = rows.iter().map(|(n, s)| format!("{n:<48} {s}\n")).collect();
    let done = rows.iter().filter(|(_, s)| s.starts_with("done")).count();
    out += &format!("{done} of {} runs done ({})\n", rows.len(), layout.out.display());
    let mut budgets: Vec<u64> = runs.iter().map(|r| r.config.train.steps).collect();
    budgets.sort();
    budgets.dedup();
    let list = budgets.iter().map(|b| b.to_string()).collect::<Vec<_>>().join(", ");
    let source = if steps_override { "the --steps override" } else { "the sweep file's configs" };
    out + &format!("done = an eval.json at train.steps = {list} ({source})\n")
}
