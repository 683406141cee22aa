//! The k-NN index over dataset features: a kiddo `ImmutableKdTree<f32, FEATURE_DIM>` built
//! once (Algorithm 1, lines 2–3) and queried in batches for the k-th neighbour's distance.
//! Identical points are stored once with a multiplicity (a KD-tree cannot split a pile of
//! equal points, and tabular data such as KDDCUP is full of them); the k-th distance counts
//! multiplicities, so it is exactly the k-th distance over the original points.
use std::collections::HashMap;
use std::num::NonZeroUsize;

use kiddo::batch::Executor;
use kiddo::{Eytzinger, KdTree, SquaredEuclidean, VecOfArenas};

/// l_H: the feature dimension the KD-tree is compiled for (a config constant).
use crate::config::FEATURE_DIM;

pub type Point = [f32; FEATURE_DIM];

/// Points per leaf of the tree: 64 rather than kiddo's default 32, which with the one-pass
/// clamp measured faster on 1M 8-d points (fewer, longer SIMD leaf scans for the same ball).
/// The tree's shape changes no value: queries are exact, and their squared distances are
/// computed point by point in either layout.
const BUCKET: usize = 64;

/// kiddo's immutable tree (`ImmutableKdTree`'s Eytzinger stems and arena leaves) with leaves
/// of [`BUCKET`] points instead of its default 32.
type Tree = KdTree<f32, u32, Eytzinger, VecOfArenas<f32, u32, FEATURE_DIM, BUCKET>, FEATURE_DIM, BUCKET>;

/// An exact k-nearest-neighbour index over feature points (kiddo's `ImmutableKdTree`, squared
/// Euclidean distances), with the clamped queries that let an unlogged training step stop once
/// a target's drop count is settled. Tested against brute force.
pub struct KnnIndex {
    tree: Tree,
    /// Multiplicity of each distinct point (indexed by the tree's item).
    counts: Vec<u32>,
    pub m: usize,
    pub k: usize,
}

