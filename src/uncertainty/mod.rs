//! DARL's distance-aware uncertainty: features h(s, a) of the whole dataset in a KD-tree,
//! U(ŷ) = l_H · log R_k(ŷ) (Eq. 3) per query, the set-level estimator of Eq. 2, and the
//! calibrated form that drives truncation.
pub mod baselines;
mod device_knn;
mod features;
mod index;

use rand::seq::index::sample;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use tch::{Device, Kind, Tensor};

pub use device_knn::{DeviceKnn, TOLERANCE_ABS, TOLERANCE_REL};
pub use features::{AuthorsFeatureNet, FeatureNet, Features};
pub use index::{KnnIndex, Point};

use crate::config::FEATURE_DIM;

use crate::config::{Calibration, UncertaintyConfig};

/// Smallest distance fed to the logarithm (two identical points would give −∞).
const MIN_DISTANCE: f64 = 1e-6;

/// Why an estimator cannot be fitted.
#[derive(Debug, thiserror::Error)]
pub enum UncertaintyError {
    #[error("k-NN index needs more than k = {k} points, got {n}")]
    TooFewPoints { k: usize, n: usize },
    #[error("KD-tree construction failed: {0}")]
    Tree(String),
    #[error("two-point calibration: the out-of-distribution reference (actions + {ood_noise}·N(0,1), median R_k {r_ood:.4}) is not farther from the data than R_0 = {r0:.4}; raise uncertainty.ood_noise or use calibration: reference")]
    Calibration { ood_noise: f64, r_ood: f64, r0: f64 },
    #[error("{model}: {message}")]
    Baseline { model: &'static str, message: String },
}

/// DARL's distance-aware uncertainty (Eq. 3) for one dataset and seed: a fixed random feature
/// network h (darl's distance-preserving one, or the authors': `uncertainty.net`), a k-d tree
/// over h(s, a) of every dataset pair, and the calibration that maps U = l_H·log R_k (R_k: the
/// k-th-neighbour feature distance) to U_c, on which the drop rule acts. Deterministic in (dataset, config, seed), so it is rebuilt on resume.
pub struct DistanceUncertainty {
    pub net: Features,
    pub index: KnnIndex,
    /// log R_0: the zero point of U_c (`reference_quantile` of leave-one-out R_k).
    pub log_r0: f64,
    /// U_c = max(0, gain · (log R_k − log R_0)); set by the calibration (config::Calibration).
    pub gain: f64,
    pub l_h: f64,
    /// What the calibration measured, kept for diagnostics and the run log.
    pub reference: CalibrationStats,
    /// The same points on the training device, when it is CUDA ([`DeviceKnn`]): a step's
    /// query then stays on the device. None on CPU, where the tree is faster.
    pub device_index: Option<DeviceKnn>,
}

/// The reference distances a calibration was fitted on.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CalibrationStats {
    pub calibration: Calibration,
    /// R_0.
    pub r0: f64,
    /// Median leave-one-out R_k of the sampled dataset pairs.
    pub r_median: f64,
    /// Median R_k of the out-of-distribution reference (two-point only; NaN otherwise).
    pub r_ood: f64,
}

fn to_points(f: &Tensor) -> Vec<Point> {
    let f = f.to_device(Device::Cpu).to_kind(Kind::Float).contiguous();
    // A CPU, contiguous Float tensor converts; an empty Vec here would silently mean "no points".
    let flat = Vec::<f32>::try_from(f.flatten(0, 1)).expect("features are a CPU Float tensor [n, FEATURE_DIM]");
    flat.chunks_exact(FEATURE_DIM).map(|c| std::array::from_fn(|j| c[j])).collect()
}

