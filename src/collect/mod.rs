//! Dataset generation with D4RL's recipe: online SAC in Rust drives the env bridge, its
//! policies at "medium" and "expert" level are rolled out with sampled actions, and its replay
//! buffer up to the medium policy is the "medium-replay" set. Files use the D4RL layout.
pub mod describe;
pub mod recipe;
pub mod rows;
pub mod sac_run;

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::Device;

/// Why a dataset (or a recipe's records) cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    #[error(transparent)]
    File(#[from] crate::fsx::PathError),
    #[error(transparent)]
    Data(#[from] crate::data::DataError),
    #[error(transparent)]
    Env(#[from] crate::env::EnvError),
    #[error(transparent)]
    Eval(#[from] crate::eval::EvalError),
    #[error(transparent)]
    Checkpoint(#[from] crate::checkpoint::CheckpointError),
    /// A file collect reads or writes (a SAC run's state, a recipe, the records) that is
    /// unreadable or not what it should be.
    #[error("{}: {message}", path.display())]
    Io { path: PathBuf, message: String },
    /// What was asked cannot be done as asked (said with the fix).
    #[error("{0}")]
    Refused(String),
}

type Result<T, E = CollectError> = std::result::Result<T, E>;

fn io_err(path: &Path, message: impl std::fmt::Display) -> CollectError {
    CollectError::Io { path: path.to_path_buf(), message: message.to_string() }
}

pub use rows::{rollouts, Behaviour, Rows, SacBehaviour, Uniform};
pub use sac_run::{EvalPoint, SacRun};

use crate::agents::sac::SacConfig;
use crate::data::hdf5::Meta;
use crate::env::{make_vec, Task};
use crate::scores::Family;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Level {
    Random,
    Medium,
    Expert,
    MediumReplay,
    MediumExpert,
}

impl Level {
    pub fn name(self) -> &'static str {
        match self {
            Level::Random => "random",
            Level::Medium => "medium",
            Level::Expert => "expert",
            Level::MediumReplay => "medium-replay",
            Level::MediumExpert => "medium-expert",
        }
    }
}

/// D4RL's own medium datasets score about this (hopper 44, halfcheetah 40, walker2d 62): the
/// SAC policy is taken as "medium" at the first evaluation (sampled actions) that reaches it.
pub fn medium_target_score(f: Family) -> Option<f64> {
    match f {
        Family::Hopper => Some(44.0),
        Family::HalfCheetah => Some(40.0),
        Family::Walker2d => Some(62.0),
        _ => None,
    }
}

#[derive(Clone)]
pub struct CollectOptions {
    pub task: Task,
    pub level: Level,
    /// Transitions in the output (medium-replay: whatever the buffer holds).
    pub size: usize,
    pub seed: u64,
    /// SAC env-step budget.
    pub steps: u64,
    pub eval_every: u64,
    pub eval_episodes: usize,
    pub checkpoint_every: u64,
    pub out: Option<PathBuf>,
    pub force: bool,
    pub sac: SacConfig,
    pub progress: bool,
    pub data_dir: PathBuf,
    /// libtorch intra-op threads (0 = libtorch's default, all cores).
    pub threads: usize,
}

/// `hopper`, or a sanitised gymnasium id for other tasks.
pub fn task_slug(t: &Task) -> String {
    match t.family {
        Some(f) => f.name().to_string(),
        None => t.env_id.to_ascii_lowercase().replace(|c: char| !c.is_ascii_alphanumeric() && c != '-', "_"),
    }
}

pub fn default_out(o: &CollectOptions, level: Level) -> PathBuf {
    o.data_dir.join(format!("{}-{}-gen-v2.hdf5", task_slug(&o.task), level.name()))
}

/// How far (normalised score) a medium set's policy may be from D4RL's medium score.
pub const MEDIUM_BAND: f64 = 15.0;

/// The policy a `medium` set rolls out, given the medium point `i` ([`medium_point`], where
/// medium-replay's buffer ends): that policy, unless its evaluation overshoots the band
/// (target + 15; SAC can jump past it between two evaluations, as hopper did from 43 to 65),
/// in which case the latest earlier evaluation within ±15 of the target.
pub fn medium_policy_point(evals: &[EvalPoint], family: Option<Family>, i: usize) -> usize {
    let Some(target) = family.and_then(medium_target_score) else { return i };
    let within = |e: &EvalPoint| e.score_mean.is_some_and(|s| (s - target).abs() <= MEDIUM_BAND);
    match evals.get(i).and_then(|e| e.score_mean) {
        Some(s) if s > target + MEDIUM_BAND => (0..i).rev().find(|&j| within(&evals[j])).unwrap_or(i),
        _ => i,
    }
}

/// The index of the medium evaluation point: the first reaching the family's D4RL medium
/// score, or (tasks without references) the first reaching a third of the run's best return.
pub fn medium_point(evals: &[EvalPoint], family: Option<Family>, finished: bool) -> Option<usize> {
    match family.and_then(medium_target_score) {
        Some(target) => evals.iter().position(|e| e.score_mean.is_some_and(|s| s >= target)),
        None if finished && !evals.is_empty() => {
            let best = evals.iter().map(|e| e.return_mean).fold(f64::NEG_INFINITY, f64::max);
            let lo = evals.iter().map(|e| e.return_mean).fold(f64::INFINITY, f64::min);
            let thr = lo + (best - lo) / 3.0;
            evals.iter().position(|e| e.return_mean >= thr)
        }
        None => None,
    }
}

fn base_meta(o: &CollectOptions, level: Level, policy_step: u64) -> Vec<(&'static str, Meta)> {
    vec![
        ("algorithm", Meta::Str(if level == Level::Random { "uniform-random".into() } else { "SAC (darl)".into() })),
        ("level", Meta::Str(level.name().into())),
        ("env_id", Meta::Str(o.task.env_id.clone())),
        ("seed", Meta::I64(o.seed as i64)),
        ("training_steps", Meta::I64(policy_step as i64)),
        ("generator", Meta::Str(format!("darl {}", env!("CARGO_PKG_VERSION")))),
        ("git_commit", Meta::Str(env!("DARL_BUILD_GIT_COMMIT").into())),
    ]
}

/// Saves a behaviour policy to `data/policies/<env>-<level>/`.
fn save_policy(o: &CollectOptions, run: &SacRun, level: Level, point: &EvalPoint) -> Result<PathBuf> {
    let dir = o.data_dir.join("policies").join(format!("{}-{}", task_slug(&o.task), level.name()));
    crate::fsx::create_dir_all(&dir)?;
    crate::fsx::copy(&run.snapshot_path(point.step), &dir.join("actor.pt"))?;
    let info = dir.join("info.json");
    let json = serde_json::to_string_pretty(&serde_json::json!({
        "env_id": o.task.env_id, "level": level.name(), "seed": o.seed, "step": point.step,
        "eval_return": point.return_mean, "eval_score": point.score_mean, "sac": run.sac.cfg,
    }))
    .map_err(|e| io_err(&info, e))?;
    crate::fsx::write(&info, json)?;
    Ok(dir)
}

/// An existing file is reused only when its own `metadata/` says it is what was asked for:
/// env, level, seed and (for fixed-size levels) the number of rows.
fn check_reuse(o: &CollectOptions, out: &std::path::Path) -> Result<()> {
    let ds = crate::data::load(out)?;
    let meta = |k: &str| ds.metadata.get(k).map(|v| v.trim().to_string());
    let mut diff = Vec::new();
    match meta("env_id") {
        Some(e) if e == o.task.env_id => {}
        Some(e) => diff.push(format!("env {e} (asked: {})", o.task.env_id)),
        None => diff.push("no darl metadata (env, level, seed)".into()),
    }
    if let Some(l) = meta("level") {
        if l != o.level.name() {
            diff.push(format!("level {l} (asked: {})", o.level.name()));
        }
    }
    if let Some(s) = meta("seed") {
        if s != o.seed.to_string() {
            diff.push(format!("seed {s} (asked: {})", o.seed));
        }
    }
    if matches!(o.level, Level::Random | Level::Medium | Level::Expert) && ds.rows() != o.size {
        diff.push(format!("{} rows (asked: --size {})", ds.rows(), o.size));
    }
    if !diff.is_empty() {
        return Err(CollectError::Refused(format!(
            "{} exists but is not the set asked for: {}; pass --force to regenerate it, or another --out",
            out.display(),
            diff.join(", ")
        )));
    }
    Ok(())
}

/// The set at `path` in one line: rows, episodes, return, score (under `family`'s
/// references) and the seconds it took.
pub fn summary_line(path: &std::path::Path, family: Option<crate::scores::Family>, secs: f64) -> Result<String> {
    let ds = crate::data::load(path)?;
    let rets: Vec<f64> = ds.episodes().iter().map(|e| e.ret).collect();
    let s = crate::scores::summarize(&rets, family);
    Ok(format!(
        "{}: {} rows, {} episodes, return {:.1} ± {:.1}, score {} ({secs:.0} s)",
        path.display(),
        ds.rows(),
        rets.len(),
        s.return_mean,
        s.return_std,
        s.score_mean.map(|m| format!("{m:.1}")).unwrap_or_else(|| "n/a".into()),
    ))
}

/// Generates (or reuses) the dataset of one level. Returns its path.
pub fn collect(o: &CollectOptions) -> Result<PathBuf> {
    let out = o.out.clone().unwrap_or_else(|| default_out(o, o.level));
    if out.is_dir() {
        return Err(CollectError::Refused(format!(
            "--out {}: is a directory; name the .hdf5 file to write (e.g. {})",
            out.display(),
            out.join("set.hdf5").display()
        )));
    }
    if out.exists() && !o.force {
        check_reuse(o, &out)?;
        eprintln!("darl collect: {} exists; reusing it (--force regenerates)", out.display());
        return Ok(out);
    }
    if o.task.adroit.is_some() {
        return Err(CollectError::Refused(
            "darl collect makes locomotion-style datasets; Adroit's human/cloned data cannot be regenerated by SAC"
                .into(),
        ));
    }
    if o.out.is_none() {
        eprintln!("darl collect: writing {} (the project's data/; --out PATH writes elsewhere)", out.display());
    }
    // Before any SAC training: the output's directory must be makeable.
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        crate::fsx::create_dir_all(parent)?;
    }
    let device = Device::Cpu;
    if o.threads > 0 {
        tch::set_num_threads(o.threads as i32);
    }
    let probe = make_vec(&o.task, 1)?;
    let spec = probe.spec().clone();
    drop(probe);
    let scale = spec.act_high.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let family = o.task.family;
    match o.level {
        Level::Random => {
            let mut env = make_vec(&o.task, 10)?;
            let mut beh = Uniform {
                low: spec.act_low.clone(),
                high: spec.act_high.clone(),
                rng: ChaCha8Rng::seed_from_u64(o.seed),
            };
            let rows = rollouts(env.as_mut(), &mut beh, o.size, o.seed)?;
            rows.write(&out, &base_meta(o, Level::Random, 0), family)?;
        }
        Level::Medium | Level::MediumReplay | Level::Expert => {
            let run_dir = o.data_dir.join("policies").join(format!("{}-sac-s{}", task_slug(&o.task), o.seed));
            let mut run = SacRun::open(run_dir, spec.obs_dim, spec.act_dim, scale, &o.sac, o.seed, device)?;
            let point = if o.level == Level::Expert {
                run.run(o, o.steps, &|_| false)?;
                let best = run
                    .evals
                    .iter()
                    .enumerate()
                    .max_by(|a, b| a.1.return_mean.total_cmp(&b.1.return_mean))
                    .map(|(i, _)| i);
                best.ok_or_else(|| CollectError::Refused("the SAC run has no evaluation yet".into()))?
            } else {
                run.run(o, o.steps, &|ev| medium_point(ev, family, false).is_some())?;
                match medium_point(&run.evals, family, run.step() >= o.steps) {
                    Some(i) => i,
                    None => {
                        return Err(CollectError::Refused(format!(
                            "SAC did not reach the medium level within {} env steps (best eval {:.1}); raise --steps",
                            o.steps,
                            run.evals.iter().map(|e| e.return_mean).fold(f64::NEG_INFINITY, f64::max)
                        )))
                    }
                }
            };
            let point = if o.level == Level::Medium { medium_policy_point(&run.evals, family, point) } else { point };
            let p = run.evals[point].clone();
            let level_for_policy = if o.level == Level::Expert { Level::Expert } else { Level::Medium };
            let pdir = save_policy(o, &run, level_for_policy, &p)?;
            eprintln!(
                "darl collect: {} policy from env step {} (eval return {:.1}) saved in {}",
                level_for_policy.name(),
                p.step,
                p.return_mean,
                pdir.display()
            );
            if o.level == Level::MediumReplay {
                let mut rows = Rows::new(spec.obs_dim, spec.act_dim);
                rows.extend_from(&run.buffer, p.buffer_len);
                rows.write(&out, &base_meta(o, Level::MediumReplay, p.step), family)?;
            } else {
                let actor = run.snapshot_actor(p.step, &o.sac)?;
                let mut env = make_vec(&o.task, 10)?;
                let mut beh = SacBehaviour {
                    actor: &actor,
                    rng: ChaCha8Rng::seed_from_u64(o.seed ^ 0xBEEF),
                    act_dim: spec.act_dim,
                    obs_dim: spec.obs_dim,
                    scale,
                    device,
                };
                let rows = rollouts(env.as_mut(), &mut beh, o.size, o.seed.wrapping_mul(7919) + 17)?;
                let mut meta = base_meta(o, o.level, p.step);
                let weights: Vec<(String, Vec<f32>)> = crate::nets::named(&actor.vs, "policy")
                    .into_iter()
                    .map(|(k, t)| (k, Vec::<f32>::try_from(t.flatten(0, -1)).unwrap_or_default()))
                    .collect();
                let names: Vec<String> = weights.iter().map(|(k, _)| k.replace("policy.", "policy/")).collect();
                let mut meta: Vec<(&str, Meta)> = std::mem::take(&mut meta);
                for ((_, w), name) in weights.into_iter().zip(&names) {
                    meta.push((name.as_str(), Meta::F32(w)));
                }
                rows.write(&out, &meta, family)?;
            }
        }
        Level::MediumExpert => {
            let sub = |level: Level| -> Result<PathBuf> {
                let so = CollectOptions { level, out: None, force: false, ..o.clone() };
                collect(&so)
            };
            let (m, e) = (sub(Level::Medium)?, sub(Level::Expert)?);
            let (dm, de) = (crate::data::load(&m)?, crate::data::load(&e)?);
            let mut rows = Rows::new(spec.obs_dim, spec.act_dim);
            for d in [&dm, &de] {
                let r = dataset_rows(d);
                rows.extend_from(&r, r.len());
            }
            rows.write(&out, &base_meta(o, Level::MediumExpert, 0), family)?;
        }
    }
    Ok(out)
}

fn dataset_rows(d: &crate::data::Dataset) -> Rows {
    let mut r = Rows::new(d.obs_dim(), d.act_dim());
    r.obs = d.observations.data.clone();
    r.next_obs = d.next_observations.as_ref().map(|m| m.data.clone()).unwrap_or_else(|| d.observations.data.clone());
    r.actions = d.actions.data.clone();
    r.rewards = d.rewards.clone();
    r.terminals = d.terminals.clone();
    r.timeouts = d.timeouts.clone();
    if let (Some(qp), Some(qv)) = (&d.qpos, &d.qvel) {
        r.nq = qp.dim;
        r.nv = qv.dim;
        r.qpos = qp.data.clone();
        r.qvel = qv.data.clone();
    }
    r.log_probs = vec![0.0; d.rows()];
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows() -> Rows {
        let mut r = Rows::new(2, 1);
        for i in 0..5 {
            let o = [i as f32, -(i as f32)];
            r.push(&o, &[0.5], 1.0, &[o[0] + 1.0, o[1]], i == 2, i == 4, &[i as f64, 0.0, 1.0], &[0.5], -0.7);
        }
        r
    }

    #[test]
    fn rows_keep_every_column_aligned() {
        let r = rows();
        assert_eq!(r.len(), 5);
        assert_eq!((r.nq, r.nv), (3, 1));
        assert_eq!(r.qpos.len(), 15);
        assert_eq!(r.episode_returns(), vec![3.0, 2.0]);
        let mut s = Rows::new(2, 1);
        s.extend_from(&r, 3);
        assert_eq!(s.len(), 3);
        assert_eq!(s.qpos.len(), 9);
        assert_eq!(s.next_obs[4..6], [3.0, -2.0]);
    }

    #[test]
    fn d4rl_layout_round_trips_through_the_loader() {
        let dir = std::env::temp_dir().join(format!("darl-collect-rt-{}", std::process::id()));
        let p = dir.join("x.hdf5");
        let r = rows();
        r.write(&p, &[("algorithm", Meta::Str("SAC".into())), ("seed", Meta::I64(3))], Some(Family::Hopper)).unwrap();
        let d = crate::data::load(&p).unwrap();
        assert_eq!(d.observations.data, r.obs);
        assert_eq!(d.next_observations.unwrap().data, r.next_obs);
        assert_eq!(d.terminals, r.terminals);
        assert_eq!(d.timeouts, r.timeouts);
        assert_eq!(d.qpos.unwrap().dim, 3);
        assert_eq!(d.qvel.unwrap().dim, 1);
        assert_eq!(d.metadata.get("algorithm").map(String::as_str), Some("SAC"));
        assert_eq!(d.metadata.get("episodes").map(String::as_str), Some("2"));
        assert!(d.metadata.contains_key("score_mean"));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn medium_policy_steps_back_when_the_first_reaching_policy_overshoots() {
        let ev = |step: u64, score: f64| EvalPoint {
            step,
            buffer_len: step as usize,
            return_mean: score,
            score_mean: Some(score),
            det_return_mean: score,
            losses: None,
        };
        let f = Some(Family::Hopper);
        // hopper's SAC run: 37.2 at 50k, 43.2 at 55k, 65.4 at 60k (target 44, band ±15).
        let evals = vec![ev(45_000, 16.1), ev(50_000, 37.2), ev(55_000, 43.2), ev(60_000, 65.4)];
        let i = medium_point(&evals, f, false).unwrap();
        assert_eq!(evals[i].step, 60_000, "medium-replay's buffer ends where the target is first reached");
        assert_eq!(evals[medium_policy_point(&evals, f, i)].step, 55_000);
        // Within the band: the first reaching policy itself.
        let evals = vec![ev(5_000, 30.0), ev(10_000, 50.0)];
        assert_eq!(medium_policy_point(&evals, f, 1), 1);
    }

    #[test]
    fn medium_point_uses_d4rl_targets_or_a_third_of_the_best() {
        let ev = |r: f64, s: Option<f64>| EvalPoint {
            step: 0,
            buffer_len: 0,
            return_mean: r,
            score_mean: s,
            det_return_mean: r,
            losses: None,
        };
        let evals = vec![ev(100.0, Some(3.0)), ev(1500.0, Some(46.0)), ev(900.0, Some(28.0))];
        assert_eq!(medium_point(&evals, Some(Family::Hopper), false), Some(1));
        assert_eq!(medium_point(&evals, Some(Family::Walker2d), true), None);
        let raw = vec![ev(0.0, None), ev(20.0, None), ev(40.0, None), ev(90.0, None)];
        assert_eq!(medium_point(&raw, None, false), None, "raw tasks need the finished run");
        assert_eq!(medium_point(&raw, None, true), Some(2), "first ≥ 0 + 90/3");
    }
}
