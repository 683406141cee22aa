//! Offline training runs: dataset → normalised tensors → agent updates (Algorithm 1's loop),
//! periodic evaluation, the run directory (`config.yaml`, `metrics.csv`, `eval.json`,
//! `checkpoints/`), exact resume from the newest valid checkpoint, stop on a signal.
//!
//! This file is the loop (open the members, update, log, evaluate, checkpoint, finish);
//! `run_dir` decides how a run starts and reads checkpoints back, `progress` formats what a
//! run prints and logs.
mod plan;
mod progress;
mod run_dir;
mod signals;
mod tensorboard;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tch::{Device, Tensor};

use crate::agents::ActorPolicy;
use crate::agents::{self, Agent, UpdateStats};
use crate::checkpoint;
use crate::config::{Config, DeviceChoice, Pack};
use crate::data::Batch;
use crate::data::Dataset;
use crate::data::{DeviceData, StateNorm};
use crate::env::VecEnv;
use crate::eval::evaluate_blocks;
use crate::runs::{metrics_header, metrics_line, CheckpointState, EvalRecord, EvalSummary};
use crate::scores::{self, Family};
pub use plan::{parse_seeds, plan, PlanError, TrainPlan, TrainRequest};
pub use progress::PlainProgress;
use progress::{eval_message, progress_bar, run_name};
pub use run_dir::{
    checkpoint_dir, default_run_dir, load_checkpoint_state, load_checkpoint_tensors, lock_held, lock_run, prepare,
    LoadedActor, Resume, RunLock, RunPlan,
};
pub use signals::{busy_threads_note, stop_on_signals};

/// Resolves `cpu|cuda|auto` against what this libtorch can use.
pub fn pick_device(choice: DeviceChoice) -> Result<Device> {
    match choice {
        DeviceChoice::Cpu => Ok(Device::Cpu),
        DeviceChoice::Cuda if tch::Cuda::is_available() => Ok(Device::Cuda(0)),
        DeviceChoice::Cuda => {
            Err(TrainError::NoCuda { torch: env!("DARL_BUILD_TORCH_VERSION"), devices: tch::Cuda::device_count() })
        }
        DeviceChoice::Auto => Ok(Device::cuda_if_available()),
    }
}

/// One run of a (possibly packed) training process: its directory and start (its config is
/// the pack's member at the same index).
pub struct MemberRun {
    pub run_dir: PathBuf,
    /// Where the run starts: see [`prepare`].
    pub plan: RunPlan,
}

/// Everything a training process needs: one member (a single run) or several of one shape
/// (packed: trained as one model, each writing its own run directory).
pub struct TrainInputs<'a> {
    /// The members' configs, checked by [`plan`]; `members[i]` is `pack.configs()[i]`'s run.
    pub pack: Pack,
    pub members: Vec<MemberRun>,
    pub dataset: &'a Dataset,
    pub env: &'a mut dyn VecEnv,
    pub family: Option<Family>,
    pub device: Device,
    pub progress: bool,
    /// Set by a signal handler: finish the step, checkpoint, return [`TrainError::Interrupted`].
    pub stop: Option<Arc<AtomicBool>>,
}

