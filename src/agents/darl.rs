//! DARL (Algorithm 1): adaptive truncated quantile critics driven by the distance-aware
//! uncertainty, with a TD3+BC actor. `n-darl` (no truncation) and `tqc` (fixed truncation)
//! share this code and differ only in how many target atoms are dropped.
use std::rc::Rc;

use tch::{Device, Kind, Tensor};

use super::losses::{
    drop_counts, quantile_huber_loss, quantile_huber_surrogate, quantile_midpoints, td3bc_actor_loss, truncated_target,
};
use super::truncation::Truncation;
use super::{percentile, ActorCritic, Agent, Batch, UpdateStats};
use crate::config::{Config, DropRule, QueryPoint};
use crate::uncertainty::DistanceUncertainty;

/// One packed member's own settings: its config (seed, η, C_min/C_max and algo may differ
/// between members), its estimator and the k-NN shortcut bounds derived from them.
struct Member {
    cfg: Config,
    /// What this member drops (made once from its config).
    truncation: Truncation,
    uncertainty: Option<Rc<DistanceUncertainty>>,
    /// Squared R_k below which f(U) = C_min ([`drop_floor_sq`]); 0 = always query exactly.
    floor_sq: f32,
    /// Squared R_k above which f(U) = C_max ([`drop_ceil_sq`]); ∞ = no ceiling.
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

/// The squared R_k whose calibrated uncertainty is `u_c`, if the real Eq. 3 → calibration →
/// f(U) path gives it `want` atoms (the check that makes the shortcut exact); else None.
fn checked_bound_sq(u: &DistanceUncertainty, u_c: f64, eta: f64, c_min: i64, c_max: i64, want: i64) -> Option<f32> {
    let r = (u.distance_at(u_c) as f32).min(f32::MAX.sqrt() / 2.0);
    let r_sq = r * r;
    // What the clamped query returns for a target settled at this bound.
    let drop = drop_counts(&u.calibrate(&u.raw_from_distances(&[r_sq.sqrt()], Device::Cpu)), eta, c_min, c_max);
    (r_sq.is_finite() && r_sq > 0.0 && drop.int64_value(&[0]) == want).then_some(r_sq)
}

/// The squared k-th-neighbour distance below which the drop count is C_min. f(U) is monotone
/// in R_k and constant (C_min) below R_0·exp((C_min + ½)/(η·gain)), so an unlogged training step
/// only needs max(R_k, floor) (`KnnIndex::kth_distance_clamped`). The floor sits 0.1 % inside
/// that bound and is checked through the pipeline itself; if the check fails, 0 (no floor).
pub fn drop_floor_sq(u: &DistanceUncertainty, eta: f64, c_min: i64, c_max: i64) -> f32 {
    checked_bound_sq(u, (c_min as f64 + 0.5) / eta - 1e-3, eta, c_min, c_max, c_min).unwrap_or(0.0)
}

/// The squared k-th-neighbour distance above which the drop count is C_max: f(U) reaches
/// C_max at U_c = (C_max − ½)/η, so an unlogged step only needs min(R_k, ceiling), and a far
/// target is settled by a radius search over the few points near it. The ceiling sits 0.1 %
/// outside that bound and is checked like the floor; ∞ if the check fails (no ceiling).
pub fn drop_ceil_sq(u: &DistanceUncertainty, eta: f64, c_min: i64, c_max: i64) -> f32 {
    if !(eta > 0.0) || c_max <= c_min {
        return f32::INFINITY;
    }
    checked_bound_sq(u, (c_max as f64 - 0.5) / eta + 1e-3, eta, c_min, c_max, c_max).unwrap_or(f32::INFINITY)
}

impl Darl {
    /// `cfgs[s]` and `estimators[s]` belong to member s; `nets` already holds every member's
    /// initial weights (see [`super::build`]). The shared hyperparameters come from `cfgs[0]`.
    pub fn new(
        cfgs: &[Config],
        nets: ActorCritic,
        estimators: Vec<Option<Rc<DistanceUncertainty>>>,
        device: Device,
    ) -> Self {
        let taus = quantile_midpoints(cfgs[0].critic.n_quantiles, device);
        let members = cfgs
            .iter()
            .zip(estimators)
            .map(|(cfg, uncertainty)| {
                let truncation = Truncation::from_config(cfg);
                // The exact k-NN shortcut bounds hold for the log-distance rule; the linear rule
                // queries every distance exactly.
                let (floor_sq, ceil_sq) = match (truncation, &uncertainty) {
                    (Truncation::Adaptive { rule: DropRule::LogDistance, eta, c_min, c_max }, Some(u)) => {
                        (drop_floor_sq(u, eta, c_min, c_max), drop_ceil_sq(u, eta, c_min, c_max))
                    }
                    _ => (0.0, f32::INFINITY),
                };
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

    fn update(&mut self, batch: &Batch, step: u64, log: bool) -> Option<Vec<UpdateStats>> {
        let (cfg, n) = (&self.members[0].cfg, &mut self.nets);
        let (a, c) = (&cfg.actor, &cfg.critic);
        let s = self.members.len() as i64;
        let b = batch.obs.size()[0] / s; // rows per member
        let rows = |t: &Tensor, i: usize| t.narrow(0, i as i64 * b, b);
        let c_min_all = self.members.iter().map(|m| m.truncation.range().0).min().unwrap_or(0);
        let total = c.n_critics * c.n_quantiles;

        // --- Critic loss (Eq. 4) against the adaptive truncated target ---
        let next_a =
            tch::no_grad(|| n.smoothed_target_action(&batch.next_obs, &batch.noise, a.policy_noise, a.noise_clip));
        // U(s', π(s')) for each target (Algorithm 1, line 6; `query: target` uses a' instead):
        // features on the device, the k-NN query on the host, per member. Unlogged steps need
        // only clamp(R_k, floor, ceiling): the same drop counts.
        let needs_pi =
            self.members.iter().any(|m| m.uncertainty.is_some() && m.cfg.uncertainty.query == QueryPoint::Policy);
        let pi_next = needs_pi.then(|| tch::no_grad(|| n.actor.forward(&batch.next_obs)));
        let dist: Vec<Option<Vec<f32>>> = self
            .members
            .iter()
            .enumerate()
            .map(|(i, m)| {
                m.uncertainty.as_ref().map(|u| {
                    let query_a = match (&m.cfg.uncertainty.query, &pi_next) {
                        (QueryPoint::Policy, Some(pi)) => pi,
                        _ => &next_a,
                    };
                    let (floor_sq, ceil_sq) = if log { (0.0, f32::INFINITY) } else { (m.floor_sq, m.ceil_sq) };
                    let points = tch::no_grad(|| u.features(&rows(&batch.next_obs, i), &rows(query_a, i)));
                    u.index.kth_distance_clamped(&points, floor_sq, ceil_sq)
                })
            })
            .collect();
        let next_atoms =
            tch::no_grad(|| n.critic_target.forward_members(&Tensor::cat(&[&batch.next_obs, &next_a], 1), s)); // [S·B, N_C, N_A]
        let pred = n.critic.forward_members(&Tensor::cat(&[&batch.obs, &batch.actions], 1), s); // [S·B, N_C, N_A]
        let (target, mask, unc, drop) = tch::no_grad(|| {
            let mut unc = Vec::new(); // per member: (raw U, calibrated U_c), `[B]` each
            let mut drops = Vec::new();
            for (m, r) in self.members.iter().zip(&dist) {
                // f(U) atoms dropped per sample (line 7), by the member's truncation.
                let (drop, u) =
                    m.truncation.drops(m.uncertainty.as_deref(), r.as_deref(), b, total, batch.obs.device());
                drops.push(drop);
                unc.push(u);
            }
            let drop = Tensor::cat(&drops, 0); // [S·B]
            let (target, mask) =
                truncated_target(&next_atoms, &drop, &batch.reward, &batch.terminal, c.gamma, c_min_all);
            (target, mask, unc, drop)
        });
        // Eq. 4's gradient in closed form (the pairwise loss's gradient; see losses.rs), line 8.
        let surrogate = quantile_huber_surrogate(&pred, &target, &mask, &self.taus, c.kappa, s, c.loss_norm);
        n.critic_opt.backward_step(&surrogate);

        // --- Actor loss (Eq. 1), delayed (line 9); then the target update ---
        if step.is_multiple_of(a.policy_delay) {
            n.critic_vs.freeze();
            let pi = n.actor.forward(&batch.obs);
            let atoms = n.critic.forward_members(&Tensor::cat(&[&batch.obs, &pi], 1), s); // [S·B, N_C, N_A]
            let q = atoms.mean_dim([1i64, 2].as_slice(), false, Kind::Float); // [S·B]
            let (actor_loss, lambda) = td3bc_actor_loss(&q, &pi, &batch.actions, a.alpha, s); // [S] each
            n.actor_opt.backward_step(&actor_loss.sum(Kind::Float));
            n.critic_vs.unfreeze();
            n.update_targets(c.tau);
            n.last_actor = Some((actor_loss.detach(), lambda));
        }
        if !log {
            return None;
        }
        let share = |t: Tensor| t.to_kind(Kind::Float).mean(Kind::Float).double_value(&[]);
        let stats = self
            .members
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let (c_min, c_max) = m.truncation.range();
                // This member's own target width (its C_min), as in a single run.
                let (tg, mk) =
                    (rows(&target, i).narrow(1, 0, total - c_min), rows(&mask, i).narrow(1, 0, total - c_min));
                let critic_loss =
                    tch::no_grad(|| quantile_huber_loss(&rows(&pred, i), &tg, &mk, &self.taus, c.kappa, c.loss_norm));
                let dr = rows(&drop, i);
                let d = dr.to_kind(Kind::Float);
                let mut st = UpdateStats {
                    critic_loss: critic_loss.double_value(&[]),
                    actor_loss: self.nets.last_actor_stats(i as i64).0,
                    q_mean: rows(&pred, i).mean(Kind::Float).double_value(&[]),
                    lambda: self.nets.last_actor_stats(i as i64).1,
                    drop_mean: d.mean(Kind::Float).double_value(&[]),
                    drop_p05: percentile(&d, 0.05),
                    drop_p50: percentile(&d, 0.5),
                    drop_p95: percentile(&d, 0.95),
                    drop_max: d.max().double_value(&[]),
                    drop_at_min: share(dr.eq(c_min)),
                    drop_at_max: share(dr.eq(c_max)),
                    ..UpdateStats::nan()
                };
                if let Some((raw, cal)) = &unc[i] {
                    st.u_raw_mean = raw.mean(Kind::Float).double_value(&[]);
                    st.u_mean = cal.mean(Kind::Float).double_value(&[]);
                    st.u_p50 = percentile(cal, 0.5);
                    st.u_p95 = percentile(cal, 0.95);
                    st.u_p99 = percentile(cal, 0.99);
                }
                st
            })
            .collect();
        Some(stats)
    }

    super::agent_state_via_nets!();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::UncertaintyConfig;

    #[test]
    fn floored_query_gives_the_exact_drop_counts() {
        tch::manual_seed(4);
        let cpu = (Kind::Float, Device::Cpu);
        let s = Tensor::randn([5000, 4], cpu);
        let a = Tensor::rand([5000, 2], cpu) * 2.0 - 1.0;
        let u = DistanceUncertainty::fit(&s, &a, &UncertaintyConfig::default(), 2).unwrap();
        let (eta, c_min, c_max) = (10.0, 10, 60);
        let floor_sq = drop_floor_sq(&u, eta, c_min, c_max);
        assert!(floor_sq > 0.0);
        // Query actions from in-distribution to far outside, so every drop count range occurs.
        let qs = s.narrow(0, 0, 600);
        let qa = &a.narrow(0, 0, 600) * Tensor::linspace(0.0, 6.0, 600, cpu).unsqueeze(1);
        let points = u.features(&qs, &qa);
        let drops = |r: Vec<f32>| drop_counts(&u.calibrate(&u.raw_from_distances(&r, Device::Cpu)), eta, c_min, c_max);
        let exact = drops(u.index.kth_distance(&points));
        let floored = drops(u.index.kth_distance_floored(&points, floor_sq));
        assert_eq!(Vec::<i64>::try_from(&exact).unwrap(), Vec::<i64>::try_from(&floored).unwrap());
        let ceil_sq = drop_ceil_sq(&u, eta, c_min, c_max);
        assert!(ceil_sq.is_finite() && ceil_sq > floor_sq);
        let clamped = drops(u.index.kth_distance_clamped(&points, floor_sq, ceil_sq));
        assert_eq!(Vec::<i64>::try_from(&exact).unwrap(), Vec::<i64>::try_from(&clamped).unwrap());
        let at_max = exact.eq(c_max).sum(Kind::Int64).int64_value(&[]);
        assert!(at_max > 20, "{at_max} of 600 queries at C_max");
        // The ceiling is tight: 1 % below it the count is C_max − 1.
        assert_eq!(drops(vec![ceil_sq.sqrt() * 0.99]).int64_value(&[0]), c_max - 1);
        let at_min = exact.eq(c_min).sum(Kind::Int64).int64_value(&[]);
        assert!(at_min > 50 && at_min < 550, "{at_min} of 600 queries at C_min");
        // The floor is tight: 1 % above it the count is already C_min + 1.
        assert_eq!(drops(vec![floor_sq.sqrt() * 1.01]).int64_value(&[0]), c_min + 1);
        // η = 0 drops C_min whatever U is: the floor is as large as it can be.
        assert!(drop_floor_sq(&u, 0.0, c_min, c_max) > 1e30);
    }
}

#[cfg(test)]
mod equivalence {
    use super::*;
    use std::collections::BTreeMap;

