//! The randomised, never-trained feature networks h. darl's ([`FeatureNet`]): an input
//! projection to l_H dims followed by D residual blocks h_d(z) = z + relu(W_d z + b_d) with
//! ‖W_d‖₂ ≤ u (spectral normalisation by power iteration). The authors' ([`AuthorsFeatureNet`]):
//! a plain random ResNet (`uncertainty.net: authors`). [`Features`] is the one the estimator
//! holds. Weights come from a seeded ChaCha stream.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use tch::{Device, Kind, Tensor};

use crate::config::{FeatureNetKind, UncertaintyConfig, AUTHORS_FEATURE_DIM, AUTHORS_FEATURE_HIDDEN, FEATURE_DIM};

/// The feature network of one estimator: either kind maps `[batch, d_in]` to the KD-tree's
/// `[batch, FEATURE_DIM]` points.
#[derive(Debug)]
pub enum Features {
    Darl(FeatureNet),
    Authors(AuthorsFeatureNet),
}

impl Features {
    /// The network `cfg.net` names, for inputs of `d_in` = obs + action dims.
    pub fn new(d_in: i64, cfg: &UncertaintyConfig, seed: u64, device: Device) -> Self {
        match cfg.net {
            FeatureNetKind::Darl => Features::Darl(FeatureNet::new(
                d_in,
                FEATURE_DIM as i64,
                cfg.layers,
                cfg.spectral_bound,
                cfg.power_iters,
                seed,
                device,
            )),
            FeatureNetKind::Authors => Features::Authors(AuthorsFeatureNet::new(
                d_in,
                AUTHORS_FEATURE_HIDDEN as i64,
                cfg.layers,
                AUTHORS_FEATURE_DIM as i64,
                seed,
                device,
            )),
        }
    }

    /// `x` `[batch, d_in]` → `[batch, FEATURE_DIM]`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        match self {
            Features::Darl(n) => n.forward(x),
            Features::Authors(n) => n.forward(x),
        }
    }

    /// l_H: the dimension the features really span (8 for darl's, 6 for the authors').
    pub fn l_h(&self) -> i64 {
        match self {
            Features::Darl(n) => n.l_h,
            Features::Authors(n) => n.out_dim,
        }
    }
}

/// The DARL authors' random feature network (their released code's default, `is_random = 1`):
/// Linear(d_in → H), D residual blocks z ↦ z + Linear(relu(Linear(relu(z)))) of width H, ReLU,
/// Linear(H → out). Every Linear draws W and b from U(−1/√fan_in, 1/√fan_in), the distribution of
/// PyTorch's default `nn.Linear` init, here from a seeded ChaCha stream; never trained, no
/// spectral normalisation. Its `out` dims (6) enter the `FEATURE_DIM`-dim KD-tree through a fixed
/// map with orthonormal rows, which keeps every distance.
#[derive(Debug)]
pub struct AuthorsFeatureNet {
    /// `(W [H, d_in], b [H])`.
    input: (Tensor, Tensor),
    /// Per block `[(W [H, H], b [H]); 2]`, applied in that order.
    blocks: Vec<[(Tensor, Tensor); 2]>,
    /// `(W [out, H], b [out])`.
    output: (Tensor, Tensor),
    /// `[out, FEATURE_DIM]` with orthonormal rows: ‖(x − y)·E‖ = ‖x − y‖.
    embed: Tensor,
    pub out_dim: i64,
}

/// `x·Wᵀ + b`.
fn linear(x: &Tensor, (w, b): &(Tensor, Tensor)) -> Tensor {
    x.matmul(&w.tr()).g_add(b)
}

impl AuthorsFeatureNet {
    pub fn new(d_in: i64, hidden: i64, depth: usize, out_dim: i64, seed: u64, device: Device) -> Self {
        assert!(out_dim as usize <= FEATURE_DIM, "the authors' features must fit the KD-tree's dimension");
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut layer = |fan_in: i64, fan_out: i64| {
            let bound = 1.0 / (fan_in as f32).sqrt();
            let mut draw = |n: i64| -> Tensor {
                let v: Vec<f32> = (0..n).map(|_| rng.random_range(-bound..bound)).collect();
                Tensor::from_slice(&v).to_device(device)
            };
            let w = draw(fan_out * fan_in).reshape([fan_out, fan_in]);
            (w, draw(fan_out))
        };
        let input = layer(d_in, hidden);
        let blocks = (0..depth).map(|_| [layer(hidden, hidden), layer(hidden, hidden)]).collect();
        let output = layer(hidden, out_dim);
        let g: Vec<f32> = gaussian(&mut rng, FEATURE_DIM * out_dim as usize);
        let (q, _) = Tensor::linalg_qr(&Tensor::from_slice(&g).reshape([FEATURE_DIM as i64, out_dim]), "reduced");
        let embed = q.tr().contiguous().to_device(device); // [out, FEATURE_DIM]
        AuthorsFeatureNet { input, blocks, output, embed, out_dim }
    }

    /// The network's own output, `[batch, d_in]` → `[batch, out]`.
    pub fn forward_raw(&self, x: &Tensor) -> Tensor {
        tch::no_grad(|| {
            let mut z = linear(x, &self.input);
            for [a, b] in &self.blocks {
                z = &z + linear(&linear(&z.relu(), a).relu(), b);
            }
            linear(&z.relu(), &self.output)
        })
    }

