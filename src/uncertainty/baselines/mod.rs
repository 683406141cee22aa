//! The uncertainty estimators the paper compares DARL's against (Figs. 1–2), in one interface:
//! fit on a dataset, score a batch of (s, a). MC Dropout (UWAC), a dynamics-model ensemble
//! (MOPO) and a behaviour VAE (BCQ); `DistanceEstimator` wraps the distance-aware estimator.
pub mod ensemble;
pub mod mc_dropout;
pub mod vae;

use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

use super::DistanceUncertainty;

/// A dataset as tensors (states already normalised). Shapes: states/next_states `[n, obs]`,
/// actions/next_actions `[n, act]`, rewards/not_done `[n]`. `next_actions` is the behaviour's
/// action at `next_states` (the dataset's next row), used by the TD target of MC Dropout.
pub struct FitData {
    pub states: Tensor,
    pub actions: Tensor,
    pub rewards: Tensor,
    pub next_states: Tensor,
    pub next_actions: Tensor,
    pub not_done: Tensor,
}

impl FitData {
    pub fn len(&self) -> i64 {
        self.states.size()[0]
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// A uniform minibatch of row indices.
    pub fn batch_idx(&self, batch: i64) -> Tensor {
        Tensor::randint(self.len(), [batch], (Kind::Int64, self.states.device()))
    }
}

/// Hyperparameters of the three baselines (documented in docs/DEVIATIONS.md).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaselinesConfig {
    pub hidden: Vec<i64>,
    pub lr: f64,
    pub batch: i64,
    /// Gradient steps for each estimator's training.
    pub steps: usize,
    /// MC Dropout: dropout probability after each hidden layer, forward samples, discount,
    /// target-network Polyak rate.
    pub dropout: f64,
    pub dropout_samples: usize,
    pub gamma: f64,
    pub tau: f64,
    /// Ensemble: number of dynamics models.
    pub n_models: usize,
    /// VAE: latent size (BCQ: 2 × act_dim when 0), KL weight (BCQ: 0.5).
    pub latent_dim: i64,
    pub kl_weight: f64,
}

impl Default for BaselinesConfig {
    fn default() -> Self {
        BaselinesConfig {
            hidden: vec![256, 256],
            lr: 1e-3,
            batch: 256,
            steps: 3000,
            dropout: 0.1,
            dropout_samples: 20,
            gamma: 0.99,
            tau: 0.005,
            n_models: 5,
            latent_dim: 0,
            kl_weight: 0.5,
        }
    }
}

/// An uncertainty estimator: higher = less like the data.
pub trait Estimator {
    fn name(&self) -> &'static str;
    /// `[n]` uncertainty of each (s, a) pair (states normalised like the fit data).
    fn score(&self, states: &Tensor, actions: &Tensor) -> Tensor;
}

/// DARL's estimator (Eq. 3's U = l_H log R_k) behind the common interface.
pub struct DistanceEstimator(pub DistanceUncertainty);

impl Estimator for DistanceEstimator {
    fn name(&self) -> &'static str {
        "darl"
    }
    fn score(&self, states: &Tensor, actions: &Tensor) -> Tensor {
        // Chunked: the KD query takes host batches.
        let n = states.size()[0];
        let mut out = Vec::new();
        let mut i = 0;
        while i < n {
            let len = 65_536.min(n - i);
            out.push(self.0.raw(&states.narrow(0, i, len), &actions.narrow(0, i, len)));
            i += len;
        }
        Tensor::cat(&out, 0)
    }
}

/// Scores in chunks without gradients (the estimators' forward passes are large on grids).
pub(crate) fn chunked(n: i64, f: impl Fn(i64, i64) -> Tensor) -> Tensor {
    tch::no_grad(|| {
        let mut out = Vec::new();
        let mut i = 0;
        while i < n {
            let len = 16_384.min(n - i);
            out.push(f(i, len));
            i += len;
        }
        Tensor::cat(&out, 0)
    })
}
