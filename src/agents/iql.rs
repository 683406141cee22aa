//! Implicit Q-learning (Kostrikov, Nair & Levine, ICLR 2022), as its paper runs MuJoCo: V
//! regressed on the target twin Q by an expectile loss, twin Q on r + γ(1 − d)·V(s'), and the
//! actor by advantage-weighted regression with the weight exp(β·A) clipped. One update, in the
//! paper's order (and CORL's `iql.py`, read for the order of the three steps):
//!
//! 1. targets (no gradient): Q̄(s, a) = min(Q'_1, Q'_2)(s, a) and V(s') from the current V;
//! 2. V step on L_V = mean |τ − 1(u < 0)|·u², u = Q̄(s, a) − V(s);
//! 3. Q step on L_Q = ½ Σ_c mean (Q_c(s, a) − r − γ(1 − d)·V(s'))², then Q' ← Polyak(Q);
//! 4. actor step on L_π = mean min(exp(β·u), w_max)·(−log π(a|s)), with u from step 2 (V before
//!    its step), π = N(max_a·tanh(MLP(s)), exp(log σ)) and log σ a state-independent vector.
//!
//! The actor's learning rate follows a cosine to 0 over `train.steps`; rewards are scaled by the
//! training loop (`iql.normalize_reward`, see [`reward_scale`]). Evaluation acts with the mean.
use std::collections::BTreeMap;

use tch::nn::{self, Init};
use tch::{Device, Kind, Tensor};

use super::losses::{expectile_loss, gaussian_log_prob, twin_mse_loss};
use super::{collect_state, with_policy, Actor, Agent, Batch, PackedActor, TwinCritics, UpdateStats};
use crate::config::{Config, IqlConfig};
use crate::nets::{self, load_named, Adam, Ensemble, StateError};

/// Layouts: critic outputs `[B, 2, 1]` (critic c of the twin at column c), V `[B, 1, 1]`, the
/// actor's mean `[B, act_dim]` and `log_std` `[act_dim]`.
pub struct Iql {
    cfg: Config,
    iql: IqlConfig,
    /// The mean network (one member), with the variable `log_std` `[act_dim]` in its store.
    actor: PackedActor,
    log_std: Tensor,
    actor_opt: Adam,
    critics: TwinCritics,
    value_vs: nn::VarStore,
    value: Ensemble,
    value_opt: Adam,
}

impl Iql {
    pub fn new(cfg: &Config, obs_dim: i64, act_dim: i64, max_action: f64, device: Device) -> Self {
        let iql = cfg.iql();
        let (a, c) = (&cfg.actor, &cfg.critic);
        let kind = nets::matmul_kind(cfg.train.precision);
        let mut actor = PackedActor::new(1, obs_dim, act_dim, &a.hidden, max_action, device);
        actor.net.matmul = kind;
        let log_std = actor.vs.root().var("log_std", &[act_dim], Init::Const(0.0));
        let actor_opt = Adam::new(&actor.vs, a.lr);
        let critics = TwinCritics::new(obs_dim + act_dim, &c.hidden, c.lr, kind, device, |_| {});
        let value_vs = nn::VarStore::new(device);
        let mut value = Ensemble::new(value_vs.root() / "value", 1, obs_dim, &c.hidden, 1);
        let value_opt = Adam::new(&value_vs, iql.value_lr);
        value.matmul = kind;
        Iql { cfg: cfg.clone(), iql, actor, log_std, actor_opt, critics, value_vs, value, value_opt }
    }

    /// The actor's learning rate for update `step` (from 1): `actor.lr` on a cosine to 0 over
    /// `train.steps` (PyTorch's `CosineAnnealingLR` after step − 1 scheduler steps), or constant.
    pub fn actor_lr(&self, step: u64) -> f64 {
        cosine_lr(self.cfg.actor.lr, step, self.cfg.train.steps, self.iql.cosine_actor_lr)
    }
}

