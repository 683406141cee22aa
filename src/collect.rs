//! Dataset generation with D4RL's recipe: online SAC in Rust drives the env bridge, its
//! policies at "medium" and "expert" level are rolled out with sampled actions, and its replay
//! buffer up to the medium policy is the "medium-replay" set. Files use the D4RL layout.
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use tch::{Device, Tensor};

use crate::agents::sac::{Sac, SacBatch, SacConfig};
use crate::data::hdf5::{Column, Meta};
use crate::data::{write_d4rl, Matrix};
use crate::env::{make_vec, Task, VecEnv};
use crate::scores::{self, Family};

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

/// Rows of a dataset being assembled, episodes contiguous.
#[derive(Default, Clone)]
pub struct Rows {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub nq: usize,
    pub nv: usize,
    pub obs: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub terminals: Vec<bool>,
    pub timeouts: Vec<bool>,
    pub qpos: Vec<f32>,
    pub qvel: Vec<f32>,
    pub log_probs: Vec<f32>,
}

impl Rows {
    pub fn new(obs_dim: usize, act_dim: usize) -> Self {
        Rows { obs_dim, act_dim, ..Default::default() }
    }
    pub fn len(&self) -> usize {
        self.rewards.len()
    }
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }
    #[allow(clippy::too_many_arguments)]
    pub fn push(
        &mut self,
        o: &[f32],
        a: &[f32],
        r: f64,
        o2: &[f32],
        term: bool,
        timeout: bool,
        qp: &[f64],
        qv: &[f64],
        logp: f32,
    ) {
        self.obs.extend_from_slice(o);
        self.actions.extend_from_slice(a);
        self.rewards.push(r as f32);
        self.next_obs.extend_from_slice(o2);
        self.terminals.push(term);
        self.timeouts.push(timeout);
        self.nq = qp.len();
        self.nv = qv.len();
        self.qpos.extend(qp.iter().map(|&x| x as f32));
        self.qvel.extend(qv.iter().map(|&x| x as f32));
        self.log_probs.push(logp);
    }
    /// Appends the first `n` rows of `other`.
    pub fn extend_from(&mut self, other: &Rows, n: usize) {
        let n = n.min(other.len());
        self.nq = other.nq;
        self.nv = other.nv;
        self.obs.extend_from_slice(&other.obs[..n * other.obs_dim]);
        self.next_obs.extend_from_slice(&other.next_obs[..n * other.obs_dim]);
        self.actions.extend_from_slice(&other.actions[..n * other.act_dim]);
        self.rewards.extend_from_slice(&other.rewards[..n]);
        self.terminals.extend_from_slice(&other.terminals[..n]);
        self.timeouts.extend_from_slice(&other.timeouts[..n]);
        self.qpos.extend_from_slice(&other.qpos[..n * other.nq]);
        self.qvel.extend_from_slice(&other.qvel[..n * other.nv]);
        self.log_probs.extend_from_slice(&other.log_probs[..n]);
    }

    /// Episode returns (split at terminals/timeouts; a trailing partial episode is left out
    /// unless it is the only one).
    pub fn episode_returns(&self) -> Vec<f64> {
        let mut out = Vec::new();
        let mut acc = 0.0;
        for i in 0..self.len() {
            acc += self.rewards[i] as f64;
            if self.terminals[i] || self.timeouts[i] {
                out.push(acc);
                acc = 0.0;
            }
        }
        if out.is_empty() && !self.is_empty() {
            out.push(acc);
        }
        out
    }

    pub fn write(&self, path: &Path, meta: &[(&str, Meta)], family: Option<Family>) -> Result<()> {
        let n = self.len();
        let m = |data: &Vec<f32>, dim: usize| Matrix { rows: n, dim, data: data.clone() };
        let (obs, next, act) =
            (m(&self.obs, self.obs_dim), m(&self.next_obs, self.obs_dim), m(&self.actions, self.act_dim));
        let (qp, qv) = (m(&self.qpos, self.nq), m(&self.qvel, self.nv));
        let rets = self.episode_returns();
        let s = scores::summarize(&rets, family);
        let mut cols = vec![
            ("observations", Column::F32(&obs)),
            ("next_observations", Column::F32(&next)),
            ("actions", Column::F32(&act)),
            ("rewards", Column::F32Vec(&self.rewards)),
            ("terminals", Column::Flags(&self.terminals)),
            ("timeouts", Column::Flags(&self.timeouts)),
            ("infos/action_log_probs", Column::F32Vec(&self.log_probs)),
        ];
        if self.nq > 0 {
            cols.push(("infos/qpos", Column::F32(&qp)));
            cols.push(("infos/qvel", Column::F32(&qv)));
        }
        let mut meta: Vec<(&str, Meta)> = meta.to_vec();
        meta.push(("return_mean", Meta::F64(s.return_mean)));
        meta.push(("return_std", Meta::F64(s.return_std)));
        meta.push(("episodes", Meta::I64(rets.len() as i64)));
        if let Some(sc) = s.score_mean {
            meta.push(("score_mean", Meta::F64(sc)));
        }
        write_d4rl(path, &cols, &meta)?;
        Ok(())
    }
}

