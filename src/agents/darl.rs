//! DARL (Algorithm 1): adaptive truncated quantile critics driven by the distance-aware
//! uncertainty, with a TD3+BC actor. `n-darl` (no truncation) and `tqc` (fixed truncation)
//! share this code and differ only in how many target atoms are dropped.
use std::rc::Rc;

use tch::{Device, Kind, Tensor};

use super::losses::{
    quantile_huber_loss, quantile_huber_surrogate, quantile_midpoints, td3bc_actor_loss, truncated_target,
};
use super::truncation::Truncation;
use super::{percentile, ActorCritic, Agent, Batch, UpdateStats};
use crate::config::{Config, QueryPoint};
use crate::profile::stage;
use crate::uncertainty::DistanceUncertainty;

/// One packed member's own settings: its config (seed, η, C_min/C_max and algo may differ
/// between members), its estimator and the k-NN shortcut bounds derived from them.
struct Member {
    cfg: Config,
    /// What this member drops (made once from its config).
    truncation: Truncation,
    uncertainty: Option<Rc<DistanceUncertainty>>,
    /// Squared R_k below which f(U) = C_min, and above which f(U) = C_max
    /// ([`Truncation::shortcut_bounds`]); (0, ∞) = always query exactly.
    floor_sq: f32,
    ceil_sq: f32,
}

/// DARL for S packed members (S = 1: a single run). Batches are member-major `[S·B, …]`.
pub struct Darl {
    members: Vec<Member>,
    /// Critic atoms `[S·B, N_C, N_A]` (member-major rows).
    nets: ActorCritic,
    /// τ_j = (j + 0.5)/N_A, `[N_A]`.
    taus: Tensor,
}

impl Darl {
    /// `cfgs[s]`, `truncations[s]` (its rule, built once by [`super::build`]) and
    /// `estimators[s]` belong to member s; `nets` already holds every member's initial weights. The shared hyperparameters come from `cfgs[0]`.
    pub fn new(
        cfgs: &[Config],
        nets: ActorCritic,
        truncations: Vec<Truncation>,
        estimators: Vec<Option<Rc<DistanceUncertainty>>>,
        device: Device,
    ) -> Self {
        let taus = quantile_midpoints(cfgs[0].critic.n_quantiles, device);
        let members = cfgs
            .iter()
            .zip(truncations.into_iter().zip(estimators))
            .map(|(cfg, (truncation, uncertainty))| {
                let (floor_sq, ceil_sq) = truncation.shortcut_bounds(uncertainty.as_deref());
                Member { cfg: cfg.clone(), truncation, uncertainty, floor_sq, ceil_sq }
            })
            .collect();
        Darl { members, nets, taus }
    }
}

impl Agent for Darl {
    fn members(&self) -> usize {
        self.members.len()
    }

