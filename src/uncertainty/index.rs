//! The k-NN index over dataset features: a kiddo `ImmutableKdTree<f32, FEATURE_DIM>` built
//! once (Algorithm 1, lines 2–3) and queried in batches for the k-th neighbour's distance.
//! Identical points are stored once with a multiplicity (a KD-tree cannot split a pile of
//! equal points, and tabular data such as KDDCUP is full of them); the k-th distance counts
//! multiplicities, so it is exactly the k-th distance over the original points.
use std::collections::HashMap;
use std::num::NonZeroUsize;

use kiddo::batch::Executor;
use kiddo::{ImmutableKdTree, SquaredEuclidean};

/// l_H: the feature dimension the KD-tree is compiled for.
pub const FEATURE_DIM: usize = 8;

pub type Point = [f32; FEATURE_DIM];

pub struct KnnIndex {
    tree: ImmutableKdTree<f32, FEATURE_DIM>,
    /// Multiplicity of each distinct point (indexed by the tree's item).
    counts: Vec<u32>,
    pub m: usize,
    pub k: usize,
}

impl KnnIndex {
    pub fn build(points: &[Point], k: usize) -> Result<Self, String> {
        if points.len() <= k {
            return Err(format!("k-NN index needs more than k = {k} points, got {}", points.len()));
        }
        let mut seen: HashMap<[u32; FEATURE_DIM], usize> = HashMap::with_capacity(points.len());
        let (mut unique, mut counts) = (Vec::new(), Vec::new());
        for p in points {
            // −0.0 and 0.0 are the same point.
            let key = p.map(|v| if v == 0.0 { 0 } else { v.to_bits() });
            match seen.get(&key) {
                Some(&i) => counts[i] += 1,
                None => {
                    seen.insert(key, unique.len());
                    unique.push(*p);
                    counts.push(1u32);
                }
            }
        }
        let tree =
            ImmutableKdTree::new_from_slice(&unique).map_err(|e| format!("KD-tree construction failed: {e:?}"))?;
        Ok(KnnIndex { tree, counts, m: points.len(), k })
    }

    /// Euclidean distance from each query to its `nth`-nearest dataset point (1-based).
    fn nth_distance(&self, queries: &[Point], nth: usize) -> Vec<f32> {
        self.nth_distance_with(queries, nth, &Executor::parallel().with_default_static_chunking())
    }

    fn nth_distance_with(&self, queries: &[Point], nth: usize, ex: &Executor) -> Vec<f32> {
        let Some(n) = NonZeroUsize::new(nth) else {
            return vec![0.0; queries.len()];
        };
        // Static chunks over the rayon pool: ~15 % faster than adaptive splitting for batches
        // of a few hundred queries (measured: 8.6 vs 10.3 ms for 256 queries, m = 1M, 2 threads).
        let res = self.tree.query_batch(queries).with_executor(ex).nearest_n::<SquaredEuclidean<f32>>(n).execute();
        // The nth point counting multiplicities is among the nth nearest distinct ones.
        // SquaredEuclidean returns squared distances.
        (0..queries.len())
            .map(|i| {
                let mut seen = 0usize;
                for nb in res[i].iter() {
                    seen += self.counts[nb.item as usize] as usize;
                    if seen >= nth {
                        return nb.distance.max(0.0).sqrt();
                    }
                }
                res[i].last().map_or(f32::INFINITY, |nb| nb.distance.max(0.0).sqrt())
            })
            .collect()
    }

    /// R_k: distance to the k-th nearest neighbour, for points not in the dataset.
    pub fn kth_distance(&self, queries: &[Point]) -> Vec<f32> {
        self.nth_distance(queries, self.k)
    }

    /// max(R_k, √floor_sq) per query, exactly, and much faster than [`Self::kth_distance`]
    /// when most queries have R_k ≤ √floor_sq: for those a radius search stops as soon as it
    /// has counted k points inside the floor (it needs no ranking), and only the others get
    /// the full k-NN search. The training step uses it with the largest R_k whose drop count
    /// is still C_min (see `agents::darl::drop_floor_sq`), so the drop counts are unchanged.
    pub fn kth_distance_floored(&self, queries: &[Point], floor_sq: f32) -> Vec<f32> {
        if !(floor_sq > 0.0) {
            return self.kth_distance(queries);
        }
        let floor = floor_sq.sqrt();
        if floor.is_infinite() {
            return vec![floor; queries.len()];
        }
        let mut out = vec![floor; queries.len()];
        let (mut rest, mut rest_at) = (Vec::new(), Vec::new());
        for (i, q) in queries.iter().enumerate() {
            if !self.has_k_within(q, floor_sq) {
                rest.push(*q);
                rest_at.push(i);
            }
        }
        // A few stragglers are not worth the thread pool's start-up.
        let ex = if rest.len() < 64 { Executor::serial() } else { Executor::parallel().with_default_static_chunking() };
        for (i, r) in rest_at.into_iter().zip(self.nth_distance_with(&rest, self.k, &ex)) {
            out[i] = r;
        }
        out
    }