/// A behaviour policy for rollouts: actions and their log-probabilities for a batch.
pub trait Behaviour {
    fn act(&mut self, obs: &[f32], n: usize) -> (Vec<f32>, Vec<f32>);
}

/// Uniform actions in the box; log-density −Σ log(high − low).
pub struct Uniform {
    pub low: Vec<f32>,
    pub high: Vec<f32>,
    pub rng: ChaCha8Rng,
}

impl Behaviour for Uniform {
    fn act(&mut self, _obs: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
        let logp = -self.low.iter().zip(&self.high).map(|(l, h)| ((h - l) as f64).ln()).sum::<f64>() as f32;
        let mut a = Vec::with_capacity(n * self.low.len());
        for _ in 0..n {
            for (l, h) in self.low.iter().zip(&self.high) {
                a.push(self.rng.random_range(*l..=*h));
            }
        }
        (a, vec![logp; n])
    }
}

/// A SAC actor with sampled (not mean) actions, scaled to the action box.
pub struct SacBehaviour<'a> {
    pub actor: &'a crate::agents::sac::GaussianActor,
    pub rng: ChaCha8Rng,
    pub act_dim: usize,
    pub obs_dim: usize,
    pub scale: f32,
    pub device: Device,
}

impl Behaviour for SacBehaviour<'_> {
    fn act(&mut self, obs: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
        let eps: Vec<f32> = (0..n * self.act_dim).map(|_| self.rng.sample(StandardNormal)).collect();
        let x = crate::nets::tensor2(obs, n, self.obs_dim, self.device);
        let e = crate::nets::tensor2(&eps, n, self.act_dim, self.device);
        let (a, lp) = tch::no_grad(|| self.actor.sample(&x, &e));
        let a = Vec::<f32>::try_from((a * self.scale as f64).to_device(Device::Cpu).flatten(0, 1)).unwrap_or_default();
        let lp = Vec::<f32>::try_from(lp.to_device(Device::Cpu)).unwrap_or_default();
        (a, lp)
    }
}

/// Rolls `policy` out on all envs until `size` transitions are recorded; each env's episode is
/// kept contiguous. Episode k is reset with seed `seed + k`.
pub fn rollouts(env: &mut dyn VecEnv, policy: &mut dyn Behaviour, size: usize, seed: u64) -> Result<Rows> {
    let spec = env.spec().clone();
    let (n, od, ad) = (env.num_envs(), spec.obs_dim, spec.act_dim);
    let mut out = Rows::new(od, ad);
    let mut eps: Vec<Rows> = (0..n).map(|_| Rows::new(od, ad)).collect();
    let mut obs = vec![0.0f32; n * od];
    let mut next_seed = seed;
    for i in 0..n {
        obs[i * od..(i + 1) * od].copy_from_slice(&env.reset_one(i, next_seed)?);
        next_seed += 1;
    }
    let active = vec![true; n];
    while out.len() < size {
        let st = env.states()?;
        let (mut a, lp) = policy.act(&obs, n);
        spec.clip_actions(&mut a);
        let s = env.step(&a, &active)?;
        for i in 0..n {
            let (qp, qv) = match &st {
                Some(st) => (&st.qpos[i * st.nq..(i + 1) * st.nq], &st.qvel[i * st.nv..(i + 1) * st.nv]),
                None => (&[][..], &[][..]),
            };
            let o2 = &s.obs[i * od..(i + 1) * od];
            eps[i].push(
                &obs[i * od..(i + 1) * od],
                &a[i * ad..(i + 1) * ad],
                s.rewards[i],
                o2,
                s.terminated[i],
                s.truncated[i] && !s.terminated[i],
                qp,
                qv,
                lp[i],
            );
            obs[i * od..(i + 1) * od].copy_from_slice(o2);
            if s.terminated[i] || s.truncated[i] {
                let take = eps[i].len().min(size - out.len());
                out.extend_from(&eps[i], take);
                eps[i] = Rows::new(od, ad);
                obs[i * od..(i + 1) * od].copy_from_slice(&env.reset_one(i, next_seed)?);
                next_seed += 1;
                if out.len() >= size {
                    break;
                }
            }
        }
    }
    Ok(out)
}

