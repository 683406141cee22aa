//! Minibatches: the dataset's state statistics, the dataset as device tensors with normalised
//! states, uniform sampling from a seeded stream, and the member-major batch of packed runs.
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

use super::Transitions;

/// A float tensor from a slice, shaped `[rows, cols]`, on `device`.
pub fn tensor2(data: &[f32], rows: usize, cols: usize, device: Device) -> Tensor {
    Tensor::from_slice(data).reshape([rows as i64, cols as i64]).to_kind(Kind::Float).to_device(device)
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

/// The dataset as device tensors with normalised states.
pub struct DeviceData {
    pub obs: Tensor,
    pub actions: Tensor,
    reward: Tensor,
    pub next_obs: Tensor,
    terminal: Tensor,
    n: usize,
}

impl DeviceData {
    pub fn new(t: &Transitions, norm: &StateNorm, device: Device) -> Self {
        let (mean, std) = norm.tensors(device);
        let obs = (tensor2(&t.obs.data, t.len(), t.obs.dim, device) - &mean) / &std;
        let next_obs = (tensor2(&t.next_obs.data, t.len(), t.obs.dim, device) - &mean) / &std;
        DeviceData {
            obs,
            next_obs,
            actions: tensor2(&t.actions.data, t.len(), t.actions.dim, device),
            reward: Tensor::from_slice(&t.rewards).to_device(device),
            terminal: Tensor::from_slice(&t.terminals).to_device(device),
            n: t.len(),
        }
    }

    /// Rewards multiplied by `k` (IQL's reward normalisation).
    pub fn scale_rewards(mut self, k: f64) -> Self {
        if k != 1.0 {
            self.reward = &self.reward * k;
        }
        self
    }

    /// A minibatch drawn uniformly with replacement from `rng` (indices and noise both come from
    /// it, so a run is a function of the seed alone), with `noise_width` standard normals per
    /// row (the action dimension for target smoothing; see `Config::noise_width`).
    pub fn sample(&self, rng: &mut ChaCha8Rng, batch: i64, noise_width: i64) -> Batch {
        let device = self.obs.device();
        let idx: Vec<i64> = (0..batch).map(|_| rng.random_range(0..self.n as i64)).collect();
        let noise: Vec<f32> = (0..batch * noise_width).map(|_| rng.sample(StandardNormal)).collect();
        let idx = Tensor::from_slice(&idx).to_device(device);
        Batch {
            obs: self.obs.index_select(0, &idx),
            actions: self.actions.index_select(0, &idx),
            reward: self.reward.index_select(0, &idx),
            next_obs: self.next_obs.index_select(0, &idx),
            terminal: self.terminal.index_select(0, &idx),
            noise: Tensor::from_slice(&noise).view([batch, noise_width]).to_device(device),
        }
    }
}

/// One minibatch; states are already normalised. Shapes: obs/next_obs `[batch, obs_dim]`,
/// actions/noise `[batch, act_dim]`, reward/terminal `[batch]`.
pub struct Batch {
    pub obs: Tensor,
    pub actions: Tensor,
    pub reward: Tensor,
    pub next_obs: Tensor,
    pub terminal: Tensor,
    /// Standard-normal draws for target policy smoothing (scaled and clipped by the agent).
    pub noise: Tensor,
}

impl Batch {
    /// Stacks per-member minibatches member-major (one member: returned as is).
    pub fn concat(mut parts: Vec<Batch>) -> Batch {
        if parts.len() == 1 {
            return parts.remove(0);
        }
        let cat = |f: fn(&Batch) -> &Tensor| Tensor::cat(&parts.iter().map(f).collect::<Vec<_>>(), 0);
        Batch {
            obs: cat(|b| &b.obs),
            actions: cat(|b| &b.actions),
            reward: cat(|b| &b.reward),
            next_obs: cat(|b| &b.next_obs),
            terminal: cat(|b| &b.terminal),
            noise: cat(|b| &b.noise),
        }
    }
}
