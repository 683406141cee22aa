//! Offline training runs: dataset → normalised tensors → agent updates (Algorithm 1's loop),
//! periodic evaluation, the run directory (`config.yaml`, `metrics.csv`, `eval.json`,
//! `checkpoint/`).
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use tch::{Device, Tensor};

use crate::agents::{self, Agent, Batch, UpdateStats};
use crate::config::{Config, DeviceChoice};
use crate::data::{Dataset, Transitions};
use crate::env::VecEnv;
use crate::eval::{evaluate, ActorPolicy};
use crate::scores::{self, Family};

pub const METRICS_HEADER: &str =
    "step,critic_loss,actor_loss,q_mean,lambda,u_mean,u_p50,u_p95,u_raw_mean,drop_mean,eval_return,eval_score";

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
            algo: cfg.algo.name().to_string(),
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
struct DeviceData {
    obs: Tensor,
    actions: Tensor,
    reward: Tensor,
    next_obs: Tensor,
    terminal: Tensor,
    n: usize,
}

impl DeviceData {
    fn new(t: &Transitions, norm: &StateNorm, device: Device) -> Self {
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
    fn sample(&self, rng: &mut ChaCha8Rng, batch: i64, act_dim: i64) -> Batch {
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
        "{step},{},{},{},{},{},{},{},{},{},{er},{es}\n",
        fmt(s.critic_loss),
        fmt(s.actor_loss),
        fmt(s.q_mean),
        fmt(s.lambda),
        fmt(s.u_mean),
        fmt(s.u_p50),
        fmt(s.u_p95),
        fmt(s.u_raw_mean),
        fmt(s.drop_mean)
    )
}

/// Writes `checkpoint/` atomically: a temp dir beside it, then a rename over the old one.
pub fn save_checkpoint(run_dir: &Path, agent: &dyn Agent, st: &CheckpointState) -> Result<()> {
    let tmp = run_dir.join("checkpoint.tmp");
    let fin = run_dir.join("checkpoint");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp)?;
    }
    std::fs::create_dir_all(&tmp)?;
    let tensors = agent.state();
    Tensor::save_multi(&tensors.iter().map(|(k, t)| (k.as_str(), t)).collect::<Vec<_>>(), tmp.join("model.pt"))
        .context("saving model.pt")?;
    std::fs::write(tmp.join("state.json"), serde_json::to_string_pretty(st)?)?;
    let old = run_dir.join("checkpoint.old");
    if fin.exists() {
        if old.exists() {
            std::fs::remove_dir_all(&old)?;
        }
        std::fs::rename(&fin, &old)?;
    }
    std::fs::rename(&tmp, &fin)?;
    if old.exists() {
        std::fs::remove_dir_all(&old)?;
    }
    Ok(())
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
    tch::manual_seed(cfg.seed as i64);
    let device = inp.device;
    let norm = StateNorm::fit(&tr, cfg.train.normalize_states, cfg.train.state_norm_eps);
    let data = DeviceData::new(&tr, &norm, device);
    let (od, ad) = (spec.obs_dim as i64, spec.act_dim as i64);
    let max_action = spec.act_high.iter().fold(0.0f32, |m, v| m.max(v.abs())) as f64;
    let mut agent =
        agents::build(cfg, od, ad, max_action, &data.obs, &data.actions, device).map_err(anyhow::Error::msg)?;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);

    std::fs::create_dir_all(&inp.run_dir)
        .with_context(|| format!("cannot create run directory {}", inp.run_dir.display()))?;
    std::fs::write(inp.run_dir.join("config.yaml"), cfg.to_yaml())
        .with_context(|| format!("cannot write {}", inp.run_dir.join("config.yaml").display()))?;
    let mut metrics = std::fs::File::create(inp.run_dir.join("metrics.csv"))?;
    writeln!(metrics, "{METRICS_HEADER}")?;

    let (mean_t, std_t) = norm.tensors(device);
    let mut evals: Vec<EvalRecord> = Vec::new();
    let pb = if inp.progress { ProgressBar::new(cfg.train.steps) } else { ProgressBar::hidden() };
    pb.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {per_sec} ETA {eta} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb.set_prefix(format!("{} {} s{}", cfg.algo.name(), cfg.task, cfg.seed));
    let ckpt_state = |step: u64, rng: &ChaCha8Rng, evals: &[EvalRecord]| CheckpointState {
        step,
        rng_seed: rng.get_seed(),
        rng_stream: rng.get_stream(),
        rng_word_pos: rng.get_word_pos().to_string(),
        norm: norm.clone(),
        config_yaml: cfg.to_yaml(),
        evals: evals.to_vec(),
        max_action,
        obs_dim: spec.obs_dim,
        act_dim: spec.act_dim,
    };
    for step in 1..=cfg.train.steps {
        let batch = data.sample(&mut rng, cfg.train.batch_size, ad);
        let is_eval = step % cfg.train.eval_every == 0 || step == cfg.train.steps;
        let log = is_eval || step % cfg.train.log_every == 0;
        let stats = agent.update(&batch, step, log);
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
        if let Some(s) = &stats {
            let watched = if cfg.algo == crate::config::Algo::Bc {
                ("actor loss", s.actor_loss)
            } else {
                ("critic loss", s.critic_loss)
            };
            if !watched.1.is_finite() || s.q_mean.is_infinite() {
                bail!(
                    "training diverged at step {step}: {} is {}; the last checkpoint in {} is intact",
                    watched.0,
                    watched.1,
                    inp.run_dir.display()
                );
            }
            metrics.write_all(metrics_line(step, s, eval_rec.as_ref()).as_bytes())?;
            metrics.flush()?;
        }
        if step % cfg.train.checkpoint_every == 0 || step == cfg.train.steps {
            save_checkpoint(&inp.run_dir, agent.as_ref(), &ckpt_state(step, &rng, &evals))?;
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    let wall = t0.elapsed().as_secs_f64();
    let summary = EvalSummary::from_evals(cfg, &inp.dataset.path.display().to_string(), &evals, wall, cfg.train.steps);
    std::fs::write(inp.run_dir.join("eval.json"), serde_json::to_string_pretty(&summary)?)?;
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
