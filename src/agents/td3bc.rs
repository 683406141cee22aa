//! TD3+BC (Fujimoto & Gu, 2021): twin MSE critics with the clipped double-Q target, target
//! policy smoothing, delayed actor updates with the TD3+BC actor loss (Eq. 1).
use std::collections::BTreeMap;

use tch::nn;
use tch::{Device, Kind, Tensor};

use super::losses::{td3bc_actor_loss, twin_min_target, twin_mse_loss};
use super::{collect_state, Actor, Agent, Batch, UpdateStats};
use crate::config::Config;
use crate::nets::{load_named, polyak, Adam, Ensemble};

pub struct Td3Bc {
    cfg: Config,
    actor: Actor,
    actor_target: Actor,
    actor_opt: Adam,
    critic_vs: nn::VarStore,
    /// `[batch, n_critics, 1]` outputs; member 0 is TD3's Q1 (used by the actor).
    critic: Ensemble,
    critic_target_vs: nn::VarStore,
    critic_target: Ensemble,
    critic_opt: Adam,
    last_actor: Option<(Tensor, Tensor)>,
}

impl Td3Bc {
    pub fn new(cfg: &Config, obs_dim: i64, act_dim: i64, max_action: f64, device: Device) -> Self {
        let (a, c) = (&cfg.actor, &cfg.critic);
        let actor = Actor::new(obs_dim, act_dim, &a.hidden, max_action, device);
        let actor_target = actor.duplicate(obs_dim, act_dim, &a.hidden);
        let actor_opt = Adam::new(&actor.vs, a.lr);
        let critic_vs = nn::VarStore::new(device);
        let critic = Ensemble::new(critic_vs.root() / "critic", c.n_critics, obs_dim + act_dim, &c.hidden, 1);
        let mut critic_target_vs = nn::VarStore::new(device);
        let critic_target =
            Ensemble::new(critic_target_vs.root() / "critic", c.n_critics, obs_dim + act_dim, &c.hidden, 1);
        critic_target_vs.copy(&critic_vs).expect("same architecture");
        let critic_opt = Adam::new(&critic_vs, c.lr);
        Td3Bc {
            cfg: cfg.clone(),
            actor,
            actor_target,
            actor_opt,
            critic_vs,
            critic,
            critic_target_vs,
            critic_target,
            critic_opt,
            last_actor: None,
        }
    }
}

impl Agent for Td3Bc {
    fn update(&mut self, batch: &Batch, step: u64, log: bool) -> Option<UpdateStats> {
        let (a, c) = (&self.cfg.actor, &self.cfg.critic);
        // --- Critic loss: twin MSE to r + γ(1 − terminal)·min_c Q'_c(s', ã') ---
        let y = tch::no_grad(|| {
            let noise = (&batch.noise * a.policy_noise).clamp(-a.noise_clip, a.noise_clip);
            let max_a = self.actor.max_action;
            let next_a = (self.actor_target.forward(&batch.next_obs) + noise).clamp(-max_a, max_a);
            let q_next = self.critic_target.forward(&Tensor::cat(&[&batch.next_obs, &next_a], 1));
            twin_min_target(&q_next, &batch.reward, &batch.terminal, c.gamma)
        });
        let q = self.critic.forward(&Tensor::cat(&[&batch.obs, &batch.actions], 1)); // [batch, n_critics, 1]
        let critic_loss = twin_mse_loss(&q, &y);
        self.critic_opt.backward_step(&critic_loss);

        // --- Actor loss (Eq. 1) on Q1, delayed; then the target update ---
        if step % a.policy_delay == 0 {
            self.critic_vs.freeze();
            let pi = self.actor.forward(&batch.obs);
            let q1 = self.critic.forward(&Tensor::cat(&[&batch.obs, &pi], 1)).select(1, 0).squeeze_dim(-1); // [batch]
            let (actor_loss, lambda) = td3bc_actor_loss(&q1, &pi, &batch.actions, a.alpha);
            self.actor_opt.backward_step(&actor_loss);
            self.critic_vs.unfreeze();
            polyak(&self.critic_target_vs, &self.critic_vs, c.tau);
            polyak(&self.actor_target.vs, &self.actor.vs, c.tau);
            self.last_actor = Some((actor_loss.detach(), lambda));
        }
        log.then(|| UpdateStats {
            critic_loss: critic_loss.double_value(&[]),
            actor_loss: self.last_actor.as_ref().map_or(f64::NAN, |(l, _)| l.double_value(&[])),
            q_mean: q.mean(Kind::Float).double_value(&[]),
            lambda: self.last_actor.as_ref().map_or(f64::NAN, |(_, l)| l.double_value(&[])),
            u_mean: f64::NAN,
            u_p50: f64::NAN,
            u_p95: f64::NAN,
            u_raw_mean: f64::NAN,
            drop_mean: f64::NAN,
        })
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
