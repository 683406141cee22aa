//! DARL (Algorithm 1): adaptive truncated quantile critics driven by the distance-aware
//! uncertainty, with a TD3+BC actor. `n-darl` (no truncation) and `tqc` (fixed truncation)
//! share this code and differ only in how many target atoms are dropped.
use std::collections::BTreeMap;

use tch::{Device, Kind, Tensor};

use super::losses::{
    drop_counts, quantile_huber_loss, quantile_huber_surrogate, quantile_midpoints, td3bc_actor_loss, truncated_target,
};
use super::{collect_state, percentile, Actor, Agent, Batch, UpdateStats};
use crate::config::{Algo, Config};
use crate::nets::{load_named, polyak, Adam, Ensemble};
use crate::uncertainty::DistanceUncertainty;
use tch::nn;

pub struct Darl {
    cfg: Config,
    actor: Actor,
    actor_target: Actor,
    actor_opt: Adam,
    critic_vs: nn::VarStore,
    critic: Ensemble,
    critic_target_vs: nn::VarStore,
    critic_target: Ensemble,
    critic_opt: Adam,
    taus: Tensor,
    uncertainty: Option<DistanceUncertainty>,
    /// (actor loss, λ) of the latest actor step, read only when logging.
    last_actor: Option<(Tensor, Tensor)>,
}

impl Darl {
    pub fn new(
        cfg: &Config,
        obs_dim: i64,
        act_dim: i64,
        max_action: f64,
        uncertainty: Option<DistanceUncertainty>,
        device: Device,
    ) -> Self {
        let (a, c) = (&cfg.actor, &cfg.critic);
        let actor = Actor::new(obs_dim, act_dim, &a.hidden, max_action, device);
        let actor_target = actor.duplicate(obs_dim, act_dim, &a.hidden);
        let actor_opt = Adam::new(&actor.vs, a.lr);
        let critic_vs = nn::VarStore::new(device);
        let critic =
            Ensemble::new(critic_vs.root() / "critic", c.n_critics, obs_dim + act_dim, &c.hidden, c.n_quantiles);
        let mut critic_target_vs = nn::VarStore::new(device);
        let critic_target =
            Ensemble::new(critic_target_vs.root() / "critic", c.n_critics, obs_dim + act_dim, &c.hidden, c.n_quantiles);
        critic_target_vs.copy(&critic_vs).expect("same architecture");
        let critic_opt = Adam::new(&critic_vs, c.lr);
        Darl {
            cfg: cfg.clone(),
            actor,
            actor_target,
            actor_opt,
            critic_vs,
            critic,
            critic_target_vs,
            critic_target,
            critic_opt,
            taus: quantile_midpoints(c.n_quantiles, device),
            uncertainty,
            last_actor: None,
        }
    }
}

impl Agent for Darl {
    fn update(&mut self, batch: &Batch, step: u64, log: bool) -> Option<UpdateStats> {
        let (a, c) = (&self.cfg.actor, &self.cfg.critic);
        let b = batch.obs.size()[0];
        let (c_min, c_max) = self.cfg.drop_range();

        // --- Critic loss (Eq. 4) against the adaptive truncated target ---
        let (target, mask, u_raw, u_cal, drop) = tch::no_grad(|| {
            let noise = (&batch.noise * a.policy_noise).clamp(-a.noise_clip, a.noise_clip);
            let max_a = self.actor.max_action;
            let next_a = (self.actor_target.forward(&batch.next_obs) + noise).clamp(-max_a, max_a);
            // U(s', a') for each target pair (Algorithm 1, line 6).
            let (u_raw, u_cal) = match &self.uncertainty {
                Some(u) => {
                    let raw = u.raw(&batch.next_obs, &next_a);
                    let cal = u.calibrate(&raw);
                    (Some(raw), Some(cal))
                }
                None => (None, None),
            };
            let drop = match (self.cfg.algo, &u_cal) {
                (Algo::Darl, Some(u)) => drop_counts(u, self.cfg.truncation.eta, c_min, c_max),
                _ => Tensor::full([b], c_min, (Kind::Int64, batch.obs.device())),
            };
            let next_atoms = self.critic_target.forward(&Tensor::cat(&[&batch.next_obs, &next_a], 1)); // [batch, N_C, N_A]
            let (target, mask) = truncated_target(&next_atoms, &drop, &batch.reward, &batch.terminal, c.gamma, c_min);
            (target, mask, u_raw, u_cal, drop)
        });
        let pred = self.critic.forward(&Tensor::cat(&[&batch.obs, &batch.actions], 1)); // [batch, N_C, N_A]
                                                                                        // Eq. 4's gradient in closed form (same gradient as the pairwise loss; see losses.rs).
        let surrogate = quantile_huber_surrogate(&pred, &target, &mask, &self.taus, c.kappa);
        self.critic_opt.backward_step(&surrogate);
        let critic_loss = || tch::no_grad(|| quantile_huber_loss(&pred, &target, &mask, &self.taus, c.kappa));

        // --- Actor loss (Eq. 1), delayed; then the target update ---
        if step % a.policy_delay == 0 {
            self.critic_vs.freeze();
            let pi = self.actor.forward(&batch.obs);
            let q = self.critic.forward(&Tensor::cat(&[&batch.obs, &pi], 1)).mean_dim(
                [1i64, 2].as_slice(),
                false,
                Kind::Float,
            ); // [batch]
            let (actor_loss, lambda) = td3bc_actor_loss(&q, &pi, &batch.actions, a.alpha);
            self.actor_opt.backward_step(&actor_loss);
            self.critic_vs.unfreeze();
            polyak(&self.critic_target_vs, &self.critic_vs, c.tau);
            polyak(&self.actor_target.vs, &self.actor.vs, c.tau);
            self.last_actor = Some((actor_loss.detach(), lambda));
        }
        if !log {
            return None;
        }
        let mut s = UpdateStats {
            critic_loss: critic_loss().double_value(&[]),
            actor_loss: self.last_actor.as_ref().map_or(f64::NAN, |(l, _)| l.double_value(&[])),
            q_mean: pred.mean(Kind::Float).double_value(&[]),
            lambda: self.last_actor.as_ref().map_or(f64::NAN, |(_, l)| l.double_value(&[])),
            drop_mean: drop.to_kind(Kind::Float).mean(Kind::Float).double_value(&[]),
            ..Default::default()
        };
        if let (Some(raw), Some(cal)) = (&u_raw, &u_cal) {
            s.u_raw_mean = raw.mean(Kind::Float).double_value(&[]);
            s.u_mean = cal.mean(Kind::Float).double_value(&[]);
            s.u_p50 = percentile(cal, 0.5);
            s.u_p95 = percentile(cal, 0.95);
        } else {
            s.u_raw_mean = f64::NAN;
            s.u_mean = f64::NAN;
            s.u_p50 = f64::NAN;
            s.u_p95 = f64::NAN;
        }
        Some(s)
    }

    fn actor(&self) -> &Actor {
        &self.actor
    }

    fn state(&self) -> Vec<(String, Tensor)> {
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

    fn load_state(&mut self, t: &BTreeMap<String, Tensor>) -> Result<(), String> {
        load_named(&self.actor.vs, "actor", t)?;
        load_named(&self.actor_target.vs, "actor_target", t)?;
        load_named(&self.critic_vs, "critic", t)?;
        load_named(&self.critic_target_vs, "critic_target", t)?;
        self.actor_opt.load_state("actor_opt", t)?;
        self.critic_opt.load_state("critic_opt", t)
    }
}