impl DistanceUncertainty {
    /// Fits on dataset pairs: `states` (normalised) `[m, obs_dim]`, `actions` `[m, act_dim]`.
    pub fn fit(
        states: &Tensor,
        actions: &Tensor,
        cfg: &UncertaintyConfig,
        seed: u64,
    ) -> Result<Self, UncertaintyError> {
        let d_in = states.size()[1] + actions.size()[1];
        let device = states.device();
        let net = Features::new(d_in, cfg, seed, device);
        let m = states.size()[0];
        let mut points = Vec::with_capacity(m as usize);
        let chunk = 65_536;
        let mut start = 0;
        while start < m {
            let len = chunk.min(m - start);
            let x = Tensor::cat(&[states.narrow(0, start, len), actions.narrow(0, start, len)], 1);
            points.extend(to_points(&net.forward(&x)));
            start += len;
        }
        let index = KnnIndex::build(&points, cfg.k)?;
        // Reference scale: leave-one-out R_k of a seeded sample of dataset points.
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
        let n_ref = cfg.reference_samples.min(points.len());
        let pick_idx: Vec<i64> = sample(&mut rng, points.len(), n_ref).iter().map(|i| i as i64).collect();
        let picks: Vec<Point> = pick_idx.iter().map(|&i| points[i as usize]).collect();
        let mut r = index.kth_distance_loo(&picks);
        r.sort_by(|a, b| a.total_cmp(b));
        let at = |r: &[f32], q: f64| (r[((r.len() - 1) as f64 * q).round() as usize] as f64).max(MIN_DISTANCE);
        let (r0, r_median) = (at(&r, cfg.reference_quantile), at(&r, 0.5));
        let l_h = net.l_h() as f64;
        let (gain, r_ood) = match cfg.calibration {
            Calibration::Reference => (1.0, f64::NAN),
            Calibration::Shifted => (l_h, f64::NAN),
            Calibration::TwoPoint => {
                // The same sampled states, actions moved by b·N(0, 1) (seeded from the same stream).
                let idx = Tensor::from_slice(&pick_idx).to_device(device);
                let a = actions.index_select(0, &idx);
                let noise: Vec<f32> = (0..a.numel()).map(|_| rng.sample::<f32, _>(StandardNormal)).collect();
                let moved = &a + Tensor::from_slice(&noise).view(a.size().as_slice()).to_device(device) * cfg.ood_noise;
                let mut ro = index
                    .kth_distance(&to_points(&net.forward(&Tensor::cat(&[states.index_select(0, &idx), moved], 1))));
                ro.sort_by(|a, b| a.total_cmp(b));
                let r_ood = at(&ro, 0.5);
                if !(r_ood > r0 * 1.01) {
                    return Err(UncertaintyError::Calibration { ood_noise: cfg.ood_noise, r_ood, r0 });
                }
                (1.0 / (r_ood / r0).ln(), r_ood)
            }
        };
        let reference = CalibrationStats { calibration: cfg.calibration, r0, r_median, r_ood };
        let device_index = match device {
            Device::Cuda(_) => Some(DeviceKnn::new(&points, cfg.k, device)?),
            _ if cfg.device_knn => Some(DeviceKnn::new(&points, cfg.k, device)?),
            _ => None,
        };
        Ok(DistanceUncertainty { net, index, log_r0: r0.ln(), gain, l_h, reference, device_index })
    }

    /// The same estimator with its points also held as a [`DeviceKnn`] on `device` (what a
    /// CUDA fit does by itself), for a CPU test or bench of the device path.
    pub fn with_device_index(mut self, points: &[Point], device: Device) -> Result<Self, UncertaintyError> {
        self.device_index = Some(DeviceKnn::new(points, self.index.k, device)?);
        Ok(self)
    }

    /// h(s, a) of a batch, `[batch, FEATURE_DIM]` on the batch's device (no host copy).
    pub fn feature_tensor(&self, states: &Tensor, actions: &Tensor) -> Tensor {
        self.net.forward(&Tensor::cat(&[states, actions], 1))
    }

    /// R_k of a batch's targets, `[batch]` Float on the batch's device: by the [`DeviceKnn`]
    /// when there is one (no host round trip; exact R_k, which gives the same drop counts as the
    /// clamp), else by the tree's clamp(R_k, floor, ceiling) (squared bounds; (0, ∞) = exact).
    pub fn target_distances(&self, states: &Tensor, actions: &Tensor, floor_sq: f32, ceil_sq: f32) -> Tensor {
        match &self.device_index {
            Some(d) => {
                let f = crate::profile::stage("features", || self.feature_tensor(states, actions));
                crate::profile::stage("k-NN", || d.kth_distance(&f))
            }
            None => {
                let points = crate::profile::stage("features", || self.features(states, actions));
                let r = crate::profile::stage("k-NN", || self.index.kth_distance_clamped(&points, floor_sq, ceil_sq));
                Tensor::from_slice(&r).to_device(states.device())
            }
        }
    }