/// One evaluation point of the SAC run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalPoint {
    pub step: u64,
    pub buffer_len: usize,
    /// With sampled actions (how the data are collected).
    pub return_mean: f64,
    pub score_mean: Option<f64>,
    /// With the mean action tanh(μ) (how SAC is usually reported).
    #[serde(default)]
    pub det_return_mean: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct SacRunState {
    step: u64,
    episodes: u64,
    grad_steps: u64,
    rng_seed: [u8; 32],
    rng_word_pos: String,
    evals: Vec<EvalPoint>,
    sac: SacConfig,
}

/// A resumable SAC run in `data/policies/<env>-sac-s<seed>/`.
pub struct SacRun {
    pub dir: PathBuf,
    pub sac: Sac,
    pub buffer: Rows,
    pub evals: Vec<EvalPoint>,
    step: u64,
    episodes: u64,
    grad_steps: u64,
    rng: ChaCha8Rng,
    obs_dim: usize,
    act_dim: usize,
    scale: f32,
    device: Device,
}

fn rows_tensors(r: &Rows) -> Vec<(String, Tensor)> {
    let f = |v: &Vec<f32>| Tensor::from_slice(v);
    let b = |v: &Vec<bool>| Tensor::from_slice(&v.iter().map(|&x| x as u8).collect::<Vec<u8>>());
    vec![
        ("buf.obs".into(), f(&r.obs)),
        ("buf.next_obs".into(), f(&r.next_obs)),
        ("buf.actions".into(), f(&r.actions)),
        ("buf.rewards".into(), f(&r.rewards)),
        ("buf.terminals".into(), b(&r.terminals)),
        ("buf.timeouts".into(), b(&r.timeouts)),
        ("buf.qpos".into(), f(&r.qpos)),
        ("buf.qvel".into(), f(&r.qvel)),
        ("buf.log_probs".into(), f(&r.log_probs)),
        ("buf.dims".into(), Tensor::from_slice(&[r.obs_dim as i64, r.act_dim as i64, r.nq as i64, r.nv as i64])),
    ]
}

fn rows_from(t: &std::collections::BTreeMap<String, Tensor>) -> Result<Rows> {
    let g = |k: &str| t.get(k).with_context(|| format!("SAC checkpoint lacks {k}"));
    let f = |k: &str| -> Result<Vec<f32>> { Ok(Vec::<f32>::try_from(g(k)?)?) };
    let b = |k: &str| -> Result<Vec<bool>> { Ok(Vec::<u8>::try_from(g(k)?)?.into_iter().map(|x| x != 0).collect()) };
    let dims = Vec::<i64>::try_from(g("buf.dims")?)?;
    Ok(Rows {
        obs_dim: dims[0] as usize,
        act_dim: dims[1] as usize,
        nq: dims[2] as usize,
        nv: dims[3] as usize,
        obs: f("buf.obs")?,
        next_obs: f("buf.next_obs")?,
        actions: f("buf.actions")?,
        rewards: f("buf.rewards")?,
        terminals: b("buf.terminals")?,
        timeouts: b("buf.timeouts")?,
        qpos: f("buf.qpos")?,
        qvel: f("buf.qvel")?,
        log_probs: f("buf.log_probs")?,
    })
}

