//! Soft Actor-Critic (Haarnoja et al. 2018), darl's online learner for data generation: a
//! tanh-Gaussian actor, twin critics with the clipped double-Q soft target, automatic entropy
//! tuning towards −|A|. All randomness arrives as standard-normal tensors from the caller.
use std::collections::BTreeMap;

use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use super::collect_state;
use super::losses::{twin_min_target, twin_mse_loss};
use crate::nets::{load_named, polyak, Adam, Ensemble, Mlp};

/// SAC's hyperparameters (D4RL's generators used the same family of settings).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    pub hidden: Vec<i64>,
    /// Actor and temperature learning rate.
    pub lr: f64,
    /// Critic learning rate.
    pub critic_lr: f64,
    pub gamma: f64,
    pub tau: f64,
    pub batch_size: i64,
    pub buffer_size: usize,
    /// Uniform-random actions before learning starts.
    pub warmup_steps: usize,
    pub log_std_min: f64,
    pub log_std_max: f64,
    pub init_alpha: f64,
}

impl Default for SacConfig {
    fn default() -> Self {
        SacConfig {
            hidden: vec![256, 256],
            lr: 3e-4,
            critic_lr: 3e-4,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 256,
            buffer_size: 1_000_000,
            warmup_steps: 10_000,
            log_std_min: -20.0,
            log_std_max: 2.0,
            init_alpha: 1.0,
        }
    }
}

/// A minibatch for SAC. `eps_next`/`eps` are standard-normal `[batch, act_dim]` draws for the
/// reparameterised next and current actions.
pub struct SacBatch {
    pub obs: Tensor,
    pub actions: Tensor,
    pub reward: Tensor,
    pub next_obs: Tensor,
    pub terminal: Tensor,
    pub eps_next: Tensor,
    pub eps: Tensor,
}

pub struct GaussianActor {
    pub vs: nn::VarStore,
    net: Mlp,
    act_dim: i64,
    log_std_min: f64,
    log_std_max: f64,
}

impl GaussianActor {
    pub fn new(obs_dim: i64, act_dim: i64, cfg: &SacConfig, device: Device) -> Self {
        let vs = nn::VarStore::new(device);
        let net = Mlp::new(vs.root() / "actor", obs_dim, &cfg.hidden, 2 * act_dim);
        GaussianActor { vs, net, act_dim, log_std_min: cfg.log_std_min, log_std_max: cfg.log_std_max }
    }

    /// (mean, log_std), each `[batch, act_dim]`.
    pub fn dist(&self, obs: &Tensor) -> (Tensor, Tensor) {
        let out = self.net.forward(obs);
        let mean = out.narrow(1, 0, self.act_dim);
        let log_std = out.narrow(1, self.act_dim, self.act_dim).clamp(self.log_std_min, self.log_std_max);
        (mean, log_std)
    }

    /// a = tanh(μ + σ·ε) in [−1, 1] and log π(a|s) `[batch]` (with the tanh correction).
    pub fn sample(&self, obs: &Tensor, eps: &Tensor) -> (Tensor, Tensor) {
        let (mean, log_std) = self.dist(obs);
        tanh_gaussian(&mean, &log_std, eps)
    }

    /// The mean action tanh(μ).
    pub fn mean_action(&self, obs: &Tensor) -> Tensor {
        self.dist(obs).0.tanh()
    }
}

/// Reparameterised tanh-Gaussian sample: a = tanh(μ + σ·ε) and log π(a) `[batch]`, all
/// inputs `[batch, act_dim]`.
pub fn tanh_gaussian(mean: &Tensor, log_std: &Tensor, eps: &Tensor) -> (Tensor, Tensor) {
    let u = mean + log_std.exp() * eps;
    let dims = [1i64];
    let log_normal = (eps.square() * -0.5 - log_std - 0.5 * (2.0 * std::f64::consts::PI).ln()).sum_dim_intlist(
        dims.as_slice(),
        false,
        Kind::Float,
    );
    // log(1 − tanh(u)²) = 2·(log 2 − u − softplus(−2u)), stable for large |u|.
    let correction = ((-&u * 2.0).softplus().neg() - &u + std::f64::consts::LN_2) * 2.0;
    let log_prob = log_normal - correction.sum_dim_intlist(dims.as_slice(), false, Kind::Float);
    (u.tanh(), log_prob)
}

