//! Adam (PyTorch's update rule, no weight decay) with checkpointable state, and its fused CPU
//! kernel (bit-identical to libtorch's op sequence).
use std::collections::BTreeMap;

use tch::nn;
use tch::{Kind, Tensor};

use super::{get_key, Slot, StateError};

/// Adam (Kingma & Ba; PyTorch's update rule, no weight decay) with state that can be saved.
#[derive(Debug)]
pub struct Adam {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub step: i64,
    params: Vec<Tensor>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
}

/// The scalars of one Adam step, as PyTorch's float32 kernels see them (each scalar operand
/// of a float32 tensor op is rounded to float32 first).
#[derive(Clone, Copy, Debug)]
struct AdamStep {
    /// 1 − β1: the lerp weight of the first moment.
    w1: f32,
    beta2: f32,
    one_minus_beta2: f32,
    /// √(1 − β2^t).
    sqrt_bc2: f32,
    eps: f32,
    /// −lr / (1 − β1^t).
    step: f32,
    /// The same scalars in f64, for the tensor-op form (libtorch rounds them itself).
    f64s: [f64; 6],
}

impl AdamStep {
    fn new(a: &Adam, bc1: f64, bc2: f64) -> Self {
        let f64s = [1.0 - a.beta1, a.beta2, 1.0 - a.beta2, bc2.sqrt(), a.eps, -a.lr / bc1];
        let f = |i: usize| f64s[i] as f32;
        AdamStep { w1: f(0), beta2: f(1), one_minus_beta2: f(2), sqrt_bc2: f(3), eps: f(4), step: f(5), f64s }
    }
}

/// One Adam update of one parameter as libtorch ops: the reference form (any device/dtype).
fn adam_ops(p: &Tensor, g: &Tensor, m: &Tensor, v: &Tensor, c: &AdamStep) {
    let [w1, beta2, one_minus_beta2, sqrt_bc2, eps, step] = c.f64s;
    let (mut p, mut m, mut v) = (p.shallow_clone(), m.shallow_clone(), v.shallow_clone());
    let _ = m.lerp_(g, w1);
    let _ = v.g_mul_scalar_(beta2);
    let _ = v.addcmul_(g, &(g * one_minus_beta2));
    let denom = (v.sqrt() / sqrt_bc2) + eps;
    let _ = p.addcdiv_(&(&m * step), &denom);
}

/// Whether a tensor can go through the fused kernel: float32, on the CPU, contiguous, `n`
/// elements.
fn fusable(t: &Tensor, n: usize) -> bool {
    t.device() == tch::Device::Cpu && t.kind() == Kind::Float && t.is_contiguous() && t.numel() == n
}

/// The moments' update, in the order and rounding of [`adam_ops`]'s libtorch kernels on x86-64
/// (checked bit for bit by `fused_adam_is_bit_identical_to_the_op_sequence`): lerp is one fused
/// multiply-add, the second moment is β2·v + g·(g·(1 − β2)) with the last product and sum fused.
#[inline(always)]
fn moments_elem(g: f32, m: &mut f32, v: &mut f32, c: &AdamStep) {
    *m = c.w1.mul_add(g - *m, *m);
    *v = g.mul_add(g * c.one_minus_beta2, *v * c.beta2);
}

/// The parameter's update from m and d = √v (libtorch's own sqrt, which is not always the
/// correctly rounded one): p + (m·step) / (d / √bc2 + eps), each a single rounding.
#[inline(always)]
fn apply_elem(p: &mut f32, m: f32, d: f32, c: &AdamStep) {
    *p += (m * c.step) / (d / c.sqrt_bc2 + c.eps);
}

fn moments_slice(g: &[f32], m: &mut [f32], v: &mut [f32], c: &AdamStep) {
    for ((g, m), v) in g.iter().zip(m.iter_mut()).zip(v.iter_mut()) {
        moments_elem(*g, m, v, c);
    }
}

