//! Dataset generation with D4RL's recipe: online SAC in Rust drives the env bridge, its
//! policies at "medium" and "expert" level are rolled out with sampled actions, and its replay
//! buffer up to the medium policy is the "medium-replay" set. Files use the D4RL layout.
mod choice;
mod describe;
mod recipe;
mod rows;
mod sac_run;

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

pub use choice::PolicyChoice;
pub use describe::{check as dataset_check, info as dataset_info};
pub use recipe::{make_sets, RecipeRun, SetRecipe};
pub use rows::{rollouts, Behaviour, Rows, SacBehaviour, Uniform};
pub use sac_run::{EvalPoint, SacRun};

use crate::agents::SacConfig;
use crate::data::Meta;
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
/// medium policy is the SAC snapshot near the first evaluation that reaches it whose set scores
/// closest to it ([`choice`]).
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
    // A medium set is at the medium level or not a medium set (files made before the check).
    if let (Level::Medium, Some(target)) = (o.level, o.task.family.and_then(medium_target_score)) {
        let score = crate::scores::summarize(&ds.episodes().iter().map(|e| e.ret).collect::<Vec<_>>(), o.task.family);
        if let Err(line) =
            choice::check_set_score(&out.display().to_string(), score.score_mean.unwrap_or(f64::NAN), target)
        {
            diff.push(line);
        }
    }
    if !diff.is_empty() {
        return Err(CollectError::Refused(format!(
            "{} exists but is not the set asked for: {}; remove it to regenerate it (outside --recipe: --force, or another --out)",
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
            let mut run = SacRun::open(sac_dir(o), spec.obs_dim, spec.act_dim, scale, &o.sac, o.seed, device)?;
            let target = family.and_then(medium_target_score);
            let set = out.file_stem().map_or_else(|| out.display().to_string(), |s| s.to_string_lossy().into_owned());
            match (o.level, target) {
                (Level::Expert, _) => {
                    run.run(o, o.steps, &|_| false)?;
                    let cands = evaluate_snapshots(o, &run, &choice::expert_candidates(&run.evals), scale)?;
                    let best = choice::expert_pick(&cands, &o.task.env_id)?;
                    let rows = rollout_policy(o, &run, best.step, scale)?;
                    write_policy_set(o, &run, &out, best.step, Level::Expert, rows)?;
                    let first = run.evals.iter().find(|e| e.score_mean.is_some_and(|s| s >= choice::EXPERT_BAR));
                    PolicyChoice {
                        level: Level::Expert.name().into(),
                        target: family.map(|_| choice::EXPERT_BAR),
                        set_band: None,
                        candidates: cands,
                        chosen_step: best.step,
                        set_score: None,
                        rejected: Vec::new(),
                        first_step_at_bar: first.map(|e| e.step),
                    }
                    .write(&choice_path(&run, Level::Expert))?;
                }
                (Level::Medium, Some(target)) => {
                    run.run(o, o.steps, &|ev| choice::medium_window_done(ev, family))?;
                    let crossing = medium_point(&run.evals, family, false).ok_or_else(|| not_medium(o, &run))?;
                    let idx = choice::medium_candidates(&run.evals, target, crossing);
                    let order = choice::medium_order(&evaluate_snapshots(o, &run, &idx, scale)?, target);
                    let choice::InBand { chosen, set_score, rows, rejected } =
                        choice::first_in_band(&set, &order, target, |c| {
                            let rows = rollout_policy(o, &run, c.step, scale)?;
                            let score = crate::scores::summarize(&rows.episode_returns(), family).score_mean;
                            Ok((score.unwrap_or(f64::NAN), rows))
                        })?;
                    eprintln!(
                        "darl collect: {set}: the policy of env step {} gives a set scoring {set_score:.1}",
                        chosen.step
                    );
                    write_policy_set(o, &run, &out, chosen.step, Level::Medium, rows)?;
                    PolicyChoice {
                        level: Level::Medium.name().into(),
                        target: Some(target),
                        set_band: Some(choice::SET_BAND),
                        candidates: order,
                        chosen_step: chosen.step,
                        set_score: Some(set_score),
                        rejected,
                        first_step_at_bar: None,
                    }
                    .write(&choice_path(&run, Level::Medium))?;
                }
                (Level::MediumReplay, Some(_)) => {
                    // The buffer ends where the medium set's checked policy was taken: the medium
                    // set is made first when it is not (its choice can move past a candidate).
                    let path = choice_path(&run, Level::Medium);
                    let made = PolicyChoice::read(&path)?.filter(|c| c.set_score.is_some());
                    let chosen = match made {
                        Some(c) => c,
                        None => {
                            drop(run);
                            eprintln!("darl collect: {set} ends at the medium policy; making the medium set first");
                            collect(&CollectOptions { level: Level::Medium, out: None, force: false, ..o.clone() })?;
                            run = SacRun::open(sac_dir(o), spec.obs_dim, spec.act_dim, scale, &o.sac, o.seed, device)?;
                            PolicyChoice::read(&path)?.filter(|c| c.set_score.is_some()).ok_or_else(|| {
                                CollectError::Refused(format!(
                                    "{}: no checked medium choice (the medium set {} predates it); remove that set and rerun",
                                    path.display(),
                                    default_out(o, Level::Medium).display()
                                ))
                            })?
                        }
                    };
                    let p = eval_at(&run, chosen.chosen_step)?;
                    let mut rows = Rows::new(spec.obs_dim, spec.act_dim);
                    rows.extend_from(&run.buffer, p.buffer_len);
                    rows.write(&out, &base_meta(o, Level::MediumReplay, p.step), family)?;
                }
                // (Medium | MediumReplay, None), tasks without D4RL references: the first
                // evaluation at a third of the best return.
                _ => {
                    run.run(o, o.steps, &|_| false)?;
                    let i =
                        medium_point(&run.evals, family, run.step() >= o.steps).ok_or_else(|| not_medium(o, &run))?;
                    let p = run.evals[i].clone();
                    if o.level == Level::MediumReplay {
                        let mut rows = Rows::new(spec.obs_dim, spec.act_dim);
                        rows.extend_from(&run.buffer, p.buffer_len);
                        rows.write(&out, &base_meta(o, Level::MediumReplay, p.step), family)?;
                    } else {
                        let rows = rollout_policy(o, &run, p.step, scale)?;
                        write_policy_set(o, &run, &out, p.step, Level::Medium, rows)?;
                    }
                }
            }
        }
        Level::MediumExpert => {
            let sub = |level: Level| -> Result<PathBuf> {
                let so = CollectOptions { level, out: None, force: false, ..o.clone() };
                collect(&so)
            };
            let (m, e) = (sub(Level::Medium)?, sub(Level::Expert)?);
            let (dm, de) = (crate::data::load(&m)?, crate::data::load(&e)?);
            let mut rows = dataset_rows(&dm);
            rows.append_set(&dataset_rows(&de));
            rows.write(&out, &base_meta(o, Level::MediumExpert, 0), family)?;
        }
    }
    Ok(out)
}

/// The SAC run behind a task's medium, medium-replay and expert sets:
/// `data/policies/<env>-sac-s<seed>/`.
pub fn sac_dir(o: &CollectOptions) -> PathBuf {
    o.data_dir.join("policies").join(format!("{}-sac-s{}", task_slug(&o.task), o.seed))
}

/// Where a SAC run keeps the policy chosen for a level (`medium-choice.json`, `expert-choice.json`).
pub fn choice_path(run: &SacRun, level: Level) -> PathBuf {
    choice_file(&run.dir, level)
}

/// `SAC_DIR/<level>-choice.json`.
pub fn choice_file(sac_dir: &Path, level: Level) -> PathBuf {
    sac_dir.join(format!("{}-choice.json", level.name()))
}

fn not_medium(o: &CollectOptions, run: &SacRun) -> CollectError {
    CollectError::Refused(format!(
        "SAC did not reach the medium level within {} env steps (best eval {:.1}); raise --steps",
        o.steps,
        run.evals.iter().map(|e| e.return_mean).fold(f64::NEG_INFINITY, f64::max)
    ))
}

/// The run's evaluation point at `step`.
fn eval_at(run: &SacRun, step: u64) -> Result<EvalPoint> {
    run.evals.iter().find(|e| e.step == step).cloned().ok_or_else(|| {
        CollectError::Refused(format!(
            "{}: the SAC run has no evaluated snapshot at env step {step}",
            run.dir.display()
        ))
    })
}

/// Evaluates the snapshots of `run.evals[idx]` with [`choice::CHOICE_EPISODES`] sampled-action
/// episodes each, reusing those kept in `SAC_DIR/evaluations.json` (a fresh one is kept at once).
fn evaluate_snapshots(o: &CollectOptions, run: &SacRun, idx: &[usize], scale: f32) -> Result<Vec<choice::Candidate>> {
    let path = run.dir.join("evaluations.json");
    let mut kept = choice::read_evaluations(&path)?;
    let mut env = None;
    let mut out = Vec::new();
    for &i in idx {
        let e = &run.evals[i];
        if let Some(c) = kept.iter().find(|c| c.step == e.step && c.episodes == choice::CHOICE_EPISODES) {
            out.push(c.clone());
            continue;
        }
        let env = match &mut env {
            Some(env) => env,
            None => env.insert(make_vec(&o.task, 10)?),
        };
        let actor = run.snapshot_actor(e.step, &run.sac.cfg)?;
        let spec = env.spec().clone();
        let mut beh = SacBehaviour {
            actor: &actor,
            rng: ChaCha8Rng::seed_from_u64(o.seed ^ 0xC401CE ^ e.step),
            act_dim: spec.act_dim,
            obs_dim: spec.obs_dim,
            scale,
            device: Device::Cpu,
        };
        let seed = o.seed.wrapping_mul(31).wrapping_add(5_000_000 + e.step);
        let r = rows::sampled_eval(env.as_mut(), &mut beh, choice::CHOICE_EPISODES, seed)?;
        let s = crate::scores::summarize(&r, o.task.family);
        let c = choice::Candidate {
            step: e.step,
            quick_score: e.score_mean,
            episodes: r.len(),
            return_mean: s.return_mean,
            score_mean: s.score_mean,
            score_se: s.score_std.map(|sd| sd / (r.len() as f64).sqrt()),
        };
        eprintln!(
            "darl collect: candidate policy of env step {}: quick evaluation {} → {} over {} episodes",
            c.step,
            c.quick_score.map_or("n/a".into(), |v| format!("{v:.1}")),
            c.score_mean.map_or(format!("return {:.0}", c.return_mean), |v| format!(
                "{v:.1} ± {:.1}",
                c.score_se.unwrap_or(0.0)
            )),
            c.episodes
        );
        kept.push(c.clone());
        choice::write_evaluations(&path, &kept)?;
        out.push(c);
    }
    Ok(out)
}

/// `size` transitions of the snapshot at `step` (sampled actions, 10 envs).
fn rollout_policy(o: &CollectOptions, run: &SacRun, step: u64, scale: f32) -> Result<Rows> {
    let actor = run.snapshot_actor(step, &run.sac.cfg)?;
    let mut env = make_vec(&o.task, 10)?;
    let spec = env.spec().clone();
    let mut beh = SacBehaviour {
        actor: &actor,
        rng: ChaCha8Rng::seed_from_u64(o.seed ^ 0xBEEF),
        act_dim: spec.act_dim,
        obs_dim: spec.obs_dim,
        scale,
        device: Device::Cpu,
    };
    rollouts(env.as_mut(), &mut beh, o.size, o.seed.wrapping_mul(7919) + 17)
}

/// Writes a rolled-out set with its behaviour policy's weights in `metadata/policy/…`, and
/// saves that policy in `data/policies/<env>-<level>/`.
fn write_policy_set(o: &CollectOptions, run: &SacRun, out: &Path, step: u64, level: Level, rows: Rows) -> Result<()> {
    let p = eval_at(run, step)?;
    let pdir = save_policy(o, run, level, &p)?;
    eprintln!(
        "darl collect: {} policy from env step {} (eval return {:.1}) saved in {}",
        level.name(),
        p.step,
        p.return_mean,
        pdir.display()
    );
    let actor = run.snapshot_actor(step, &run.sac.cfg)?;
    let mut weights = Vec::new();
    for (k, t) in crate::nets::named(&actor.vs, "policy") {
        let w = Vec::<f32>::try_from(t.flatten(0, -1))
            .map_err(|e| io_err(&run.snapshot_path(step), format!("policy weight {k}: {e}")))?;
        weights.push((k.replace("policy.", "policy/"), w));
    }
    let mut meta: Vec<(&str, Meta)> = base_meta(o, o.level, p.step);
    for (name, w) in &weights {
        meta.push((name.as_str(), Meta::F32(w.clone())));
    }
    rows.write(out, &meta, o.task.family)?;
    Ok(())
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

    /// medium-expert's seam: the first set's cut last episode ends in a timeout, so D4RL's
    /// time-limit handling (`TimeLimits::Drop`, obs[i + 1] as the next state) makes no
    /// transition from the medium set's last state into the expert set's first; a first set
    /// that ends on a terminal keeps it as it is; every other row is unchanged.
    #[test]
    fn medium_expert_seam_is_a_timeout() {
        let dir = tempfile::tempdir().unwrap();
        let medium = rows();
        let mut expert = rows();
        expert.obs.iter_mut().chain(expert.next_obs.iter_mut()).for_each(|x| *x += 100.0);
        let mut cut = Rows::new(2, 1);
        cut.extend_from(&medium, 4); // rows 0..3: the last (row 3) ends no episode
        assert!(!cut.terminals[3] && !cut.timeouts[3]);
        let mut me = Rows::new(2, 1);
        me.extend_from(&cut, cut.len());
        me.append_set(&expert);
        assert_eq!(me.len(), 9);
        assert!(me.timeouts[3] && !me.terminals[3], "the seam is a timeout");
        assert_eq!(&me.timeouts[..3], &cut.timeouts[..3]);
        assert_eq!(&me.timeouts[4..], &expert.timeouts[..]);
        assert_eq!(&me.obs[8..], &expert.obs[..]);
        let p = dir.path().join("me.hdf5");
        me.write(&p, &[], Some(Family::Hopper)).unwrap();
        let d = crate::data::load(&p).unwrap();
        let t = d.transitions(crate::config::TimeLimits::Drop, 1000).unwrap();
        // No transition starts at the medium part's last state (row 3), so none leads from it
        // into expert row 0: rows 0–7 have a successor, the seam (row 3) is dropped.
        let seam_obs = &me.obs[6..8];
        assert!(t.obs.data.chunks(2).all(|o| o != seam_obs), "the seam row is dropped as a time limit");
        assert_eq!(t.rewards.len(), 8 - 1);
        // Without the flag the seam would be one: the same rows joined by extend_from.
        let mut plain = Rows::new(2, 1);
        plain.extend_from(&cut, cut.len());
        plain.extend_from(&expert, expert.len());
        let q = dir.path().join("plain.hdf5");
        plain.write(&q, &[], Some(Family::Hopper)).unwrap();
        let tp = crate::data::load(&q).unwrap().transitions(crate::config::TimeLimits::Drop, 1000).unwrap();
        assert!(tp.obs.data.chunks(2).any(|o| o == seam_obs), "extend_from alone keeps the seam");
        // A first set ending on a terminal is left as it is.
        let mut ended = Rows::new(2, 1);
        ended.extend_from(&medium, 3); // row 2 is a terminal
        ended.append_set(&expert);
        assert!(ended.terminals[2] && !ended.timeouts[2]);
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
