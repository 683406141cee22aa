//! Networks and their optimisation: MLP actor/critic bodies, the vectorised critic ensemble
//! (one batched matmul per layer), Adam with checkpointable state, Polyak averaging.
use std::collections::BTreeMap;

use tch::nn::{self, Init, Module};
use tch::{Kind, Tensor};

mod adam;
pub use adam::Adam;

/// PyTorch's default `nn.Linear` init: U(−1/√fan_in, 1/√fan_in) for weights and biases.
fn torch_default(fan_in: i64) -> Init {
    let b = 1.0 / (fan_in as f64).sqrt();
    Init::Uniform { lo: -b, up: b }
}

/// A ReLU MLP; the output layer is linear (callers add tanh etc.).
#[derive(Debug)]
pub struct Mlp {
    layers: Vec<nn::Linear>,
}

impl Mlp {
    pub fn new(p: nn::Path, input: i64, hidden: &[i64], output: i64) -> Self {
        let mut dims = vec![input];
        dims.extend_from_slice(hidden);
        dims.push(output);
        let layers = dims
            .windows(2)
            .enumerate()
            .map(|(i, w)| {
                let cfg =
                    nn::LinearConfig { ws_init: torch_default(w[0]), bs_init: Some(torch_default(w[0])), bias: true };
                nn::linear(&p / format!("l{i}"), w[0], w[1], cfg)
            })
            .collect();
        Mlp { layers }
    }
}

impl Module for Mlp {
    fn forward(&self, x: &Tensor) -> Tensor {
        let last = self.layers.len() - 1;
        let mut h = x.shallow_clone();
        for (i, l) in self.layers.iter().enumerate() {
            h = l.forward(&h);
            if i < last {
                h = h.relu();
            }
        }
        h
    }
}

/// The layers of `n` stacked MLPs: weights `w{i}` `[n, in, out]` and biases `b{i}` `[n, 1, out]`,
/// created w0, b0, w1, b1, … with PyTorch's default init.
fn stacked_layers(p: &nn::Path, n: i64, input: i64, hidden: &[i64], output: i64) -> (Vec<Tensor>, Vec<Tensor>) {
    let mut dims = vec![input];
    dims.extend_from_slice(hidden);
    dims.push(output);
    let (mut ws, mut bs) = (Vec::new(), Vec::new());
    for (i, w) in dims.windows(2).enumerate() {
        ws.push(p.var(&format!("w{i}"), &[n, w[0], w[1]], torch_default(w[0])));
        bs.push(p.var(&format!("b{i}"), &[n, 1, w[1]], torch_default(w[0])));
    }
    (ws, bs)
}

/// S independent ReLU MLPs (the members of a packed run) evaluated with one batched matmul per
/// layer. Weights `[S, out, in]` (each member's is an `nn::Linear` weight), biases `[S, 1, out]`;
/// input `[S, batch, in]` (each member its own rows) → output `[S, batch, out]`. Variables are
/// created as [`Mlp`] creates its own (per layer the bias, then the weight, same shapes per
/// member), so a single member draws the same initial weights as an `Mlp` from the same torch
/// seed, and optimiser state lines up with a single run's (and with checkpoints written before
/// packing existed).
#[derive(Debug)]
pub struct PackedMlp {
    pub members: i64,
    ws: Vec<Tensor>,
    bs: Vec<Tensor>,
    /// Kind of the matrix multiplies (Float, or BFloat16 with fp32 weights: see [`matmul_in`]).
    pub matmul: Kind,
}

impl PackedMlp {
    pub fn new(p: nn::Path, members: i64, input: i64, hidden: &[i64], output: i64) -> Self {
        let mut dims = vec![input];
        dims.extend_from_slice(hidden);
        dims.push(output);
        let (mut ws, mut bs) = (Vec::new(), Vec::new());
        for (i, w) in dims.windows(2).enumerate() {
            let l = &p / format!("l{i}");
            bs.push(l.var("bias", &[members, 1, w[1]], torch_default(w[0])));
            ws.push(l.var("weight", &[members, w[1], w[0]], torch_default(w[0])));
        }
        PackedMlp { members, ws, bs, matmul: Kind::Float }
    }