    /// The floored k-NN query is an optimisation only: an agent that queries every R_k exactly
    /// ends up with bit-identical parameters.
    #[test]
    fn training_with_the_floored_query_is_bit_identical() {
        let yaml = "algo: darl\ntask: hopper-medium-v2\nseed: 0\n\
            train: {steps: 40, batch_size: 64}\n\
            actor: {hidden: [32, 32]}\ncritic: {n_critics: 3, n_quantiles: 5, hidden: [32, 32]}\n\
            truncation: {eta: 10.0, c_min: 2, c_max: 12}\n";
        let cfg = Config::from_yaml(yaml, std::path::Path::new("t.yaml")).unwrap();
        let cpu = (Kind::Float, Device::Cpu);
        tch::manual_seed(9);
        let (m, od, ad) = (4000, 5, 2);
        let s = Tensor::randn([m, od], cpu);
        // Narrow behaviour actions, so a fresh policy's actions are partly out of distribution.
        let a = Tensor::randn([m, ad], cpu) * 0.1;
        let make = || {
            let u = DistanceUncertainty::fit(&s, &a, &cfg.uncertainty, 0).unwrap();
            let nets = ActorCritic::new(&cfg, 1, od, ad, 1.0, cfg.critic.n_quantiles, Device::Cpu);
            Darl::new(std::slice::from_ref(&cfg), nets, vec![Some(Rc::new(u))], Device::Cpu)
        };
        // Same start: the second agent loads the first one's state (the global libtorch
        // generator is shared with tests running on other threads).
        let (mut fast, mut exact) = (make(), make());
        let start: BTreeMap<String, Tensor> = fast.state(0).into_iter().collect();
        exact.load_state(0, &start).unwrap();
        assert!(fast.members[0].floor_sq > 0.0 && fast.members[0].ceil_sq.is_finite());
        exact.members[0].floor_sq = 0.0;
        exact.members[0].ceil_sq = f32::INFINITY;
        let mut drops = Vec::new();
        for step in 0..40u64 {
            let idx = Tensor::randint(m, [64], (Kind::Int64, Device::Cpu));
            let batch = Batch {
                obs: s.index_select(0, &idx),
                actions: a.index_select(0, &idx),
                reward: Tensor::randn([64], cpu),
                next_obs: s.index_select(0, &idx.roll([1], [0])),
                terminal: Tensor::zeros([64], cpu),
                noise: Tensor::randn([64, ad], cpu),
            };
            let _ = fast.update(&batch, step, false);
            if let Some(st) = exact.update(&batch, step, step % 5 == 0) {
                drops.push((st[0].drop_mean, st[0].u_p50, st[0].drop_at_max));
            }
        }
        for ((name, x), (_, y)) in fast.state(0).iter().zip(exact.state(0).iter()) {
            assert!(x.equal(y), "{name} differs");
        }
        // Not vacuous: in one batch, most targets at C_min (U_c below (C_min + ½)/η: floor hits)
        // and some above it (full searches).
        assert!(drops.iter().any(|(d, p50, _)| *d > 2.0 && *p50 < 0.25), "(drop mean, U_c median, at C_max) {drops:?}");
        // ... and some at C_max (ceiling hits).
        assert!(drops.iter().any(|(_, _, m)| *m > 0.0), "{drops:?}");
    }
}

#[cfg(test)]
mod pytorch {
    use super::*;
    use crate::agents::losses::linear_drop_counts;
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
        let nets = ActorCritic::new(&cfg, 1, od, ad, 1.0, cfg.critic.n_quantiles, Device::Cpu);
        let mut agent = Darl::new(std::slice::from_ref(&cfg), nets, vec![Some(u.clone())], Device::Cpu);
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
        let peer = run_peer("--check-update", &npz);
        assert_updates_match(&start, &weights(&agent), &peer);
    }