/// `base`·½(1 + cos(π·(step − 1)/total)) when `cosine`, else `base`.
pub fn cosine_lr(base: f64, step: u64, total: u64, cosine: bool) -> f64 {
    if !cosine {
        return base;
    }
    let t = (step.saturating_sub(1)) as f64 / total.max(1) as f64;
    base * 0.5 * (1.0 + (std::f64::consts::PI * t.min(1.0)).cos())
}

/// IQL's reward scale for MuJoCo: 1000 / (max − min) of the dataset's episode returns (episodes
/// end at terminals and time-outs), 1 when the returns do not spread.
pub fn reward_scale(episode_returns: &[f64]) -> f64 {
    let (lo, hi) = episode_returns.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), r| (l.min(*r), h.max(*r)));
    let range = hi - lo;
    if range.is_finite() && range > 0.0 {
        1000.0 / range
    } else {
        1.0
    }
}

impl Agent for Iql {
    fn update(&mut self, batch: &Batch, step: u64, log: bool) -> Option<Vec<UpdateStats>> {
        let (c, q) = (&self.cfg.critic, &self.iql);
        let b = batch.obs.size()[0];
        let obs_act = Tensor::cat(&[&batch.obs, &batch.actions], 1);
        // --- 1. Targets: min of the target twin at (s, a), and V(s') ---
        let (q_bar, next_v) = tch::no_grad(|| {
            let qt = self.critics.target.forward_members(&obs_act, 1).view([b, 2]);
            (qt.min_dim(1, false).0, self.value.forward_members(&batch.next_obs, 1).view([b]))
        });
        // --- 2. V: expectile regression on the target Q ---
        let v = self.value.forward_members(&batch.obs, 1).view([b]);
        let adv = &q_bar - &v;
        let value_loss = expectile_loss(&adv, q.expectile);
        self.value_opt.backward_step(&value_loss);
        // --- 3. Q: twin MSE to r + γ(1 − d)·V(s'), averaged over the two; then the target ---
        let y = &batch.reward + (batch.terminal.neg() + 1.0) * &next_v * c.gamma;
        let qs = self.critics.net.forward_members(&obs_act, 1); // [B, 2, 1]
        let critic_loss = twin_mse_loss(&qs, &y, 1) * 0.5; // [1]
        self.critics.opt.backward_step(&critic_loss.sum(Kind::Float));
        self.critics.update_target(c.tau);
        // --- 4. Actor: advantage-weighted regression, weight exp(β·A) clipped at w_max ---
        let weight = (adv.detach() * q.beta).exp().clamp_max(q.max_weight);
        let mean = self.actor.forward(&batch.obs);
        let log_std = self.log_std.clamp(q.log_std_min, q.log_std_max);
        let nll = -gaussian_log_prob(&mean, &log_std, &batch.actions); // [B]
        let actor_loss = (&weight * nll).mean(Kind::Float);
        self.actor_opt.lr = self.actor_lr(step);
        self.actor_opt.backward_step(&actor_loss);
        log.then(|| {
            vec![UpdateStats {
                critic_loss: critic_loss.double_value(&[0]),
                actor_loss: actor_loss.double_value(&[]),
                q_mean: qs.mean(Kind::Float).double_value(&[]),
                ..UpdateStats::nan()
            }]
        })
    }

    fn actor(&self, _member: usize) -> Actor {
        self.actor.member(0)
    }

    fn state(&self, _member: usize) -> Vec<(String, Tensor)> {
        let state = collect_state(
            &[("actor", &self.actor.vs), self.critics.stores()[0], self.critics.stores()[1], ("value", &self.value_vs)],
            &[("actor_opt", &self.actor_opt), ("critic_opt", &self.critics.opt), ("value_opt", &self.value_opt)],
        );
        with_policy(state, &self.actor(0))
    }