/// Errors a caller (the CLI, a sweep) acts on.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("stopped by a signal after step {step}; checkpoint written. Resume with: darl train --resume {}", run_dir.display())]
    Interrupted { step: u64, run_dir: PathBuf },
    #[error("training diverged at step {step}: {what} is not finite ({value}); nothing was saved for this step; {}", match last_good { Some(s) => format!("the last good checkpoint (step {s}) in {} is intact", run_dir.display()), None => format!("no checkpoint had been written to {} yet", run_dir.display()) })]
    Diverged { step: u64, what: String, value: String, run_dir: PathBuf, last_good: Option<u64> },
    #[error("{}: already holds a run ({detail}); pass --resume {} to continue it, or --force to start it over", run_dir.display(), run_dir.display())]
    Exists { run_dir: PathBuf, detail: String },
    #[error("{}: was made with a different config (differing keys: {keys}); refusing to resume (--force resumes with the new config)", run_dir.display())]
    ConfigChanged { run_dir: PathBuf, keys: String },
    #[error("{}: is being trained by another darl process (its .lock is held)", run_dir.display())]
    Locked { run_dir: PathBuf },
    #[error("{}: cannot write to the run directory: {message}", run_dir.display())]
    NotWritable { run_dir: PathBuf, message: String },
    #[error("--device cuda: CUDA is not usable here (libtorch {torch} sees {devices} CUDA devices); use --device cpu or auto")]
    NoCuda { torch: &'static str, devices: i64 },
    #[error("{}: not enough disk space for the checkpoints: {members} member(s) of {member_mb:.1} MB each (up to {keep} checkpoints held at once): {need_mb:.1} MB more needed, {free_mb:.1} MB free; free space, or train fewer members", run_dir.display(), keep = checkpoint::KEEP + 1)]
    NoSpace { run_dir: PathBuf, members: usize, member_mb: f64, need_mb: f64, free_mb: f64 },
    #[error("{}: no transitions left after the time-limit rule", path.display())]
    NoTransitions { path: PathBuf },
    #[error("packed runs must continue from one step, but {at}; continue them one at a time")]
    PackedStart { at: String },
    #[error("{}: the dataset's state statistics differ from the checkpoint's: not the same dataset", dir.display())]
    OtherDataset { dir: PathBuf },
    #[error("{}: the checkpoint is at step {start}, past train.steps = {steps}", run_dir.display())]
    PastBudget { run_dir: PathBuf, start: u64, steps: u64 },
    /// A checkpoint file that cannot be read or does not fit the model.
    #[error("{}: {message}", path.display())]
    Checkpoint { path: PathBuf, message: String },
    #[error(transparent)]
    Files(#[from] checkpoint::CheckpointError),
    #[error(transparent)]
    Data(#[from] crate::data::DataError),
    #[error(transparent)]
    Env(#[from] crate::env::EnvError),
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    #[error(transparent)]
    Agent(#[from] agents::AgentError),
    #[error(transparent)]
    Eval(#[from] crate::eval::EvalError),
}

type Result<T, E = TrainError> = std::result::Result<T, E>;

fn checkpoint_err(path: &Path, message: impl std::fmt::Display) -> TrainError {
    TrainError::Checkpoint { path: path.to_path_buf(), message: message.to_string() }
}

/// The name of the first tensor holding NaN/Inf, if any.
fn first_non_finite(tensors: &[(String, Tensor)]) -> Option<String> {
    tensors
        .iter()
        .find(|(_, t)| t.is_floating_point() && !bool::try_from(t.isfinite().all()).unwrap_or(false))
        .map(|(k, _)| k.clone())
}

/// A member's bookkeeping during training: its stream of minibatches, evaluations and files.
struct Member<'m> {
    cfg: &'m Config,
    run_dir: &'m Path,
    rng: ChaCha8Rng,
    evals: Vec<EvalRecord>,
    metrics: std::fs::File,
    cfg_yaml: String,
    cfg_sha: String,
    /// Wall time this run had spent before this process, and the step it counts from
    /// ([`CheckpointState::wall_so_far`]; (0, 0) for a fresh run).
    wall_before: (f64, u64),
    /// `RUN_DIR/tb/`'s event stream, mirroring `metrics.csv` (None with `train.tensorboard: false`).
    tb: Option<crate::tensorboard::EventWriter>,
}

/// What every stage shares: the data's statistics, the env's shape and the state tensors.
struct Shared {
    norm: StateNorm,
    max_action: f64,
    spec: crate::env::EnvSpec,
    mean: Tensor,
    std: Tensor,
}

/// Trains one run, or S packed runs as one model, and writes each run's directory. Returns
/// one evaluation summary per member, in order. The loop (Algorithm 1): sample each member's
/// minibatch, one update of the packed agent, then log, evaluate and checkpoint when due.
pub fn train(inp: TrainInputs<'_>) -> Result<Vec<EvalSummary>> {
    let t0 = Instant::now();
    let first = inp.pack.first();
    let spec = inp.env.spec().clone();
    inp.dataset.check_dims(spec.obs_dim, spec.act_dim)?;
    let tr = inp.dataset.transitions(first.train.time_limits, spec.max_episode_steps)?;
    if tr.is_empty() {
        return Err(TrainError::NoTransitions { path: inp.dataset.path.clone() });
    }
    set_threads(first.train.threads);
    let device = inp.device;
    let norm = StateNorm::fit(&tr, first.train.normalize_states, first.train.state_norm_eps);
    let data = DeviceData::new(&tr, &norm, device).scale_rewards(reward_scale(first, inp.dataset));
    let (od, ad) = (spec.obs_dim as i64, spec.act_dim as i64);
    let max_action = spec.act_high.iter().fold(0.0f32, |m, v| m.max(v.abs())) as f64;
    // Same seed, same initial networks and estimator (build seeds each member) — on resume they
    // are then overwritten by the checkpoint (updates draw no torch randomness: minibatches and
    // noise come from each member's `rng`).
    let mut agent = agents::build(&inp.pack, od, ad, max_action, &data.obs, &data.actions, device)?;
    check_disk_space(&inp.members, agent.as_ref())?;
    let (mean, std) = norm.tensors(device);
    let sh = Shared { norm, max_action, spec, mean, std };
    let (mut members, start) = open_members(&inp.pack, &inp.members, &sh, agent.as_mut(), device)?;
    let (t, steps) = (&first.train, first.train.steps);

    let name = run_name(&members);
    let pb = progress_bar(inp.progress, &name, start, steps);
    let stopped = || inp.stop.as_ref().is_some_and(|f| f.load(Ordering::SeqCst));
    let mut plain =
        PlainProgress::new(format!("darl train {name}"), start, !std::io::IsTerminal::is_terminal(&std::io::stderr()));
    for step in start + 1..=steps {
        // Member-major rows: member i owns rows i·B .. (i+1)·B, drawn from its own stream.
        let width = first.noise_width(ad);
        let batch = Batch::concat(members.iter_mut().map(|m| data.sample(&mut m.rng, t.batch_size, width)).collect());
        let is_eval = step % t.eval_every == 0 || step == steps;
        let stats = agent.update(&batch, step, is_eval || step % t.log_every == 0);
        for (m, s) in members.iter().zip(stats.iter().flatten()) {
            check_finite(m, s, step)?;
        }
        let evals = if is_eval {
            evaluate_members(&mut members, agent.as_ref(), &sh, &mut *inp.env, inp.family, step)?
        } else {
            vec![None; members.len()]
        };
        if is_eval {
            pb.set_message(format!("eval score {}", eval_message(&evals)));
        }
        // Without a terminal (nohup, sweeps, Slurm) the bar is hidden: a plain line instead.
        if plain.due(is_eval) {
            eprintln!("{}", plain.line(step, steps, members[0].evals.last()));
        }
        if let Some(stats) = &stats {
            write_metrics(&mut members, step, stats, &evals)?;
        }
        let stop = stopped();
        if step % t.checkpoint_every == 0 || step == steps || stop {
            let wall = t0.elapsed().as_secs_f64();
            for (i, m) in members.iter().enumerate() {
                checkpoint_member(step, i, m, agent.as_ref(), &sh, wall)?;
            }
        }
        pb.inc(1);
        if stop && step < steps {
            pb.finish_and_clear();
            return Err(TrainError::Interrupted { step, run_dir: members[0].run_dir.to_path_buf() });
        }
    }
    pb.finish_and_clear();
    finish(&members, inp.dataset, device, t0.elapsed().as_secs_f64(), steps)
}

/// The new checkpoint bytes a run of `members` members must find room for, each member's of
/// `member_bytes`: [`checkpoint::KEEP`] sealed checkpoints and one being written, less the
/// `sealed` ones a resumed member already has (the oldest is removed only after a new one is
/// sealed).
pub fn checkpoint_need(member_bytes: u64, members: usize, sealed: usize) -> u64 {
    member_bytes * members as u64 * (checkpoint::KEEP + 1).saturating_sub(sealed.min(checkpoint::KEEP)) as u64
}

/// Free bytes for an unprivileged writer on the filesystem holding `p` (its nearest existing
/// ancestor); None where it cannot be read.
fn free_bytes(p: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let mut dir = p;
    while !dir.exists() {
        dir = dir.parent()?;
    }
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    // SAFETY: `c` is a valid NUL-terminated path and `s` a zeroed statvfs for libc to fill.
    let mut s: libc::statvfs = unsafe { std::mem::zeroed() };
    (unsafe { libc::statvfs(c.as_ptr(), &mut s) } == 0).then(|| s.f_bavail as u64 * s.f_frsize as u64)
}

/// Before anything is written: the run's checkpoints must fit on its disk (a member's state
/// serialised once, times members × checkpoints held at once), else one clear error.
fn check_disk_space(runs: &[MemberRun], agent: &dyn Agent) -> Result<()> {
    let Some(first) = runs.first() else { return Ok(()) };
    let bytes = checkpoint::tensors_to_bytes(&agent.state(0), &first.run_dir.join("model.pt"))?.len() as u64;
    let sealed = runs.iter().map(|m| checkpoint::list(&m.run_dir).len()).min().unwrap_or(0);
    let need = checkpoint_need(bytes, runs.len(), sealed);
    match free_bytes(&first.run_dir) {
        Some(free) if need > free => Err(TrainError::NoSpace {
            run_dir: first.run_dir.clone(),
            members: runs.len(),
            member_mb: bytes as f64 / 1e6,
            need_mb: need as f64 / 1e6,
            free_mb: free as f64 / 1e6,
        }),
        _ => Ok(()),
    }
}

/// Prepare / resume: each member's stream, evaluations and weights (from its checkpoint when
/// it resumes), its `config.yaml`, and its `metrics.csv` cut back to the start step.
fn open_members<'m>(
    pack: &'m Pack,
    runs: &'m [MemberRun],
    sh: &Shared,
    agent: &mut dyn Agent,
    device: Device,
) -> Result<(Vec<Member<'m>>, u64)> {
    let starts: Vec<u64> = runs.iter().map(|m| m.plan.checkpoint.as_ref().map_or(0, |c| c.step)).collect();
    let start = starts[0];
    if starts.iter().any(|s| *s != start) {
        let at: Vec<String> =
            runs.iter().zip(&starts).map(|(m, s)| format!("{} at step {s}", m.run_dir.display())).collect();
        return Err(TrainError::PackedStart { at: at.join(", ") });
    }
    // Every member's tb/ must take a new stream before any member's files are rewritten: a
    // refusal after config.yaml was rewritten would make the next plain --resume refuse too.
    for (m, _) in runs.iter().zip(pack.configs()).filter(|(_, c)| c.train.tensorboard) {
        tensorboard::check_writable(&m.run_dir)?;
    }
    let mut members = Vec::new();
    for (i, (m, cfg)) in runs.iter().zip(pack.configs()).enumerate() {
        let run_dir = m.run_dir.as_path();
        let cfg_yaml = cfg.to_yaml();
        let cfg_sha = crate::hash::sha256_hex(cfg_yaml.as_bytes());
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let mut evals = Vec::new();
        let mut wall_before = (0.0, 0);
        if let Some(run_dir::Resume { dir, state: st, .. }) = &m.plan.checkpoint {
            if st.norm != sh.norm {
                return Err(TrainError::OtherDataset { dir: dir.clone() });
            }
            agent
                .load_state(i, &load_checkpoint_tensors(dir)?)
                .map_err(|e| checkpoint_err(&dir.join("model.pt"), e))?;
            rng = ChaCha8Rng::from_seed(st.rng_seed);
            rng.set_stream(st.rng_stream);
            let pos = st
                .rng_word_pos
                .parse()
                .map_err(|e| checkpoint_err(&dir.join("state.json"), format!("rng_word_pos: {e}")))?;
            rng.set_word_pos(pos);
            wall_before = st.wall_so_far();
            evals = st.evals.clone();
        }
        if m.plan.wipe {
            for f in ["checkpoints", "checkpoint"] {
                let _ = std::fs::remove_dir_all(run_dir.join(f));
            }
            let _ = std::fs::remove_file(run_dir.join("eval.json"));
        }
        checkpoint::write_atomic(&run_dir.join("config.yaml"), cfg_yaml.as_bytes())?;
        let metrics_path = run_dir.join("metrics.csv");
        checkpoint::truncate_metrics(&metrics_path, metrics_header(), start)?;
        let metrics = std::fs::OpenOptions::new().append(true).open(&metrics_path).map_err(|e| {
            TrainError::NotWritable { run_dir: run_dir.to_path_buf(), message: format!("metrics.csv: {e}") }
        })?;
        let tb = match cfg.train.tensorboard {
            true => Some(tensorboard::open(run_dir, &cfg_yaml, &metrics_path, device, cfg.train.precision)?),
            false => {
                tensorboard::remove_stale(run_dir)?;
                None
            }
        };
        members.push(Member { cfg, run_dir, rng, evals, metrics, cfg_yaml, cfg_sha, wall_before, tb });
    }
    let steps = pack.first().train.steps;
    if start > steps {
        return Err(TrainError::PastBudget { run_dir: runs[0].run_dir.clone(), start, steps });
    }
    Ok((members, start))
}

/// Evaluate: every member's actor in one vectorised env (member i owns the envs
/// i·n .. (i+1)·n), episode e of member i seeded `seed_i + 100 + e` as in a single run. The
/// records are appended to each member's evaluations and returned.
fn evaluate_members(
    members: &mut [Member],
    agent: &dyn Agent,
    sh: &Shared,
    env: &mut dyn VecEnv,
    family: Option<Family>,
    step: u64,
) -> Result<Vec<Option<EvalRecord>>> {
    let actors: Vec<agents::Actor> = (0..members.len()).map(|i| agent.actor(i)).collect();
    let mut policies: Vec<ActorPolicy> = actors
        .iter()
        .zip(members.iter())
        .map(|(actor, m)| ActorPolicy {
            actor,
            mean: sh.mean.shallow_clone(),
            std: sh.std.shallow_clone(),
            obs_dim: sh.spec.obs_dim,
            label: m.cfg.algo.name().into(),
        })
        .collect();
    let mut refs: Vec<&mut dyn crate::eval::Policy> =
        policies.iter_mut().map(|p| p as &mut dyn crate::eval::Policy).collect();
    let seeds: Vec<u64> = members.iter().map(|m| m.cfg.seed + 100).collect();
    let results = evaluate_blocks(env, &mut refs, members[0].cfg.train.eval_episodes, &seeds)?;
    let mut out = Vec::new();
    for (m, r) in members.iter_mut().zip(results) {
        let s = scores::summarize(&r.returns, family);
        let rec = EvalRecord { step, return_mean: s.return_mean, score_mean: s.score_mean };
        m.evals.push(rec.clone());
        out.push(Some(rec));
    }
    Ok(out)
}

/// One `metrics.csv` line per member; one write per whole line, so a kill leaves at most a
/// torn last line, cut on resume.
fn write_metrics(members: &mut [Member], step: u64, stats: &[UpdateStats], evals: &[Option<EvalRecord>]) -> Result<()> {
    for ((m, s), e) in members.iter_mut().zip(stats).zip(evals) {
        let line = metrics_line(step, s, e.as_ref());
        m.metrics.write_all(line.as_bytes()).and_then(|()| m.metrics.flush()).map_err(|e| TrainError::NotWritable {
            run_dir: m.run_dir.to_path_buf(),
            message: format!("metrics.csv: {e}"),
        })?;
        if let Some(tb) = m.tb.as_mut() {
            tensorboard::mirror_line(tb, &line).map_err(|e| tensorboard::err(m.run_dir, e))?;
        }
    }
    Ok(())
}

/// Checkpoint: member i's tensors, stream position, evaluations and config, sealed in
/// `checkpoints/step-<N>/` (a non-finite tensor is refused: the last good checkpoint stays).
/// `wall`: this process's seconds so far, added to the run's earlier ones.
fn checkpoint_member(step: u64, i: usize, m: &Member, agent: &dyn Agent, sh: &Shared, wall: f64) -> Result<()> {
    let tensors = agent.state(i);
    if let Some(tensor) = first_non_finite(&tensors) {
        return Err(TrainError::Diverged {
            step,
            what: format!("tensor {tensor}"),
            value: "NaN/Inf".into(),
            run_dir: m.run_dir.to_path_buf(),
            last_good: checkpoint::list(m.run_dir).first().map(|c| c.0),
        });
    }
    let st = CheckpointState {
        step,
        rng_seed: m.rng.get_seed(),
        rng_stream: m.rng.get_stream(),
        rng_word_pos: m.rng.get_word_pos().to_string(),
        norm: sh.norm.clone(),
        config_yaml: m.cfg_yaml.clone(),
        config_sha256: m.cfg_sha.clone(),
        evals: m.evals.clone(),
        max_action: sh.max_action,
        obs_dim: sh.spec.obs_dim,
        act_dim: sh.spec.act_dim,
        wall_s: Some(m.wall_before.0 + wall),
        wall_from_step: m.wall_before.1,
    };
    let json = serde_json::to_string_pretty(&st).map_err(|e| checkpoint_err(m.run_dir, e))?;
    checkpoint::save(m.run_dir, step, &tensors, json.as_bytes())?;
    Ok(())
}

/// `train.threads` for libtorch's intra-op pool and for rayon's global pool, where the k-NN
/// batch queries run. 0 leaves libtorch at its default (`OMP_NUM_THREADS`, which a sweep sets
/// per job, else all cores) and gives rayon the same count. Without the second, a one-thread
/// run of a two-job sweep still searched the KD-tree on every core (rayon reads
/// `RAYON_NUM_THREADS`, not `OMP_NUM_THREADS`), and its idle workers spun on the core the
/// other job trained on. Rayon's pool is sized once per process; a later call leaves it as it is.
pub fn set_threads(threads: usize) {
    if threads > 0 {
        tch::set_num_threads(threads as i32);
    }
    let n = tch::get_num_threads().max(1) as usize;
    let _ = rayon::ThreadPoolBuilder::new().num_threads(n).build_global();
}

/// Each member's `eval.json`: its evaluations, budget, wall time (over every process that
/// trained it) and provenance.
fn finish(members: &[Member], dataset: &Dataset, device: Device, wall: f64, steps: u64) -> Result<Vec<EvalSummary>> {
    let mut out = Vec::new();
    let dataset_sha = crate::hash::file_sha256(&dataset.path).ok();
    let content_sha = dataset.content_sha256();
    for m in members {
        let (before, from) = m.wall_before;
        let mut summary =
            EvalSummary::from_evals(m.cfg, &dataset.path.display().to_string(), &m.evals, steps, before + wall, from);
        let mut prov = crate::provenance::Provenance::here(device, m.cfg.train.precision).with_config(&m.cfg_yaml);
        prov.dataset_sha256 = dataset_sha.clone();
        prov.dataset_content_sha256 = Some(content_sha.clone());
        summary.provenance = Some(prov);
        let json =
            serde_json::to_string_pretty(&summary).map_err(|e| checkpoint_err(&m.run_dir.join("eval.json"), e))?;
        checkpoint::write_atomic(&m.run_dir.join("eval.json"), json.as_bytes())?;
        out.push(summary);
    }
    Ok(out)
}

/// Loads the members' dataset (the first member's `dataset`, else its task's) and evaluation
/// env (one block of `min(eval_envs, eval_episodes)` envs per member, stepped together) and
/// trains them; `stop` is the signal flag of [`TrainInputs::stop`].
pub fn load_and_train(
    pack: Pack,
    members: Vec<MemberRun>,
    device: Device,
    stop: Option<Arc<AtomicBool>>,
) -> Result<Vec<EvalSummary>> {
    let first = pack.first();
    let task = crate::env::resolve_task(&first.task)?;
    let path = crate::data::resolve_path(first.dataset.as_deref().unwrap_or(&first.task))?;
    let dataset = crate::data::load(&path)?;
    let n_env = first.train.eval_envs.min(first.train.eval_episodes).max(1);
    let mut env = crate::env::make_vec(&task, n_env * members.len())?;
    train(TrainInputs {
        pack,
        members,
        dataset: &dataset,
        env: env.as_mut(),
        family: task.family,
        device,
        progress: true,
        stop,
    })
}

/// The factor rewards are trained at: IQL's 1000 / (max − min episode return) when
/// `iql.normalize_reward`, else 1 (said on stderr, since it is read off the dataset).
fn reward_scale(cfg: &Config, dataset: &Dataset) -> f64 {
    if cfg.algo != crate::config::Algo::Iql || !cfg.iql().normalize_reward {
        return 1.0;
    }
    let returns: Vec<f64> = dataset.episodes().iter().map(|e| e.ret).collect();
    let k = agents::reward_scale(&returns);
    eprintln!("iql: rewards × {k:.6} (1000 / the range of {} episode returns)", returns.len());
    k
}

/// A logged update whose watched loss or mean Q is not finite ends the run (nothing is saved
/// for this step).
fn check_finite(m: &Member, s: &UpdateStats, step: u64) -> Result<()> {
    let bc = m.cfg.algo == crate::config::Algo::Bc;
    let watched = if bc { ("actor loss", s.actor_loss) } else { ("critic loss", s.critic_loss) };
    for (what, v) in [watched, ("mean Q", s.q_mean)] {
        if !v.is_finite() && (what != "mean Q" || !v.is_nan() || !bc) {
            return Err(TrainError::Diverged {
                step,
                what: what.into(),
                value: v.to_string(),
                run_dir: m.run_dir.to_path_buf(),
                last_good: checkpoint::list(m.run_dir).first().map(|c| c.0),
            });
        }
    }
    Ok(())
}