    /// h(s, a) of a batch as host points: the first half of the uncertainty path (the only
    /// device → host copy of a training step).
    pub fn features(&self, states: &Tensor, actions: &Tensor) -> Vec<Point> {
        to_points(&self.net.forward(&Tensor::cat(&[states, actions], 1)))
    }

    /// Eq. 3 from R_k values: U = l_H · log R_k, `[batch]` on `device`.
    pub fn raw_from_distances(&self, r: &[f32], device: Device) -> Tensor {
        self.raw_from_distance_tensor(&Tensor::from_slice(r).to_device(device))
    }

    /// The same from a `[batch]` Float tensor of R_k values (left unchanged).
    pub fn raw_from_distance_tensor(&self, r: &Tensor) -> Tensor {
        r.clamp_min(MIN_DISTANCE).log() * self.l_h
    }

    /// Eq. 3: U(ŷ) = l_H · log R_k(ŷ), `[batch]`.
    pub fn raw(&self, states: &Tensor, actions: &Tensor) -> Tensor {
        self.raw_from_distances(&self.index.kth_distance(&self.features(states, actions)), states.device())
    }

    /// The uncertainty that the drop function sees, from Eq. 3's U = l_H log R_k:
    /// U_c = max(0, gain · (U / l_H − log R_0)) = max(0, gain · log(R_k / R_0)); 0 for pairs at
    /// least as close to the data as the reference dataset point.
    pub fn calibrate(&self, raw: &Tensor) -> Tensor {
        ((raw / self.l_h - self.log_r0) * self.gain).clamp_min(0.0)
    }

    /// The inverse of [`Self::calibrate`] above 0: the R_k whose calibrated uncertainty is `u_c`,
    /// R_0·exp(u_c / gain).
    pub fn distance_at(&self, u_c: f64) -> f64 {
        (self.log_r0 + u_c / self.gain).exp()
    }

