//! Dataset rows being assembled (episodes contiguous), behaviour policies, and rollouts that
//! record D4RL's columns (state before each step, log-probabilities, time-outs).
use std::path::Path;

use super::CollectError;

type Result<T, E = CollectError> = std::result::Result<T, E>;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use tch::Device;

use crate::data::{write_d4rl, Matrix};
use crate::data::{Column, Meta};
use crate::env::VecEnv;
use crate::scores::{self, Family};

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
    /// Appends every row of `other` after this set's, as D4RL lays medium-expert out (medium,
    /// then expert). The last row here, when it ends no episode (a rollout set's last episode
    /// is cut at `--size`), becomes a timeout: D4RL's `qlearning_dataset` pairs row i with
    /// observation i + 1 unless row i is a timeout, so without the flag the seam would be a
    /// transition from one set's last state into the other set's first.
    pub fn append_set(&mut self, other: &Rows) {
        if let Some(last) = self.len().checked_sub(1) {
            if !self.terminals[last] {
                self.timeouts[last] = true;
            }
        }
        self.extend_from(other, other.len());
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
    pub actor: &'a crate::agents::GaussianActor,
    pub rng: ChaCha8Rng,
    pub act_dim: usize,
    pub obs_dim: usize,
    pub scale: f32,
    pub device: Device,
}

impl Behaviour for SacBehaviour<'_> {
    fn act(&mut self, obs: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
        let eps: Vec<f32> = (0..n * self.act_dim).map(|_| self.rng.sample(StandardNormal)).collect();
        let x = crate::data::tensor2(obs, n, self.obs_dim, self.device);
        let e = crate::data::tensor2(&eps, n, self.act_dim, self.device);
        let (a, lp) = tch::no_grad(|| self.actor.sample(&x, &e));
        // CPU Float tensors convert; an empty Vec would silently record no actions.
        let a = Vec::<f32>::try_from((a * self.scale as f64).to_device(Device::Cpu).flatten(0, 1))
            .expect("SAC actions are a Float tensor [n, act_dim]");
        let lp = Vec::<f32>::try_from(lp.to_device(Device::Cpu)).expect("SAC log-probs are a Float tensor [n]");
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

/// Returns with the mean action tanh(μ) of a SAC actor.
pub fn deterministic_eval(
    env: &mut dyn VecEnv,
    actor: &crate::agents::GaussianActor,
    scale: f32,
    episodes: usize,
    seed: u64,
    device: Device,
) -> Result<Vec<f64>> {
    struct Det<'a>(&'a crate::agents::GaussianActor, f32, usize, Device);
    impl crate::eval::Policy for Det<'_> {
        fn name(&self) -> String {
            "sac-mean".into()
        }
        fn act(&mut self, obs: &[f32], episodes: &[usize]) -> Result<Vec<f32>, crate::eval::EvalError> {
            let x = crate::data::tensor2(obs, episodes.len(), self.2, self.3);
            let a = tch::no_grad(|| self.0.mean_action(&x)) * self.1 as f64;
            Vec::<f32>::try_from(a.to_device(Device::Cpu).flatten(0, 1))
                .map_err(|e| crate::eval::EvalError::policy("sac-mean", e))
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
        fn act(&mut self, obs: &[f32], episodes: &[usize]) -> Result<Vec<f32>, crate::eval::EvalError> {
            Ok(self.0.act(obs, episodes.len()).0)
        }
    }
    Ok(crate::eval::evaluate(env, &mut Wrap(beh), episodes, seed)?.returns)
}