    /// Whether at least k dataset points (counting multiplicities) lie within √r_sq of `q`;
    /// stops at the k-th one found.
    fn has_k_within(&self, q: &Point, r_sq: f32) -> bool {
        let mut seen = 0usize;
        for nb in self.tree.query(q).within::<SquaredEuclidean<f32>>(r_sq).unsorted().iter() {
            seen += self.counts[nb.item as usize] as usize;
            if seen >= self.k {
                return true;
            }
        }
        false
    }

    /// Leave-one-out R_k for dataset points (their nearest neighbour is themselves).
    pub fn kth_distance_loo(&self, queries: &[Point]) -> Vec<f32> {
        self.nth_distance(queries, self.k + 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn brute_kth(points: &[Point], q: &Point, k: usize) -> f32 {
        let mut d: Vec<f32> =
            points.iter().map(|p| p.iter().zip(q).map(|(a, b)| (a - b) * (a - b)).sum::<f32>()).collect();
        d.sort_by(|a, b| a.partial_cmp(b).unwrap());
        d[k - 1].sqrt()
    }

    #[test]
    fn kth_neighbour_matches_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let pts: Vec<Point> = (0..3000).map(|_| std::array::from_fn(|_| rng.random_range(-1.0..1.0))).collect();
        let qs: Vec<Point> = (0..200).map(|_| std::array::from_fn(|_| rng.random_range(-1.5..1.5))).collect();
        for k in [1usize, 3, 10] {
            let idx = KnnIndex::build(&pts, k).unwrap();
            let got = idx.kth_distance(&qs);
            for (q, g) in qs.iter().zip(&got) {
                let want = brute_kth(&pts, q, k);
                assert!((g - want).abs() <= 1e-5 * want.max(1.0), "k={k}: {g} vs {want}");
            }
            // Leave-one-out on dataset points = the (k+1)-th neighbour, i.e. skip itself.
            let loo = idx.kth_distance_loo(&pts[..50]);
            for (p, g) in pts[..50].iter().zip(&loo) {
                assert!((g - brute_kth(&pts, p, k + 1)).abs() <= 1e-5);
            }
        }
    }

    #[test]
    fn duplicates_count_like_separate_points() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let base: Vec<Point> = (0..300).map(|_| std::array::from_fn(|_| rng.random_range(-1.0..1.0))).collect();
        // Each point 1–4 times.
        let pts: Vec<Point> = base.iter().enumerate().flat_map(|(i, p)| std::iter::repeat_n(*p, 1 + i % 4)).collect();
        let qs: Vec<Point> = (0..100).map(|_| std::array::from_fn(|_| rng.random_range(-1.2..1.2))).collect();
        for k in [1usize, 2, 5, 9] {
            let idx = KnnIndex::build(&pts, k).unwrap();
            assert_eq!(idx.m, pts.len());
            for (q, g) in qs.iter().zip(idx.kth_distance(&qs)) {
                let want = brute_kth(&pts, q, k);
                assert!((g - want).abs() <= 1e-5 * want.max(1.0), "k={k}: {g} vs {want}");
            }
            // A dataset point with ≥ k + 1 copies has leave-one-out distance 0.
            let loo = idx.kth_distance_loo(&pts[..60]);
            for (p, g) in pts[..60].iter().zip(&loo) {
                assert!((g - brute_kth(&pts, p, k + 1)).abs() <= 1e-5, "k={k}");
            }
        }
    }

    #[test]
    fn floored_query_is_max_of_brute_force_and_floor() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let base: Vec<Point> = (0..2000).map(|_| std::array::from_fn(|_| rng.random_range(-1.0..1.0))).collect();
        let pts: Vec<Point> = base.iter().enumerate().flat_map(|(i, p)| std::iter::repeat_n(*p, 1 + i % 3)).collect();
        // Queries near the data and far from it, so both branches run.
        let qs: Vec<Point> =
            (0..300).map(|i| std::array::from_fn(|_| rng.random_range(-1.0..1.0) * (1.0 + (i % 3) as f32))).collect();
        for k in [1usize, 5] {
            let idx = KnnIndex::build(&pts, k).unwrap();
            let exact: Vec<f32> = qs.iter().map(|q| brute_kth(&pts, q, k)).collect();
            let mut sorted = exact.clone();
            sorted.sort_by(|a, b| a.total_cmp(b));
            let quantile = |f: f64| sorted[((sorted.len() - 1) as f64 * f) as usize];
            for (i, floor) in [0.0, quantile(0.2), quantile(0.5), quantile(0.8), f32::INFINITY].into_iter().enumerate()
            {
                let got = idx.kth_distance_floored(&qs, floor * floor);
                let (mut below, mut above) = (0, 0);
                for (e, g) in exact.iter().zip(&got) {
                    let want = e.max(floor);
                    if want.is_infinite() {
                        assert_eq!(*g, want);
                        continue;
                    }
                    assert!((g - want).abs() <= 1e-5 * want.max(1.0), "k={k} floor={floor}: {g} vs {want}");
                    if *e <= floor {
                        below += 1
                    } else {
                        above += 1
                    }
                }
                if (1..=3).contains(&i) {
                    assert!(below >= 50 && above >= 50, "floor {floor}: {below} below, {above} above");
                }
            }
        }
    }

    #[test]
    fn too_few_points_is_an_error() {
        assert!(KnnIndex::build(&[[0.0; FEATURE_DIM]; 2], 2).is_err());
    }
}