    /// A minibatch of `b` dataset pairs with random rewards, 20 % terminals and smoothing
    /// noise; next states are the drawn states shifted by one.
    fn random_batch(s: &Tensor, a: &Tensor, b: i64) -> Batch {
        let cpu = (Kind::Float, Device::Cpu);
        let idx = Tensor::randint(s.size()[0], [b], (Kind::Int64, Device::Cpu));
        Batch {
            obs: s.index_select(0, &idx),
            actions: a.index_select(0, &idx),
            reward: Tensor::randn([b], cpu),
            next_obs: s.index_select(0, &idx.roll([1], [0])),
            terminal: Tensor::rand([b], cpu).lt(0.2).to_kind(Kind::Float),
            noise: Tensor::randn([b, a.size()[1]], cpu),
        }
    }

    /// Appends update `step`'s minibatch (and `extra` tensors) to the peer's input as
    /// `b{step}.{field}`.
    fn push_batch(npz: &mut Vec<(String, Tensor)>, step: u64, batch: &Batch, extra: &[(&str, &Tensor)]) {
        let fields = [
            ("obs", &batch.obs),
            ("actions", &batch.actions),
            ("reward", &batch.reward),
            ("next_obs", &batch.next_obs),
            ("terminal", &batch.terminal),
        ];
        for (f, t) in fields.iter().chain(extra) {
            npz.push((format!("b{step}.{f}"), t.copy()));
        }
    }

