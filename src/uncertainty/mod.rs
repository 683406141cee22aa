//! DARL's distance-aware uncertainty: features h(s, a) of the whole dataset in a KD-tree,
//! U(ŷ) = l_H · log R_k(ŷ) (Eq. 3) per query, the set-level estimator of Eq. 2, and the
//! calibrated form that drives truncation.
pub mod baselines;
pub mod features;
pub mod index;

use rand::seq::index::sample;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tch::{Device, Kind, Tensor};

pub use features::FeatureNet;
pub use index::{KnnIndex, Point, FEATURE_DIM};

use crate::config::UncertaintyConfig;

/// Smallest distance fed to the logarithm (two identical points would give −∞).
const MIN_DISTANCE: f64 = 1e-6;

pub struct DistanceUncertainty {
    pub net: FeatureNet,
    pub index: KnnIndex,
    /// l_H · log R_ref, R_ref the `reference_quantile` of leave-one-out R_k over dataset points.
    pub u_ref: f64,
    pub l_h: f64,
}

fn to_points(f: &Tensor) -> Vec<Point> {
    let f = f.to_device(Device::Cpu).to_kind(Kind::Float).contiguous();
    let flat = Vec::<f32>::try_from(f.flatten(0, 1)).unwrap_or_default();
    flat.chunks_exact(FEATURE_DIM).map(|c| std::array::from_fn(|j| c[j])).collect()
}

impl DistanceUncertainty {
    /// Fits on dataset pairs: `states` (normalised) `[m, obs_dim]`, `actions` `[m, act_dim]`.
    pub fn fit(states: &Tensor, actions: &Tensor, cfg: &UncertaintyConfig, seed: u64) -> Result<Self, String> {
        let d_in = states.size()[1] + actions.size()[1];
        let device = states.device();
        let net =
            FeatureNet::new(d_in, FEATURE_DIM as i64, cfg.layers, cfg.spectral_bound, cfg.power_iters, seed, device);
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
        let picks: Vec<Point> = sample(&mut rng, points.len(), n_ref).iter().map(|i| points[i]).collect();
        let mut r = index.kth_distance_loo(&picks);
        r.sort_by(|a, b| a.total_cmp(b));
        let q = ((r.len() - 1) as f64 * cfg.reference_quantile).round() as usize;
        let r_ref = (r[q] as f64).max(MIN_DISTANCE);
        let l_h = FEATURE_DIM as f64;
        Ok(DistanceUncertainty { net, index, u_ref: l_h * r_ref.ln(), l_h })
    }

    /// h(s, a) of a batch as host points: the first half of the uncertainty path (the only
    /// device → host copy of a training step).
    pub fn features(&self, states: &Tensor, actions: &Tensor) -> Vec<Point> {
        to_points(&self.net.forward(&Tensor::cat(&[states, actions], 1)))
    }

    /// Eq. 3 from R_k values: U = l_H · log R_k, `[batch]` on `device`.
    pub fn raw_from_distances(&self, r: &[f32], device: Device) -> Tensor {
        Tensor::from_slice(r).to_device(device).clamp_min(MIN_DISTANCE).log() * self.l_h
    }

    /// Eq. 3: U(ŷ) = l_H · log R_k(ŷ), `[batch]`.
    pub fn raw(&self, states: &Tensor, actions: &Tensor) -> Tensor {
        self.raw_from_distances(&self.index.kth_distance(&self.features(states, actions)), states.device())
    }

    /// The scale-free uncertainty that the drop function sees: max(0, (U − U_ref) / l_H) =
    /// max(0, log(R_k / R_ref)); 0 for pairs as close to the data as a typical dataset point.
    pub fn calibrate(&self, raw: &Tensor) -> Tensor {
        ((raw - self.u_ref) / self.l_h).clamp_min(0.0)
    }

    /// The inverse of [`Self::calibrate`] above 0: the R_k whose calibrated uncertainty is `u_c`,
    /// R_ref·exp(u_c).
    pub fn distance_at(&self, u_c: f64) -> f64 {
        (self.u_ref / self.l_h + u_c).exp()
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
}
