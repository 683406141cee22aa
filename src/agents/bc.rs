//! Behaviour cloning: the deterministic actor regressed onto dataset actions (MSE).
use std::collections::BTreeMap;

use tch::{Device, Tensor};

use super::losses::bc_loss;
use super::{collect_state, Actor, Agent, Batch, UpdateStats};
use crate::config::Config;
use crate::nets::{load_named, Adam};

pub struct Bc {
    actor: Actor,
    actor_opt: Adam,
}

impl Bc {
    pub fn new(cfg: &Config, obs_dim: i64, act_dim: i64, max_action: f64, device: Device) -> Self {
        let actor = Actor::new(obs_dim, act_dim, &cfg.actor.hidden, max_action, device);
        let actor_opt = Adam::new(&actor.vs, cfg.actor.lr);
        Bc { actor, actor_opt }
    }
}

impl Agent for Bc {
    fn update(&mut self, batch: &Batch, _step: u64, log: bool) -> Option<Vec<UpdateStats>> {
        let loss = bc_loss(&self.actor.forward(&batch.obs), &batch.actions);
        self.actor_opt.backward_step(&loss);
        log.then(|| vec![UpdateStats { actor_loss: loss.double_value(&[]), ..UpdateStats::nan() }])
    }

    fn actor(&self, _member: usize) -> Actor {
        self.actor.duplicate()
    }

    fn state(&self, _member: usize) -> Vec<(String, Tensor)> {
        collect_state(&[("actor", &self.actor.vs)], &[("actor_opt", &self.actor_opt)])
    }

    fn load_state(&mut self, _member: usize, t: &BTreeMap<String, Tensor>) -> Result<(), crate::nets::StateError> {
        load_named(&self.actor.vs, "actor", t)?;
        self.actor_opt.load_state("actor_opt", t)
    }
}
