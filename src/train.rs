//! Offline training runs: dataset → normalised tensors → agent updates (Algorithm 1's loop),
//! periodic evaluation, the run directory (`config.yaml`, `metrics.csv`, `eval.json`,
//! `checkpoints/`), exact resume from the newest valid checkpoint, stop on a signal.
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use tch::{Device, Tensor};

use crate::agents::{self, Agent, Batch, UpdateStats};
use crate::checkpoint;
use crate::config::{Config, DeviceChoice};
use crate::data::{Dataset, Transitions};
use crate::env::VecEnv;
use crate::eval::{evaluate, ActorPolicy};
use crate::scores::{self, Family};

pub const METRICS_HEADER: &str =
    "step,critic_loss,actor_loss,q_mean,lambda,u_mean,u_p50,u_p95,u_p99,u_raw_mean,drop_mean,drop_p05,drop_p50,\
drop_p95,drop_max,drop_at_min,drop_at_max,eval_return,eval_score";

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

/// Resolves `cpu|cuda|auto` against what this libtorch can use.
pub fn pick_device(choice: DeviceChoice) -> Result<Device> {
    match choice {
        DeviceChoice::Cpu => Ok(Device::Cpu),
        DeviceChoice::Cuda if tch::Cuda::is_available() => Ok(Device::Cuda(0)),
        DeviceChoice::Cuda => bail!(
            "--device cuda: CUDA is not usable here (libtorch {} sees {} CUDA devices); use --device cpu or auto",
            env!("DARL_BUILD_TORCH_VERSION"),
            tch::Cuda::device_count()
        ),
        DeviceChoice::Auto => Ok(Device::cuda_if_available()),
    }
}

/// Dataset statistics used to normalise states, in training and at evaluation.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct StateNorm {
    pub mean: Vec<f32>,
    /// std + eps.
    pub std: Vec<f32>,
}

impl StateNorm {
    pub fn fit(t: &Transitions, enabled: bool, eps: f64) -> Self {
        let (n, d) = (t.obs.rows, t.obs.dim);
        if !enabled || n == 0 {
            return StateNorm { mean: vec![0.0; d], std: vec![1.0; d] };
        }
        let mut mean = vec![0.0f64; d];
        for r in 0..n {
            for (m, x) in mean.iter_mut().zip(t.obs.row(r)) {
                *m += *x as f64;
            }
        }
        mean.iter_mut().for_each(|m| *m /= n as f64);
        let mut var = vec![0.0f64; d];
        for r in 0..n {
            for ((v, m), x) in var.iter_mut().zip(&mean).zip(t.obs.row(r)) {
                *v += (*x as f64 - m).powi(2);
            }
        }
        StateNorm {
            mean: mean.iter().map(|m| *m as f32).collect(),
            std: var.iter().map(|v| ((v / n as f64).sqrt() + eps) as f32).collect(),
        }
    }

    pub fn tensors(&self, device: Device) -> (Tensor, Tensor) {
        let d = self.mean.len() as i64;
        (
            Tensor::from_slice(&self.mean).view([1, d]).to_device(device),
            Tensor::from_slice(&self.std).view([1, d]).to_device(device),
        )
    }
}

/// Everything a run needs besides the config.
pub struct TrainInputs<'a> {
    pub dataset: &'a Dataset,
    pub env: &'a mut dyn VecEnv,
    pub family: Option<Family>,
    pub run_dir: PathBuf,
    pub device: Device,
    pub progress: bool,
    /// Where the run starts: see [`prepare`].
    pub plan: RunPlan,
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
}

/// How a run starts, decided by [`prepare`] before anything is loaded or written.
#[derive(Debug, Clone, Default)]
pub struct RunPlan {
    /// The newest valid checkpoint to continue from, if any.
    pub checkpoint: Option<(u64, PathBuf)>,
    /// Remove the old run's files first (`--force` on a fresh start).
    pub wipe: bool,
    /// `--force` accepted a changed config on resume.
    pub config_changed: bool,
    /// Lines to show the user (skipped damaged checkpoints, …).
    pub warnings: Vec<String>,
}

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
    pub wall_s: f64,
    pub steps_per_s: f64,
}