fn apply_slice(p: &mut [f32], m: &[f32], d: &[f32], c: &AdamStep) {
    for ((p, m), d) in p.iter_mut().zip(m).zip(d) {
        apply_elem(p, *m, *d, c);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn moments_slice_fma(g: &[f32], m: &mut [f32], v: &mut [f32], c: &AdamStep) {
    moments_slice(g, m, v, c)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn apply_slice_fma(p: &mut [f32], m: &[f32], d: &[f32], c: &AdamStep) {
    apply_slice(p, m, d, c)
}

fn has_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// A chunk of one parameter: its (param, grad, m, v) pointers and a length.
struct Job {
    p: *mut f32,
    g: *const f32,
    m: *mut f32,
    v: *mut f32,
    len: usize,
}
// SAFETY: the jobs of one pass cover disjoint ranges (of distinct tensors or of one tensor);
// each job is run by exactly one thread.
unsafe impl Send for Job {}
unsafe impl Sync for Job {}

/// Elements from which a fused Adam pass is split over threads.
const PARALLEL_FROM: usize = 1 << 20;

/// Elements per job: the chunk's p, g, m, v and √v (640 KiB) stay in a core's L2 between the
/// moments, the square root and the parameter update.
const CHUNK: usize = 1 << 15;

/// Runs `f` over chunks of the (param, grad, m, v) quadruples, split over libtorch's thread
/// count when there are at least [`PARALLEL_FROM`] elements.
fn for_chunks(work: &[[&Tensor; 4]], f: &(dyn Fn(&Job) + Sync)) {
    let mut jobs = Vec::new();
    for [p, g, m, v] in work {
        let n = p.numel();
        let ptr = |t: &Tensor| t.data_ptr() as *mut f32;
        let (pp, gp, mp, vp) = (ptr(p), ptr(g) as *const f32, ptr(m), ptr(v));
        let mut at = 0;
        while at < n {
            let len = CHUNK.min(n - at);
            // SAFETY: at + len ≤ n, each tensor's element count (checked by `fusable`).
            unsafe { jobs.push(Job { p: pp.add(at), g: gp.add(at), m: mp.add(at), v: vp.add(at), len }) };
            at += len;
        }
    }
    // Threads only where the work is large: spawning them for small networks costs more than
    // the update (measured 3× slower steps for 32-unit nets on a loaded 2-core machine).
    let total: usize = jobs.iter().map(|j| j.len).sum();
    let threads = if total < PARALLEL_FROM { 1 } else { tch::get_num_threads().max(1) as usize };
    let threads = threads.min(jobs.len().max(1));
    if threads <= 1 {
        jobs.iter().for_each(f);
        return;
    }
    let per = jobs.len().div_ceil(threads);
    std::thread::scope(|s| {
        let mut parts = jobs.chunks(per);
        let first = parts.next().unwrap_or(&[]);
        for part in parts {
            s.spawn(move || part.iter().for_each(f));
        }
        first.iter().for_each(f);
    });
}

/// The update of [`adam_ops`] for every (param, grad, m, v) of `work` (each checked by
/// [`fusable`]), one cache-sized chunk at a time instead of libtorch's nine kernels and five
/// temporaries over whole tensors: the moments, libtorch's own sqrt of the chunk of v, the
/// parameter. Each element is read and written once from memory (the whole-tensor passes
/// streamed p, m, v and √v through memory twice: Adam was ~15 % of a DARL step).
fn adam_fused(work: &[[&Tensor; 4]], c: &AdamStep) {
    let fma = has_fma();
    // SAFETY: a Job's pointers are valid for j.len elements of contiguous float32 tensors that
    // nothing else touches during the step, and jobs do not overlap.
    let run = |j: &Job| {
        {
            let (g, m, v) = unsafe {
                (
                    std::slice::from_raw_parts(j.g, j.len),
                    std::slice::from_raw_parts_mut(j.m, j.len),
                    std::slice::from_raw_parts_mut(j.v, j.len),
                )
            };
            #[cfg(target_arch = "x86_64")]
            if fma {
                // SAFETY: the CPU has the features the function is compiled for.
                unsafe { moments_slice_fma(g, m, v, c) }
            } else {
                moments_slice(g, m, v, c)
            }
            #[cfg(not(target_arch = "x86_64"))]
            moments_slice(g, m, v, c);
        }
        // libtorch's sqrt of this chunk of v (the kernel `adam_ops` uses), while it is in cache.
        // SAFETY: the blob is this job's chunk of v, which nothing writes while `root` is made.
        let root =
            unsafe { Tensor::from_blob(j.v as *const u8, &[j.len as i64], &[1], Kind::Float, tch::Device::Cpu) }.sqrt();
        let (p, m, d) = unsafe {
            (
                std::slice::from_raw_parts_mut(j.p, j.len),
                std::slice::from_raw_parts(j.m as *const f32, j.len),
                // `root` is a fresh contiguous float32 tensor of j.len elements.
                std::slice::from_raw_parts(root.data_ptr() as *const f32, j.len),
            )
        };
        #[cfg(target_arch = "x86_64")]
        if fma {
            // SAFETY: as above.
            return unsafe { apply_slice_fma(p, m, d, c) };
        }
        apply_slice(p, m, d, c)
    };
    for_chunks(work, &run);
}

impl Adam {
    pub fn new(vs: &nn::VarStore, lr: f64) -> Self {
        let params = vs.trainable_variables();
        let m = params.iter().map(|p| p.zeros_like()).collect();
        let v = params.iter().map(|p| p.zeros_like()).collect();
        Adam { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, step: 0, params, m, v }
    }

    pub fn zero_grad(&mut self) {
        for p in self.params.iter_mut() {
            p.zero_grad();
        }
    }

    /// `loss.backward()` then one Adam step.
    pub fn backward_step(&mut self, loss: &Tensor) {
        self.zero_grad();
        loss.backward();
        self.step += 1;
        let bc1 = 1.0 - self.beta1.powi(self.step as i32);
        let bc2 = 1.0 - self.beta2.powi(self.step as i32);
        let c = AdamStep::new(self, bc1, bc2);
        tch::no_grad(|| {
            let grads: Vec<Tensor> = self.params.iter().map(|p| p.grad()).collect();
            let mut fused: Vec<[&Tensor; 4]> = Vec::new();
            for (((p, g), m), v) in self.params.iter().zip(&grads).zip(&self.m).zip(&self.v) {
                if !g.defined() {
                    continue;
                }
                if [p, g, m, v].iter().all(|t| fusable(t, p.numel())) {
                    fused.push([p, g, m, v]);
                } else {
                    adam_ops(p, g, m, v, &c);
                }
            }
            adam_fused(&fused, &c);
        });
    }

    /// Optimiser state as named tensors (for checkpoints).
    pub fn state(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let mut out = vec![(format!("{prefix}.step"), Tensor::from(self.step))];
        for (i, (m, v)) in self.m.iter().zip(&self.v).enumerate() {
            out.push((format!("{prefix}.m{i}"), m.shallow_clone()));
            out.push((format!("{prefix}.v{i}"), v.shallow_clone()));
        }
        out
    }

    /// Member `s`'s optimiser state in a single run's layout; `slots[i]` places parameter i
    /// (Adam's moments are elementwise, so one packed Adam is S independent ones).
    pub fn member_state(&self, prefix: &str, slots: &[Slot], s: i64) -> Vec<(String, Tensor)> {
        let mut out = vec![(format!("{prefix}.step"), Tensor::from(self.step))];
        for (i, ((m, v), slot)) in self.m.iter().zip(&self.v).zip(slots).enumerate() {
            out.push((format!("{prefix}.m{i}"), slot.get(m, s)));
            out.push((format!("{prefix}.v{i}"), slot.get(v, s)));
        }
        out
    }

    /// Loads member `s`'s optimiser state from a single run's checkpoint tensors.
    pub fn load_member_state(
        &mut self,
        prefix: &str,
        slots: &[Slot],
        s: i64,
        t: &BTreeMap<String, Tensor>,
    ) -> Result<(), StateError> {
        let key = format!("{prefix}.step");
        let step = get_key(t, &key)?.int64_value(&[]);
        if s > 0 && step != self.step {
            return Err(StateError::Step { key, found: step, want: self.step });
        }
        self.step = step;
        for (i, slot) in slots.iter().enumerate() {
            for (name, dst) in [(format!("{prefix}.m{i}"), &self.m[i]), (format!("{prefix}.v{i}"), &self.v[i])] {
                slot.set(dst, s, get_key(t, &name)?, &name)?;
            }
        }
        Ok(())
    }

    pub fn load_state(&mut self, prefix: &str, t: &BTreeMap<String, Tensor>) -> Result<(), StateError> {
        self.step = get_key(t, &format!("{prefix}.step"))?.int64_value(&[]);
        for i in 0..self.m.len() {
            for (name, dst) in [(format!("{prefix}.m{i}"), &mut self.m[i]), (format!("{prefix}.v{i}"), &mut self.v[i])]
            {
                let src = get_key(t, &name)?;
                if src.size() != dst.size() {
                    return Err(StateError::Shape { key: name, found: src.size(), want: dst.size() });
                }
                tch::no_grad(|| dst.copy_(src));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    /// The fused Adam kernel gives, bit for bit, what libtorch's op sequence gives ([`adam_ops`],
    /// the form every earlier run trained with): sizes with and without a vector tail, gradients
    /// over many magnitudes (and exact zeros), one and two threads, the first steps (large bias
    /// corrections) and later ones.
    #[test]
    fn fused_adam_is_bit_identical_to_the_op_sequence() {
        let threads = tch::get_num_threads();
        for (nthreads, sizes) in [(1, [1i64, 7, 125, 4099]), (2, [800_003, 330_000, 8, 256])] {
            tch::set_num_threads(nthreads);
            tch::manual_seed(11);
            let a =
                Adam { lr: 3e-4, beta1: 0.9, beta2: 0.999, eps: 1e-8, step: 0, params: vec![], m: vec![], v: vec![] };
            let make = |n: i64| Tensor::randn([n], (Kind::Float, Device::Cpu));
            let ps: Vec<Tensor> = sizes.iter().map(|&n| make(n)).collect();
            let (mut ms, mut vs): (Vec<Tensor>, Vec<Tensor>) =
                (sizes.iter().map(|&n| make(n) * 0.0).collect(), sizes.iter().map(|&n| make(n) * 0.0).collect());
            let (pf, mf, vf): (Vec<Tensor>, Vec<Tensor>, Vec<Tensor>) = (
                ps.iter().map(|t| t.copy()).collect(),
                ms.iter().map(|t| t.copy()).collect(),
                vs.iter().map(|t| t.copy()).collect(),
            );
            let mut pr: Vec<Tensor> = ps.iter().map(|t| t.copy()).collect();
            for step in 1..=20i32 {
                let bc1 = 1.0 - a.beta1.powi(step);
                let bc2 = 1.0 - a.beta2.powi(step);
                let c = AdamStep::new(&a, bc1, bc2);
                let grads: Vec<Tensor> = sizes
                    .iter()
                    .map(|&n| {
                        let scale = (Tensor::randn([n], (Kind::Float, Device::Cpu)) * 4.0).exp();
                        let keep = Tensor::rand([n], (Kind::Float, Device::Cpu)).gt(0.05).to_kind(Kind::Float);
                        make(n) * scale * keep
                    })
                    .collect();
                for i in 0..sizes.len() {
                    adam_ops(&pr[i], &grads[i], &ms[i], &vs[i], &c);
                }
                let work: Vec<[&Tensor; 4]> = (0..sizes.len()).map(|i| [&pf[i], &grads[i], &mf[i], &vf[i]]).collect();
                assert!(work.iter().all(|w| w.iter().all(|t| fusable(t, w[0].numel()))));
                adam_fused(&work, &c);
                for i in 0..sizes.len() {
                    for (name, r, f) in [("param", &pr[i], &pf[i]), ("m", &ms[i], &mf[i]), ("v", &vs[i], &vf[i])] {
                        let differ = r.ne_tensor(f).sum(Kind::Int64).int64_value(&[]);
                        if differ > 0 {
                            let idx = r.ne_tensor(f).nonzero();
                            eprintln!(
                                "{name} size {} step {step} idx {:?}",
                                sizes[i],
                                Vec::<i64>::try_from(idx.flatten(0, -1)).unwrap()
                            );
                            let j = idx.flatten(0, -1).int64_value(&[0]);
                            eprintln!(
                                "  ref {:e} fused {:e}; m {:e} {:e} v {:e} {:e} g {:e}",
                                r.double_value(&[j]),
                                f.double_value(&[j]),
                                ms[i].double_value(&[j]),
                                mf[i].double_value(&[j]),
                                vs[i].double_value(&[j]),
                                vf[i].double_value(&[j]),
                                grads[i].double_value(&[j])
                            );
                        }
                        assert_eq!(
                            differ, 0,
                            "{nthreads} threads, step {step}, size {}: {name} differs in {differ} elements",
                            sizes[i]
                        );
                    }
                }
            }
            pr.clear();
            ms.clear();
            vs.clear();
        }
        tch::set_num_threads(threads);
    }
}