    /// The weights (no optimiser state, no stats) of a single-run agent, as copies.
    fn weights(ag: &Darl) -> BTreeMap<String, Tensor> {
        let is_weight = |k: &str| !k.contains("_opt.") && !k.starts_with("stats.");
        ag.state(0).into_iter().filter(|(k, _)| is_weight(k)).map(|(k, t)| (k, t.copy())).collect()
    }

    /// Runs `bench/peer_pytorch.py MODE IN OUT` on the tensors and returns its weights.
    fn run_peer(mode: &str, npz: &[(String, Tensor)]) -> BTreeMap<String, Tensor> {
        let dir = tempfile::tempdir().unwrap();
        let (inp, out) = (dir.path().join("in.npz"), dir.path().join("out.npz"));
        Tensor::write_npz(&npz.iter().map(|(k, t)| (k.as_str(), t)).collect::<Vec<_>>(), &inp).unwrap();
        let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("bench/peer_pytorch.py");
        let o = std::process::Command::new(crate::python::interpreter())
            .arg(&script)
            .arg(mode)
            .args([&inp, &out])
            .output()
            .expect("run the .venv interpreter");
        assert!(o.status.success(), "peer {mode}: {}", String::from_utf8_lossy(&o.stderr));
        Tensor::read_npz(&out).unwrap().into_iter().collect()
    }

