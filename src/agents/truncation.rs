//! The truncation decision, made once from a run's config: how many of the pooled N_C·N_A
//! target atoms each sample drops (Algorithm 1, line 7), and from what.
use tch::{Device, Kind, Tensor};

use crate::config::{Algo, Config, DropRule};
use crate::uncertainty::DistanceUncertainty;

/// What a run drops: nothing (n-darl, td3bc, bc), a fixed C (tqc) or an adaptive f(U) (darl).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Truncation {
    /// No atom dropped.
    None,
    /// The same C atoms for every sample (TQC).
    Fixed(i64),
    /// f(U) atoms between `c_min` and `c_max`, by `rule` at scale `eta`.
    Adaptive { rule: DropRule, eta: f64, c_min: i64, c_max: i64 },
}

impl Truncation {
    pub fn from_config(cfg: &Config) -> Self {
        let t = &cfg.truncation;
        match cfg.algo {
            Algo::Darl => Truncation::Adaptive { rule: t.rule, eta: t.eta, c_min: t.c_min, c_max: t.c_max },
            Algo::Tqc => Truncation::Fixed(t.c_min),
            Algo::NDarl | Algo::Td3bc | Algo::Bc | Algo::Iql | Algo::Cql => Truncation::None,
        }
    }

    /// Whether the drop count follows the uncertainty (then the run needs a fitted estimator).
    pub fn is_adaptive(&self) -> bool {
        matches!(self, Truncation::Adaptive { .. })
    }

    /// The fewest and the most atoms a sample drops.
    pub fn range(&self) -> (i64, i64) {
        match *self {
            Truncation::None => (0, 0),
            Truncation::Fixed(c) => (c, c),
            Truncation::Adaptive { c_min, c_max, .. } => (c_min, c_max),
        }
    }

    /// The squared R_k (floor, ceiling) outside which the drop count is settled at C_min / C_max,
    /// so an unlogged step may clamp its k-NN query to them ([`drop_floor_sq`], [`drop_ceil_sq`]).
    /// The bounds are exact for the log-distance rule; the linear rule (and no estimator) queries
    /// every distance exactly: (0, ∞).
    pub fn shortcut_bounds(&self, u: Option<&DistanceUncertainty>) -> (f32, f32) {
        match (*self, u) {
            (Truncation::Adaptive { rule: DropRule::LogDistance, eta, c_min, c_max }, Some(u)) => {
                (drop_floor_sq(u, eta, c_min, c_max), drop_ceil_sq(u, eta, c_min, c_max))
            }
            _ => (0.0, f32::INFINITY),
        }
    }

    /// The drop count of each of `b` targets, `[b]` Int64 on `device`, and for an adaptive rule
    /// the uncertainty it saw, for the logs: (Eq. 3's raw U = l_H log R_k, the rule's input: U_c
    /// for `log-distance`, the raw distance d for `linear-distance`), `[b]` each. `r` are the
    /// targets' k-th-neighbour feature distances, `[b]` Float (None without an estimator);
    /// `total` = N_C·N_A.
    pub fn drops(
        &self,
        u: Option<&DistanceUncertainty>,
        r: Option<&Tensor>,
        b: i64,
        total: i64,
        device: Device,
    ) -> (Tensor, Option<(Tensor, Tensor)>) {
        let (c_min, _) = self.range();
        let fixed = || Tensor::full([b], c_min, (Kind::Int64, device));
        match (*self, u, r) {
            (Truncation::Adaptive { rule, eta, c_min, c_max }, Some(u), Some(r)) => {
                // `[b]` distances on the device: Eq. 3 reads them, and the linear rule too.
                let d = r.to_device(device);
                let raw = u.raw_from_distance_tensor(&d);
                let (drop, seen) = match rule {
                    DropRule::LogDistance => {
                        let cal = u.calibrate(&raw);
                        (drop_counts(&cal, eta, c_min, c_max), cal)
                    }
                    DropRule::LinearDistance => (linear_drop_counts(&d, eta, c_min, c_max, total), d),
                };
                (drop, Some((raw, seen)))
            }
            _ => (fixed(), None),
        }
    }
}

/// Number of atoms to drop per sample: f(U) = clip(round(η·U), C_min, C_max), `[batch]` Int64.
pub fn drop_counts(u: &Tensor, eta: f64, c_min: i64, c_max: i64) -> Tensor {
    (u * eta).round().clamp(c_min as f64, c_max as f64).to_kind(Kind::Int64)
}

