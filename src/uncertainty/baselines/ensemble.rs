//! A model ensemble (as in MOPO): N Gaussian dynamics models (s, a) → (Δs, r) with mean and
//! log-variance heads, each trained by Gaussian NLL on its own bootstrap order of minibatches;
//! the uncertainty of (s, a) is MOPO's max over models of ‖σ_i(s, a)‖₂.
use tch::nn::{self, Module, OptimizerConfig};
use tch::{Kind, Tensor};

use super::{chunked, BaselinesConfig, Estimator, FitData};

pub struct ModelEnsemble {
    _vs: Vec<nn::VarStore>,
    models: Vec<crate::nets::Mlp>,
    out: i64,
}

/// (mean, log-variance clamped to [−10, 0.5]) of one model, each `[n, out]`.
fn heads(m: &crate::nets::Mlp, x: &Tensor, out: i64) -> (Tensor, Tensor) {
    let y = m.forward(x);
    (y.narrow(1, 0, out), y.narrow(1, out, out).clamp(-10.0, 0.5))
}

impl ModelEnsemble {
    pub fn fit(
        d: &FitData,
        cfg: &BaselinesConfig,
        device: tch::Device,
    ) -> Result<Self, crate::uncertainty::UncertaintyError> {
        let (od, ad) = (d.states.size()[1], d.actions.size()[1]);
        let out = od + 1;
        let target = Tensor::cat(&[&d.next_states - &d.states, d.rewards.unsqueeze(1)], 1); // [n, od + 1]
        let (mut vss, mut models) = (Vec::new(), Vec::new());
        for _ in 0..cfg.n_models.max(2) {
            let vs = nn::VarStore::new(device);
            let m = crate::nets::Mlp::new(vs.root() / "model", od + ad, &cfg.hidden, 2 * out);
            let mut opt = nn::Adam::default().build(&vs, cfg.lr).map_err(|e| {
                crate::uncertainty::UncertaintyError::Baseline { model: "model ensemble", message: e.to_string() }
            })?;
            for _ in 0..cfg.steps {
                let idx = d.batch_idx(cfg.batch);
                let x = Tensor::cat(&[d.states.index_select(0, &idx), d.actions.index_select(0, &idx)], 1);
                let (mu, logvar) = heads(&m, &x, out);
                let y = target.index_select(0, &idx);
                let nll = ((&mu - y).square() * (-&logvar).exp() + &logvar).mean(Kind::Float);
                opt.backward_step(&nll);
            }
            vss.push(vs);
            models.push(m);
        }
        Ok(ModelEnsemble { _vs: vss, models, out })
    }
}

impl Estimator for ModelEnsemble {
    fn name(&self) -> &'static str {
        "ensemble"
    }
    fn score(&self, states: &Tensor, actions: &Tensor) -> Tensor {
        chunked(states.size()[0], |i, len| {
            let x = Tensor::cat(&[states.narrow(0, i, len), actions.narrow(0, i, len)], 1);
            let norms: Vec<Tensor> = self
                .models
                .iter()
                .map(|m| {
                    let (_, logvar) = heads(m, &x, self.out);
                    (logvar * 0.5).exp().square().sum_dim_intlist([1i64].as_slice(), false, Kind::Float).sqrt()
                })
                .collect();
            Tensor::stack(&norms, 0).amax([0i64].as_slice(), false) // [len]
        })
    }
}