    /// Every weight's total update (end − start) equals the peer's within 0.1 % of the step plus
    /// 4 float32 ulps of the weight, and every weight moved.
    fn assert_updates_match(
        start: &BTreeMap<String, Tensor>,
        end: &BTreeMap<String, Tensor>,
        peer: &BTreeMap<String, Tensor>,
    ) {
        assert_eq!(peer.keys().collect::<Vec<_>>(), end.keys().collect::<Vec<_>>());
        for (k, ours) in end {
            // Compare the updates themselves (end − start), so the check is as tight as the
            // steps are small: Adam moves a weight by ~lr per step.
            let (d_ours, d_peer) = (ours - &start[k], &peer[k] - &start[k]);
            let moved = d_ours.abs().max().double_value(&[]);
            let diff = (&d_ours - &d_peer).abs().max().double_value(&[]);
            // Tolerance: 0.1 % of the step, plus a few float32 ulps of the weights themselves.
            let ulps = 4.0 * f32::EPSILON as f64 * ours.abs().max().double_value(&[]);
            assert!(moved > 0.0, "{k} did not move");
            assert!(diff <= 1e-3 * moved + ulps, "{k}: update differs from PyTorch's by {diff:e} (moved {moved:e})");
        }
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
        let nets = ActorCritic::new(&cfg, 1, od, ad, 1.0, cfg.critic.n_quantiles, Device::Cpu);
        let mut agent = Darl::new(std::slice::from_ref(&cfg), nets, vec![Some(u.clone())], Device::Cpu);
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
        let peer = run_peer("--check-update-authors", &npz);
        assert_updates_match(&start, &weights(&agent), &peer);
    }
}