    fn load_state(&mut self, _member: usize, t: &BTreeMap<String, Tensor>) -> Result<(), StateError> {
        load_named(&self.actor.vs, "actor", t)?;
        self.critics.load(t)?;
        load_named(&self.value_vs, "value", t)?;
        self.actor_opt.load_state("actor_opt", t)?;
        self.value_opt.load_state("value_opt", t)
    }
}

/// Learning, not plumbing: a one-step bandit (every transition terminal) whose reward is the
/// first action coordinate, from uniform-random actions. Behaviour cloning (β = 0) stays at a
/// mean action near 0; IQL's advantage weights must move the first coordinate's mean well
/// towards +1 and leave the second (which pays nothing) near 0. Flipping the advantage's sign,
/// or the expectile's asymmetry with it, sends the mean the other way and fails this test.
#[cfg(test)]
mod learning {
    use super::*;

    fn mean_action(beta: f64) -> (f64, f64) {
        let yaml = format!(
            "algo: iql\ntask: hopper-medium-v2\nseed: 0\ntrain: {{steps: 1500, batch_size: 128}}\n\
             actor: {{hidden: [32, 32]}}\ncritic: {{n_critics: 2, n_quantiles: 1, hidden: [32, 32]}}\n\
             iql: {{beta: {beta}}}\n"
        );
        let cfg = Config::from_yaml(&yaml, std::path::Path::new("t.yaml")).unwrap();
        tch::manual_seed(1);
        let cpu = (Kind::Float, Device::Cpu);
        let mut agent = Iql::new(&cfg, 3, 2, 1.0, Device::Cpu);
        for step in 1..=cfg.train.steps {
            let actions = Tensor::rand([128, 2], cpu) * 2.0 - 1.0;
            let batch = Batch {
                obs: Tensor::randn([128, 3], cpu),
                reward: actions.select(1, 0),
                actions,
                next_obs: Tensor::randn([128, 3], cpu),
                terminal: Tensor::ones([128], cpu),
                noise: Tensor::zeros([128, 2], cpu),
            };
            agent.update(&batch, step, false);
        }
        let a = tch::no_grad(|| agent.actor(0).forward(&Tensor::randn([256, 3], cpu)));
        (a.select(1, 0).mean(Kind::Float).double_value(&[]), a.select(1, 1).mean(Kind::Float).double_value(&[]))
    }

    #[test]
    fn advantage_weights_move_the_policy_towards_the_paying_action() {
        let (bc0, bc1) = mean_action(0.0);
        let (a0, a1) = mean_action(3.0);
        assert!(bc0.abs() < 0.15 && bc1.abs() < 0.15, "β = 0 is behaviour cloning: mean ({bc0:.2}, {bc1:.2})");
        assert!(a0 > 0.4 && a0 > bc0 + 0.3, "IQL's mean first action {a0:.2} (BC {bc0:.2})");
        assert!(a1.abs() < 0.2, "the second action pays nothing: mean {a1:.2}");
    }
}

#[cfg(test)]
mod pytorch {
    use super::*;
    use crate::agents::golden::{
        assert_updates_match, peer_input, random_batch, run_peer, updates_differ, weights, with_setting,
    };

    fn settings(cfg: &Config) -> Vec<(&'static str, f64)> {
        let q = cfg.iql();
        vec![
            ("actor_lr", cfg.actor.lr),
            ("critic_lr", cfg.critic.lr),
            ("value_lr", q.value_lr),
            ("expectile", q.expectile),
            ("beta", q.beta),
            ("max_weight", q.max_weight),
            ("gamma", cfg.critic.gamma),
            ("tau", cfg.critic.tau),
            ("max_action", 1.0),
            ("log_std_min", q.log_std_min),
            ("log_std_max", q.log_std_max),
            ("cosine", q.cosine_actor_lr as i64 as f64),
            ("total_steps", cfg.train.steps as f64),
        ]
    }

