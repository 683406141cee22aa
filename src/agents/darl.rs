//! DARL (Algorithm 1): adaptive truncated quantile critics driven by the distance-aware
//! uncertainty, with a TD3+BC actor. `n-darl` (no truncation) and `tqc` (fixed truncation)
//! share this code and differ only in how many target atoms are dropped.
use std::collections::BTreeMap;

use tch::{Device, Kind, Tensor};

use super::losses::{
    drop_counts, quantile_huber_loss, quantile_huber_surrogate, quantile_midpoints, td3bc_actor_loss, truncated_target,
};
use super::{percentile, Actor, ActorCritic, Agent, Batch, UpdateStats};
use crate::config::{Algo, Config};
use crate::uncertainty::DistanceUncertainty;

pub struct Darl {
    cfg: Config,
    /// Critic atoms `[batch, N_C, N_A]`.
    nets: ActorCritic,
    /// τ_j = (j + 0.5)/N_A, `[N_A]`.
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
        let nets = ActorCritic::new(cfg, obs_dim, act_dim, max_action, cfg.critic.n_quantiles, device);
        let taus = quantile_midpoints(cfg.critic.n_quantiles, device);
        Darl { cfg: cfg.clone(), nets, taus, uncertainty, last_actor: None }
    }
}

impl Agent for Darl {
    fn update(&mut self, batch: &Batch, step: u64, log: bool) -> Option<UpdateStats> {
        let (a, c, n) = (&self.cfg.actor, &self.cfg.critic, &mut self.nets);
        let b = batch.obs.size()[0];
        let (c_min, c_max) = self.cfg.drop_range();

        // --- Critic loss (Eq. 4) against the adaptive truncated target ---
        let next_a =
            tch::no_grad(|| n.smoothed_target_action(&batch.next_obs, &batch.noise, a.policy_noise, a.noise_clip));
        // U(s', a') for each target pair (Algorithm 1, line 6). The KD query (host, kiddo) runs
        // on its own thread while libtorch computes both critics' forward passes: neither needs U.
        let points = self.uncertainty.as_ref().map(|u| tch::no_grad(|| u.features(&batch.next_obs, &next_a)));
        let index = self.uncertainty.as_ref().map(|u| &u.index);
        let (next_atoms, pred, dist) = std::thread::scope(|sc| {
            let query = match (index, &points) {
                (Some(ix), Some(p)) => Some(sc.spawn(move || ix.kth_distance_serial(p))),
                _ => None,
            };
            let next_atoms = tch::no_grad(|| n.critic_target.forward(&Tensor::cat(&[&batch.next_obs, &next_a], 1))); // [batch, N_C, N_A]
            let pred = n.critic.forward(&Tensor::cat(&[&batch.obs, &batch.actions], 1)); // [batch, N_C, N_A]
            (next_atoms, pred, query.map(|h| h.join().expect("KD query thread")))
        });
        let (target, mask, u_raw, u_cal, drop) = tch::no_grad(|| {
            let u_raw = match (&self.uncertainty, &dist) {
                (Some(u), Some(r)) => Some(u.raw_from_distances(r, batch.obs.device())),
                _ => None,
            };
            let u_cal = match (&self.uncertainty, &u_raw) {
                (Some(u), Some(raw)) => Some(u.calibrate(raw)),
                _ => None,
            };
            // f(U) atoms dropped per sample (line 7).
            let drop = match (self.cfg.algo, &u_cal) {
                (Algo::Darl, Some(u)) => drop_counts(u, self.cfg.truncation.eta, c_min, c_max),
                _ => Tensor::full([b], c_min, (Kind::Int64, batch.obs.device())),
            };
            let (target, mask) = truncated_target(&next_atoms, &drop, &batch.reward, &batch.terminal, c.gamma, c_min);
            (target, mask, u_raw, u_cal, drop)
        });
        // Eq. 4's gradient in closed form (the pairwise loss's gradient; see losses.rs), line 8.
        let surrogate = quantile_huber_surrogate(&pred, &target, &mask, &self.taus, c.kappa);
        n.critic_opt.backward_step(&surrogate);

        // --- Actor loss (Eq. 1), delayed (line 9); then the target update ---
        if step % a.policy_delay == 0 {
            n.critic_vs.freeze();
            let pi = n.actor.forward(&batch.obs);
            let atoms = n.critic.forward(&Tensor::cat(&[&batch.obs, &pi], 1)); // [batch, N_C, N_A]
            let q = atoms.mean_dim([1i64, 2].as_slice(), false, Kind::Float); // [batch]
            let (actor_loss, lambda) = td3bc_actor_loss(&q, &pi, &batch.actions, a.alpha);
            n.actor_opt.backward_step(&actor_loss);
            n.critic_vs.unfreeze();
            n.update_targets(c.tau);
            self.last_actor = Some((actor_loss.detach(), lambda));
        }
        if !log {
            return None;
        }
        let critic_loss = tch::no_grad(|| quantile_huber_loss(&pred, &target, &mask, &self.taus, c.kappa));
        let mut s = UpdateStats {
            critic_loss: critic_loss.double_value(&[]),
            actor_loss: self.last_actor.as_ref().map_or(f64::NAN, |(l, _)| l.double_value(&[])),
            q_mean: pred.mean(Kind::Float).double_value(&[]),
            lambda: self.last_actor.as_ref().map_or(f64::NAN, |(_, l)| l.double_value(&[])),
            drop_mean: drop.to_kind(Kind::Float).mean(Kind::Float).double_value(&[]),
            ..UpdateStats::nan()
        };
        if let (Some(raw), Some(cal)) = (&u_raw, &u_cal) {
            s.u_raw_mean = raw.mean(Kind::Float).double_value(&[]);
            s.u_mean = cal.mean(Kind::Float).double_value(&[]);
            s.u_p50 = percentile(cal, 0.5);
            s.u_p95 = percentile(cal, 0.95);
        }
        Some(s)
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