pub struct Sac {
    pub cfg: SacConfig,
    pub actor: GaussianActor,
    actor_opt: Adam,
    critic_vs: nn::VarStore,
    critic: Ensemble,
    critic_target_vs: nn::VarStore,
    critic_target: Ensemble,
    critic_opt: Adam,
    alpha_vs: nn::VarStore,
    log_alpha: Tensor,
    alpha_opt: Adam,
    target_entropy: f64,
}

#[derive(Debug, Clone, Default)]
pub struct SacStats {
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub alpha: f64,
    pub entropy: f64,
}

/// SAC's entropy-temperature loss: −mean(log α · (log π + H_target)), log π detached.
pub fn alpha_loss(log_alpha: &Tensor, log_prob: &Tensor, target_entropy: f64) -> Tensor {
    -(log_alpha * (log_prob.detach() + target_entropy)).mean(Kind::Float)
}

/// SAC's soft clipped double-Q target y = r + γ(1 − d)(min_c Q'_c − α log π'), `[batch]`;
/// `q_next` `[batch, n_critics, 1]`, the rest `[batch]` (α `[1]`).
pub fn soft_target(
    q_next: &Tensor,
    reward: &Tensor,
    terminal: &Tensor,
    alpha: &Tensor,
    next_logp: &Tensor,
    gamma: f64,
) -> Tensor {
    let soft = alpha * next_logp * -gamma * (terminal.neg() + 1.0);
    twin_min_target(q_next, reward, terminal, gamma) + soft
}

/// The soft actor loss: mean(α·log π − min_c Q_c(s, a)). `q` `[batch, n_critics, 1]`.
pub fn soft_actor_loss(alpha: &Tensor, log_prob: &Tensor, q: &Tensor) -> Tensor {
    let (b, nc, _) = q.size3().expect("q is [batch, n_critics, 1]");
    let (min_q, _) = q.view([b, nc]).min_dim(1, false);
    (alpha * log_prob - min_q).mean(Kind::Float)
}

impl Sac {
    pub fn new(obs_dim: i64, act_dim: i64, cfg: &SacConfig, device: Device) -> Self {
        let actor = GaussianActor::new(obs_dim, act_dim, cfg, device);
        let actor_opt = Adam::new(&actor.vs, cfg.lr);
        let critic_vs = nn::VarStore::new(device);
        let critic = Ensemble::new(critic_vs.root() / "critic", 2, obs_dim + act_dim, &cfg.hidden, 1);
        let mut critic_target_vs = nn::VarStore::new(device);
        let critic_target = Ensemble::new(critic_target_vs.root() / "critic", 2, obs_dim + act_dim, &cfg.hidden, 1);
        critic_target_vs.copy(&critic_vs).expect("same architecture");
        let critic_opt = Adam::new(&critic_vs, cfg.critic_lr);
        let alpha_vs = nn::VarStore::new(device);
        let log_alpha = alpha_vs.root().var_copy("log_alpha", &Tensor::from_slice(&[cfg.init_alpha.ln() as f32]));
        let alpha_opt = Adam::new(&alpha_vs, cfg.lr);
        Sac {
            cfg: cfg.clone(),
            actor,
            actor_opt,
            critic_vs,
            critic,
            critic_target_vs,
            critic_target,
            critic_opt,
            alpha_vs,
            log_alpha,
            alpha_opt,
            target_entropy: -(act_dim as f64),
        }
    }

    pub fn update(&mut self, b: &SacBatch, log: bool) -> Option<SacStats> {
        let alpha = self.log_alpha.exp().detach();
        // --- Critic: soft clipped double-Q target ---
        let y = tch::no_grad(|| {
            let (next_a, next_logp) = self.actor.sample(&b.next_obs, &b.eps_next);
            let q_next = self.critic_target.forward(&Tensor::cat(&[&b.next_obs, &next_a], 1)); // [batch, 2, 1]
            soft_target(&q_next, &b.reward, &b.terminal, &alpha, &next_logp, self.cfg.gamma)
        });
        let q = self.critic.forward(&Tensor::cat(&[&b.obs, &b.actions], 1));
        let critic_loss = twin_mse_loss(&q, &y, 1).squeeze();
        self.critic_opt.backward_step(&critic_loss);
        // --- Actor ---
        self.critic_vs.freeze();
        let (a, logp) = self.actor.sample(&b.obs, &b.eps);
        let q_pi = self.critic.forward(&Tensor::cat(&[&b.obs, &a], 1));
        let actor_loss = soft_actor_loss(&alpha, &logp, &q_pi);
        self.actor_opt.backward_step(&actor_loss);
        self.critic_vs.unfreeze();
        // --- Temperature ---
        let a_loss = alpha_loss(&self.log_alpha, &logp, self.target_entropy);
        self.alpha_opt.backward_step(&a_loss);
        // --- Target update ---
        polyak(&self.critic_target_vs, &self.critic_vs, self.cfg.tau);
        log.then(|| SacStats {
            critic_loss: critic_loss.double_value(&[]),
            actor_loss: actor_loss.double_value(&[]),
            alpha: alpha.double_value(&[0]),
            entropy: -logp.mean(Kind::Float).double_value(&[]),
        })
    }