    /// Algorithm 1's lines 5–10 for every member at once, in the paper's order: the target
    /// (a', U, f(U), the truncated atoms), Eq. 4's critic step, Eq. 1's delayed actor step, the
    /// Polyak update.
    fn update(&mut self, batch: &Batch, step: u64, log: bool) -> Option<Vec<UpdateStats>> {
        let Darl { members, nets: n, taus } = self;
        let (a, c) = (&members[0].cfg.actor, &members[0].cfg.critic);
        let s = members.len() as i64;
        let b = batch.obs.size()[0] / s; // rows per member
        let total = c.n_critics * c.n_quantiles; // pooled atoms N_C·N_A

        // --- The target (lines 5–7): a' = π_target(s') + clipped noise, U, f(U), truncation ---
        let next_a = stage("target action", || {
            tch::no_grad(|| n.smoothed_target_action(&batch.next_obs, &batch.noise, a.policy_noise, a.noise_clip))
        });
        let dist = knn_distances(members, n, batch, &next_a, log); // per member: R_k `[B]`
        let next_atoms = stage("target critics", || {
            tch::no_grad(|| n.critic_target.forward_members(&Tensor::cat(&[&batch.next_obs, &next_a], 1), s))
        }); // [S·B, N_C, N_A]
        let pred =
            stage("critic forward", || n.critic.forward_members(&Tensor::cat(&[&batch.obs, &batch.actions], 1), s)); // [S·B, N_C, N_A]
        let (drop, unc) =
            stage("drop counts", || tch::no_grad(|| member_drops(members, &dist, b, total, batch.obs.device()))); // [S·B]
        let c_min_all = members.iter().map(|m| m.truncation.range().0).min().unwrap_or(0);
        let (target, mask) = stage("sort and truncation", || {
            tch::no_grad(|| truncated_target(&next_atoms, &drop, &batch.reward, &batch.terminal, c.gamma, c_min_all))
        }); // [S·B, N_C·N_A − C_min] each

        // --- Critic loss (Eq. 4), line 8: the pairwise loss's gradient in closed form ---
        let surrogate =
            stage("critic loss", || quantile_huber_surrogate(&pred, &target, &mask, taus, c.kappa, s, c.loss_norm));
        stage("critic backward + Adam", || n.critic_opt.backward_step(&surrogate));

        // --- Actor loss (Eq. 1), delayed (line 9); then the target update (line 10) ---
        if step.is_multiple_of(a.policy_delay) {
            stage("actor (forward, backward, Adam)", || {
                n.critic_vs.freeze();
                let pi = n.actor.forward(&batch.obs);
                let atoms = n.critic.forward_members(&Tensor::cat(&[&batch.obs, &pi], 1), s); // [S·B, N_C, N_A]
                let q = atoms.mean_dim([1i64, 2].as_slice(), false, Kind::Float); // [S·B]
                let (actor_loss, lambda) = td3bc_actor_loss(&q, &pi, &batch.actions, a.alpha, s); // [S] each
                n.actor_opt.backward_step(&actor_loss.sum(Kind::Float));
                n.critic_vs.unfreeze();
                n.last_actor = Some((actor_loss.detach(), lambda));
            });
            stage("Polyak", || n.update_targets(c.tau));
        }
        log.then(|| {
            stage("logging", || {
                logged_stats(
                    members,
                    n,
                    taus,
                    &Step { pred: &pred, target: &target, mask: &mask, drop: &drop, unc: &unc, b },
                )
            })
        })
    }

    super::agent_state_via_nets!();
}

/// Each member's k-th-neighbour feature distance R_k of its targets (Algorithm 1, line 6;
/// `[B]` per member, None without an estimator): features of (s', π(s')) — or of (s', a') with
/// `query: target` — on the device, the k-NN query on the host (on CUDA, on the device:
/// [`DistanceUncertainty::target_distances`]). Unlogged host queries need only
/// clamp(R_k, floor, ceiling), which gives the same drop counts.
fn knn_distances(
    members: &[Member],
    n: &ActorCritic,
    batch: &Batch,
    next_a: &Tensor,
    log: bool,
) -> Vec<Option<Tensor>> {
    let b = batch.obs.size()[0] / members.len() as i64;
    let rows = |t: &Tensor, i: usize| t.narrow(0, i as i64 * b, b);
    let needs_pi = members.iter().any(|m| m.uncertainty.is_some() && m.cfg.uncertainty.query == QueryPoint::Policy);
    let pi_next = needs_pi.then(|| stage("features", || tch::no_grad(|| n.actor.forward(&batch.next_obs))));
    let distances = |(i, m): (usize, &Member)| {
        m.uncertainty.as_ref().map(|u| {
            let query_a = match (&m.cfg.uncertainty.query, &pi_next) {
                (QueryPoint::Policy, Some(pi)) => pi,
                _ => next_a,
            };
            let (floor_sq, ceil_sq) = if log { (0.0, f32::INFINITY) } else { (m.floor_sq, m.ceil_sq) };
            tch::no_grad(|| u.target_distances(&rows(&batch.next_obs, i), &rows(query_a, i), floor_sq, ceil_sq))
        })
    };
    members.iter().enumerate().map(distances).collect()
}

/// Per member, the uncertainty its rule saw: (raw U, the rule's input), `[B]` each.
type SeenUncertainty = Option<(Tensor, Tensor)>;