    /// Golden check against PyTorch (`bench/peer_offline.py --check-iql`, written from the IQL
    /// paper with torch.distributions and torch.optim.Adam): four updates from the same weights
    /// and minibatches move every tensor as the peer's do (within 0.1 % plus 4 ulps). The test
    /// is not blind: some advantage weights are clipped and some advantages are negative in
    /// these batches, and the peer with the expectile, β, the clip, the value lr or the cosine
    /// changed lands outside the tolerance.
    #[test]
    fn iql_updates_equal_pytorch() {
        let yaml = "algo: iql\ntask: hopper-medium-v2\nseed: 0\ntrain: {steps: 8, batch_size: 64}\n\
            actor: {hidden: [16, 16]}\ncritic: {n_critics: 2, n_quantiles: 1, hidden: [16, 16]}\n\
            iql: {max_weight: 1.05}\n";
        let cfg = Config::from_yaml(yaml, std::path::Path::new("t.yaml")).unwrap();
        let cpu = (Kind::Float, Device::Cpu);
        let (m, od, ad, b) = (500i64, 5i64, 2i64, 64i64);
        let (s, a) = (Tensor::randn([m, od], cpu), (Tensor::rand([m, ad], cpu) * 1.8 - 0.9));
        let mut agent = Iql::new(&cfg, od, ad, 1.0, Device::Cpu);
        // Whatever the random init, centre V on the data's advantages (its last bias moved by
        // their median), so that the batches hold both signs and both sides of the clip.
        tch::no_grad(|| {
            let q = agent.critics.target.forward(&Tensor::cat(&[&s, &a], 1)).view([m, 2]).min_dim(1, false).0;
            let median = (q - agent.value.forward(&s).view([m])).median().double_value(&[]);
            let last = format!("value.b{}", cfg.critic.hidden.len());
            let _ = agent.value_vs.variables()[&last].shallow_clone().g_add_scalar_(median);
        });
        let start = weights(&agent);
        let (mut clipped, mut negative, mut batches) = (0, 0, Vec::new());
        for step in 1..=4u64 {
            let batch = random_batch(&s, &a, b);
            let adv = tch::no_grad(|| {
                let qt = agent.critics.target.forward(&Tensor::cat(&[&batch.obs, &batch.actions], 1)).view([b, 2]);
                qt.min_dim(1, false).0 - agent.value.forward(&batch.obs).view([b])
            });
            clipped += (adv.shallow_clone() * 3.0).exp().gt(1.05).sum(Kind::Int64).int64_value(&[]);
            negative += adv.lt(0.0).sum(Kind::Int64).int64_value(&[]);
            agent.update(&batch, step, false);
            batches.push(batch);
        }
        assert!(clipped > 0 && clipped < 4 * b, "{clipped} of {} weights clipped", 4 * b);
        assert!(negative > 0 && negative < 4 * b, "{negative} negative advantages");
        let npz = peer_input(&start, &settings(&cfg), &batches);
        let end = weights(&agent);
        assert_updates_match(&start, &end, &run_peer("peer_offline.py", "--check-iql", &npz));
        for (key, value) in
            [("expectile", 0.6), ("beta", 2.5), ("max_weight", 1.2), ("value_lr", 4e-4), ("cosine", 0.0)]
        {
            let peer = run_peer("peer_offline.py", "--check-iql", &with_setting(&npz, key, value));
            assert!(updates_differ(&start, &end, &peer), "the check is blind to {key}");
        }
    }

    #[test]
    fn the_cosine_schedule_and_the_reward_scale() {
        assert_eq!(cosine_lr(1e-3, 1, 100, true), 1e-3);
        assert!((cosine_lr(1e-3, 51, 100, true) - 5e-4).abs() < 1e-12);
        assert!(cosine_lr(1e-3, 101, 100, true).abs() < 1e-12);
        assert_eq!(cosine_lr(1e-3, 70, 100, false), 1e-3);
        assert!((reward_scale(&[-50.0, 150.0, 20.0]) - 5.0).abs() < 1e-12);
        assert_eq!(reward_scale(&[3.0]), 1.0);
    }
}