impl KnnIndex {
    pub fn build(points: &[Point], k: usize) -> Result<Self, super::UncertaintyError> {
        if points.len() <= k {
            return Err(super::UncertaintyError::TooFewPoints { k, n: points.len() });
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
        let tree = Tree::new_from_slice(&unique).map_err(|e| super::UncertaintyError::Tree(format!("{e:?}")))?;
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

    /// max(R_k, floor) per query: `kth_distance_clamped` with no ceiling.
    pub fn kth_distance_floored(&self, queries: &[Point], floor_sq: f32) -> Vec<f32> {
        self.kth_distance_clamped(queries, floor_sq, f32::INFINITY)
    }

    /// clamp(R_k, floor, ceiling) per query, exactly, where `floor_sq` / `ceil_sq` are the
    /// squared bounds (0 / ∞ = none). A query with ≥ k points within the floor gets the floor
    /// (a radius search that stops at the k-th point); every other query gets one k-NN search
    /// pruned at the ceiling, and the ceiling when fewer than k points lie within it. On real
    /// data (hopper / halfcheetah random-gen sets, a trained actor's targets, one thread) this
    /// measured 15–25 % faster than a separate ceiling radius test followed by an unbounded
    /// k-NN search for the queries between the bounds, with the same results. The queries run
    /// on rayon's pool when it has more than one thread.
    pub fn kth_distance_clamped(&self, queries: &[Point], floor_sq: f32, ceil_sq: f32) -> Vec<f32> {
        let use_floor = floor_sq > 0.0;
        let use_ceil = ceil_sq.is_finite() && ceil_sq > floor_sq.max(0.0);
        if !use_floor && !use_ceil {
            return self.kth_distance(queries);
        }
        let floor = floor_sq.max(0.0).sqrt();
        if floor.is_infinite() {
            return vec![floor; queries.len()];
        }
        let (ceil, radius_sq) = if use_ceil { (ceil_sq.sqrt(), ceil_sq) } else { (f32::INFINITY, f32::INFINITY) };
        // `top`: the one-pass search's k smallest distances, one buffer per thread, not per query.
        let one = |top: &mut Vec<f32>, q: &Point| -> f32 {
            if use_ceil {
                return self
                    .clamped_one_pass(q, use_floor.then_some(floor_sq), ceil_sq, top)
                    .map_or(ceil, |r| r.clamp(floor, ceil));
            }
            if use_floor && self.count_within(q, floor_sq) >= self.k {
                return floor;
            }
            self.kth_within(q, radius_sq).map_or(ceil, |r| r.clamp(floor, ceil))
        };
        let buffer = || Vec::with_capacity(self.k + 1);
        if queries.len() >= 64 && rayon::current_num_threads() > 1 {
            use rayon::prelude::*;
            queries.par_iter().with_min_len(16).map_init(buffer, one).collect()
        } else {
            let mut top = buffer();
            queries.iter().map(|q| one(&mut top, q)).collect()
        }
    }

    /// One radius search at the ceiling for what [`Self::kth_distance_clamped`] needs: R_k
    /// (counting multiplicities) if it is at most √`ceil_sq`, else None; and as soon as k points
    /// lie within the floor (`floor_sq`, when given), 0 (the caller's clamp lifts it to the
    /// floor). The same values, bit for bit, as a floor count followed by a k-NN search pruned
    /// at the ceiling (`one_pass_clamp_equals_the_two_pass_search_bit_for_bit`), in one
    /// traversal instead of two: a query above the floor no longer walks the floor ball and then
    /// the ceiling ball. With [`BUCKET`] = 64 it cut the training path's query by about a
    /// quarter (`darl bench --case uncertainty`, one thread, AVX2 EPYC: hopper random-gen
    /// 7.2–11.7 → 5.6–6.0 ms, 1M synthetic rows 12.8–18.5 → 9.4–9.6 ms per 256 targets;
    /// issue 57's note).
    ///
    /// `top` is scratch space (cleared here): it holds the k smallest squared distances seen,
    /// with multiplicity, ascending.
    fn clamped_one_pass(&self, q: &Point, floor_sq: Option<f32>, ceil_sq: f32, top: &mut Vec<f32>) -> Option<f32> {
        let k = self.k;
        top.clear();
        let (mut within_floor, mut within_ceil) = (0usize, 0usize);
        for nb in self.tree.query(q).within::<SquaredEuclidean<f32>>(ceil_sq).unsorted().iter() {
            let (d, c) = (nb.distance, self.counts[nb.item as usize] as usize);
            within_ceil += c;
            if floor_sq.is_some_and(|f| d <= f) {
                within_floor += c;
                if within_floor >= k {
                    return Some(0.0);
                }
            }
            if top.len() < k || d < top[k - 1] {
                let at = top.partition_point(|&t| t <= d);
                for _ in 0..c.min(k) {
                    top.insert(at, d);
                }
                top.truncate(k);
            }
        }
        (within_ceil >= k).then(|| top[k - 1].max(0.0).sqrt())
    }

    /// R_k (counting multiplicities) if it is at most √`r_sq`, else None: a k-NN search pruned
    /// at the radius. The k-th point with multiplicity is among the k nearest distinct ones.
    fn kth_within(&self, q: &Point, r_sq: f32) -> Option<f32> {
        let k = NonZeroUsize::new(self.k)?;
        let res = self.tree.query(q).nearest_n::<SquaredEuclidean<f32>>(k).within(r_sq).execute();
        let mut seen = 0usize;
        for nb in res.iter() {
            seen += self.counts[nb.item as usize] as usize;
            if seen >= self.k {
                return Some(nb.distance.max(0.0).sqrt());
            }
        }
        None
    }

    /// The number of indexed points (with multiplicity) within `r_sq` of `q`, counted up to k.
    fn count_within(&self, q: &Point, r_sq: f32) -> usize {
        let mut seen = 0usize;
        for nb in self.tree.query(q).within::<SquaredEuclidean<f32>>(r_sq).unsorted().iter() {
            seen += self.counts[nb.item as usize] as usize;
            if seen >= self.k {
                break;
            }
        }
        seen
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

    /// 2,000 points in the unit cube, each 1–3 times, and 300 queries near the data and far
    /// from it (so every branch of the bounded queries runs).
    fn near_and_far(seed: u64) -> (Vec<Point>, Vec<Point>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let base: Vec<Point> = (0..2000).map(|_| std::array::from_fn(|_| rng.random_range(-1.0..1.0))).collect();
        let pts = base.iter().enumerate().flat_map(|(i, p)| std::iter::repeat_n(*p, 1 + i % 3)).collect();
        let qs =
            (0..300).map(|i| std::array::from_fn(|_| rng.random_range(-1.0..1.0) * (1.0 + (i % 3) as f32))).collect();
        (pts, qs)
    }

    #[test]
    fn floored_query_is_max_of_brute_force_and_floor() {
        let (pts, qs) = near_and_far(11);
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
    fn clamped_query_is_brute_force_clamped_to_floor_and_ceiling() {
        let (pts, qs) = near_and_far(12);
        // The same points with every third one stored three times (multiplicities count).
        let mut dup = pts.clone();
        dup.extend(pts.iter().step_by(3).flat_map(|p| [*p, *p]));
        for (pts, k) in [(&pts, 1usize), (&pts, 5), (&dup, 5)] {
            let idx = KnnIndex::build(pts, k).unwrap();
            let exact: Vec<f32> = qs.iter().map(|q| brute_kth(pts, q, k)).collect();
            let mut sorted = exact.clone();
            sorted.sort_by(|a, b| a.total_cmp(b));
            let quantile = |f: f64| sorted[((sorted.len() - 1) as f64 * f) as usize];
            for (lo, hi) in [(0.0, quantile(0.6)), (quantile(0.3), quantile(0.7)), (quantile(0.5), f32::INFINITY)] {
                let got = idx.kth_distance_clamped(&qs, lo * lo, hi * hi);
                let (mut low, mut mid, mut high) = (0, 0, 0);
                for (e, g) in exact.iter().zip(&got) {
                    let want = e.clamp(lo, hi);
                    assert!((g - want).abs() <= 1e-5 * want.max(1.0), "k={k} [{lo}, {hi}]: {g} vs {want} (exact {e})");
                    match (*e <= lo, *e >= hi) {
                        (true, _) => low += 1,
                        (_, true) => high += 1,
                        _ => mid += 1,
                    }
                }
                assert!(mid >= 30, "[{lo}, {hi}]: {low} / {mid} / {high}");
                assert!((lo == 0.0 || low >= 30) && (hi.is_infinite() || high >= 30), "{low} / {mid} / {high}");
            }
        }
    }

    /// The clamp as two searches (what `kth_distance_clamped` did before its one-pass form): a
    /// floor count, then a k-NN search pruned at the ceiling.
    fn two_pass_clamped(idx: &KnnIndex, q: &Point, floor_sq: f32, ceil_sq: f32) -> f32 {
        let (floor, ceil) = (floor_sq.sqrt(), ceil_sq.sqrt());
        if floor_sq > 0.0 && idx.count_within(q, floor_sq) >= idx.k {
            return floor;
        }
        idx.kth_within(q, ceil_sq).map_or(ceil, |r| r.clamp(floor, ceil))
    }

    /// The one-pass clamp gives the two-pass one's values bit for bit, with duplicates, with and
    /// without a floor, on queries below, inside and above the band.
    #[test]
    fn one_pass_clamp_equals_the_two_pass_search_bit_for_bit() {
        let (pts, qs) = near_and_far(13);
        let mut dup = pts.clone();
        dup.extend(pts.iter().step_by(4).flat_map(|p| [*p, *p, *p]));
        for (pts, k) in [(&pts, 1usize), (&pts, 5), (&dup, 5), (&dup, 8)] {
            let idx = KnnIndex::build(pts, k).unwrap();
            let mut exact: Vec<f32> = qs.iter().map(|q| brute_kth(pts, q, k)).collect();
            exact.sort_by(|a, b| a.total_cmp(b));
            let quantile = |f: f64| exact[((exact.len() - 1) as f64 * f) as usize];
            for (lo, hi) in [(0.0, quantile(0.5)), (quantile(0.2), quantile(0.3)), (quantile(0.45), quantile(0.9))] {
                let got = idx.kth_distance_clamped(&qs, lo * lo, hi * hi);
                let (mut low, mut high) = (0, 0);
                for (q, g) in qs.iter().zip(&got) {
                    let want = two_pass_clamped(&idx, q, lo * lo, hi * hi);
                    assert_eq!(g.to_bits(), want.to_bits(), "k={k} [{lo}, {hi}]: {g} vs {want}");
                    low += (*g == lo) as usize;
                    high += (*g == hi) as usize;
                }
                assert!((lo == 0.0 || low >= 30) && high >= 30, "[{lo}, {hi}]: {low} low, {high} high");
            }
        }
    }

    #[test]
    fn too_few_points_is_an_error() {
        assert!(KnnIndex::build(&[[0.0; FEATURE_DIM]; 2], 2).is_err());
    }
}
