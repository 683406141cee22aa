//! Policy evaluation: episodes rolled out over a `VecEnv`, the policy called once per batch
//! step for all active envs; episode i is reset with seed `seed + i` whatever the batch size.
use std::collections::HashMap;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::env::{EnvError, EnvSpec, Task, VecEnv};
use crate::scores::summarize;

/// Why an evaluation cannot run or stopped.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error("{policies} policies but {seeds} seeds")]
    Seeds { policies: usize, seeds: usize },
    #[error("{envs} envs cannot be split evenly over {policies} policies (need a multiple of {policies})")]
    Split { envs: usize, policies: usize },
    #[error("policy {policy} returned {got} values, expected {expected}")]
    ActionCount { policy: String, got: usize, expected: usize },
    #[error("policy {policy}: {message}")]
    Policy { policy: String, message: String },
}

impl EvalError {
    /// A policy's own failure (a tensor that cannot be read back, …).
    pub fn policy(policy: impl Into<String>, e: impl std::fmt::Display) -> Self {
        EvalError::Policy { policy: policy.into(), message: e.to_string() }
    }
}

/// A batched policy: `obs` is `[episodes.len(), obs_dim]` (the active envs), `episodes` their
/// episode indices; returns `[episodes.len(), act_dim]` actions.
pub trait Policy {
    fn name(&self) -> String;
    fn act(&mut self, obs: &[f32], episodes: &[usize]) -> Result<Vec<f32>, EvalError>;
}

/// Uniform actions in the action box; one RNG per episode, so results do not depend on how
/// episodes are spread over envs.
pub struct RandomPolicy {
    low: Vec<f32>,
    high: Vec<f32>,
    seed: u64,
    rngs: HashMap<usize, ChaCha8Rng>,
}

impl RandomPolicy {
    pub fn new(spec: &EnvSpec, seed: u64) -> Self {
        RandomPolicy { low: spec.act_low.clone(), high: spec.act_high.clone(), seed, rngs: HashMap::new() }
    }
}

impl Policy for RandomPolicy {
    fn name(&self) -> String {
        "random".into()
    }
    fn act(&mut self, _obs: &[f32], episodes: &[usize]) -> Result<Vec<f32>, EvalError> {
        let mut out = Vec::with_capacity(episodes.len() * self.low.len());
        for &ep in episodes {
            let seed = self.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(ep as u64);
            let rng = self.rngs.entry(ep).or_insert_with(|| ChaCha8Rng::seed_from_u64(seed));
            for (lo, hi) in self.low.iter().zip(&self.high) {
                out.push(rng.random_range(*lo..=*hi));
            }
        }
        Ok(out)
    }
}

pub struct ZeroPolicy {
    pub act_dim: usize,
}

impl Policy for ZeroPolicy {
    fn name(&self) -> String {
        "zero".into()
    }
    fn act(&mut self, _obs: &[f32], episodes: &[usize]) -> Result<Vec<f32>, EvalError> {
        Ok(vec![0.0; episodes.len() * self.act_dim])
    }
}

#[derive(Debug, Clone, Default)]
pub struct EvalResult {
    pub returns: Vec<f64>,
    pub lengths: Vec<usize>,
    pub env_steps: usize,
    pub wall_s: f64,
    /// Time inside `VecEnv::step` (simulator + the Python crossing).
    pub env_s: f64,
    /// Time inside the policy.
    pub policy_s: f64,
}

/// Runs `episodes` episodes. Episodes end at `terminated || truncated`.
pub fn evaluate(
    env: &mut dyn VecEnv,
    policy: &mut dyn Policy,
    episodes: usize,
    seed: u64,
) -> Result<EvalResult, EvalError> {
    let mut r = evaluate_blocks(env, &mut [policy], episodes, &[seed])?;
    Ok(r.remove(0))
}