    /// Eq. 2: the set-level estimate (1/n) Σ_i l_H log R_k(y_i) for samples y_i ~ μ.
    pub fn set_level(&self, states: &Tensor, actions: &Tensor) -> f64 {
        self.raw(states, actions).mean(Kind::Float).double_value(&[])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn far_pairs_are_more_uncertain_than_near_ones() {
        tch::manual_seed(0);
        let cfg = UncertaintyConfig::default();
        let s = Tensor::randn([4000, 3], (Kind::Float, Device::Cpu));
        let a = (Tensor::randn([4000, 2], (Kind::Float, Device::Cpu)) * 0.1).clamp(-1.0, 1.0);
        let u = DistanceUncertainty::fit(&s, &a, &cfg, 1).unwrap();
        let near = u.raw(&s.narrow(0, 0, 200), &(a.narrow(0, 0, 200) + 0.01));
        let far = u.raw(&s.narrow(0, 0, 200), &(a.narrow(0, 0, 200) + 1.0));
        let (n, f) = (near.mean(Kind::Float).double_value(&[]), far.mean(Kind::Float).double_value(&[]));
        assert!(f > n + 1.0, "far {f} near {n}");
        // Calibrated: in-distribution ≈ 0, far clearly positive.
        let cn = u.calibrate(&near).mean(Kind::Float).double_value(&[]);
        let cf = u.calibrate(&far).mean(Kind::Float).double_value(&[]);
        assert!(cn < 0.5 && cf > 1.0, "calibrated near {cn} far {cf}");
        // distance_at inverts calibrate.
        for uc in [0.5, 1.05, 3.0] {
            let r = u.distance_at(uc) as f32;
            let back = u.calibrate(&u.raw_from_distances(&[r], Device::Cpu)).double_value(&[0]);
            assert!((back - uc).abs() < 1e-5, "{uc} -> {r} -> {back}");
        }
        // Eq. 2 agrees with the mean of Eq. 3.
        assert!((u.set_level(&s.narrow(0, 0, 200), &(a.narrow(0, 0, 200) + 1.0)) - f).abs() < 1e-6);
    }

    /// Each calibration puts U_c = 0 at R_0 and has its own gain: two-point reaches 1 at the
    /// out-of-distribution reference's median R_k, shifted grows l_H times faster than reference.
    #[test]
    fn calibrations_have_their_zero_points_and_gains() {
        tch::manual_seed(1);
        let s = Tensor::randn([3000, 3], (Kind::Float, Device::Cpu));
        let a = (Tensor::randn([3000, 2], (Kind::Float, Device::Cpu)) * 0.1).clamp(-1.0, 1.0);
        let fit = |calibration, q| {
            let cfg = UncertaintyConfig { calibration, reference_quantile: q, ..Default::default() };
            DistanceUncertainty::fit(&s, &a, &cfg, 1).unwrap()
        };
        let uc = |u: &DistanceUncertainty, r: f64| {
            u.calibrate(&u.raw_from_distances(&[r as f32], Device::Cpu)).double_value(&[0])
        };
        let two = fit(Calibration::TwoPoint, 0.5);
        let st = two.reference;
        assert!(st.r_ood > 2.0 * st.r0, "{st:?}");
        assert!((uc(&two, st.r0 * 0.5)).abs() < 1e-9, "below R_0 is 0");
        assert!((uc(&two, st.r_ood) - 1.0).abs() < 1e-4, "R_ood maps to 1: {}", uc(&two, st.r_ood));
        assert!((two.distance_at(1.0) / st.r_ood - 1.0).abs() < 1e-9);
        let (refm, sh) = (fit(Calibration::Reference, 0.5), fit(Calibration::Shifted, 0.5));
        assert_eq!(refm.reference.r0, sh.reference.r0);
        let r = st.r0 * 3.0;
        assert!((uc(&sh, r) - 8.0 * uc(&refm, r)).abs() < 1e-4);
        // A higher reference quantile moves the zero point out.
        assert!(fit(Calibration::Reference, 0.95).reference.r0 > refm.reference.r0);
    }

    /// With the authors' feature net the estimator still orders pairs by their distance from the
    /// data, and U = l_H·log R_k uses its 6 dims.
    #[test]
    fn the_authors_net_ranks_far_pairs_above_near_ones() {
        tch::manual_seed(0);
        let cfg = UncertaintyConfig { net: crate::config::FeatureNetKind::Authors, ..Default::default() };
        let s = Tensor::randn([4000, 3], (Kind::Float, Device::Cpu));
        let a = (Tensor::randn([4000, 2], (Kind::Float, Device::Cpu)) * 0.1).clamp(-1.0, 1.0);
        let u = DistanceUncertainty::fit(&s, &a, &cfg, 1).unwrap();
        assert!(matches!(u.net, Features::Authors(_)) && u.l_h == 6.0);
        let near = u.index.kth_distance(&u.features(&s.narrow(0, 0, 200), &(a.narrow(0, 0, 200) + 0.01)));
        let far = u.index.kth_distance(&u.features(&s.narrow(0, 0, 200), &(a.narrow(0, 0, 200) + 1.0)));
        let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
        assert!(mean(&far) > 2.0 * mean(&near), "far {} near {}", mean(&far), mean(&near));
        let uc = |r: &[f32]| u.calibrate(&u.raw_from_distances(r, Device::Cpu)).mean(Kind::Float).double_value(&[]);
        let (cn, cf) = (uc(&near), uc(&far));
        assert!(cn < 0.5 && cf > 0.5 && cf > 2.0 * cn, "calibrated near {cn} far {cf}");
    }

    #[test]
    fn two_point_refuses_a_reference_that_is_not_farther() {
        let s = Tensor::randn([500, 3], (Kind::Float, Device::Cpu));
        let a = Tensor::zeros([500, 2], (Kind::Float, Device::Cpu));
        let cfg = UncertaintyConfig { ood_noise: 1e-9, reference_samples: 200, ..Default::default() };
        let e = DistanceUncertainty::fit(&s, &a, &cfg, 0).err().expect("must refuse");
        assert!(matches!(e, UncertaintyError::Calibration { .. }) && e.to_string().contains("ood_noise"), "{e}");
    }
}