    /// `x`: `[S, batch, in]` → `[S, batch, out]` (Float).
    ///
    /// Each member runs as its own batch-of-one matmul chain on its slice of the packed
    /// tensors, so a packed member issues exactly the ops, shapes and strides of a single run
    /// (S = 1), and gets its bits: a threaded GEMM decomposes a batch of S matrices differently
    /// from a batch of one (measured on an AVX2 EPYC with 2 threads: the gradient of a
    /// 5-input first layer differs by an ulp between S = 1 and S = 4).
    pub fn forward(&self, x: &Tensor) -> Tensor {
        self.forward_then(x, |h| h)
    }

    /// [`Self::forward`] with `then` applied to each member's `[1, batch, out]` output before
    /// the members are joined (so elementwise ops also see a single run's tensor).
    pub fn forward_then(&self, x: &Tensor, then: impl Fn(Tensor) -> Tensor) -> Tensor {
        let last = self.ws.len() - 1;
        // One split per tensor (its backward is one concatenation; S narrows would each
        // scatter into a zero tensor of the whole size).
        let (xs, ws, bs) = (split_members(x, 1), per_member(&self.ws, 1), per_member(&self.bs, 1));
        let member = |s: usize| {
            let mut h = matmul_in(&xs[s], self.matmul);
            for (i, (w, bias)) in ws.iter().zip(&bs).enumerate() {
                let (w, bias) = (&w[s], &bias[s]);
                h = matmul_in(bias, self.matmul).baddbmm(&h, &matmul_in(w, self.matmul).transpose(1, 2), 1.0, 1.0);
                if i < last {
                    h = h.relu();
                }
            }
            then(h.to_kind(Kind::Float))
        };
        join_members((0..self.members as usize).map(member).collect())
    }

    /// The variables with the names a single [`Mlp`] gives them (`l{i}.bias` `[out]`,
    /// `l{i}.weight` `[out, in]`) and how member s's copy sits in each, in creation order.
    pub fn member_layout(&self) -> Vec<(String, Tensor, Slot)> {
        let mut v = Vec::new();
        for (i, (w, b)) in self.ws.iter().zip(&self.bs).enumerate() {
            v.push((format!("l{i}.bias"), b.shallow_clone(), Slot::LinearBias));
            v.push((format!("l{i}.weight"), w.shallow_clone(), Slot::Rows(1)));
        }
        v
    }
}

/// `t` split into member slices of `rows` along the first dimension (`t` itself for one
/// member, so a single run's graph has no extra op).
fn split_members(t: &Tensor, rows: i64) -> Vec<Tensor> {
    if t.size()[0] == rows {
        return vec![t.shallow_clone()];
    }
    t.split(rows, 0)
}

/// [`split_members`] of every tensor: `out[layer][member]`.
fn per_member(ts: &[Tensor], rows: i64) -> Vec<Vec<Tensor>> {
    ts.iter().map(|t| split_members(t, rows)).collect()
}

/// The members' outputs joined along the first dimension (member-major); one member's output
/// is returned as it is, so a single run's graph has no extra op.
fn join_members(mut parts: Vec<Tensor>) -> Tensor {
    if parts.len() == 1 {
        return parts.remove(0);
    }
    Tensor::cat(&parts, 0)
}

/// `t` in the matmul kind: itself for Float; a bf16 copy otherwise (autograd casts the
/// gradient back, so weights and their optimiser state stay fp32, as under autocast).
pub fn matmul_in(t: &Tensor, kind: Kind) -> Tensor {
    if t.kind() == kind {
        t.shallow_clone()
    } else {
        t.to_kind(kind)
    }
}