impl SacRun {
    pub fn open(
        dir: PathBuf,
        obs_dim: usize,
        act_dim: usize,
        scale: f32,
        cfg: &SacConfig,
        seed: u64,
        device: Device,
    ) -> Result<Self> {
        tch::manual_seed(seed as i64);
        let mut sac = Sac::new(obs_dim as i64, act_dim as i64, cfg, device);
        let ck = dir.join("checkpoint");
        if ck.join("state.json").exists() {
            let st: SacRunState = serde_json::from_str(&std::fs::read_to_string(ck.join("state.json"))?)
                .with_context(|| format!("{}: not a SAC run state", ck.display()))?;
            let t: std::collections::BTreeMap<String, Tensor> =
                Tensor::load_multi(ck.join("model.pt"))?.into_iter().collect();
            sac.load_state(&t).map_err(anyhow::Error::msg)?;
            let mut buffer = rows_from(&t)?;
            // The episode in flight when the run stopped is cut: mark the boundary explicitly.
            if let (Some(te), Some(to)) = (buffer.terminals.last().copied(), buffer.timeouts.last_mut()) {
                if !te {
                    *to = true;
                }
            }
            let mut rng = ChaCha8Rng::from_seed(st.rng_seed);
            rng.set_word_pos(st.rng_word_pos.parse().unwrap_or(0));
            eprintln!("darl collect: resuming SAC run {} at env step {}", dir.display(), st.step);
            return Ok(SacRun {
                dir,
                sac,
                buffer,
                evals: st.evals,
                step: st.step,
                episodes: st.episodes,
                grad_steps: st.grad_steps,
                rng,
                obs_dim,
                act_dim,
                scale,
                device,
            });
        }
        Ok(SacRun {
            dir,
            sac,
            buffer: Rows::new(obs_dim, act_dim),
            evals: Vec::new(),
            step: 0,
            episodes: 0,
            grad_steps: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            obs_dim,
            act_dim,
            scale,
            device,
        })
    }

    pub fn step(&self) -> u64 {
        self.step
    }

