//! MC Dropout (as in UWAC): a Q-network with dropout after each hidden layer, trained by TD on
//! the dataset (target r + γ(1 − d)·Q'(s', a'), a' the dataset's next action); the uncertainty
//! of (s, a) is the std of Q(s, a) over forward passes with dropout on.
use tch::nn::{self, Module, OptimizerConfig};
use tch::{Kind, Tensor};

use super::{chunked, BaselinesConfig, Estimator, FitData};

pub struct McDropout {
    _vs: nn::VarStore,
    layers: Vec<nn::Linear>,
    p: f64,
    samples: usize,
}

fn build(p: &nn::Path, input: i64, hidden: &[i64]) -> Vec<nn::Linear> {
    let mut dims = vec![input];
    dims.extend_from_slice(hidden);
    dims.push(1);
    dims.windows(2).enumerate().map(|(i, w)| nn::linear(p / format!("l{i}"), w[0], w[1], Default::default())).collect()
}

/// Q(s, a) `[n]`; dropout (p) after every hidden layer when `train`.
fn forward(layers: &[nn::Linear], x: &Tensor, p: f64, train: bool) -> Tensor {
    let mut h = x.shallow_clone();
    for (i, l) in layers.iter().enumerate() {
        h = l.forward(&h);
        if i + 1 < layers.len() {
            h = h.relu().dropout(p, train);
        }
    }
    h.squeeze_dim(-1)
}

impl McDropout {
    pub fn fit(
        d: &FitData,
        cfg: &BaselinesConfig,
        device: tch::Device,
    ) -> Result<Self, crate::uncertainty::UncertaintyError> {
        let input = d.states.size()[1] + d.actions.size()[1];
        let vs = nn::VarStore::new(device);
        let layers = build(&(vs.root() / "q"), input, &cfg.hidden);
        let mut tvs = nn::VarStore::new(device);
        let target = build(&(tvs.root() / "q"), input, &cfg.hidden);
        tvs.copy(&vs).map_err(|e| crate::uncertainty::UncertaintyError::Baseline {
            model: "MC dropout",
            message: e.to_string(),
        })?;
        let mut opt = nn::Adam::default().build(&vs, cfg.lr).map_err(|e| {
            crate::uncertainty::UncertaintyError::Baseline { model: "MC dropout", message: e.to_string() }
        })?;
        for _ in 0..cfg.steps {
            let idx = d.batch_idx(cfg.batch);
            let s = d.states.index_select(0, &idx);
            let a = d.actions.index_select(0, &idx);
            let y = tch::no_grad(|| {
                let x2 = Tensor::cat(&[d.next_states.index_select(0, &idx), d.next_actions.index_select(0, &idx)], 1);
                d.rewards.index_select(0, &idx)
                    + d.not_done.index_select(0, &idx) * forward(&target, &x2, cfg.dropout, false) * cfg.gamma
            });
            let q = forward(&layers, &Tensor::cat(&[s, a], 1), cfg.dropout, true);
            let loss = (q - y).square().mean(Kind::Float);
            opt.backward_step(&loss);
            tch::no_grad(|| {
                for (t, v) in tvs.trainable_variables().iter_mut().zip(vs.trainable_variables()) {
                    let _ = t.g_mul_scalar_(1.0 - cfg.tau).g_add_(&(v * cfg.tau));
                }
            });
        }
        Ok(McDropout { _vs: vs, layers, p: cfg.dropout, samples: cfg.dropout_samples.max(2) })
    }
}

impl Estimator for McDropout {
    fn name(&self) -> &'static str {
        "mc_dropout"
    }
    fn score(&self, states: &Tensor, actions: &Tensor) -> Tensor {
        chunked(states.size()[0], |i, len| {
            let x = Tensor::cat(&[states.narrow(0, i, len), actions.narrow(0, i, len)], 1);
            let qs: Vec<Tensor> = (0..self.samples).map(|_| forward(&self.layers, &x, self.p, true)).collect();
            Tensor::stack(&qs, 0).std_dim([0i64].as_slice(), true, false) // [len]
        })
    }
}