/// f(U) atoms dropped per target (line 7) by each member's truncation, `[S·B]` Int64, and
/// what each member's rule saw (for the logs).
fn member_drops(
    members: &[Member],
    dist: &[Option<Tensor>],
    b: i64,
    total: i64,
    device: Device,
) -> (Tensor, Vec<SeenUncertainty>) {
    let (drops, unc): (Vec<Tensor>, Vec<SeenUncertainty>) = members
        .iter()
        .zip(dist)
        .map(|(m, r)| m.truncation.drops(m.uncertainty.as_deref(), r.as_ref(), b, total, device))
        .unzip();
    (Tensor::cat(&drops, 0), unc)
}

/// One update's tensors that the logged stats read.
struct Step<'a> {
    /// `[S·B, N_C, N_A]`.
    pred: &'a Tensor,
    /// `[S·B, N_C·N_A − min C_min]` each.
    target: &'a Tensor,
    mask: &'a Tensor,
    /// `[S·B]`.
    drop: &'a Tensor,
    unc: &'a [SeenUncertainty],
    /// Rows per member.
    b: i64,
}

/// Each member's logged row: its critic loss over its own target width (its C_min, as in a
/// single run), its last actor step, and its drop and uncertainty distributions.
fn logged_stats(members: &[Member], n: &ActorCritic, taus: &Tensor, t: &Step) -> Vec<UpdateStats> {
    let c = &members[0].cfg.critic;
    let total = c.n_critics * c.n_quantiles;
    let rows = |x: &Tensor, i: usize| x.narrow(0, i as i64 * t.b, t.b);
    let share = |x: Tensor| x.to_kind(Kind::Float).mean(Kind::Float).double_value(&[]);
    let member = |(i, m): (usize, &Member)| {
        let (c_min, c_max) = m.truncation.range();
        let (tg, mk) = (rows(t.target, i).narrow(1, 0, total - c_min), rows(t.mask, i).narrow(1, 0, total - c_min));
        let critic_loss = tch::no_grad(|| quantile_huber_loss(&rows(t.pred, i), &tg, &mk, taus, c.kappa, c.loss_norm));
        let dr = rows(t.drop, i);
        let d = dr.to_kind(Kind::Float);
        let (actor_loss, lambda) = n.last_actor_stats(i as i64);
        let mut st = UpdateStats {
            critic_loss: critic_loss.double_value(&[]),
            actor_loss,
            q_mean: rows(t.pred, i).mean(Kind::Float).double_value(&[]),
            lambda,
            drop_mean: d.mean(Kind::Float).double_value(&[]),
            drop_p05: percentile(&d, 0.05),
            drop_p50: percentile(&d, 0.5),
            drop_p95: percentile(&d, 0.95),
            drop_max: d.max().double_value(&[]),
            drop_at_min: share(dr.eq(c_min)),
            drop_at_max: share(dr.eq(c_max)),
            ..UpdateStats::nan()
        };
        if let Some((raw, cal)) = &t.unc[i] {
            st.u_raw_mean = raw.mean(Kind::Float).double_value(&[]);
            st.u_mean = cal.mean(Kind::Float).double_value(&[]);
            st.u_p50 = percentile(cal, 0.5);
            st.u_p95 = percentile(cal, 0.95);
            st.u_p99 = percentile(cal, 0.99);
        }
        st
    };
    members.iter().enumerate().map(member).collect()
}

#[cfg(test)]
mod equivalence {
    use super::*;
    use std::collections::BTreeMap;

    /// The small DARL these tests train, seeded: its config and a dataset whose narrow behaviour
    /// actions leave a fresh policy's actions partly out of distribution.
    fn setup(seed: i64) -> (Config, Tensor, Tensor) {
        let yaml = "algo: darl\ntask: hopper-medium-v2\nseed: 0\n\
            train: {steps: 40, batch_size: 64}\n\
            actor: {hidden: [32, 32]}\ncritic: {n_critics: 3, n_quantiles: 5, hidden: [32, 32]}\n\
            truncation: {eta: 10.0, c_min: 2, c_max: 12}\n";
        let cfg = Config::from_yaml(yaml, std::path::Path::new("t.yaml")).unwrap();
        tch::manual_seed(seed);
        let s = Tensor::randn([4000, 5], (Kind::Float, Device::Cpu));
        let a = Tensor::randn([4000, 2], (Kind::Float, Device::Cpu)) * 0.1;
        (cfg, s, a)
    }

