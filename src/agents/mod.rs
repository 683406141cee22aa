//! Offline agents: DARL (and its n-darl / tqc variants), TD3+BC, BC, IQL and CQL, behind one `Agent`
//! trait; the shared deterministic actor; checkpoint state as named tensors.
mod bc;
mod cql;
mod darl;
#[cfg(test)]
pub(crate) mod golden;
mod iql;
mod losses;
mod policy;
mod sac;
mod td3bc;
mod truncation;

pub use cql::Cql;
pub use iql::{reward_scale, Iql};
pub use losses::{quantile_huber_loss, quantile_midpoints, td3bc_actor_loss, truncated_target, twin_mse_loss};
pub use policy::ActorPolicy;
pub use sac::{GaussianActor, Sac, SacBatch, SacConfig, SacStats};
pub use truncation::{drop_ceil_sq, drop_counts, drop_floor_sq, linear_drop_counts};

use std::collections::BTreeMap;

use tch::nn::{self, Module};
use tch::{Device, Tensor};

use crate::config::{Algo, Config, Pack};
use crate::nets::{self, Mlp, StateError};
use crate::uncertainty::DistanceUncertainty;
use truncation::Truncation;

use crate::data::Batch;

/// Defines [`UpdateStats`] from one list: the fields (each a `metrics.csv` column of the same
/// name, in this order), [`UpdateStats::COLUMNS`], [`UpdateStats::values`] and
/// [`UpdateStats::nan`]; adding a column is one line here.
macro_rules! update_stats {
    ($( $(#[$doc:meta])* $name:ident ),* $(,)?) => {
        /// What an update reports on logged steps.
        #[derive(Debug, Clone, Default)]
        pub struct UpdateStats {
            $( $(#[$doc])* pub $name: f64, )*
        }

        impl UpdateStats {
            /// The fields' names in order: `metrics.csv`'s columns after `step`.
            pub const COLUMNS: &'static [&'static str] = &[$(stringify!($name)),*];

            /// The fields' values in [`Self::COLUMNS`]' order.
            pub fn values(&self) -> Vec<f64> {
                vec![$(self.$name),*]
            }

            /// All fields NaN (not applicable), to be filled by each agent.
            pub fn nan() -> Self {
                UpdateStats { $($name: f64::NAN),* }
            }
        }
    };
}

update_stats! {
    critic_loss,
    actor_loss,
    q_mean,
    lambda,
    /// Calibrated uncertainty U_c of the target pairs (mean, median, 95th/99th percentile).
    u_mean,
    u_p50,
    u_p95,
    u_p99,
    /// Eq. 3's raw U = l_H log R_k, mean over the batch.
    u_raw_mean,
    /// Atoms dropped per target f(U): mean, 5th/50th/95th percentile and maximum over the batch.
    drop_mean,
    drop_p05,
    drop_p50,
    drop_p95,
    drop_max,
    /// Shares (0–1) of the batch's targets at C_min and at C_max.
    drop_at_min,
    drop_at_max,
}

/// A trainer of one run or of S packed runs ("members"). Batches are member-major: member s
/// owns rows `s·B .. (s+1)·B` of every batch tensor. Each member's state uses the names and
/// shapes of a single run's checkpoint, so a member can be resumed alone and vice versa.
pub trait Agent {
    /// Number of packed members (1 for a single run).
    fn members(&self) -> usize {
        1
    }
    /// One gradient step for every member (`step` counts from 1). Returns one stats row per
    /// member when `log` is set.
    fn update(&mut self, batch: &Batch, step: u64, log: bool) -> Option<Vec<UpdateStats>>;
    /// Member `member`'s actor as a single-run actor (a copy of its weights).
    fn actor(&self, member: usize) -> Actor;
    /// Every tensor a member's checkpoint needs (networks, targets, optimiser state).
    fn state(&self, member: usize) -> Vec<(String, Tensor)>;
    fn load_state(&mut self, member: usize, t: &BTreeMap<String, Tensor>) -> Result<(), StateError>;
}

/// The `actor` / `state` / `load_state` of an [`Agent`] whose networks are an [`ActorCritic`]
/// in a field `nets` (darl and its variants, td3bc): one definition for both.
macro_rules! agent_state_via_nets {
    () => {
        fn actor(&self, member: usize) -> crate::agents::Actor {
            self.nets.member_actor(member as i64)
        }

        fn state(&self, member: usize) -> Vec<(String, tch::Tensor)> {
            self.nets.state(member as i64)
        }

        fn load_state(
            &mut self,
            member: usize,
            t: &std::collections::BTreeMap<String, tch::Tensor>,
        ) -> Result<(), crate::nets::StateError> {
            self.nets.load_state(member as i64, t)
        }
    };
}
pub(crate) use agent_state_via_nets;

/// Deterministic actor: a = max_action · tanh(MLP(s)).
pub struct Actor {
    pub vs: nn::VarStore,
    net: Mlp,
    pub max_action: f64,
    dims: (i64, i64, Vec<i64>),
}

impl Actor {
    pub fn new(obs_dim: i64, act_dim: i64, hidden: &[i64], max_action: f64, device: Device) -> Self {
        let vs = nn::VarStore::new(device);
        let net = Mlp::new(vs.root() / "actor", obs_dim, hidden, act_dim);
        Actor { vs, net, max_action, dims: (obs_dim, act_dim, hidden.to_vec()) }
    }

    /// A copy with the same weights (target network).
    pub fn duplicate(&self) -> Self {
        let (o, a, h) = &self.dims;
        let mut c = Actor::new(*o, *a, h, self.max_action, self.vs.device());
        c.vs.copy(&self.vs).expect("same architecture");
        c
    }

    pub fn forward(&self, obs: &Tensor) -> Tensor {
        self.net.forward(obs).tanh() * self.max_action
    }
}

/// S deterministic actors packed: a = max_action · tanh(PackedMlp(s)). Input rows are
/// member-major `[S·batch, obs_dim]` → `[S·batch, act_dim]`.
pub struct PackedActor {
    pub vs: nn::VarStore,
    net: nets::PackedMlp,
    pub max_action: f64,
    dims: (i64, i64, Vec<i64>),
}

impl PackedActor {
    pub fn new(members: i64, obs_dim: i64, act_dim: i64, hidden: &[i64], max_action: f64, device: Device) -> Self {
        let vs = nn::VarStore::new(device);
        let net = nets::PackedMlp::new(vs.root() / "actor", members, obs_dim, hidden, act_dim);
        PackedActor { vs, net, max_action, dims: (obs_dim, act_dim, hidden.to_vec()) }
    }

    pub fn forward(&self, obs: &Tensor) -> Tensor {
        let (rows, d) = obs.size2().expect("actor input is [S·batch, obs_dim]");
        let s = self.net.members;
        let max_a = self.max_action;
        let out = self.net.forward_then(&obs.view([s, rows / s, d]), |h| h.tanh() * max_a); // [S, batch, act]
        out.view([rows, -1])
    }

    /// Member `s` as a single-run [`Actor`] (a copy).
    pub fn member(&self, s: i64) -> Actor {
        let (o, a, h) = &self.dims;
        let single = Actor::new(*o, *a, h, self.max_action, self.vs.device());
        let named: BTreeMap<String, Tensor> = self.member_named("actor", s).into_iter().collect();
        nets::load_named(&single.vs, "actor", &named).expect("a member has a single actor's layout");
        single
    }

    /// Member `s`'s variables under a single actor's checkpoint names (`{prefix}.actor.l0.weight`, …).
    fn member_named(&self, prefix: &str, s: i64) -> Vec<(String, Tensor)> {
        self.net
            .member_layout()
            .into_iter()
            .map(|(k, t, slot)| (format!("{prefix}.actor.{k}"), slot.get(&t, s)))
            .collect()
    }

    fn load_member(&self, prefix: &str, s: i64, t: &BTreeMap<String, Tensor>) -> Result<(), StateError> {
        for (k, p, slot) in self.net.member_layout() {
            let key = format!("{prefix}.actor.{k}");
            slot.set(&p, s, nets::get_key(t, &key)?, &key)?;
        }
        Ok(())
    }

    fn slots(&self) -> Vec<nets::Slot> {
        self.net.member_layout().into_iter().map(|(_, _, s)| s).collect()
    }
}

/// The networks TD3-style agents share, for S packed members: actors, the critic ensemble
/// (S·n_critics critics, member-major; `forward_members` gives `[S·batch, n_critics, n_out]`),
/// their targets and optimisers. S = 1 is a single run.
pub struct ActorCritic {
    pub members: i64,
    pub actor: PackedActor,
    pub actor_target: PackedActor,
    pub actor_opt: nets::Adam,
    pub critic_vs: nn::VarStore,
    pub critic: nets::Ensemble,
    pub critic_target_vs: nn::VarStore,
    pub critic_target: nets::Ensemble,
    pub critic_opt: nets::Adam,
    /// (actor loss, λ) per member, `[S]` each, of the latest actor step (logged, checkpointed).
    pub last_actor: Option<(Tensor, Tensor)>,
}

impl ActorCritic {
    /// Networks for `members` runs of one config shape. Each member's initial weights are
    /// those a single run with its seed gets: `init(s)` is called with the torch seed already
    /// set by the caller, see [`build`].
    pub fn new(
        cfg: &Config,
        members: i64,
        obs_dim: i64,
        act_dim: i64,
        max_action: f64,
        n_out: i64,
        device: Device,
    ) -> Self {
        let (a, c) = (&cfg.actor, &cfg.critic);
        let actor = PackedActor::new(members, obs_dim, act_dim, &a.hidden, max_action, device);
        let mut actor_target = PackedActor::new(members, obs_dim, act_dim, &a.hidden, max_action, device);
        actor_target.vs.copy(&actor.vs).expect("same architecture");
        let actor_opt = nets::Adam::new(&actor.vs, a.lr);
        let critic_vs = nn::VarStore::new(device);
        let n = members * c.n_critics;
        let critic = nets::Ensemble::new(critic_vs.root() / "critic", n, obs_dim + act_dim, &c.hidden, n_out);
        let mut critic_target_vs = nn::VarStore::new(device);
        let critic_target =
            nets::Ensemble::new(critic_target_vs.root() / "critic", n, obs_dim + act_dim, &c.hidden, n_out);
        critic_target_vs.copy(&critic_vs).expect("same architecture");
        let critic_opt = nets::Adam::new(&critic_vs, c.lr);
        let kind = nets::matmul_kind(cfg.train.precision);
        let (mut actor, mut critic, mut critic_target) = (actor, critic, critic_target);
        actor.net.matmul = kind;
        actor_target.net.matmul = kind;
        critic.matmul = kind;
        critic_target.matmul = kind;
        ActorCritic {
            members,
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

    fn critic_named(&self, net: &nets::Ensemble, prefix: &str, s: i64) -> Vec<(String, Tensor)> {
        net.member_layout(self.members)
            .into_iter()
            .map(|(k, t, slot)| (format!("{prefix}.critic.{k}"), slot.get(&t, s)))
            .collect()
    }

    fn critic_slots(&self) -> Vec<nets::Slot> {
        self.critic.member_layout(self.members).into_iter().map(|(_, _, s)| s).collect()
    }

    /// Member `s`'s actor as a single-run actor.
    pub fn member_actor(&self, s: i64) -> Actor {
        self.actor.member(s)
    }

    /// The latest actor step's (loss, λ) of member `s`, NaN before the first.
    pub fn last_actor_stats(&self, s: i64) -> (f64, f64) {
        self.last_actor.as_ref().map_or((f64::NAN, f64::NAN), |(l, lam)| (l.double_value(&[s]), lam.double_value(&[s])))
    }

    /// Member `s`'s tensors under a single run's checkpoint names, the latest actor stats included.
    pub fn state(&self, s: i64) -> Vec<(String, Tensor)> {
        let mut out = self.actor.member_named("actor", s);
        out.extend(self.actor_target.member_named("actor_target", s));
        out.extend(self.critic_named(&self.critic, "critic", s));
        out.extend(self.critic_named(&self.critic_target, "critic_target", s));
        out.sort_by(|a, b| a.0.cmp(&b.0));
        out.extend(self.actor_opt.member_state("actor_opt", &self.actor.slots(), s));
        out.extend(self.critic_opt.member_state("critic_opt", &self.critic_slots(), s));
        out.extend(last_actor_state(&self.last_actor, s));
        out
    }

    pub fn load_state(&mut self, s: i64, t: &BTreeMap<String, Tensor>) -> Result<(), StateError> {
        load_last_actor(&mut self.last_actor, self.members, s, t);
        self.actor.load_member("actor", s, t)?;
        self.actor_target.load_member("actor_target", s, t)?;
        for (prefix, net) in [("critic", &self.critic), ("critic_target", &self.critic_target)] {
            for (k, p, slot) in net.member_layout(self.members) {
                let key = format!("{prefix}.critic.{k}");
                slot.set(&p, s, nets::get_key(t, &key)?, &key)?;
            }
        }
        let (actor_slots, critic_slots) = (self.actor.slots(), self.critic_slots());
        self.actor_opt.load_member_state("actor_opt", &actor_slots, s, t)?;
        self.critic_opt.load_member_state("critic_opt", &critic_slots, s, t)
    }
}

/// Why an agent cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error(transparent)]
    Uncertainty(#[from] crate::uncertainty::UncertaintyError),
    #[error(transparent)]
    State(#[from] StateError),
}

/// Builds the agent for one run or for S packed runs, as [`Pack`] has checked them (one
/// shape; an algorithm that packs when S > 1). `states`/`actions` (normalised dataset pairs)
/// are used by DARL to fit its uncertainty estimators. Each member starts exactly as a single
/// run with its seed does: the torch seed is set to the member's, its estimator is fitted and
/// its networks are drawn, then copied into the packed tensors. Each member's truncation rule
/// is built here, once, and handed to [`darl::Darl::new`].
pub fn build(
    pack: &Pack,
    obs_dim: i64,
    act_dim: i64,
    max_action: f64,
    states: &Tensor,
    actions: &Tensor,
    device: Device,
) -> Result<Box<dyn Agent>, AgentError> {
    let (cfgs, first) = (pack.configs(), pack.first());
    let s = cfgs.len() as i64;
    Ok(match first.algo {
        Algo::Darl | Algo::NDarl | Algo::Tqc => {
            let n_out = first.critic.n_quantiles;
            let truncations: Vec<Truncation> = cfgs.iter().map(Truncation::from_config).collect();
            let mut estimators: Vec<Option<std::rc::Rc<DistanceUncertainty>>> = Vec::new();
            let mut inits = Vec::new();
            for (i, c) in cfgs.iter().enumerate() {
                tch::manual_seed(c.seed as i64);
                // One estimator per (seed, uncertainty settings): members that share both share it.
                let unc = if truncations[i].is_adaptive() {
                    let same = cfgs.iter().zip(&truncations).zip(&estimators).find(|((o, t), e)| {
                        e.is_some() && o.seed == c.seed && t.is_adaptive() && o.uncertainty == c.uncertainty
                    });
                    // (The fit draws from its own seeded stream, not torch's: skipping it leaves
                    // the networks below unchanged.)
                    match same {
                        Some((_, e)) => e.clone(),
                        None => {
                            Some(std::rc::Rc::new(DistanceUncertainty::fit(states, actions, &c.uncertainty, c.seed)?))
                        }
                    }
                } else {
                    None
                };
                estimators.push(unc);
                inits.push(ActorCritic::new(c, 1, obs_dim, act_dim, max_action, n_out, device).state(0));
            }
            let mut nets = ActorCritic::new(first, s, obs_dim, act_dim, max_action, n_out, device);
            for (i, t) in inits.into_iter().enumerate() {
                nets.load_state(i as i64, &t.into_iter().collect())?;
            }
            Box::new(darl::Darl::new(cfgs, nets, truncations, estimators, device))
        }
        Algo::Td3bc => {
            let mut inits = Vec::new();
            for c in cfgs {
                tch::manual_seed(c.seed as i64);
                inits.push(ActorCritic::new(c, 1, obs_dim, act_dim, max_action, 1, device).state(0));
            }
            let mut nets = ActorCritic::new(first, s, obs_dim, act_dim, max_action, 1, device);
            for (i, t) in inits.into_iter().enumerate() {
                nets.load_state(i as i64, &t.into_iter().collect())?;
            }
            Box::new(td3bc::Td3Bc::new(first, nets))
        }
        // One member: `Pack::new` refuses several runs of an algorithm that does not pack.
        Algo::Bc => {
            tch::manual_seed(first.seed as i64);
            Box::new(bc::Bc::new(first, obs_dim, act_dim, max_action, device))
        }
        Algo::Iql => {
            tch::manual_seed(first.seed as i64);
            Box::new(iql::Iql::new(first, obs_dim, act_dim, max_action, device))
        }
        Algo::Cql => {
            tch::manual_seed(first.seed as i64);
            Box::new(cql::Cql::new(first, obs_dim, act_dim, max_action, device))
        }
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

/// Member `s`'s latest actor step (loss, λ) as checkpoint tensors (`last` holds `[S]`
/// tensors), so that a resumed run logs the same values on its first logged step as an
/// uninterrupted one.
fn last_actor_state(last: &Option<(Tensor, Tensor)>, s: i64) -> Vec<(String, Tensor)> {
    match last {
        Some((l, lam)) => {
            vec![("stats.actor_loss".into(), l.get(s).copy()), ("stats.lambda".into(), lam.get(s).copy())]
        }
        None => Vec::new(),
    }
}

/// Writes member `s`'s (loss, λ) from a checkpoint into the `[S]` tensors (created on the
/// first member that has them).
fn load_last_actor(last: &mut Option<(Tensor, Tensor)>, members: i64, s: i64, t: &BTreeMap<String, Tensor>) {
    if let (Some(l), Some(lam)) = (t.get("stats.actor_loss"), t.get("stats.lambda")) {
        let (dl, dlam) = last.get_or_insert_with(|| {
            (Tensor::zeros([members], (l.kind(), l.device())), Tensor::zeros([members], (lam.kind(), lam.device())))
        });
        tch::no_grad(|| {
            dl.get(s).copy_(l);
            dlam.get(s).copy_(lam);
        });
    }
}

/// Collects the state of stores and optimisers under stable names.
/// A twin of scalar critics with its target and optimiser, as IQL and CQL hold it: outputs
/// `[B, 2, 1]` (critic c at column c); checkpoint names `critic.*`, `critic_target.*`,
/// `critic_opt.*`. `init` runs on the fresh critics before the target copies them.
pub(crate) struct TwinCritics {
    pub vs: nn::VarStore,
    pub net: nets::Ensemble,
    pub target_vs: nn::VarStore,
    pub target: nets::Ensemble,
    pub opt: nets::Adam,
}

impl TwinCritics {
    pub fn new(
        in_dim: i64,
        hidden: &[i64],
        lr: f64,
        kind: tch::Kind,
        device: Device,
        init: impl FnOnce(&nn::VarStore),
    ) -> Self {
        let vs = nn::VarStore::new(device);
        let mut net = nets::Ensemble::new(vs.root() / "critic", 2, in_dim, hidden, 1);
        init(&vs);
        let mut target_vs = nn::VarStore::new(device);
        let mut target = nets::Ensemble::new(target_vs.root() / "critic", 2, in_dim, hidden, 1);
        target_vs.copy(&vs).expect("same architecture");
        let opt = nets::Adam::new(&vs, lr);
        net.matmul = kind;
        target.matmul = kind;
        TwinCritics { vs, net, target_vs, target, opt }
    }

    /// Q' ← Polyak(Q).
    pub fn update_target(&self, tau: f64) {
        nets::polyak(&self.target_vs, &self.vs, tau);
    }

    /// The two stores under their checkpoint prefixes.
    pub fn stores(&self) -> [(&'static str, &nn::VarStore); 2] {
        [("critic", &self.vs), ("critic_target", &self.target_vs)]
    }

    pub fn load(&mut self, t: &BTreeMap<String, Tensor>) -> Result<(), StateError> {
        nets::load_named(&self.vs, "critic", t)?;
        nets::load_named(&self.target_vs, "critic_target", t)?;
        self.opt.load_state("critic_opt", t)
    }
}

/// The checkpoint prefix of the evaluation policy, for agents whose trained actor is not a
/// plain [`Actor`] (IQL's Gaussian, CQL's tanh-Gaussian): `policy.actor.l0.weight`, … hold the
/// deterministic actor that `darl eval` loads; agents without it are evaluated from `actor.*`.
pub const POLICY_PREFIX: &str = "policy";

/// `state` with the evaluation policy `actor` added under [`POLICY_PREFIX`].
pub(crate) fn with_policy(mut state: Vec<(String, Tensor)>, actor: &Actor) -> Vec<(String, Tensor)> {
    state.extend(nets::named(&actor.vs, POLICY_PREFIX));
    state
}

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

#[cfg(test)]
mod packing;