    fn save(&self) -> Result<()> {
        let tmp = self.dir.join("checkpoint.tmp");
        let fin = self.dir.join("checkpoint");
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp)?;
        }
        std::fs::create_dir_all(&tmp)?;
        let mut tensors = self.sac.state();
        tensors.extend(rows_tensors(&self.buffer));
        Tensor::save_multi(&tensors.iter().map(|(k, t)| (k.as_str(), t)).collect::<Vec<_>>(), tmp.join("model.pt"))?;
        let st = SacRunState {
            step: self.step,
            episodes: self.episodes,
            grad_steps: self.grad_steps,
            rng_seed: self.rng.get_seed(),
            rng_word_pos: self.rng.get_word_pos().to_string(),
            evals: self.evals.clone(),
            sac: self.sac.cfg.clone(),
        };
        std::fs::write(tmp.join("state.json"), serde_json::to_string_pretty(&st)?)?;
        if fin.exists() {
            std::fs::remove_dir_all(&fin)?;
        }
        std::fs::rename(&tmp, &fin)?;
        Ok(())
    }

    fn snapshot_path(&self, step: u64) -> PathBuf {
        self.dir.join("snapshots").join(format!("actor-{step:08}.pt"))
    }

    /// Loads an evaluated snapshot's actor.
    pub fn snapshot_actor(&self, step: u64, cfg: &SacConfig) -> Result<crate::agents::sac::GaussianActor> {
        let a = crate::agents::sac::GaussianActor::new(self.obs_dim as i64, self.act_dim as i64, cfg, self.device);
        let t: std::collections::BTreeMap<String, Tensor> =
            Tensor::load_multi(self.snapshot_path(step))?.into_iter().collect();
        crate::nets::load_named(&a.vs, "actor", &t).map_err(anyhow::Error::msg)?;
        Ok(a)
    }

    /// Trains until `stop(evals)` says so or `budget` env steps are done.
    pub fn run(&mut self, o: &CollectOptions, budget: u64, stop: &dyn Fn(&[EvalPoint]) -> bool) -> Result<()> {
        if stop(&self.evals) || self.step >= budget {
            return Ok(());
        }
        std::fs::create_dir_all(self.dir.join("snapshots"))?;
        let mut env = make_vec(&o.task, 1)?;
        let mut eval_env = make_vec(&o.task, o.eval_episodes.clamp(1, 10))?;
        let spec = env.spec().clone();
        let (od, ad) = (self.obs_dim, self.act_dim);
        let mut obs = env.reset_one(0, o.seed.wrapping_mul(1_000_003) + self.episodes)?;
        let pb = if o.progress { ProgressBar::new(budget) } else { ProgressBar::hidden() };
        pb.set_style(
            ProgressStyle::with_template("SAC {prefix} [{bar:25}] {pos}/{len} env steps, ETA {eta} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        pb.set_prefix(o.task.env_id.clone());
        pb.set_position(self.step);
        let t0 = Instant::now();
        let (step0, grad0) = (self.step, self.grad_steps);
        let mut uniform = Uniform {
            low: spec.act_low.clone(),
            high: spec.act_high.clone(),
            rng: ChaCha8Rng::seed_from_u64(o.seed ^ 0xA11),
        };
        let cfg = self.sac.cfg.clone();
        let mut last_msg = String::new();
        while self.step < budget {
            let st = env.states()?;
            let (mut a, lp) = if (self.step as usize) < cfg.warmup_steps {
                uniform.act(&obs, 1)
            } else {
                let mut beh = SacBehaviour {
                    actor: &self.sac.actor,
                    rng: self.rng.clone(),
                    act_dim: ad,
                    obs_dim: od,
                    scale: self.scale,
                    device: self.device,
                };
                let r = beh.act(&obs, 1);
                self.rng = beh.rng;
                r
            };
            spec.clip_actions(&mut a);
            let s = env.step(&a, &[true])?;
            let (qp, qv) = match &st {
                Some(st) => (st.qpos.clone(), st.qvel.clone()),
                None => (vec![], vec![]),
            };
            self.buffer.push(
                &obs,
                &a,
                s.rewards[0],
                &s.obs,
                s.terminated[0],
                s.truncated[0] && !s.terminated[0],
                &qp,
                &qv,
                lp[0],
            );
            obs = s.obs.clone();
            self.step += 1;
            if s.terminated[0] || s.truncated[0] {
                self.episodes += 1;
                obs = env.reset_one(0, o.seed.wrapping_mul(1_000_003) + self.episodes)?;
            }
            if self.step as usize >= cfg.warmup_steps {
                let b = self.sample_batch(cfg.batch_size);
                if let Some(st) =
                    self.sac.update(&b, std::env::var_os("DARL_SAC_DEBUG").is_some() && self.step % 500 == 0)
                {
                    eprintln!("SAC debug step {}: {st:?}", self.step);
                }
                self.grad_steps += 1;
            }
            if self.step % o.eval_every == 0 || self.step == budget {
                let mut beh = SacBehaviour {
                    actor: &self.sac.actor,
                    rng: ChaCha8Rng::seed_from_u64(o.seed + self.step),
                    act_dim: ad,
                    obs_dim: od,
                    scale: self.scale,
                    device: self.device,
                };
                let r = sampled_eval(eval_env.as_mut(), &mut beh, o.eval_episodes, o.seed + 100 + self.step)?;
                let s = scores::summarize(&r, o.task.family);
                let det = deterministic_eval(
                    eval_env.as_mut(),
                    &self.sac.actor,
                    self.scale,
                    o.eval_episodes,
                    o.seed + 100 + self.step,
                    self.device,
                )?;
                let det_mean = scores::mean_std(&det).0;
                self.evals.push(EvalPoint {
                    step: self.step,
                    buffer_len: self.buffer.len(),
                    return_mean: s.return_mean,
                    score_mean: s.score_mean,
                    det_return_mean: det_mean,
                });
                Tensor::save_multi(
                    &crate::nets::named(&self.sac.actor.vs, "actor")
                        .iter()
                        .map(|(k, t)| (k.as_str(), t))
                        .collect::<Vec<_>>(),
                    self.snapshot_path(self.step),
                )?;
                let dt = t0.elapsed().as_secs_f64().max(1e-9);
                last_msg = format!(
                    "{:.0} env/s {:.0} grad/s | eval return {:.0}{} (mean action: {:.0})",
                    (self.step - step0) as f64 / dt,
                    (self.grad_steps - grad0) as f64 / dt,
                    s.return_mean,
                    s.score_mean.map(|x| format!(" score {x:.1}")).unwrap_or_default(),
                    det_mean
                );
                pb.set_message(last_msg.clone());
                if !o.progress {
                    eprintln!("SAC {} step {}: {last_msg}", o.task.env_id, self.step);
                }
                if stop(&self.evals) {
                    break;
                }
            }
            if self.step % o.checkpoint_every == 0 {
                self.save()?;
            }
            pb.set_position(self.step);
        }
        self.save()?;
        let mut curve = String::from("env_step,grad_steps_at_eval,eval_return,eval_score\n");
        for e in &self.evals {
            let warm = self.sac.cfg.warmup_steps as u64;
            curve.push_str(&format!(
                "{},{},{},{}\n",
                e.step,
                e.step.saturating_sub(warm),
                e.return_mean,
                e.score_mean.map(|s| s.to_string()).unwrap_or_default()
            ));
        }
        std::fs::write(self.dir.join("curve.csv"), curve)?;
        pb.finish_and_clear();
        eprintln!("SAC {}: stopped at env step {} ({last_msg})", o.task.env_id, self.step);
        Ok(())
    }

    fn sample_batch(&mut self, batch: i64) -> SacBatch {
        let (od, ad, n) = (self.obs_dim, self.act_dim, self.buffer.len());
        let b = batch as usize;
        let mut obs = Vec::with_capacity(b * od);
        let mut next = Vec::with_capacity(b * od);
        let mut act = Vec::with_capacity(b * ad);
        let mut rew = Vec::with_capacity(b);
        let mut term = Vec::with_capacity(b);
        for _ in 0..b {
            let i = self.rng.random_range(0..n);
            obs.extend_from_slice(&self.buffer.obs[i * od..(i + 1) * od]);
            next.extend_from_slice(&self.buffer.next_obs[i * od..(i + 1) * od]);
            // SAC acts in [−1, 1]; the buffer holds env actions.
            act.extend(self.buffer.actions[i * ad..(i + 1) * ad].iter().map(|a| a / self.scale));
            rew.push(self.buffer.rewards[i]);
            term.push(if self.buffer.terminals[i] { 1.0f32 } else { 0.0 });
        }
        let eps: Vec<f32> = (0..2 * b * ad).map(|_| self.rng.sample(StandardNormal)).collect();
        let d = self.device;
        SacBatch {
            obs: crate::nets::tensor2(&obs, b, od, d),
            actions: crate::nets::tensor2(&act, b, ad, d),
            reward: Tensor::from_slice(&rew).to_device(d),
            next_obs: crate::nets::tensor2(&next, b, od, d),
            terminal: Tensor::from_slice(&term).to_device(d),
            eps_next: crate::nets::tensor2(&eps[..b * ad], b, ad, d),
            eps: crate::nets::tensor2(&eps[b * ad..], b, ad, d),
        }
    }
}

/// Returns with the mean action tanh(μ) of a SAC actor.
pub fn deterministic_eval(
    env: &mut dyn VecEnv,
    actor: &crate::agents::sac::GaussianActor,
    scale: f32,
    episodes: usize,
    seed: u64,
    device: Device,
) -> Result<Vec<f64>> {
    struct Det<'a>(&'a crate::agents::sac::GaussianActor, f32, usize, Device);
    impl crate::eval::Policy for Det<'_> {
        fn name(&self) -> String {
            "sac-mean".into()
        }
        fn act(&mut self, obs: &[f32], episodes: &[usize]) -> Result<Vec<f32>> {
            let x = crate::nets::tensor2(obs, episodes.len(), self.2, self.3);
            let a = tch::no_grad(|| self.0.mean_action(&x)) * self.1 as f64;
            Ok(Vec::<f32>::try_from(a.to_device(Device::Cpu).flatten(0, 1))?)
        }
    }
    let od = env.spec().obs_dim;
    Ok(crate::eval::evaluate(env, &mut Det(actor, scale, od, device), episodes, seed)?.returns)
}