/// Evaluates several policies at once in one vectorised env: policy b owns the envs
/// `b·n .. (b+1)·n` (n = num_envs / policies) and runs `episodes` episodes there, episode i
/// reset with seed `seeds[b] + i`. Every block schedules its episodes exactly as [`evaluate`]
/// does on an n-env batch, so each policy's result equals its own evaluation; the envs of all
/// blocks step in one call. Timings (`wall_s`, `env_s`) are the shared totals.
pub fn evaluate_blocks(
    env: &mut dyn VecEnv,
    policies: &mut [&mut dyn Policy],
    episodes: usize,
    seeds: &[u64],
) -> Result<Vec<EvalResult>, EvalError> {
    let t0 = Instant::now();
    let spec = env.spec().clone();
    let (nb, od, ad) = (policies.len(), spec.obs_dim, spec.act_dim);
    if nb == 0 || seeds.len() != nb {
        return Err(EvalError::Seeds { policies: nb, seeds: seeds.len() });
    }
    let total = env.num_envs();
    if !total.is_multiple_of(nb) || total < nb {
        return Err(EvalError::Split { envs: total, policies: nb });
    }
    let n = total / nb;
    let mut res: Vec<EvalResult> = (0..nb)
        .map(|_| EvalResult { returns: vec![0.0; episodes], lengths: vec![0; episodes], ..Default::default() })
        .collect();
    // slot[i]: the episode env i is running (envs of block b are b·n .. (b+1)·n).
    let mut slot: Vec<Option<usize>> = vec![None; total];
    let mut obs = vec![0.0f32; total * od];
    let mut next_ep = vec![0usize; nb];
    for b in 0..nb {
        for i in b * n..b * n + n.min(episodes) {
            let o = env.reset_one(i, seeds[b] + next_ep[b] as u64)?;
            obs[i * od..(i + 1) * od].copy_from_slice(&o);
            slot[i] = Some(next_ep[b]);
            next_ep[b] += 1;
        }
    }
    let mut actions = vec![0.0f32; total * ad];
    let mut policy_s = 0.0;
    let mut env_s = 0.0;
    while slot.iter().any(|s| s.is_some()) {
        actions.iter_mut().for_each(|v| *v = 0.0);
        let mut active_all = Vec::new();
        for (b, policy) in policies.iter_mut().enumerate() {
            let active: Vec<usize> = (b * n..(b + 1) * n).filter(|&i| slot[i].is_some()).collect();
            if active.is_empty() {
                continue;
            }
            let eps: Vec<usize> = active.iter().map(|&i| slot[i].unwrap_or(0)).collect();
            let mut batch_obs = Vec::with_capacity(active.len() * od);
            for &i in &active {
                batch_obs.extend_from_slice(&obs[i * od..(i + 1) * od]);
            }
            let tp = Instant::now();
            let a = policy.act(&batch_obs, &eps)?;
            policy_s += tp.elapsed().as_secs_f64();
            if a.len() != active.len() * ad {
                return Err(EvalError::ActionCount {
                    policy: policy.name(),
                    got: a.len(),
                    expected: active.len() * ad,
                });
            }
            for (k, &i) in active.iter().enumerate() {
                actions[i * ad..(i + 1) * ad].copy_from_slice(&a[k * ad..(k + 1) * ad]);
            }
            res[b].env_steps += active.len();
            active_all.extend(active);
        }
        spec.clip_actions(&mut actions);
        let mask: Vec<bool> = slot.iter().map(|s| s.is_some()).collect();
        let te = Instant::now();
        let st = env.step(&actions, &mask)?;
        env_s += te.elapsed().as_secs_f64();
        for &i in &active_all {
            let Some(ep) = slot[i] else { continue };
            let b = i / n;
            res[b].returns[ep] += st.rewards[i];
            res[b].lengths[ep] += 1;
            obs[i * od..(i + 1) * od].copy_from_slice(&st.obs[i * od..(i + 1) * od]);
            if st.terminated[i] || st.truncated[i] {
                if next_ep[b] < episodes {
                    let o = env.reset_one(i, seeds[b] + next_ep[b] as u64)?;
                    obs[i * od..(i + 1) * od].copy_from_slice(&o);
                    slot[i] = Some(next_ep[b]);
                    next_ep[b] += 1;
                } else {
                    slot[i] = None;
                }
            }
        }
    }
    let wall_s = t0.elapsed().as_secs_f64();
    for r in &mut res {
        (r.wall_s, r.env_s, r.policy_s) = (wall_s, env_s, policy_s);
    }
    Ok(res)
}

/// Episodes rolled out one after another in env 0 (for watching and recording), with the
/// rgb frames when `record`.
pub struct Rollout {
    pub returns: Vec<f64>,
    pub lengths: Vec<usize>,
    /// `[n, h, w, 3]` bytes, row-major; empty unless recorded.
    pub frames: Vec<u8>,
    /// (n, h, w) of `frames`.
    pub frame_shape: (usize, usize, usize),
}

/// Runs `episodes` episodes in env 0 of `env`, episode i reset with `seed + i`; with
/// `record`, the env's rgb frame before each step (the env must render rgb_array).
pub fn rollout(
    env: &mut crate::env::GymVecEnv,
    policy: &mut dyn Policy,
    episodes: usize,
    seed: u64,
    record: bool,
) -> Result<Rollout, EvalError> {
    let od = env.spec().obs_dim;
    let mut out = Rollout { returns: Vec::new(), lengths: Vec::new(), frames: Vec::new(), frame_shape: (0, 0, 0) };
    for ep in 0..episodes {
        let mut obs = env.reset_one(0, seed + ep as u64)?;
        let (mut ret, mut len) = (0.0, 0usize);
        loop {
            if record {
                let (h, w, f) = env.render()?;
                out.frame_shape = (out.frame_shape.0 + 1, h, w);
                out.frames.extend_from_slice(&f);
            }
            let mut a = policy.act(&obs, &[ep])?;
            env.spec().clip_actions(&mut a);
            let s = VecEnv::step(env, &a, &[true])?;
            ret += s.rewards[0];
            len += 1;
            obs = s.obs[..od].to_vec();
            if s.terminated[0] || s.truncated[0] {
                break;
            }
        }
        out.returns.push(ret);
        out.lengths.push(len);
    }
    Ok(out)
}