impl EvalSummary {
    fn from_evals(cfg: &Config, dataset: &str, evals: &[EvalRecord], wall_s: f64, steps_done: u64) -> Self {
        let rets: Vec<f64> = evals.iter().map(|e| e.return_mean).collect();
        let scores: Option<Vec<f64>> = evals.iter().map(|e| e.score_mean).collect();
        let last10 = |v: &[f64]| scores::mean_std(&v[v.len().saturating_sub(10)..]).0;
        let best = |v: &[f64]| v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        EvalSummary {
            task: cfg.task.clone(),
            algo: cfg.label().to_string(),
            seed: cfg.seed,
            steps: steps_done,
            dataset: dataset.to_string(),
            final_score: scores.as_ref().and_then(|s| s.last().copied()),
            last10_score: scores.as_ref().filter(|s| !s.is_empty()).map(|s| last10(s)),
            best_score: scores.as_ref().filter(|s| !s.is_empty()).map(|s| best(s)),
            final_return: rets.last().copied().unwrap_or(f64::NAN),
            last10_return: if rets.is_empty() { f64::NAN } else { last10(&rets) },
            best_return: if rets.is_empty() { f64::NAN } else { best(&rets) },
            evals: evals.to_vec(),
            wall_s,
            steps_per_s: steps_done as f64 / wall_s.max(1e-9),
        }
    }
}

/// The dataset as device tensors with normalised states.
pub(crate) struct DeviceData {
    pub(crate) obs: Tensor,
    pub(crate) actions: Tensor,
    reward: Tensor,
    pub(crate) next_obs: Tensor,
    terminal: Tensor,
    n: usize,
}

impl DeviceData {
    pub(crate) fn new(t: &Transitions, norm: &StateNorm, device: Device) -> Self {
        let (mean, std) = norm.tensors(device);
        let obs = (crate::nets::tensor2(&t.obs.data, t.len(), t.obs.dim, device) - &mean) / &std;
        let next_obs = (crate::nets::tensor2(&t.next_obs.data, t.len(), t.obs.dim, device) - &mean) / &std;
        DeviceData {
            obs,
            next_obs,
            actions: crate::nets::tensor2(&t.actions.data, t.len(), t.actions.dim, device),
            reward: Tensor::from_slice(&t.rewards).to_device(device),
            terminal: Tensor::from_slice(&t.terminals).to_device(device),
            n: t.len(),
        }
    }