/// Returns of `episodes` episodes of a behaviour policy (sampled actions).
pub fn sampled_eval(env: &mut dyn VecEnv, beh: &mut dyn Behaviour, episodes: usize, seed: u64) -> Result<Vec<f64>> {
    struct Wrap<'a>(&'a mut dyn Behaviour);
    impl crate::eval::Policy for Wrap<'_> {
        fn name(&self) -> String {
            "sac-sampled".into()
        }
        fn act(&mut self, obs: &[f32], episodes: &[usize]) -> Result<Vec<f32>> {
            Ok(self.0.act(obs, episodes.len()).0)
        }
    }
    Ok(crate::eval::evaluate(env, &mut Wrap(beh), episodes, seed)?.returns)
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
    ]
}

/// Saves a behaviour policy to `data/policies/<env>-<level>/`.
fn save_policy(o: &CollectOptions, run: &SacRun, level: Level, point: &EvalPoint) -> Result<PathBuf> {
    let dir = o.data_dir.join("policies").join(format!("{}-{}", task_slug(&o.task), level.name()));
    std::fs::create_dir_all(&dir)?;
    std::fs::copy(run.snapshot_path(point.step), dir.join("actor.pt"))?;
    std::fs::write(
        dir.join("info.json"),
        serde_json::to_string_pretty(&serde_json::json!({
            "env_id": o.task.env_id, "level": level.name(), "seed": o.seed, "step": point.step,
            "eval_return": point.return_mean, "eval_score": point.score_mean, "sac": run.sac.cfg,
        }))?,
    )?;
    Ok(dir)
}

