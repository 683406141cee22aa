//! Offline agents: DARL (and its n-darl / tqc variants), TD3+BC and BC, behind one `Agent`
//! trait; the shared deterministic actor; checkpoint state as named tensors.
pub mod bc;
pub mod darl;
pub mod losses;
pub mod sac;
pub mod td3bc;

use std::collections::BTreeMap;

use tch::nn::{self, Module};
use tch::{Device, Tensor};

use crate::config::{Algo, Config};
use crate::nets::{self, Mlp};
use crate::uncertainty::DistanceUncertainty;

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

/// What an update reports on logged steps.
#[derive(Debug, Clone, Default)]
pub struct UpdateStats {
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub q_mean: f64,
    pub lambda: f64,
    /// Calibrated uncertainty U_c of the target pairs (mean, median, 95th/99th percentile).
    pub u_mean: f64,
    pub u_p50: f64,
    pub u_p95: f64,
    pub u_p99: f64,
    /// Eq. 3's raw U = l_H log R_k, mean over the batch.
    pub u_raw_mean: f64,
    /// Atoms dropped per target f(U): mean, 5th/50th/95th percentile and maximum over the batch.
    pub drop_mean: f64,
    pub drop_p05: f64,
    pub drop_p50: f64,
    pub drop_p95: f64,
    pub drop_max: f64,
    /// Shares (0–1) of the batch's targets at C_min and at C_max.
    pub drop_at_min: f64,
    pub drop_at_max: f64,
}

pub trait Agent {
    /// One gradient step (`step` counts from 1). Returns stats when `log` is set.
    fn update(&mut self, batch: &Batch, step: u64, log: bool) -> Option<UpdateStats>;
    fn actor(&self) -> &Actor;
    /// Every tensor a checkpoint needs (networks, targets, optimiser state).
    fn state(&self) -> Vec<(String, Tensor)>;
    fn load_state(&mut self, t: &BTreeMap<String, Tensor>) -> Result<(), String>;
}

/// Deterministic actor: a = max_action · tanh(MLP(s)).
pub struct Actor {
    pub vs: nn::VarStore,
    net: Mlp,
    pub max_action: f64,
}

impl Actor {
    pub fn new(obs_dim: i64, act_dim: i64, hidden: &[i64], max_action: f64, device: Device) -> Self {
        let vs = nn::VarStore::new(device);
        let net = Mlp::new(vs.root() / "actor", obs_dim, hidden, act_dim);
        Actor { vs, net, max_action }
    }

    /// A copy with the same weights (target network).
    pub fn duplicate(&self, obs_dim: i64, act_dim: i64, hidden: &[i64]) -> Self {
        let mut a = Actor::new(obs_dim, act_dim, hidden, self.max_action, self.vs.device());
        a.vs.copy(&self.vs).expect("same architecture");
        a
    }

    pub fn forward(&self, obs: &Tensor) -> Tensor {
        self.net.forward(obs).tanh() * self.max_action
    }
}

/// The networks TD3-style agents share: actor, critic ensemble (`[batch, n_critics, n_out]`),
/// their targets and optimisers.
pub struct ActorCritic {
    pub actor: Actor,
    pub actor_target: Actor,
    pub actor_opt: nets::Adam,
    pub critic_vs: nn::VarStore,
    pub critic: nets::Ensemble,
    pub critic_target_vs: nn::VarStore,
    pub critic_target: nets::Ensemble,
    pub critic_opt: nets::Adam,
}

impl ActorCritic {
    pub fn new(cfg: &Config, obs_dim: i64, act_dim: i64, max_action: f64, n_out: i64, device: Device) -> Self {
        let (a, c) = (&cfg.actor, &cfg.critic);
        let actor = Actor::new(obs_dim, act_dim, &a.hidden, max_action, device);
        let actor_target = actor.duplicate(obs_dim, act_dim, &a.hidden);
        let actor_opt = nets::Adam::new(&actor.vs, a.lr);
        let critic_vs = nn::VarStore::new(device);
        let critic = nets::Ensemble::new(critic_vs.root() / "critic", c.n_critics, obs_dim + act_dim, &c.hidden, n_out);
        let mut critic_target_vs = nn::VarStore::new(device);
        let critic_target =
            nets::Ensemble::new(critic_target_vs.root() / "critic", c.n_critics, obs_dim + act_dim, &c.hidden, n_out);
        critic_target_vs.copy(&critic_vs).expect("same architecture");
        let critic_opt = nets::Adam::new(&critic_vs, c.lr);
        ActorCritic { actor, actor_target, actor_opt, critic_vs, critic, critic_target_vs, critic_target, critic_opt }
    }