    /// A minibatch drawn uniformly with replacement from `rng` (indices and smoothing noise
    /// both come from it, so a run is a function of the seed alone).
    pub(crate) fn sample(&self, rng: &mut ChaCha8Rng, batch: i64, act_dim: i64) -> Batch {
        let device = self.obs.device();
        let idx: Vec<i64> = (0..batch).map(|_| rng.random_range(0..self.n as i64)).collect();
        let noise: Vec<f32> = (0..batch * act_dim).map(|_| rng.sample(StandardNormal)).collect();
        let idx = Tensor::from_slice(&idx).to_device(device);
        Batch {
            obs: self.obs.index_select(0, &idx),
            actions: self.actions.index_select(0, &idx),
            reward: self.reward.index_select(0, &idx),
            next_obs: self.next_obs.index_select(0, &idx),
            terminal: self.terminal.index_select(0, &idx),
            noise: Tensor::from_slice(&noise).view([batch, act_dim]).to_device(device),
        }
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
}

fn fmt(x: f64) -> String {
    if x.is_finite() {
        format!("{x}")
    } else {
        String::new()
    }
}

fn metrics_line(step: u64, s: &UpdateStats, eval: Option<&EvalRecord>) -> String {
    let (er, es) = match eval {
        Some(e) => (fmt(e.return_mean), e.score_mean.map(fmt).unwrap_or_default()),
        None => (String::new(), String::new()),
    };
    format!(
        "{step},{},{er},{es}\n",
        [
            s.critic_loss,
            s.actor_loss,
            s.q_mean,
            s.lambda,
            s.u_mean,
            s.u_p50,
            s.u_p95,
            s.u_p99,
            s.u_raw_mean,
            s.drop_mean,
            s.drop_p05,
            s.drop_p50,
            s.drop_p95,
            s.drop_max,
            s.drop_at_min,
            s.drop_at_max
        ]
        .map(fmt)
        .join(",")
    )
}

pub fn load_checkpoint_tensors(dir: &Path) -> Result<BTreeMap<String, Tensor>> {
    let p = dir.join("model.pt");
    let v = Tensor::load_multi(&p).with_context(|| format!("{}: cannot load checkpoint tensors", p.display()))?;
    Ok(v.into_iter().collect())
}

pub fn load_checkpoint_state(dir: &Path) -> Result<CheckpointState> {
    let p = dir.join("state.json");
    let text = std::fs::read_to_string(&p).with_context(|| format!("{}: cannot read", p.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a darl checkpoint state", p.display()))
}

/// The top-level keys (`section.field`) whose values differ between two configs' YAML.
fn differing_keys(a: &str, b: &str) -> Vec<String> {
    let flat = |y: &str| -> BTreeMap<String, String> {
        let v: serde_yaml::Value = serde_yaml::from_str(y).unwrap_or(serde_yaml::Value::Null);
        let mut out = BTreeMap::new();
        if let serde_yaml::Value::Mapping(m) = v {
            for (k, v) in m {
                let k = serde_yaml::to_string(&k).unwrap_or_default().trim().to_string();
                match v {
                    serde_yaml::Value::Mapping(inner) => {
                        for (k2, v2) in inner {
                            let k2 = serde_yaml::to_string(&k2).unwrap_or_default().trim().to_string();
                            out.insert(format!("{k}.{k2}"), serde_yaml::to_string(&v2).unwrap_or_default());
                        }
                    }
                    v => {
                        out.insert(k, serde_yaml::to_string(&v).unwrap_or_default());
                    }
                }
            }
        }
        out
    };
    let (fa, fb) = (flat(a), flat(b));
    let keys: std::collections::BTreeSet<&String> = fa.keys().chain(fb.keys()).collect();
    keys.into_iter().filter(|k| fa.get(*k) != fb.get(*k)).cloned().collect()
}

/// Decides how a run starts, before any data is loaded: refuses to overwrite an existing run
/// (unless `force`), refuses to resume under a changed config (unless `force`), finds the
/// newest valid checkpoint, and checks that the run directory is writable.
pub fn prepare(cfg: &Config, run_dir: &Path, resume: bool, force: bool) -> Result<RunPlan, TrainError> {
    let not_writable =
        |e: std::io::Error| TrainError::NotWritable { run_dir: run_dir.to_path_buf(), message: e.to_string() };
    std::fs::create_dir_all(run_dir).map_err(not_writable)?;
    let probe = run_dir.join(".darl-write-probe");
    std::fs::write(&probe, b"").map_err(not_writable)?;
    let _ = std::fs::remove_file(&probe);
    let mut plan = RunPlan::default();
    let has_ckpt = !checkpoint::list(run_dir).is_empty();
    let has_metrics = run_dir.join("metrics.csv").exists();
    if !resume {
        if (has_ckpt || has_metrics) && !force {
            let detail = match checkpoint::list(run_dir).first() {
                Some((s, _)) => format!("checkpoints up to step {s}"),
                None => "a metrics.csv".into(),
            };
            return Err(TrainError::Exists { run_dir: run_dir.to_path_buf(), detail });
        }
        plan.wipe = true;
        return Ok(plan);
    }
    let saved = std::fs::read_to_string(run_dir.join("config.yaml")).ok();
    if let Some(saved) = &saved {
        let keys = differing_keys(saved, &cfg.to_yaml());
        if !keys.is_empty() {
            if !force {
                return Err(TrainError::ConfigChanged { run_dir: run_dir.to_path_buf(), keys: keys.join(", ") });
            }
            plan.warnings.push(format!("--force: resuming with a changed config ({})", keys.join(", ")));
            plan.config_changed = true;
        }
    }
    match checkpoint::newest_valid(run_dir) {
        Ok((step, dir, warnings)) => {
            plan.warnings.extend(warnings);
            plan.checkpoint = Some((step, dir));
        }
        Err(e) => {
            // A run that never started (a sweep's first call) has nothing to warn about.
            if has_ckpt || has_metrics {
                plan.warnings.push(format!("{e}; starting from step 0"));
            }
            plan.wipe = true;
        }
    }
    Ok(plan)
}

/// An exclusive lock on a run directory (`.lock`, flock(2)), held for the life of the
/// process: two processes never train the same run. The kernel drops it when the process dies.
pub struct RunLock {
    _file: std::fs::File,
}

pub fn lock_run(run_dir: &Path) -> Result<RunLock, TrainError> {
    let p = run_dir.join(".lock");
    let f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&p)
        .map_err(|e| TrainError::NotWritable { run_dir: run_dir.to_path_buf(), message: e.to_string() })?;
    use std::os::unix::io::AsRawFd;
    // SAFETY: flock on a descriptor we own.
    if unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        return Err(TrainError::Locked { run_dir: run_dir.to_path_buf() });
    }
    Ok(RunLock { _file: f })
}

/// Whether another process holds `run_dir`'s lock.
pub fn lock_held(run_dir: &Path) -> bool {
    let Ok(f) = std::fs::File::open(run_dir.join(".lock")) else { return false };
    use std::os::unix::io::AsRawFd;
    // SAFETY: flock on a descriptor we own; released at once.
    unsafe {
        if libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) != 0 {
            return true;
        }
        libc::flock(f.as_raw_fd(), libc::LOCK_UN);
    }
    false
}