/// Why checkpoint tensors cannot be loaded into a model: every message names the key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StateError {
    #[error("checkpoint lacks {0}")]
    Missing(String),
    #[error("{key}: shape {found:?} in the checkpoint, {want:?} in the model")]
    Shape { key: String, found: Vec<i64>, want: Vec<i64> },
    #[error("{key} is {found}, another member's is {want}: packed members must be at one step")]
    Step { key: String, found: i64, want: i64 },
}

/// `t[key]`, or [`StateError::Missing`].
pub fn get_key<'a>(t: &'a BTreeMap<String, Tensor>, key: &str) -> Result<&'a Tensor, StateError> {
    t.get(key).ok_or_else(|| StateError::Missing(key.to_string()))
}

/// Where member s's copy of a single run's tensor sits inside a packed tensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Slot {
    /// Packed `[S, 1, out]` ↔ single `[out]`.
    LinearBias,
    /// Packed `[S·n, …]` ↔ single `[n, …]` (n rows per packed member: a critic ensemble's
    /// members, or 1 for an actor's `[S, out, in]` weight ↔ `[out, in]`).
    Rows(i64),
}

impl Slot {
    /// Member `s`'s tensor in the single run's layout: a copy that owns its own storage (a
    /// view would carry the whole pack's storage into the member's checkpoint, so S members'
    /// files would grow as S²).
    pub fn get(self, packed: &Tensor, s: i64) -> Tensor {
        let view = match self {
            Slot::LinearBias => packed.get(s).reshape([-1]),
            Slot::Rows(1) => packed.get(s),
            Slot::Rows(n) => packed.narrow(0, s * n, n),
        };
        tch::no_grad(|| view.copy())
    }

    /// Writes a single run's tensor (checkpoint key `key`) into member `s`'s place; the shape is
    /// checked first.
    pub fn set(self, packed: &Tensor, s: i64, single: &Tensor, key: &str) -> Result<(), StateError> {
        let mut dst = match self {
            Slot::LinearBias => packed.get(s).squeeze_dim(0),
            Slot::Rows(1) => packed.get(s),
            Slot::Rows(n) => packed.narrow(0, s * n, n),
        };
        if dst.size() != single.size() {
            return Err(StateError::Shape { key: key.into(), found: single.size(), want: dst.size() });
        }
        tch::no_grad(|| dst.copy_(single));
        Ok(())
    }
}

/// Keeps freed memory in the process (glibc): blocks up to 256 MiB come from the heap rather
/// than fresh mmaps, and the heap is not trimmed below 1 GiB. A step's activations and
/// gradients are freed and reallocated every update; with glibc's defaults each large one is a
/// new mapping whose pages fault in again. Measured on the AVX-512 EPYC, one thread, `darl bench
/// --case sac` (2 × 256 nets, batch 256): page faults in a 6 s run 138k → 66k, system time
/// 0.42 → 0.27 s, updates/s 81.5 → 88.8 (means of five alternating 10 s runs; the machine drifts
/// ±10 % between runs); the darl, tqc and td3bc updates unchanged within that drift. It changes
/// no number a run computes, only where its memory comes from.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only adjusts glibc's allocator parameters; called once at start-up.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 256 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
    }
}

/// Whether this CPU runs bf16 matmuls natively (AMX-BF16 or AVX512-BF16 in /proc/cpuinfo).
/// Without either, oneDNN emulates them: a DARL step measured ~19× slower than fp32 on a 2-core
/// AMD EPYC (1.39 vs 26.2 steps/s, one thread, `darl bench --case darl --precision bf16`).
pub fn cpu_has_native_bf16() -> bool {
    std::fs::read_to_string("/proc/cpuinfo")
        .is_ok_and(|s| s.split_whitespace().any(|w| w == "amx_bf16" || w == "avx512_bf16"))
}

/// The environment variable with which `darl sweep --allow-slow-bf16` lets its runs train in
/// emulated bf16 (as `darl train --allow-slow-bf16` does).
pub const ALLOW_SLOW_BF16_ENV: &str = "DARL_ALLOW_SLOW_BF16";

