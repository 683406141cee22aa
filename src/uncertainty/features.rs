//! The randomised, never-trained feature network h: an input projection to l_H dims followed
//! by D residual blocks h_d(z) = z + relu(W_d z + b_d) with ‖W_d‖₂ ≤ u (spectral
//! normalisation by power iteration). Weights come from a seeded ChaCha stream.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use tch::{Device, Kind, Tensor};

#[derive(Debug)]
pub struct FeatureNet {
    /// `[d_in, l_H]` with orthonormal columns (d_in ≥ l_H) or rows (d_in < l_H): ‖zP‖ ≤ ‖z‖,
    /// an isometry when d_in ≤ l_H.
    pub proj: Tensor,
    /// `(W_d [l_H, l_H], b_d [l_H])`, applied as z·W_dᵀ + b_d.
    pub layers: Vec<(Tensor, Tensor)>,
    pub d_in: i64,
    pub l_h: i64,
}

fn gaussian(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.sample::<f32, _>(StandardNormal)).collect()
}

/// Largest singular value of `w` by `iters` power iterations from a seeded start.
pub fn power_iteration(w: &Tensor, iters: usize, rng: &mut ChaCha8Rng) -> f64 {
    let (_, n) = w.size2().expect("matrix");
    let mut v = Tensor::from_slice(&gaussian(rng, n as usize)).to_device(w.device());
    v = &v / v.norm();
    let mut sigma = 0.0;
    for _ in 0..iters {
        let u = w.mv(&v);
        let un = u.norm().double_value(&[]).max(1e-12);
        let u = u / un;
        let wv = w.tr().mv(&u);
        sigma = wv.norm().double_value(&[]);
        v = wv / sigma.max(1e-12);
    }
    sigma
}

impl FeatureNet {
    pub fn new(d_in: i64, l_h: i64, depth: usize, u: f64, power_iters: usize, seed: u64, device: Device) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (rows, cols) = (d_in.max(l_h), d_in.min(l_h));
        let g = Tensor::from_slice(&gaussian(&mut rng, (rows * cols) as usize)).reshape([rows, cols]);
        let (q, _) = Tensor::linalg_qr(&g, "reduced"); // [rows, cols], orthonormal columns
        let proj = if d_in >= l_h { q } else { q.tr().contiguous() }; // [d_in, l_h]
        let mut layers = Vec::with_capacity(depth);
        for _ in 0..depth {
            let w =
                Tensor::from_slice(&gaussian(&mut rng, (l_h * l_h) as usize)).reshape([l_h, l_h]) / (l_h as f64).sqrt();
            let sigma = power_iteration(&w, power_iters, &mut rng);
            let w = if sigma > u { w * (u / sigma) } else { w };
            let b: Vec<f32> = (0..l_h).map(|_| rng.random_range(-1.0f32..1.0)).collect();
            layers.push((w.to_device(device), Tensor::from_slice(&b).to_device(device)));
        }
        FeatureNet { proj: proj.to_kind(Kind::Float).to_device(device), layers, d_in, l_h }
    }

    /// `x` `[batch, d_in]` → `[batch, l_H]`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        debug_assert_eq!(x.size()[1], self.d_in);
        tch::no_grad(|| {
            let mut z = x.matmul(&self.proj);
            for (w, b) in &self.layers {
                z = &z + z.matmul(&w.tr()).g_add(b).relu();
            }
            z
        })
    }

    /// The residual stack alone (for the distance-ratio bounds).
    pub fn residual(&self, z: &Tensor) -> Tensor {
        tch::no_grad(|| {
            let mut z = z.shallow_clone();
            for (w, b) in &self.layers {
                z = &z + z.matmul(&w.tr()).g_add(b).relu();
            }
            z
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spectral_norm_is_bounded_by_u() {
        let net = FeatureNet::new(14, 8, 3, 0.9, 50, 1, Device::Cpu);
        for (w, _) in &net.layers {
            let s = w.tr().matmul(w).linalg_eigvalsh("L").max().double_value(&[]).sqrt();
            assert!(s <= 0.9 * (1.0 + 1e-4), "σ = {s}");
            assert!(s > 0.5, "normalisation should bind for N(0, 1/l) weights: σ = {s}");
        }
    }

    #[test]
    fn power_iteration_finds_the_top_singular_value() {
        let w = Tensor::from_slice(&[3.0f32, 0.0, 0.0, 0.5]).reshape([2, 2]);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        assert!((power_iteration(&w, 30, &mut rng) - 3.0).abs() < 1e-4);
    }

    #[test]
    fn residual_stack_is_bi_lipschitz() {
        // ‖h(x) − h(x')‖ / ‖x − x'‖ ∈ [(1 − u)^D, (1 + u)^D] for every pair.
        let (u, depth) = (0.5, 2);
        let net = FeatureNet::new(8, 8, depth, u, 50, 3, Device::Cpu);
        tch::manual_seed(0);
        let a = Tensor::randn([500, 8], (Kind::Float, Device::Cpu));
        let b = &a + Tensor::randn([500, 8], (Kind::Float, Device::Cpu)) * 0.3;
        let num = (net.residual(&a) - net.residual(&b)).norm_scalaropt_dim(2, [1i64].as_slice(), false);
        let den = (&a - &b).norm_scalaropt_dim(2, [1i64].as_slice(), false);
        let r = num / den;
        let (lo, hi) = (r.min().double_value(&[]), r.max().double_value(&[]));
        assert!(lo >= (1.0 - u).powi(depth as i32) - 1e-5, "min ratio {lo}");
        assert!(hi <= (1.0 + u).powi(depth as i32) + 1e-5, "max ratio {hi}");
        // d_in ≤ l_H: the projection is an isometry, so the whole map obeys the same bounds.
        let net2 = FeatureNet::new(3, 8, depth, u, 50, 4, Device::Cpu);
        let x = Tensor::randn([300, 3], (Kind::Float, Device::Cpu));
        let y = Tensor::randn([300, 3], (Kind::Float, Device::Cpu));
        let r2 = (net2.forward(&x) - net2.forward(&y)).norm_scalaropt_dim(2, [1i64].as_slice(), false)
            / (&x - &y).norm_scalaropt_dim(2, [1i64].as_slice(), false);
        assert!(r2.min().double_value(&[]) >= (1.0 - u).powi(2) - 1e-5);
        assert!(r2.max().double_value(&[]) <= (1.0 + u).powi(2) + 1e-5);
    }

    #[test]
    fn same_seed_same_features() {
        let a = FeatureNet::new(5, 8, 2, 0.9, 20, 9, Device::Cpu);
        let b = FeatureNet::new(5, 8, 2, 0.9, 20, 9, Device::Cpu);
        let x = Tensor::ones([2, 5], (Kind::Float, Device::Cpu));
        assert_eq!(
            Vec::<f32>::try_from(a.forward(&x).flatten(0, 1)).unwrap(),
            Vec::<f32>::try_from(b.forward(&x).flatten(0, 1)).unwrap()
        );
    }
}