/// The name of the first tensor holding NaN/Inf, if any.
fn first_non_finite(tensors: &[(String, Tensor)]) -> Option<String> {
    tensors
        .iter()
        .find(|(_, t)| t.is_floating_point() && !bool::try_from(t.isfinite().all()).unwrap_or(false))
        .map(|(k, _)| k.clone())
}

/// Trains one run and writes its directory. Returns the evaluation summary.
pub fn train(cfg: &Config, inp: TrainInputs<'_>) -> Result<EvalSummary> {
    let t0 = Instant::now();
    let spec = inp.env.spec().clone();
    inp.dataset.check_dims(spec.obs_dim, spec.act_dim)?;
    let tr = inp.dataset.transitions(cfg.train.time_limits, spec.max_episode_steps)?;
    if tr.is_empty() {
        bail!("{}: no transitions left after the time-limit rule", inp.dataset.path.display());
    }
    if cfg.train.threads > 0 {
        tch::set_num_threads(cfg.train.threads as i32);
    }
    // Same seed, same initial networks and estimator — on resume they are then overwritten
    // by the checkpoint (updates draw no torch randomness: minibatches and noise come from `rng`).
    tch::manual_seed(cfg.seed as i64);
    let device = inp.device;
    let norm = StateNorm::fit(&tr, cfg.train.normalize_states, cfg.train.state_norm_eps);
    let data = DeviceData::new(&tr, &norm, device);
    let (od, ad) = (spec.obs_dim as i64, spec.act_dim as i64);
    let max_action = spec.act_high.iter().fold(0.0f32, |m, v| m.max(v.abs())) as f64;
    let mut agent =
        agents::build(cfg, od, ad, max_action, &data.obs, &data.actions, device).map_err(anyhow::Error::msg)?;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut evals: Vec<EvalRecord> = Vec::new();
    let mut start = 0u64;
    let run_dir = &inp.run_dir;
    let cfg_yaml = cfg.to_yaml();
    let cfg_sha = checkpoint::sha256_hex(cfg_yaml.as_bytes());
    if let Some((step, dir)) = &inp.plan.checkpoint {
        let st = load_checkpoint_state(dir)?;
        if st.config_sha256 != cfg_sha && !inp.plan.config_changed {
            return Err(TrainError::ConfigChanged {
                run_dir: run_dir.clone(),
                keys: differing_keys(&st.config_yaml, &cfg_yaml).join(", "),
            }
            .into());
        }
        if st.norm != norm {
            bail!(
                "{}: the dataset's state statistics differ from the checkpoint's: not the same dataset",
                dir.display()
            );
        }
        agent.load_state(&load_checkpoint_tensors(dir)?).map_err(anyhow::Error::msg)?;
        rng = ChaCha8Rng::from_seed(st.rng_seed);
        rng.set_stream(st.rng_stream);
        rng.set_word_pos(st.rng_word_pos.parse().context("checkpoint rng_word_pos")?);
        evals = st.evals;
        start = *step;
    }
    if inp.plan.wipe {
        for f in ["checkpoints", "checkpoint"] {
            let _ = std::fs::remove_dir_all(run_dir.join(f));
        }
        let _ = std::fs::remove_file(run_dir.join("eval.json"));
    }
    std::fs::write(run_dir.join("config.yaml"), &cfg_yaml)
        .with_context(|| format!("cannot write {}", run_dir.join("config.yaml").display()))?;
    let metrics_path = run_dir.join("metrics.csv");
    checkpoint::truncate_metrics(&metrics_path, METRICS_HEADER, start)?;
    let mut metrics = std::fs::OpenOptions::new()
        .append(true)
        .open(&metrics_path)
        .with_context(|| format!("cannot open {}", metrics_path.display()))?;

    let (mean_t, std_t) = norm.tensors(device);
    let pb = if inp.progress { ProgressBar::new(cfg.train.steps) } else { ProgressBar::hidden() };
    pb.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {per_sec} ETA {eta} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb.set_prefix(format!("{} {} s{}", cfg.algo.name(), cfg.task, cfg.seed));
    pb.set_position(start);
    let ckpt = |step: u64, rng: &ChaCha8Rng, evals: &[EvalRecord], agent: &dyn Agent| -> Result<()> {
        let tensors = agent.state();
        if let Some(name) = first_non_finite(&tensors) {
            return Err(TrainError::Diverged {
                step,
                what: format!("tensor {name}"),
                value: "NaN/Inf".into(),
                run_dir: run_dir.clone(),
                last_good: checkpoint::list(run_dir).first().map(|c| c.0),
            }
            .into());
        }
        let st = CheckpointState {
            step,
            rng_seed: rng.get_seed(),
            rng_stream: rng.get_stream(),
            rng_word_pos: rng.get_word_pos().to_string(),
            norm: norm.clone(),
            config_yaml: cfg_yaml.clone(),
            config_sha256: cfg_sha.clone(),
            evals: evals.to_vec(),
            max_action,
            obs_dim: spec.obs_dim,
            act_dim: spec.act_dim,
        };
        checkpoint::save(run_dir, step, &tensors, serde_json::to_string_pretty(&st)?.as_bytes())?;
        Ok(())
    };
    if start > cfg.train.steps {
        bail!("{}: the checkpoint is at step {start}, past train.steps = {}", run_dir.display(), cfg.train.steps);
    }
    let stopped = || inp.stop.as_ref().is_some_and(|f| f.load(Ordering::SeqCst));
    let mut plain = PlainProgress::new(
        format!("darl train {} {} s{}", cfg.label.as_deref().unwrap_or(cfg.algo.name()), cfg.task, cfg.seed),
        start,
        !std::io::IsTerminal::is_terminal(&std::io::stderr()),
    );
    for step in start + 1..=cfg.train.steps {
        let batch = data.sample(&mut rng, cfg.train.batch_size, ad);
        let is_eval = step % cfg.train.eval_every == 0 || step == cfg.train.steps;
        let log = is_eval || step % cfg.train.log_every == 0;
        let stats = agent.update(&batch, step, log);
        if let Some(s) = &stats {
            let watched = if cfg.algo == crate::config::Algo::Bc {
                ("actor loss", s.actor_loss)
            } else {
                ("critic loss", s.critic_loss)
            };
            for (what, v) in [watched, ("mean Q", s.q_mean)] {
                if !v.is_finite() && !(what == "mean Q" && v.is_nan() && cfg.algo == crate::config::Algo::Bc) {
                    return Err(TrainError::Diverged {
                        step,
                        what: what.into(),
                        value: v.to_string(),
                        run_dir: run_dir.clone(),
                        last_good: checkpoint::list(run_dir).first().map(|c| c.0),
                    }
                    .into());
                }
            }
        }
        let mut eval_rec = None;
        if is_eval {
            let mut policy = ActorPolicy {
                actor: agent.actor(),
                mean: mean_t.shallow_clone(),
                std: std_t.shallow_clone(),
                obs_dim: spec.obs_dim,
                label: cfg.algo.name().into(),
            };
            let r = evaluate(inp.env, &mut policy, cfg.train.eval_episodes, cfg.seed + 100)?;
            let s = scores::summarize(&r.returns, inp.family);
            let rec = EvalRecord { step, return_mean: s.return_mean, score_mean: s.score_mean };
            pb.set_message(match rec.score_mean {
                Some(sc) => format!("eval score {sc:.1} (return {:.0})", rec.return_mean),
                None => format!("eval return {:.1}", rec.return_mean),
            });
            evals.push(rec.clone());
            eval_rec = Some(rec);
        }
        // Without a terminal (nohup, sweeps, Slurm) the bar is hidden: a plain line instead.
        if plain.due(eval_rec.is_some()) {
            eprintln!("{}", plain.line(step, cfg.train.steps, evals.last()));
        }
        if let Some(s) = &stats {
            // One write per whole line: a kill leaves at most a torn last line, cut on resume.
            metrics.write_all(metrics_line(step, s, eval_rec.as_ref()).as_bytes())?;
            metrics.flush()?;
        }
        let stop = stopped();
        if step % cfg.train.checkpoint_every == 0 || step == cfg.train.steps || stop {
            ckpt(step, &rng, &evals, agent.as_ref())?;
        }
        pb.inc(1);
        if stop && step < cfg.train.steps {
            pb.finish_and_clear();
            return Err(TrainError::Interrupted { step, run_dir: run_dir.clone() }.into());
        }
    }
    pb.finish_and_clear();
    let wall = t0.elapsed().as_secs_f64();
    let done = cfg.train.steps - start;
    let mut summary = EvalSummary::from_evals(cfg, &inp.dataset.path.display().to_string(), &evals, wall, done);
    summary.steps = cfg.train.steps;
    std::fs::write(run_dir.join("eval.json"), serde_json::to_string_pretty(&summary)?)?;
    Ok(summary)
}

/// Default run directory: `results/runs/<algo>-<task>-s<seed>/` under the project root.
pub fn default_run_dir(cfg: &Config) -> PathBuf {
    let task = cfg.task.replace('/', "_");
    PathBuf::from(env!("DARL_BUILD_ROOT")).join("results/runs").join(format!(
        "{}-{}-s{}",
        cfg.algo.name(),
        task,
        cfg.seed
    ))
}