/// The tensor kind a precision's matmuls run in.
pub fn matmul_kind(p: crate::config::Precision) -> Kind {
    match p {
        crate::config::Precision::Fp32 => Kind::Float,
        crate::config::Precision::Bf16 => Kind::BFloat16,
    }
}

/// N independent MLPs evaluated together. Weights `[n, in, out]`, biases `[n, 1, out]`.
/// Input `[batch, in]` (shared by all members) → output `[batch, n, out]`.
#[derive(Debug)]
pub struct Ensemble {
    pub n: i64,
    pub output: i64,
    ws: Vec<Tensor>,
    bs: Vec<Tensor>,
    /// Kind of the matrix multiplies in `forward_members` (see [`matmul_in`]).
    pub matmul: Kind,
    /// 0..n on the weights' device: the index of `forward_members`' identity gather.
    identity: Tensor,
}

impl Ensemble {
    pub fn new(p: nn::Path, n: i64, input: i64, hidden: &[i64], output: i64) -> Self {
        let (ws, bs) = stacked_layers(&p, n, input, hidden, output);
        let identity = Tensor::arange(n, (Kind::Int64, p.device()));
        Ensemble { n, output, ws, bs, matmul: Kind::Float, identity }
    }

    /// `x`: `[batch, in]` → `[batch, n, out]`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let (b, input) = x.size2().expect("ensemble input is [batch, in]");
        let mut h = x.unsqueeze(0).expand([self.n, b, input], false);
        let last = self.ws.len() - 1;
        for (i, (w, bias)) in self.ws.iter().zip(&self.bs).enumerate() {
            h = bias.baddbmm(&h, w, 1.0, 1.0); // [n, batch, out_i]
            if i < last {
                h = h.relu();
            }
        }
        let out = h.permute([1, 0, 2]); // [batch, n, out]
        debug_assert_eq!(out.size(), vec![b, self.n, self.output]);
        out
    }

    /// Packed form: the ensemble holds S members × n/S critics (member-major), and member s
    /// sees only its own rows. `x`: `[S·batch, in]` (member-major rows) → `[S·batch, n/S, out]`.
    /// Each member runs on its own slices with a single run's ops, shapes and strides (see
    /// [`PackedMlp::forward`]), and the members' outputs are joined at the end.
    pub fn forward_members(&self, x: &Tensor, members: i64) -> Tensor {
        let (rows, input) = x.size2().expect("ensemble input is [S·batch, in]");
        let (b, nc) = (rows / members, self.n / members);
        let last = self.ws.len() - 1;
        let identity = self.identity.narrow(0, 0, nc);
        let (xs, ws, bs) = (split_members(x, b), per_member(&self.ws, nc), per_member(&self.bs, nc));
        let member = |s: usize| {
            let x = matmul_in(&xs[s], self.matmul);
            let mut h = x.view([1, b, input]).expand([nc, b, input], false);
            for (i, (w, bias)) in ws.iter().zip(&bs).enumerate() {
                let (w, bias) = (&w[s], &bias[s]);
                h = matmul_in(bias, self.matmul).baddbmm(&h, &matmul_in(w, self.matmul), 1.0, 1.0); // [n_c, batch, out_i]
                if i < last {
                    h = h.relu();
                }
            }
            let h = h.to_kind(Kind::Float);
            // An identity gather whose backward writes a fresh contiguous gradient: without it
            // the last layer's gradient would arrive as a strided view, and the bias gradient
            // (a sum over the batch) would be summed in another order than a copy's.
            let h = h.index_select(0, &identity);
            // Contiguous, so reductions over it run in one order.
            h.permute([1, 0, 2]).contiguous() // [batch, n_c, out]
        };
        join_members((0..members as usize).map(member).collect())
    }

    /// The variables (`w{i}`, `b{i}`) and how member s's `n/S` critics sit in each.
    pub fn member_layout(&self, members: i64) -> Vec<(String, Tensor, Slot)> {
        let mut v = Vec::new();
        for (i, (w, b)) in self.ws.iter().zip(&self.bs).enumerate() {
            v.push((format!("w{i}"), w.shallow_clone(), Slot::Rows(self.n / members)));
            v.push((format!("b{i}"), b.shallow_clone(), Slot::Rows(self.n / members)));
        }
        v
    }
}