/// The DARL authors' drop rule from raw distances `d` `[batch]` (float32): of the `total`
/// pooled atoms keep the lowest ⌈(total − C_min) − (C_max − C_min)·clip(η·d, 0, 1)⌉ (their
/// float32 `arange(total) < cond` mask), so drop C_min + ⌊(C_max − C_min)·clip(η·d, 0, 1)⌋
/// up to float32 rounding; `[batch]` Int64.
pub fn linear_drop_counts(d: &Tensor, eta: f64, c_min: i64, c_max: i64, total: i64) -> Tensor {
    let x = (d.to_kind(Kind::Float) * eta).clamp(0.0, 1.0);
    let cond = (x * (c_max - c_min) as f64).neg() + (total - c_min) as f64; // float32, as theirs
    let keep = cond.ceil().clamp(0.0, total as f64).to_kind(Kind::Int64);
    keep.neg() + total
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::UncertaintyConfig;

    #[test]
    fn linear_drop_counts_equal_the_authors_mask() {
        // python (.venv torch, the rule as issue 37 reads the authors' code):
        //   d = torch.tensor([0.0, 0.001, 0.004, 0.0049, 0.005, 0.00333, 0.01, 0.5, 0.00499999])
        //   cond = -torch.clamp_(200.0 * d, 0, 1) * 100 + 200
        //   mask = (torch.arange(250).repeat(len(d), 1) < cond[:, None]).float()
        //   print((250 - mask.sum(1)).long().tolist())
        //   -> [50, 70, 130, 148, 150, 116, 150, 150, 149]
        let d = Tensor::from_slice(&[0.0f32, 0.001, 0.004, 0.0049, 0.005, 0.00333, 0.01, 0.5, 0.00499999]);
        let drop = linear_drop_counts(&d, 200.0, 50, 150, 250);
        assert_eq!(Vec::<i64>::try_from(&drop).unwrap(), vec![50, 70, 130, 148, 150, 116, 150, 150, 149]);
    }

    /// The device k-NN gives the tree's drop counts on a seeded batch of targets whose distances
    /// sit farther than the stated tolerance from every threshold of f(U).
    #[test]
    fn the_device_knn_gives_the_trees_drop_counts() {
        use crate::uncertainty::{TOLERANCE_ABS, TOLERANCE_REL};
        tch::manual_seed(6);
        let cpu = (Kind::Float, Device::Cpu);
        let s = Tensor::randn([6000, 4], cpu);
        let a = Tensor::rand([6000, 2], cpu) * 2.0 - 1.0;
        let u = DistanceUncertainty::fit(&s, &a, &UncertaintyConfig::default(), 2).unwrap();
        let pts = u.features(&s, &a);
        let u = u.with_device_index(&pts, Device::Cpu).unwrap();
        let (eta, c_min, c_max) = (10.0, 10, 60);
        let qs = s.narrow(0, 0, 512);
        let qa = &a.narrow(0, 0, 512) * Tensor::linspace(0.0, 5.0, 512, cpu).unsqueeze(1);
        let tree = u.index.kth_distance(&u.features(&qs, &qa));
        let dev = u.target_distances(&qs, &qa, 0.0, f32::INFINITY);
        // The batch: the targets whose R_k lies farther than the tolerance from every threshold
        // of f(U) (there the two may round to different sides; nearly all are kept).
        let thresholds: Vec<f32> = (c_min..c_max).map(|c| u.distance_at((c as f64 + 0.5) / eta) as f32).collect();
        let keep: Vec<i64> = (0..tree.len() as i64)
            .filter(|&i| {
                let r = tree[i as usize];
                thresholds.iter().all(|t| (r - t).abs() > 2.0 * (TOLERANCE_REL * t + TOLERANCE_ABS))
            })
            .collect();
        assert!(keep.len() >= 500, "{} of 512 kept", keep.len());
        let keep = Tensor::from_slice(&keep);
        let drops = |r: &Tensor| drop_counts(&u.calibrate(&u.raw_from_distance_tensor(r)), eta, c_min, c_max);
        let (want, got) = (drops(&Tensor::from_slice(&tree)), drops(&dev));
        let (want, got) = (want.index_select(0, &keep), got.index_select(0, &keep));
        assert_eq!(Vec::<i64>::try_from(&want).unwrap(), Vec::<i64>::try_from(&got).unwrap());
        // Not vacuous: the counts spread over the range.
        let between = want.gt(c_min).logical_and(&want.lt(c_max)).sum(Kind::Int64).int64_value(&[]);
        assert!(between > 50 && want.eq(c_min).sum(Kind::Int64).int64_value(&[]) > 20, "{between} between");
    }

    #[test]
    fn drop_counts_clip_and_round() {
        let u = Tensor::from_slice(&[-3.0f32, 0.04, 0.26, 10.0]);
        let d = Vec::<i64>::try_from(drop_counts(&u, 10.0, 1, 50)).unwrap();
        assert_eq!(d, vec![1, 1, 3, 50]);
    }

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
