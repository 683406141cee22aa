//! An exact k-NN on the training device: the k-th-neighbour distance R_k from a batch of
//! target features to every dataset feature by chunked matrix products and a k-smallest
//! selection, so a CUDA step never copies its features to the host for a KD-tree query.
//!
//! Layout: the dataset's features `[m, FEATURE_DIM]` and their squared norms `[m]`, Float64 on
//! the device (duplicates kept, so multiplicities count as in [`super::KnnIndex`]). A query
//! batch `[q, FEATURE_DIM]` gives `[q]` distances.
//!
//! Arithmetic: d² = |x|² + |p|² − 2 x·p in float64, clamped at 0, for float32 features. Against
//! the KD-tree's float32 Σ (x_i − p_i)², the two differ by at most
//! - the tree's rounding: (FEATURE_DIM + 2)·2⁻²⁴ ≈ 6·10⁻⁷ of d² (3·10⁻⁷ of d), and
//! - this form's cancellation: a few 2⁻⁵³·(|x|² + |p|²) of d², i.e. ≲ 10⁻⁷·√(|x|² + |p|²)
//!   of d (≲ 10⁻⁶ for features of norm ≤ 10; duplicates, d = 0 in the tree, land there).
//!
//! so [`TOLERANCE_REL`]·d + [`TOLERANCE_ABS`] bounds |R_k(tree) − R_k(device)| with room.
use tch::{Device, Kind, Tensor};

use super::{Point, UncertaintyError};
use crate::config::FEATURE_DIM;

/// Relative part of the stated agreement with the KD-tree (see the module doc).
pub const TOLERANCE_REL: f32 = 1e-6;
/// Absolute part (features of norm ≤ 10).
pub const TOLERANCE_ABS: f32 = 1e-6;

/// Dataset rows per chunk on CPU: `[q, CHUNK]` float64 distances at a time (64 MiB for q = 256).
const CHUNK: i64 = 32_768;
/// On CUDA, fewer and larger chunks (512 MiB for q = 256).
const CHUNK_CUDA: i64 = 262_144;

/// The dataset's features on a device, for exact k-th-neighbour distances.
pub struct DeviceKnn {
    /// `[m, FEATURE_DIM]` Float64.
    points: Tensor,
    /// `[m]` Float64: |p|².
    sq_norms: Tensor,
    pub k: usize,
}

impl DeviceKnn {
    pub fn new(points: &[Point], k: usize, device: Device) -> Result<Self, UncertaintyError> {
        if points.len() <= k {
            return Err(UncertaintyError::TooFewPoints { k, n: points.len() });
        }
        let flat: Vec<f32> = points.iter().flatten().copied().collect();
        let p = Tensor::from_slice(&flat).view([points.len() as i64, FEATURE_DIM as i64]).to_kind(Kind::Double);
        let p = p.to_device(device);
        let sq_norms = p.square().sum_dim_intlist([1i64].as_slice(), false, Kind::Double);
        Ok(DeviceKnn { points: p, sq_norms, k })
    }