    /// Target action with clipped smoothing noise: clip(π'(s') + clip(σ·ε, ±c), ±max_action).
    pub fn smoothed_target_action(&self, next_obs: &Tensor, noise: &Tensor, sigma: f64, clip: f64) -> Tensor {
        let max_a = self.actor.max_action;
        (self.actor_target.forward(next_obs) + (noise * sigma).clamp(-clip, clip)).clamp(-max_a, max_a)
    }

    /// Polyak-averages both targets.
    pub fn update_targets(&self, tau: f64) {
        nets::polyak(&self.critic_target_vs, &self.critic_vs, tau);
        nets::polyak(&self.actor_target.vs, &self.actor.vs, tau);
    }

    pub fn state(&self) -> Vec<(String, Tensor)> {
        collect_state(
            &[
                ("actor", &self.actor.vs),
                ("actor_target", &self.actor_target.vs),
                ("critic", &self.critic_vs),
                ("critic_target", &self.critic_target_vs),
            ],
            &[("actor_opt", &self.actor_opt), ("critic_opt", &self.critic_opt)],
        )
    }

    pub fn load_state(&mut self, t: &BTreeMap<String, Tensor>) -> Result<(), String> {
        nets::load_named(&self.actor.vs, "actor", t)?;
        nets::load_named(&self.actor_target.vs, "actor_target", t)?;
        nets::load_named(&self.critic_vs, "critic", t)?;
        nets::load_named(&self.critic_target_vs, "critic_target", t)?;
        self.actor_opt.load_state("actor_opt", t)?;
        self.critic_opt.load_state("critic_opt", t)
    }
}

impl UpdateStats {
    /// All fields NaN (not applicable), to be filled by each agent.
    pub fn nan() -> Self {
        let n = f64::NAN;
        UpdateStats {
            critic_loss: n,
            actor_loss: n,
            q_mean: n,
            lambda: n,
            u_mean: n,
            u_p50: n,
            u_p95: n,
            u_p99: n,
            u_raw_mean: n,
            drop_mean: n,
            drop_p05: n,
            drop_p50: n,
            drop_p95: n,
            drop_max: n,
            drop_at_min: n,
            drop_at_max: n,
        }
    }
}

/// Builds the agent a config asks for. `states`/`actions` (normalised dataset pairs) are used
/// by DARL to fit its uncertainty estimator.
pub fn build(
    cfg: &Config,
    obs_dim: i64,
    act_dim: i64,
    max_action: f64,
    states: &Tensor,
    actions: &Tensor,
    device: Device,
) -> Result<Box<dyn Agent>, String> {
    Ok(match cfg.algo {
        Algo::Darl | Algo::NDarl | Algo::Tqc => {
            let unc = if cfg.algo == Algo::Darl {
                Some(DistanceUncertainty::fit(states, actions, &cfg.uncertainty, cfg.seed)?)
            } else {
                None
            };
            Box::new(darl::Darl::new(cfg, obs_dim, act_dim, max_action, unc, device))
        }
        Algo::Td3bc => Box::new(td3bc::Td3Bc::new(cfg, obs_dim, act_dim, max_action, device)),
        Algo::Bc => Box::new(bc::Bc::new(cfg, obs_dim, act_dim, max_action, device)),
    })
}

/// Percentile of a 1-D tensor (nearest rank), as f64.
pub(crate) fn percentile(t: &Tensor, q: f64) -> f64 {
    let n = t.size()[0];
    if n == 0 {
        return f64::NAN;
    }
    let (s, _) = t.sort(0, false);
    let i = ((n - 1) as f64 * q).round() as i64;
    s.double_value(&[i])
}

/// The latest actor step's (loss, λ) as checkpoint tensors, so that a resumed run logs the same
/// values on its first logged step as an uninterrupted one.
pub(crate) fn last_actor_state(last: &Option<(Tensor, Tensor)>) -> Vec<(String, Tensor)> {
    match last {
        Some((l, lam)) => {
            vec![("stats.actor_loss".into(), l.shallow_clone()), ("stats.lambda".into(), lam.shallow_clone())]
        }
        None => Vec::new(),
    }
}

pub(crate) fn load_last_actor(t: &BTreeMap<String, Tensor>) -> Option<(Tensor, Tensor)> {
    match (t.get("stats.actor_loss"), t.get("stats.lambda")) {
        (Some(l), Some(lam)) => Some((l.shallow_clone(), lam.shallow_clone())),
        _ => None,
    }
}

/// Collects the state of stores and optimisers under stable names.
pub(crate) fn collect_state(stores: &[(&str, &nn::VarStore)], opts: &[(&str, &nets::Adam)]) -> Vec<(String, Tensor)> {
    let mut out = Vec::new();
    for (p, vs) in stores {
        out.extend(nets::named(vs, p));
    }
    for (p, o) in opts {
        out.extend(o.state(p));
    }
    out
}