    /// 64 dataset pairs with random rewards, no terminals, smoothing noise; next states are the
    /// drawn states shifted by one.
    fn batch(s: &Tensor, a: &Tensor) -> Batch {
        let cpu = (Kind::Float, Device::Cpu);
        let idx = Tensor::randint(s.size()[0], [64], (Kind::Int64, Device::Cpu));
        Batch {
            obs: s.index_select(0, &idx),
            actions: a.index_select(0, &idx),
            reward: Tensor::randn([64], cpu),
            next_obs: s.index_select(0, &idx.roll([1], [0])),
            terminal: Tensor::zeros([64], cpu),
            noise: Tensor::randn([64, a.size()[1]], cpu),
        }
    }

    /// An agent on (s, a), its estimator optionally also on a [`crate::uncertainty::DeviceKnn`]
    /// (`uncertainty.device_knn`, the CUDA path's query, here on CPU).
    fn agent(cfg: &Config, s: &Tensor, a: &Tensor, device_index: bool) -> Darl {
        let mut unc = cfg.uncertainty.clone();
        unc.device_knn = device_index;
        let u = DistanceUncertainty::fit(s, a, &unc, 0).unwrap();
        assert_eq!(u.device_index.is_some(), device_index);
        single(cfg, s.size()[1], a.size()[1], Rc::new(u))
    }

    /// A one-member agent with fresh networks and the estimator `u`.
    pub(super) fn single(cfg: &Config, od: i64, ad: i64, u: Rc<DistanceUncertainty>) -> Darl {
        let nets = ActorCritic::new(cfg, 1, od, ad, 1.0, cfg.critic.n_quantiles, Device::Cpu);
        Darl::new(std::slice::from_ref(cfg), nets, vec![Truncation::from_config(cfg)], vec![Some(u)], Device::Cpu)
    }

    fn assert_same_state(x: &Darl, y: &Darl) {
        for ((name, a), (_, b)) in x.state(0).iter().zip(y.state(0).iter()) {
            assert!(a.equal(b), "{name} differs");
        }
    }

    /// The floored k-NN query is an optimisation only: an agent that queries every R_k exactly
    /// ends up with bit-identical parameters.
    #[test]
    fn training_with_the_floored_query_is_bit_identical() {
        let (cfg, s, a) = setup(9);
        // Same start: the second agent loads the first one's state (the global libtorch
        // generator is shared with tests running on other threads).
        let (mut fast, mut exact) = (agent(&cfg, &s, &a, false), agent(&cfg, &s, &a, false));
        let start: BTreeMap<String, Tensor> = fast.state(0).into_iter().collect();
        exact.load_state(0, &start).unwrap();
        assert!(fast.members[0].floor_sq > 0.0 && fast.members[0].ceil_sq.is_finite());
        exact.members[0].floor_sq = 0.0;
        exact.members[0].ceil_sq = f32::INFINITY;
        let mut drops = Vec::new();
        for step in 0..40u64 {
            let b = batch(&s, &a);
            let _ = fast.update(&b, step, false);
            if let Some(st) = exact.update(&b, step, step % 5 == 0) {
                drops.push((st[0].drop_mean, st[0].u_p50, st[0].drop_at_max));
            }
        }
        assert_same_state(&fast, &exact);
        // Not vacuous: in one batch, most targets at C_min (U_c below (C_min + ½)/η: floor hits)
        // and some above it (full searches).
        assert!(drops.iter().any(|(d, p50, _)| *d > 2.0 && *p50 < 0.25), "(drop mean, U_c median, at C_max) {drops:?}");
        // ... and some at C_max (ceiling hits).
        assert!(drops.iter().any(|(_, _, m)| *m > 0.0), "{drops:?}");
    }