    /// Rows indexed.
    pub fn len(&self) -> usize {
        self.points.size()[0] as usize
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// R_k of each query, `queries` `[q, FEATURE_DIM]` (any float kind, on this index's
    /// device) → `[q]` Float on that device.
    pub fn kth_distance(&self, queries: &Tensor) -> Tensor {
        let x = queries.to_kind(Kind::Double);
        let x_sq = x.square().sum_dim_intlist([1i64].as_slice(), true, Kind::Double); // [q, 1]
        let x_neg2 = &x * -2.0;
        let (m, k) = (self.points.size()[0], self.k as i64);
        let chunk = if self.points.device().is_cuda() { CHUNK_CUDA } else { CHUNK };
        let mut best: Option<Tensor> = None; // [q, ≤ k] the smallest d² so far, ascending
        let mut start = 0;
        while start < m {
            let len = chunk.min(m - start);
            let p = self.points.narrow(0, start, len); // [len, D]
                                                       // |x|² + |p|² − 2 x·pᵀ: one broadcast sum, one addmm into it, clamped in place.
            let base = &x_sq + self.sq_norms.narrow(0, start, len).unsqueeze(0); // [q, len]
            let mut d2 = base.addmm(&x_neg2, &p.transpose(0, 1));
            let _ = d2.clamp_min_(0.0);
            let (v, _) = d2.topk(k.min(len), 1, false, true);
            best = Some(match best {
                None => v,
                Some(b) => {
                    let both = Tensor::cat(&[b, v], 1);
                    let keep = k.min(both.size()[1]);
                    both.topk(keep, 1, false, true).0
                }
            });
            start += len;
        }
        let best = best.expect("m > k ≥ 1 rows, so at least one chunk");
        best.select(1, k - 1).sqrt().to_kind(Kind::Float)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uncertainty::KnnIndex;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn tensor(points: &[Point]) -> Tensor {
        let flat: Vec<f32> = points.iter().flatten().copied().collect();
        Tensor::from_slice(&flat).view([points.len() as i64, FEATURE_DIM as i64])
    }

    /// The tree's and the device's R_k agree within the stated tolerance, query by query.
    fn assert_agree(points: &[Point], queries: &[Point], k: usize) -> Vec<(f32, f32)> {
        let tree = KnnIndex::build(points, k).unwrap();
        let dev = DeviceKnn::new(points, k, Device::Cpu).unwrap();
        let want = tree.kth_distance(queries);
        let got = Vec::<f32>::try_from(dev.kth_distance(&tensor(queries))).unwrap();
        for (i, (w, g)) in want.iter().zip(&got).enumerate() {
            assert!((w - g).abs() <= TOLERANCE_REL * w + TOLERANCE_ABS, "k={k} query {i}: tree {w} device {g}");
        }
        want.into_iter().zip(got).collect()
    }

    #[test]
    fn equals_the_tree_on_random_points_across_chunks() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // More rows than one chunk, so the k-smallest merge across chunks runs.
        let pts: Vec<Point> =
            (0..CHUNK as usize + 5_000).map(|_| std::array::from_fn(|_| rng.random_range(-2.0..2.0))).collect();
        let qs: Vec<Point> = (0..256).map(|_| std::array::from_fn(|_| rng.random_range(-3.0..3.0))).collect();
        for k in [1usize, 5, 10] {
            assert_agree(&pts, &qs, k);
        }
    }

    /// Duplicates and ties: repeated points count once each (R_k = 0 when a query sits on ≥ k
    /// copies), and equal distances from a grid.
    #[test]
    fn equals_the_tree_with_duplicates_and_ties() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let base: Vec<Point> = (0..500).map(|_| std::array::from_fn(|_| rng.random_range(-1.0..1.0))).collect();
        let mut pts: Vec<Point> =
            base.iter().enumerate().flat_map(|(i, p)| std::iter::repeat_n(*p, 1 + i % 4)).collect();
        // A lattice: many exactly equal distances from its centre.
        for i in 0..6 {
            for j in 0..6 {
                let mut p = [0.0f32; FEATURE_DIM];
                (p[0], p[1]) = (i as f32 * 0.25, j as f32 * 0.25);
                pts.push(p);
            }
        }
        let mut qs: Vec<Point> = base[..100].to_vec(); // on the data, 1–4 copies
        qs.push([0.0; FEATURE_DIM]);
        let mut c = [0.0f32; FEATURE_DIM];
        (c[0], c[1]) = (0.625, 0.625);
        qs.push(c);
        qs.extend((0..100).map(|_| std::array::from_fn(|_| rng.random_range(-1.5..1.5))));
        for k in [1usize, 2, 3, 5] {
            let pairs = assert_agree(&pts, &qs, k);
            // Not vacuous: some queries sit on ≥ k copies (exactly 0 in the tree).
            if k <= 2 {
                assert!(pairs.iter().any(|(w, _)| *w == 0.0), "k={k}");
            }
        }
    }

    /// On real features (darl's feature net over a generated hopper set's pairs, when the file
    /// is present; else a synthetic stand-in of the same sizes) the two agree as well.
    #[test]
    fn equals_the_tree_on_features_of_real_pairs() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/hopper-random-gen-v2.hdf5");
        let (s, a) = match crate::data::load(&path) {
            Ok(d) => {
                let n = 40_000usize.min(d.rows());
                let s =
                    Tensor::from_slice(&d.observations.data[..n * d.obs_dim()]).view([n as i64, d.obs_dim() as i64]);
                let a = Tensor::from_slice(&d.actions.data[..n * d.act_dim()]).view([n as i64, d.act_dim() as i64]);
                (s, a)
            }
            Err(_) => {
                tch::manual_seed(5);
                (
                    Tensor::randn([40_000, 11], (Kind::Float, Device::Cpu)),
                    Tensor::rand([40_000, 3], (Kind::Float, Device::Cpu)) * 2.0 - 1.0,
                )
            }
        };
        let cfg = crate::config::UncertaintyConfig::default();
        let u = crate::uncertainty::DistanceUncertainty::fit(&s, &a, &cfg, 0).unwrap();
        let pts = u.features(&s, &a);
        let noisy = (a.narrow(0, 0, 256) + Tensor::randn([256, a.size()[1]], (Kind::Float, Device::Cpu)) * 0.3)
            .clamp(-1.0, 1.0);
        let qs = u.features(&s.narrow(0, 0, 256), &noisy);
        assert_agree(&pts, &qs, cfg.k);
    }
}
