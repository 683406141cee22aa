//! TD3+BC (Fujimoto & Gu, 2021): twin MSE critics with the clipped double-Q target, target
//! policy smoothing, delayed actor updates with the TD3+BC actor loss (Eq. 1).
use std::collections::BTreeMap;

use tch::{Device, Kind, Tensor};

use super::losses::{td3bc_actor_loss, twin_min_target, twin_mse_loss};
use super::{Actor, ActorCritic, Agent, Batch, UpdateStats};
use crate::config::Config;

pub struct Td3Bc {
    cfg: Config,
    /// Critic outputs `[batch, n_critics, 1]`; member 0 is TD3's Q1 (used by the actor).
    nets: ActorCritic,
    last_actor: Option<(Tensor, Tensor)>,
}

impl Td3Bc {
    pub fn new(cfg: &Config, obs_dim: i64, act_dim: i64, max_action: f64, device: Device) -> Self {
        Td3Bc {
            cfg: cfg.clone(),
            nets: ActorCritic::new(cfg, obs_dim, act_dim, max_action, 1, device),
            last_actor: None,
        }
    }
}

impl Agent for Td3Bc {
    fn update(&mut self, batch: &Batch, step: u64, log: bool) -> Option<UpdateStats> {
        let (a, c, n) = (&self.cfg.actor, &self.cfg.critic, &mut self.nets);
        // --- Critic loss: twin MSE to r + γ(1 − terminal)·min_c Q'_c(s', ã') ---
        let y = tch::no_grad(|| {
            let next_a = n.smoothed_target_action(&batch.next_obs, &batch.noise, a.policy_noise, a.noise_clip);
            let q_next = n.critic_target.forward(&Tensor::cat(&[&batch.next_obs, &next_a], 1));
            twin_min_target(&q_next, &batch.reward, &batch.terminal, c.gamma)
        });
        let q = n.critic.forward(&Tensor::cat(&[&batch.obs, &batch.actions], 1)); // [batch, n_critics, 1]
        let critic_loss = twin_mse_loss(&q, &y);
        n.critic_opt.backward_step(&critic_loss);

        // --- Actor loss (Eq. 1) on Q1, delayed; then the target update ---
        if step % a.policy_delay == 0 {
            n.critic_vs.freeze();
            let pi = n.actor.forward(&batch.obs);
            let q1 = n.critic.forward(&Tensor::cat(&[&batch.obs, &pi], 1)).select(1, 0).squeeze_dim(-1); // [batch]
            let (actor_loss, lambda) = td3bc_actor_loss(&q1, &pi, &batch.actions, a.alpha);
            n.actor_opt.backward_step(&actor_loss);
            n.critic_vs.unfreeze();
            n.update_targets(c.tau);
            self.last_actor = Some((actor_loss.detach(), lambda));
        }
        log.then(|| UpdateStats {
            critic_loss: critic_loss.double_value(&[]),
            actor_loss: self.last_actor.as_ref().map_or(f64::NAN, |(l, _)| l.double_value(&[])),
            q_mean: q.mean(Kind::Float).double_value(&[]),
            lambda: self.last_actor.as_ref().map_or(f64::NAN, |(_, l)| l.double_value(&[])),
            ..UpdateStats::nan()
        })
    }

    fn actor(&self) -> &Actor {
        &self.nets.actor
    }

    fn state(&self) -> Vec<(String, Tensor)> {
        let mut s = self.nets.state();
        s.extend(super::last_actor_state(&self.last_actor));
        s
    }

    fn load_state(&mut self, t: &BTreeMap<String, Tensor>) -> Result<(), String> {
        self.last_actor = super::load_last_actor(t);
        self.nets.load_state(t)
    }
}