    /// `[batch, d_in]` → `[batch, FEATURE_DIM]`: the output through the isometry.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        tch::no_grad(|| self.forward_raw(x).matmul(&self.embed))
    }
}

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

    /// The authors' architecture against PyTorch, with weights set by a formula in both:
    /// ```python
    /// import torch, math
    /// def lin(i_n, o_n, L):
    ///     l = torch.nn.Linear(i_n, o_n)
    ///     with torch.no_grad():
    ///         for i in range(o_n):
    ///             for j in range(i_n):
    ///                 l.weight[i, j] = 0.5 * math.sin(1.0 + 0.7 * i + 1.3 * j + 0.9 * L)
    ///             l.bias[i] = 0.1 * math.cos(0.5 * i + L)
    ///     return l
    /// class Block(torch.nn.Module):  # the authors' ResBlock: x + fc(x)
    ///     def __init__(s, L):
    ///         super().__init__()
    ///         s.fc = torch.nn.Sequential(torch.nn.ReLU(), lin(4, 4, L), torch.nn.ReLU(), lin(4, 4, L + 1))
    ///     def forward(s, x): return x + s.fc(x)
    /// net, out = torch.nn.Sequential(lin(3, 4, 0), Block(1), Block(3)), lin(4, 2, 5)
    /// x = torch.tensor([[0.3, -1.2, 0.8], [-0.5, 0.4, 2.0]])
    /// print(out(torch.relu(net(x))).tolist())
    /// ```
    #[test]
    fn authors_net_equals_pytorch() {
        let mut net = AuthorsFeatureNet::new(3, 4, 2, 2, 0, Device::Cpu);
        let lin = |i_n: i64, o_n: i64, l: usize| {
            let w: Vec<f32> = (0..o_n)
                .flat_map(|i| {
                    (0..i_n).map(move |j| 0.5 * (1.0 + 0.7 * i as f64 + 1.3 * j as f64 + 0.9 * l as f64).sin() as f32)
                })
                .collect();
            let b: Vec<f32> = (0..o_n).map(|i| (0.1 * (0.5 * i as f64 + l as f64).cos()) as f32).collect();
            (Tensor::from_slice(&w).reshape([o_n, i_n]), Tensor::from_slice(&b))
        };
        net.input = lin(3, 4, 0);
        net.blocks = vec![[lin(4, 4, 1), lin(4, 4, 2)], [lin(4, 4, 3), lin(4, 4, 4)]];
        net.output = lin(4, 2, 5);
        let x = Tensor::from_slice(&[0.3f32, -1.2, 0.8, -0.5, 0.4, 2.0]).reshape([2, 3]);
        let got = Vec::<f32>::try_from(net.forward_raw(&x).flatten(0, 1)).unwrap();
        let want = [0.099_156_19f32, -0.037_636_206, 0.028_366_22, 0.070_866_98];
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-6, "{got:?} vs {want:?}");
        }
    }

    /// Brute force: every pairwise distance of the tree's 8-dim points equals that of the
    /// network's own 6-dim output, and no tree coordinate is constant (no degenerate split axis).
    #[test]
    fn authors_features_keep_every_distance() {
        let net = AuthorsFeatureNet::new(14, 256, 2, 6, 7, Device::Cpu);
        tch::manual_seed(3);
        let x = Tensor::randn([120, 14], (Kind::Float, Device::Cpu));
        let (raw, emb) = (net.forward_raw(&x), net.forward(&x));
        assert_eq!((raw.size(), emb.size()), (vec![120, 6], vec![120, 8]));
        let pd = |z: &Tensor| {
            let v = Vec::<f32>::try_from(z.flatten(0, 1)).unwrap();
            let d = z.size()[1] as usize;
            let mut out = Vec::new();
            for i in 0..120 {
                for j in 0..i {
                    let s: f32 = (0..d).map(|c| (v[i * d + c] - v[j * d + c]).powi(2)).sum();
                    out.push(s.sqrt());
                }
            }
            out
        };
        let (a, b) = (pd(&raw), pd(&emb));
        let worst = a.iter().zip(&b).map(|(a, b)| (a - b).abs() / a.max(1e-6)).fold(0.0f32, f32::max);
        assert!(worst < 1e-4, "relative distance error {worst}");
        let sd = emb.std_dim([0i64].as_slice(), true, false);
        assert!(sd.min().double_value(&[]) > 1e-3, "a constant coordinate: {sd:?}");
    }

    /// PyTorch's default `nn.Linear` init: W and b from U(−1/√fan_in, 1/√fan_in); seeded.
    #[test]
    fn authors_init_is_pytorchs_uniform_and_seeded() {
        let net = AuthorsFeatureNet::new(14, 256, 2, 6, 5, Device::Cpu);
        let check = |(w, b): &(Tensor, Tensor), fan_in: f64| {
            let bound = 1.0 / fan_in.sqrt();
            for t in [w, b] {
                let (lo, hi) = (t.min().double_value(&[]), t.max().double_value(&[]));
                assert!(lo >= -bound && hi <= bound, "[{lo}, {hi}] vs ±{bound}");
            }
            let (lo, hi) = (w.min().double_value(&[]), w.max().double_value(&[]));
            assert!(hi - lo > 1.9 * bound, "W spans only [{lo}, {hi}] of ±{bound}");
            let sd = w.std(true).double_value(&[]);
            assert!((sd / (bound / 3f64.sqrt()) - 1.0).abs() < 0.05, "std {sd}");
        };
        check(&net.input, 14.0);
        check(&net.blocks[1][0], 256.0);
        check(&net.output, 256.0);
        let x = Tensor::ones([2, 14], (Kind::Float, Device::Cpu));
        let same = AuthorsFeatureNet::new(14, 256, 2, 6, 5, Device::Cpu).forward(&x);
        let other = AuthorsFeatureNet::new(14, 256, 2, 6, 6, Device::Cpu).forward(&x);
        assert!(net.forward(&x).equal(&same) && !net.forward(&x).equal(&other));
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