    pub fn state(&self) -> Vec<(String, Tensor)> {
        collect_state(
            &[
                ("actor", &self.actor.vs),
                ("critic", &self.critic_vs),
                ("critic_target", &self.critic_target_vs),
                ("alpha", &self.alpha_vs),
            ],
            &[("actor_opt", &self.actor_opt), ("critic_opt", &self.critic_opt), ("alpha_opt", &self.alpha_opt)],
        )
    }

    pub fn load_state(&mut self, t: &BTreeMap<String, Tensor>) -> Result<(), crate::nets::StateError> {
        load_named(&self.actor.vs, "actor", t)?;
        load_named(&self.critic_vs, "critic", t)?;
        load_named(&self.critic_target_vs, "critic_target", t)?;
        load_named(&self.alpha_vs, "alpha", t)?;
        self.actor_opt.load_state("actor_opt", t)?;
        self.critic_opt.load_state("critic_opt", t)?;
        self.alpha_opt.load_state("alpha_opt", t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tanh_gaussian_log_prob_matches_pytorch() {
        // python: mean=torch.tensor([[0.3,-1.2]]); log_std=torch.tensor([[-0.5,0.4]]); eps=torch.tensor([[0.7,-0.2]])
        //   u = mean + log_std.exp()*eps; d = torch.distributions.Normal(mean, log_std.exp())
        //   lp = d.log_prob(u).sum(-1) - torch.log(1 - torch.tanh(u)**2).sum(-1)
        //   print(torch.tanh(u).tolist(), lp.item())
        //   -> [[0.6197329759597778, -0.9048523902893066]] 0.18966436386108398
        let eps = Tensor::from_slice(&[0.7f32, -0.2]).view([1, 2]);
        let mean = Tensor::from_slice(&[0.3f32, -1.2]).view([1, 2]);
        let log_std = Tensor::from_slice(&[-0.5f32, 0.4]).view([1, 2]);
        let (a, lp) = tanh_gaussian(&mean, &log_std, &eps);
        let lp = lp.double_value(&[0]);
        let a = Vec::<f32>::try_from(a.flatten(0, 1)).unwrap();
        assert!((a[0] - 0.619_733).abs() < 1e-6 && (a[1] + 0.904_852_4).abs() < 1e-6, "{a:?}");
        assert!((lp - 0.189_664_36).abs() < 1e-5, "{lp}");
    }

    #[test]
    fn soft_target_masks_entropy_and_value_at_terminals() {
        // y = r + γ(1 − d)(min Q' − α log π')
        let q_next = Tensor::from_slice(&[2.0f32, 3.0, 1.0, 0.5]).view([2, 2, 1]);
        let r = Tensor::from_slice(&[1.0f32, 1.0]);
        let d = Tensor::from_slice(&[0.0f32, 1.0]);
        let alpha = Tensor::from_slice(&[0.5f32]);
        let logp = Tensor::from_slice(&[-2.0f32, -2.0]);
        let y = Vec::<f32>::try_from(&soft_target(&q_next, &r, &d, &alpha, &logp, 0.9)).unwrap();
        // Sample 0: min(2, 3) = 2, minus α log π = +1: 1 + 0.9·3. Sample 1 is terminal: r alone.
        assert!((y[0] - (1.0 + 0.9 * (2.0 + 1.0))).abs() < 1e-6, "{y:?}");
        assert!((y[1] - 1.0).abs() < 1e-6, "{y:?}");
    }

    #[test]
    fn temperature_loss_pushes_towards_target_entropy() {
        // log π = −1 per sample with target entropy −3: entropy 1 > −3, so α should shrink:
        // d/d(log α) of −log α·(log π + H) = −(−1 − 3) = 4 > 0.
        let log_alpha = Tensor::from_slice(&[0.0f32]).set_requires_grad(true);
        let l = alpha_loss(&log_alpha, &Tensor::from_slice(&[-1.0f32, -1.0]), -3.0);
        let g = Tensor::run_backward(&[&l], &[&log_alpha], false, false).remove(0);
        assert!((g.double_value(&[0]) - 4.0).abs() < 1e-6);
    }
}