/// Generates (or reuses) the dataset of one level. Returns its path.
pub fn collect(o: &CollectOptions) -> Result<PathBuf> {
    let out = o.out.clone().unwrap_or_else(|| default_out(o, o.level));
    if out.exists() && !o.force {
        eprintln!("darl collect: {} exists; reusing it (--force regenerates)", out.display());
        return Ok(out);
    }
    if o.task.adroit.is_some() {
        bail!("darl collect makes locomotion-style datasets; Adroit's human/cloned data cannot be regenerated by SAC");
    }
    let device = Device::Cpu;
    if let Some(n) = std::env::var("DARL_THREADS").ok().and_then(|v| v.parse::<i32>().ok()) {
        tch::set_num_threads(n);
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
                best.context("the SAC run has no evaluation yet")?
            } else {
                run.run(o, o.steps, &|ev| medium_point(ev, family, false).is_some())?;
                match medium_point(&run.evals, family, run.step() >= o.steps) {
                    Some(i) => i,
                    None => bail!(
                        "SAC did not reach the medium level within {} env steps (best eval {:.1}); raise --steps",
                        o.steps,
                        run.evals.iter().map(|e| e.return_mean).fold(f64::NEG_INFINITY, f64::max)
                    ),
                }
            };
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
                let mut meta: Vec<(&str, Meta)> = meta.drain(..).collect();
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
    fn medium_point_uses_d4rl_targets_or_a_third_of_the_best() {
        let ev = |r: f64, s: Option<f64>| EvalPoint {
            step: 0,
            buffer_len: 0,
            return_mean: r,
            score_mean: s,
            det_return_mean: r,
        };
        let evals = vec![ev(100.0, Some(3.0)), ev(1500.0, Some(46.0)), ev(900.0, Some(28.0))];
        assert_eq!(medium_point(&evals, Some(Family::Hopper), false), Some(1));
        assert_eq!(medium_point(&evals, Some(Family::Walker2d), true), None);
        let raw = vec![ev(0.0, None), ev(20.0, None), ev(40.0, None), ev(90.0, None)];
        assert_eq!(medium_point(&raw, None, false), None, "raw tasks need the finished run");
        assert_eq!(medium_point(&raw, None, true), Some(2), "first ≥ 0 + 90/3");
    }
}
