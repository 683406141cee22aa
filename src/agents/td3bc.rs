//! TD3+BC (Fujimoto & Gu, 2021): twin MSE critics with the clipped double-Q target, target
//! policy smoothing, delayed actor updates with the TD3+BC actor loss (Eq. 1).
use tch::{Kind, Tensor};

use super::losses::{td3bc_actor_loss, twin_min_target, twin_mse_loss};
use super::{ActorCritic, Agent, Batch, UpdateStats};
use crate::config::Config;

/// TD3+BC for S packed members (S = 1: a single run); batches are member-major `[S·B, …]`.
pub struct Td3Bc {
    cfg: Config,
    /// Critic outputs `[S·B, n_critics, 1]`; critic 0 of each member is TD3's Q1 (used by the actor).
    nets: ActorCritic,
}

impl Td3Bc {
    /// `nets` already holds every member's initial weights (see [`super::build`]); the packed
    /// members share `cfg` but for their seeds.
    pub fn new(cfg: &Config, nets: ActorCritic) -> Self {
        Td3Bc { cfg: cfg.clone(), nets }
    }
}

impl Agent for Td3Bc {
    fn members(&self) -> usize {
        self.nets.members as usize
    }

    fn update(&mut self, batch: &Batch, step: u64, log: bool) -> Option<Vec<UpdateStats>> {
        let (a, c, n) = (&self.cfg.actor, &self.cfg.critic, &mut self.nets);
        let s = n.members;
        // --- Critic loss: twin MSE to r + γ(1 − terminal)·min_c Q'_c(s', ã') ---
        let y = tch::no_grad(|| {
            let next_a = n.smoothed_target_action(&batch.next_obs, &batch.noise, a.policy_noise, a.noise_clip);
            let q_next = n.critic_target.forward_members(&Tensor::cat(&[&batch.next_obs, &next_a], 1), s);
            twin_min_target(&q_next, &batch.reward, &batch.terminal, c.gamma)
        });
        let q = n.critic.forward_members(&Tensor::cat(&[&batch.obs, &batch.actions], 1), s); // [S·B, n_critics, 1]
        let critic_loss = twin_mse_loss(&q, &y, s); // [S]
        n.critic_opt.backward_step(&critic_loss.sum(Kind::Float));

        // --- Actor loss (Eq. 1) on Q1, delayed; then the target update ---
        if step.is_multiple_of(a.policy_delay) {
            n.critic_vs.freeze();
            let pi = n.actor.forward(&batch.obs);
            let q1 = n.critic.forward_members(&Tensor::cat(&[&batch.obs, &pi], 1), s).select(1, 0).squeeze_dim(-1); // [S·B]
            let (actor_loss, lambda) = td3bc_actor_loss(&q1, &pi, &batch.actions, a.alpha, s);
            n.actor_opt.backward_step(&actor_loss.sum(Kind::Float));
            n.critic_vs.unfreeze();
            n.update_targets(c.tau);
            n.last_actor = Some((actor_loss.detach(), lambda));
        }
        let b = batch.obs.size()[0] / s;
        log.then(|| {
            (0..s)
                .map(|i| UpdateStats {
                    critic_loss: critic_loss.double_value(&[i]),
                    actor_loss: self.nets.last_actor_stats(i).0,
                    q_mean: q.narrow(0, i * b, b).mean(Kind::Float).double_value(&[]),
                    lambda: self.nets.last_actor_stats(i).1,
                    ..UpdateStats::nan()
                })
                .collect()
        })
    }

    super::agent_state_via_nets!();
}
