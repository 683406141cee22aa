//! `darl dataset info|check`: what a dataset file holds, and whether its states replay in the
//! task's simulator.
use serde_json::{json, Value};

use super::Result;
use crate::config::TimeLimits;
use crate::data;
use crate::env::resolve_task;

/// The set `spec` (a path or a set name) described ([`data::Dataset::summary`]), its dims
/// checked against `task`'s env when one is given (whose time limit then counts the
/// transitions; 1,000 otherwise). `path` and `task` are added to the summary.
pub fn info(spec: &str, task: Option<&str>, keep_timeouts: bool) -> Result<Value> {
    let path = data::resolve_path(spec)?;
    let ds = data::load(&path)?;
    let task = task.map(resolve_task).transpose()?;
    let mut max_steps = 1000;
    if let Some(t) = &task {
        let spec = crate::env::spec(t)?;
        ds.check_dims(spec.obs_dim, spec.act_dim)?;
        max_steps = spec.max_episode_steps;
    }
    let mode = if keep_timeouts { TimeLimits::Bootstrap } else { TimeLimits::Drop };
    let mut v = ds.summary(mode, max_steps, task.as_ref().and_then(|t| t.family))?;
    v["path"] = json!(path);
    v["task"] = json!(task.as_ref().map(|t| t.name.clone()));
    Ok(v)
}

/// The first `limit` rows (0: all) of `spec` replayed in `task`'s simulator: the report (with
/// `path`, `task` and `pass`) and, when it fails, why (the file and each failed criterion).
pub fn check(spec: &str, task: &str, limit: usize) -> Result<(Value, Option<String>)> {
    let path = data::resolve_path(spec)?;
    let ds = data::load(&path)?;
    let task = resolve_task(task)?;
    let env = crate::env::spec(&task)?;
    ds.check_dims(env.obs_dim, env.act_dim)?;
    let report = crate::env::replay_states(&task, &ds, limit)?;
    let failures = report.failures();
    let mut v = serde_json::to_value(&report).map_err(|e| super::CollectError::Refused(e.to_string()))?;
    v["path"] = json!(path);
    v["task"] = json!(task.name);
    v["pass"] = json!(failures.is_empty());
    let failed = (!failures.is_empty()).then(|| format!("{}: {}", path.display(), failures.join("; ")));
    Ok((v, failed))
}