    /// A step that queries the device k-NN (what a CUDA run does) trains exactly as one that
    /// queries the tree, here on CPU: R_k only sets the drop counts, and they agree (40 steps,
    /// the floored-and-ceiled tree query against the device's exact one).
    #[test]
    fn training_through_the_device_knn_is_bit_identical() {
        let (cfg, s, a) = setup(10);
        let (mut tree, mut dev) = (agent(&cfg, &s, &a, false), agent(&cfg, &s, &a, true));
        let start: BTreeMap<String, Tensor> = tree.state(0).into_iter().collect();
        dev.load_state(0, &start).unwrap();
        let mut spread = false;
        for step in 0..40u64 {
            let b = batch(&s, &a);
            let _ = tree.update(&b, step, false);
            if let Some(st) = dev.update(&b, step, step % 5 == 0) {
                spread |= st[0].drop_mean > 2.0 && st[0].drop_at_max < 1.0;
            }
        }
        assert_same_state(&tree, &dev);
        assert!(spread, "no logged step had drop counts above C_min: the comparison is vacuous");
    }
}

#[cfg(test)]
mod pytorch {
    use super::*;
    use crate::agents::golden::{assert_updates_match, push_batch, random_batch, run_peer};
    use crate::agents::truncation::{drop_counts, linear_drop_counts};
    use std::collections::BTreeMap;

    /// Golden check against PyTorch: four DARL updates (critic every step; actor and Polyak
    /// every second), from the same weights, minibatches, smoothing noise and adaptive drop
    /// counts, equal plain PyTorch autograd of the pairwise quantile Huber loss (Eq. 4) and the
    /// TD3+BC actor loss (Eq. 1) with torch.optim.Adam (`bench/peer_pytorch.py --check-update`):
    /// every tensor's total update within 0.1 % plus 4 float32 ulps. darl's critic gradient is
    /// a closed form, so this is what shows it is the loss's. (Checked by hand: one more dropped
    /// atom, or α × 1.01, in the peer makes it fail.)
    #[test]
    fn one_update_equals_pytorch_autograd() {
        let yaml = "algo: darl\ntask: hopper-medium-v2\nseed: 0\ntrain: {steps: 2, batch_size: 64}\n\
            actor: {hidden: [16, 16]}\ncritic: {n_critics: 3, n_quantiles: 5, hidden: [16, 16]}\n\
            truncation: {eta: 10.0, c_min: 2, c_max: 12}\n";
        let cfg = Config::from_yaml(yaml, std::path::Path::new("t.yaml")).unwrap();
        let cpu = (Kind::Float, Device::Cpu);
        let (m, od, ad, b) = (2000i64, 5i64, 2i64, 64i64);
        let (s, a) = (Tensor::randn([m, od], cpu), Tensor::randn([m, ad], cpu) * 0.1);
        let u = Rc::new(DistanceUncertainty::fit(&s, &a, &cfg.uncertainty, 0).unwrap());
        let mut agent = super::equivalence::single(&cfg, od, ad, u.clone());
        let start = weights(&agent);
        let mut npz: Vec<(String, Tensor)> = start.iter().map(|(k, t)| (k.clone(), t.shallow_clone())).collect();
        npz.push(("c_min".into(), Tensor::from(2i64)));
        npz.push(("c_max".into(), Tensor::from(12i64)));
        let mut above_min = 0;
        for step in 1..=4u64 {
            let batch = random_batch(&s, &a, b);
            // The drop counts this update uses: U(s', π(s')) through the exact query.
            let pi = tch::no_grad(|| agent.nets.actor.forward(&batch.next_obs));
            let r = u.index.kth_distance(&tch::no_grad(|| u.features(&batch.next_obs, &pi)));
            let drop = drop_counts(&u.calibrate(&u.raw_from_distances(&r, Device::Cpu)), 10.0, 2, 12);
            above_min += drop.gt(2).sum(Kind::Int64).int64_value(&[]);
            push_batch(&mut npz, step, &batch, &[("noise", &batch.noise), ("drop", &drop)]);
            agent.update(&batch, step, false);
        }
        assert!(above_min > 5, "only {above_min} targets above C_min: the adaptive part is not exercised");
        let peer = run_peer("peer_pytorch.py", "--check-update", &npz);
        assert_updates_match(&start, &weights(&agent), &peer);
    }

