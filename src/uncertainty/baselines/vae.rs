//! A behaviour VAE (as in BCQ): encoder (s, a) → N(μ, σ) over z, decoder (s, z) → a
//! (tanh-bounded), loss = reconstruction + kl_weight·KL; the uncertainty of (s, a) is the
//! reconstruction error ‖a − dec(s, μ(s, a))‖² (the latent mean, no sampling).
use tch::nn::{self, Module, OptimizerConfig};
use tch::{Kind, Tensor};

use super::{chunked, BaselinesConfig, Estimator, FitData};
use crate::nets::Mlp;

pub struct BehaviourVae {
    _vs: nn::VarStore,
    enc: Mlp,
    dec: Mlp,
    latent: i64,
    max_action: f64,
}

impl BehaviourVae {
    pub fn fit(
        d: &FitData,
        cfg: &BaselinesConfig,
        device: tch::Device,
    ) -> Result<Self, crate::uncertainty::UncertaintyError> {
        let (od, ad) = (d.states.size()[1], d.actions.size()[1]);
        let latent = if cfg.latent_dim > 0 { cfg.latent_dim } else { 2 * ad };
        let max_action = d.actions.abs().max().double_value(&[]).max(1e-6);
        let vs = nn::VarStore::new(device);
        let enc = Mlp::new(vs.root() / "enc", od + ad, &cfg.hidden, 2 * latent);
        let dec = Mlp::new(vs.root() / "dec", od + latent, &cfg.hidden, ad);
        let mut opt = nn::Adam::default().build(&vs, cfg.lr).map_err(|e| {
            crate::uncertainty::UncertaintyError::Baseline { model: "behaviour VAE", message: e.to_string() }
        })?;
        let v = BehaviourVae { _vs: vs, enc, dec, latent, max_action };
        for _ in 0..cfg.steps {
            let idx = d.batch_idx(cfg.batch);
            let s = d.states.index_select(0, &idx);
            let a = d.actions.index_select(0, &idx);
            let (mu, logstd) = v.encode(&s, &a);
            let std = logstd.exp();
            let z = &mu + &std * std.randn_like();
            let recon = v.decode(&s, &z);
            let rec = (recon - &a).square().mean(Kind::Float);
            // KL(N(μ, σ) ‖ N(0, 1)) = −½ (1 + 2 log σ − μ² − σ²)
            let kl = ((&logstd * 2.0 + 1.0 - mu.square() - std.square()) * -0.5).mean(Kind::Float);
            opt.backward_step(&(rec + kl * cfg.kl_weight));
        }
        Ok(v)
    }

    /// (μ, log σ clamped to [−4, 15] as in BCQ), each `[n, latent]`.
    fn encode(&self, s: &Tensor, a: &Tensor) -> (Tensor, Tensor) {
        let h = self.enc.forward(&Tensor::cat(&[s, a], 1));
        (h.narrow(1, 0, self.latent), h.narrow(1, self.latent, self.latent).clamp(-4.0, 15.0))
    }

    fn decode(&self, s: &Tensor, z: &Tensor) -> Tensor {
        self.dec.forward(&Tensor::cat(&[s, z], 1)).tanh() * self.max_action
    }
}

impl Estimator for BehaviourVae {
    fn name(&self) -> &'static str {
        "vae"
    }
    fn score(&self, states: &Tensor, actions: &Tensor) -> Tensor {
        chunked(states.size()[0], |i, len| {
            let (s, a) = (states.narrow(0, i, len), actions.narrow(0, i, len));
            let (mu, _) = self.encode(&s, &a);
            (self.decode(&s, &mu) - &a).square().sum_dim_intlist([1i64].as_slice(), false, Kind::Float)
        })
    }
}