/// target ← τ·source + (1 − τ)·target, for every variable of the two stores.
pub fn polyak(target: &nn::VarStore, source: &nn::VarStore, tau: f64) {
    let src = source.variables();
    tch::no_grad(|| {
        for (name, mut t) in target.variables() {
            if let Some(s) = src.get(&name) {
                let _ = t.lerp_(s, tau);
            }
        }
    });
}

/// Named variables of a store, sorted by name (a stable order for checkpoints).
pub fn named(vs: &nn::VarStore, prefix: &str) -> Vec<(String, Tensor)> {
    let mut v: Vec<(String, Tensor)> = vs.variables().into_iter().map(|(k, t)| (format!("{prefix}.{k}"), t)).collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// Copies `prefix.*` tensors of a checkpoint into a store.
pub fn load_named(vs: &nn::VarStore, prefix: &str, t: &BTreeMap<String, Tensor>) -> Result<(), StateError> {
    tch::no_grad(|| {
        for (k, mut v) in vs.variables() {
            let key = format!("{prefix}.{k}");
            let src = get_key(t, &key)?;
            if src.size() != v.size() {
                return Err(StateError::Shape { key, found: src.size(), want: v.size() });
            }
            v.copy_(src);
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    #[test]
    fn ensemble_members_are_independent_mlps() {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let e = Ensemble::new(vs.root() / "e", 3, 4, &[8, 8], 2);
        let x = Tensor::randn([5, 4], (Kind::Float, Device::Cpu));
        let y = e.forward(&x);
        assert_eq!(y.size(), vec![5, 3, 2]);
        // Member 1 by hand: relu(relu(x W0 + b0) W1 + b1) W2 + b2.
        let mut h = x.shallow_clone();
        for i in 0..3 {
            h = h.matmul(&e.ws[i].get(1)) + e.bs[i].get(1);
            if i < 2 {
                h = h.relu();
            }
        }
        let diff = (y.select(1, 1) - h).abs().max().double_value(&[]);
        assert!(diff < 1e-6, "{diff}");
    }

    #[test]
    fn adam_matches_pytorch_on_a_quadratic() {
        // python: p = torch.tensor([1.0, -2.0], requires_grad=True); opt = torch.optim.Adam([p], lr=0.1)
        //         for _ in range(3): opt.zero_grad(); (p**2).sum().backward(); opt.step()
        //         print(p.tolist())  ->  [0.7015863060951233, -1.7006233930587769]
        let vs = nn::VarStore::new(Device::Cpu);
        let p = vs.root().var_copy("p", &Tensor::from_slice(&[1.0f32, -2.0]));
        let mut opt = Adam::new(&vs, 0.1);
        for _ in 0..3 {
            let loss = (&p * &p).sum(Kind::Float);
            opt.backward_step(&loss);
        }
        let got: Vec<f32> = Vec::<f32>::try_from(&p).unwrap();
        assert!((got[0] - 0.701_586_3).abs() < 1e-6 && (got[1] + 1.700_623_4).abs() < 1e-6, "{got:?}");
    }

    #[test]
    fn polyak_moves_target_by_tau() {
        let a = nn::VarStore::new(Device::Cpu);
        let b = nn::VarStore::new(Device::Cpu);
        let _ = a.root().var_copy("w", &Tensor::from_slice(&[0.0f32, 0.0]));
        let _ = b.root().var_copy("w", &Tensor::from_slice(&[1.0f32, 2.0]));
        polyak(&a, &b, 0.25);
        let w = Vec::<f32>::try_from(&a.variables()["w"]).unwrap();
        assert_eq!(w, vec![0.25, 0.5]);
    }
}