    /// The weights (no optimiser state, no stats) of a single-run agent, as copies.
    fn weights(ag: &Darl) -> BTreeMap<String, Tensor> {
        let is_weight = |k: &str| !k.contains("_opt.") && !k.starts_with("stats.");
        ag.state(0).into_iter().filter(|(k, _)| is_weight(k)).map(|(k, t)| (k, t.copy())).collect()
    }

    /// Golden check of the DARL authors' rule (issue 37's reading of their code) against PyTorch
    /// (`bench/peer_pytorch.py --check-update-authors`, written from that description): four
    /// updates from the same weights and minibatches, with the nearest-neighbour distances d of
    /// (s', π_target(s')) that darl's index returns. The peer forms the mask itself from d
    /// (⌈(N − C_min) − (C_max − C_min)·clip(η·d, 0, 1)⌉ of the N pooled atoms kept), averages
    /// the loss over all N atoms and uses π_target(s') with no noise, so a change to the rule, the
    /// loss normalisation or the target makes the updates differ. Tolerance as in
    /// [`one_update_equals_pytorch_autograd`].
    #[test]
    fn one_update_under_the_authors_rule_equals_pytorch() {
        let cpu = (Kind::Float, Device::Cpu);
        let (m, od, ad, b, c_min, c_max) = (2000i64, 5i64, 2i64, 64i64, 3i64, 9i64);
        let (s, a) = (Tensor::randn([m, od], cpu), Tensor::randn([m, ad], cpu) * 0.1);
        let base = |eta: f64| {
            format!(
                "algo: darl\ntask: hopper-medium-v2\nseed: 0\ntrain: {{steps: 2, batch_size: 64}}\n\
                 actor: {{hidden: [16, 16], policy_noise: 0.0}}\n\
                 critic: {{n_critics: 3, n_quantiles: 5, hidden: [16, 16], loss_norm: all}}\n\
                 truncation: {{rule: linear-distance, eta: {eta}, c_min: {c_min}, c_max: {c_max}}}\n\
                 uncertainty: {{k: 1, query: target}}\n"
            )
        };
        let probe = Config::from_yaml(&base(1.0), std::path::Path::new("t.yaml")).unwrap();
        let u = Rc::new(DistanceUncertainty::fit(&s, &a, &probe.uncertainty, 0).unwrap());
        // η from the data's own scale: η·d = ½ at the median leave-one-out distance, so the drop
        // counts spread over the range.
        let loo = u.index.kth_distance_loo(&u.features(&s.narrow(0, 0, 500), &a.narrow(0, 0, 500)));
        let eta = 0.5 / percentile(&Tensor::from_slice(&loo), 0.5);
        let cfg = Config::from_yaml(&base(eta), std::path::Path::new("t.yaml")).unwrap();
        let mut agent = super::equivalence::single(&cfg, od, ad, u.clone());
        let start = weights(&agent);
        let mut npz: Vec<(String, Tensor)> = start.iter().map(|(k, t)| (k.clone(), t.shallow_clone())).collect();
        npz.push(("c_min".into(), Tensor::from(c_min)));
        npz.push(("c_max".into(), Tensor::from(c_max)));
        npz.push(("eta".into(), Tensor::from(eta)));
        let total = cfg.critic.n_critics * cfg.critic.n_quantiles;
        let mut between = 0;
        for step in 1..=4u64 {
            // (Its smoothing noise is ignored at policy_noise 0; the peer never sees it.)
            let batch = random_batch(&s, &a, b);
            let target_a = tch::no_grad(|| agent.nets.actor_target.forward(&batch.next_obs));
            let d = u.index.kth_distance(&tch::no_grad(|| u.features(&batch.next_obs, &target_a)));
            let drop = linear_drop_counts(&Tensor::from_slice(&d), eta, c_min, c_max, total);
            between += drop.gt(c_min).logical_and(&drop.lt(c_max)).sum(Kind::Int64).int64_value(&[]);
            push_batch(&mut npz, step, &batch, &[("dist", &Tensor::from_slice(&d))]);
            agent.update(&batch, step, false);
        }
        assert!(between > 20, "only {between} targets strictly between C_min and C_max: the rule is not exercised");
        let peer = run_peer("peer_pytorch.py", "--check-update-authors", &npz);
        assert_updates_match(&start, &weights(&agent), &peer);
    }
}