/// The JSON that `darl eval` prints.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    pub task: String,
    pub env_id: String,
    pub policy: String,
    pub episodes: usize,
    pub seed: u64,
    pub returns: Vec<f64>,
    pub lengths: Vec<usize>,
    pub return_mean: f64,
    pub return_std: f64,
    pub score_mean: Option<f64>,
    pub score_std: Option<f64>,
    pub num_envs: usize,
    pub env_steps: usize,
    pub wall_s: f64,
    pub env_steps_per_s: f64,
}

/// The report as one line for a person: task, policy, episodes, return, score, speed.
impl std::fmt::Display for EvalReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let score = match (self.score_mean, self.score_std) {
            (Some(m), Some(s)) => format!("{m:.2} ± {s:.2}"),
            _ => "n/a (no D4RL reference)".into(),
        };
        write!(
            f,
            "{} ({}), policy {}, {} episodes, seed {}: return {:.1} ± {:.1}, score {score} ({} env steps/s over {} envs)",
            self.task,
            self.env_id,
            self.policy,
            self.episodes,
            self.seed,
            self.return_mean,
            self.return_std,
            self.env_steps_per_s.round(),
            self.num_envs
        )
    }
}

impl EvalReport {
    pub fn new(task: &Task, policy: &str, seed: u64, num_envs: usize, r: &EvalResult) -> Self {
        let s = summarize(&r.returns, task.family);
        EvalReport {
            task: task.name.clone(),
            env_id: task.env_id.clone(),
            policy: policy.to_string(),
            episodes: r.returns.len(),
            seed,
            returns: r.returns.clone(),
            lengths: r.lengths.clone(),
            return_mean: s.return_mean,
            return_std: s.return_std,
            score_mean: s.score_mean,
            score_std: s.score_std,
            num_envs,
            env_steps: r.env_steps,
            wall_s: r.wall_s,
            env_steps_per_s: r.env_steps as f64 / r.wall_s.max(1e-9),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Env, EnvList, FakeEnv};

    fn fake(n: usize) -> EnvList<FakeEnv> {
        EnvList::new((0..n).map(|_| FakeEnv::new(3, 2, 25)).collect())
    }

    #[test]
    fn results_do_not_depend_on_batch_size() {
        let spec = fake(1).envs[0].spec().clone();
        let r1 = evaluate(&mut fake(1), &mut RandomPolicy::new(&spec, 3), 7, 11).unwrap();
        let r4 = evaluate(&mut fake(4), &mut RandomPolicy::new(&spec, 3), 7, 11).unwrap();
        assert_eq!(r1.returns, r4.returns);
        assert_eq!(r1.lengths, r4.lengths);
        assert_eq!(r1.env_steps, r1.lengths.iter().sum::<usize>());
    }

    #[test]
    fn seeds_change_returns() {
        let spec = fake(1).envs[0].spec().clone();
        let a = evaluate(&mut fake(2), &mut RandomPolicy::new(&spec, 1), 4, 0).unwrap();
        let b = evaluate(&mut fake(2), &mut RandomPolicy::new(&spec, 2), 4, 100).unwrap();
        assert_ne!(a.returns, b.returns);
    }

    /// A packed evaluation equals each policy's own: same returns, lengths and step counts.
    #[test]
    fn blocks_equal_separate_evaluations() {
        let spec = fake(1).envs[0].spec().clone();
        for (n, episodes) in [(3, 3), (2, 5)] {
            let alone: Vec<EvalResult> = [(1u64, 10u64), (2, 20), (3, 30)]
                .iter()
                .map(|&(p, s)| evaluate(&mut fake(n), &mut RandomPolicy::new(&spec, p), episodes, s).unwrap())
                .collect();
            let (mut a, mut b, mut c) =
                (RandomPolicy::new(&spec, 1), RandomPolicy::new(&spec, 2), RandomPolicy::new(&spec, 3));
            let packed =
                evaluate_blocks(&mut fake(3 * n), &mut [&mut a, &mut b, &mut c], episodes, &[10, 20, 30]).unwrap();
            for (p, q) in packed.iter().zip(&alone) {
                assert_eq!((&p.returns, &p.lengths, p.env_steps), (&q.returns, &q.lengths, q.env_steps));
            }
            assert_ne!(packed[0].returns, packed[1].returns);
        }
        let mut z = ZeroPolicy { act_dim: 2 };
        let mut y = ZeroPolicy { act_dim: 2 };
        let e = evaluate_blocks(&mut fake(3), &mut [&mut z, &mut y], 2, &[0, 0]).unwrap_err().to_string();
        assert!(e.contains("3 envs cannot be split evenly over 2 policies"), "{e}");
    }

    #[test]
    fn zero_policy_runs_to_the_time_limit() {
        let r = evaluate(&mut fake(3), &mut ZeroPolicy { act_dim: 2 }, 5, 0).unwrap();
        assert_eq!(r.lengths, vec![25; 5]);
    }
}
