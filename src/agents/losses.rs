//! The losses, as pure functions of tensors: quantile Huber (Eq. 4), the adaptive truncated
//! target (the drop counts come from [`super::truncation`]), TD3+BC's actor loss (Eq. 1), TD3's twin-critic loss, behaviour cloning.
//!
//! Layouts: critic atoms `[batch, n_critics, n_quantiles]`; pooled targets `[batch, m]` with a
//! `[batch, m]` mask (1 = kept atom); actions `[batch, act_dim]`; scalars per sample `[batch]`.
//! In packed training (S members) `batch` is S·B member-major rows; the losses that average
//! over the batch take `members` and return one value per member, `[S]` (their sum is the
//! loss to differentiate: members share no parameters).
use tch::{Kind, Tensor};

use crate::config::LossNorm;

/// τ_j = (j + 0.5) / N_A, `[n_quantiles]`.
pub fn quantile_midpoints(n_quantiles: i64, device: tch::Device) -> Tensor {
    (Tensor::arange(n_quantiles, (Kind::Float, device)) + 0.5) / n_quantiles as f64
}

/// The adaptive truncated target. Pools the `N_C·N_A` target atoms of each sample, sorts them
/// ascending, keeps the lowest `N_C·N_A − drop[b]` and forms `r + γ(1 − terminal)·atom`.
/// Returns `(target, mask)`, both `[batch, N_C·N_A − c_min]` (no sample keeps more).
pub fn truncated_target(
    next_atoms: &Tensor,
    drop: &Tensor,
    reward: &Tensor,
    terminal: &Tensor,
    gamma: f64,
    c_min: i64,
) -> (Tensor, Tensor) {
    let (b, nc, na) = next_atoms.size3().expect("next_atoms is [batch, n_critics, n_quantiles]");
    debug_assert_eq!(drop.size(), vec![b]);
    debug_assert_eq!(reward.size(), vec![b]);
    debug_assert_eq!(terminal.size(), vec![b]);
    let total = nc * na;
    let m = total - c_min;
    let (sorted, _) = next_atoms.reshape([b, total]).sort(-1, false);
    let kept = sorted.narrow(1, 0, m); // [batch, m]
    let idx = Tensor::arange(m, (Kind::Int64, next_atoms.device())).unsqueeze(0); // [1, m]
    let n_keep = (drop.neg() + total).unsqueeze(1); // [batch, 1]
    let mask = idx.lt_tensor(&n_keep).to_kind(Kind::Float); // [batch, m]
    let not_done = (terminal.neg() + 1.0).unsqueeze(1); // bootstrap mask = 1 − terminal
    let target = reward.unsqueeze(1) + kept * not_done * gamma;
    (target, mask)
}

/// Eq. 4 with the Huber loss (κ): for each sample, (1 / (N'·N_A)) Σ_j Σ_i ρ^κ_{τ_j}(y_i − θ_j),
/// over its own N' kept atoms (`LossNorm::Kept`; `All` divides by the N_C·N_A pooled atoms
/// instead of N'); averaged over samples and critics.
/// `pred` `[batch, N_C, N_A]`, `target`/`mask` `[batch, m]`, `taus` `[N_A]`.
pub fn quantile_huber_loss(
    pred: &Tensor,
    target: &Tensor,
    mask: &Tensor,
    taus: &Tensor,
    kappa: f64,
    norm: LossNorm,
) -> Tensor {
    let (b, nc, na) = pred.size3().expect("pred is [batch, n_critics, n_quantiles]");
    let (bt, m) = target.size2().expect("target is [batch, m]");
    debug_assert_eq!(b, bt);
    debug_assert_eq!(mask.size(), vec![b, m]);
    let delta = target.view([b, 1, 1, m]) - pred.unsqueeze(-1); // [batch, N_C, N_A, m]
    let abs = delta.abs();
    let quad = &delta * &delta * 0.5;
    let lin = (&abs - 0.5 * kappa) * kappa;
    let huber = quad.where_self(&abs.le(kappa), &lin) / kappa;
    let weight = (taus.view([1, 1, na, 1]) - delta.lt(0.0).to_kind(Kind::Float)).abs();
    let per_atom = (weight * huber * mask.view([b, 1, 1, m])).sum_dim_intlist([-1i64].as_slice(), false, Kind::Float);
    let n = match norm {
        LossNorm::Kept => mask.sum_dim_intlist([-1i64].as_slice(), false, Kind::Float).view([b, 1, 1]),
        LossNorm::All => Tensor::from((nc * na) as f32).to_device(pred.device()),
    };
    (per_atom / n).mean(Kind::Float)
}

/// dL/dθ of [`quantile_huber_loss`] in closed form, without the `[batch, N_C, N_A, m]`
/// pairwise tensor. With targets sorted ascending and u = y − θ, each kept target contributes
/// −ρ'(u) = −|τ − 1{u<0}|·clip(u, −κ, κ)/κ, which is constant outside |u| < κ and linear
/// inside; `searchsorted` finds the four ranges and prefix sums add them up. Cost
/// O(batch·(m + N_C·N_A·log m)) instead of O(batch·N_C·N_A·m). Sums run in float64 so the
/// result matches the pairwise form to ~1e-7.
/// `pred` `[batch, N_C, N_A]`; `target` `[batch, m]` sorted ascending per row; `mask` as in
/// `truncated_target` (the kept atoms are a prefix of each row). The gradient is that of each
/// member's own mean (batch = `members`·B rows), normalised by `norm` as the loss is.
pub fn quantile_huber_grad(
    pred: &Tensor,
    target: &Tensor,
    mask: &Tensor,
    taus: &Tensor,
    kappa: f64,
    members: i64,
    norm: LossNorm,
) -> Tensor {
    let (b, nc, na) = pred.size3().expect("pred is [batch, n_critics, n_quantiles]");
    let f64k = (Kind::Double, pred.device());
    let y = target.to_kind(Kind::Double);
    let theta = pred.to_kind(Kind::Double).reshape([b, nc * na]); // [batch, K]
    let n = mask.sum_dim_intlist([-1i64].as_slice(), false, Kind::Double).view([b, 1]); // N' per sample
    let prefix = Tensor::cat(&[Tensor::zeros([b, 1], f64k), y.cumsum(1, Kind::Double)], 1); // [batch, m+1]
    let [p1, p2, p3] = counts_below(&y, &theta, &n.to_kind(Kind::Int64), kappa);
    let s = |p: &Tensor| prefix.gather(1, p, false);
    let tau = taus.to_kind(Kind::Double).view([1, 1, na]).expand([b, nc, na], false).reshape([b, nc * na]);
    let (p1f, p2f, p3f) = (p1.to_kind(Kind::Double), p2.to_kind(Kind::Double), p3.to_kind(Kind::Double));
    let low = -(&tau.neg() + 1.0) * &p1f; // u < −κ: −(1 − τ) each
    let mid_low = (&tau.neg() + 1.0) / kappa * (s(&p2) - s(&p1) - &theta * (&p2f - &p1f)); // −κ ≤ u < 0
    let mid_high = &tau / kappa * (s(&p3) - s(&p2) - &theta * (&p3f - &p2f)); // 0 ≤ u < κ
    let high = &tau * (&n - &p3f); // u ≥ κ: τ each
    let denom = match norm {
        LossNorm::Kept => n.shallow_clone(),                           // N' per sample
        LossNorm::All => Tensor::full([b, 1], (nc * na) as f64, f64k), // every pooled atom
    };
    let dsum = -(low + mid_low + mid_high + high) / &denom; // d/dθ of (1/N') Σ_i ρ(y_i − θ), or 1/(N_C·N_A)
    (dsum / ((b / members) * nc * na) as f64).to_kind(pred.kind()).view([b, nc, na])
}

/// For each atom θ of each row, the number of kept targets strictly below θ − κ, θ and θ + κ,
/// `[batch, K]` Int64 each: `searchsorted(y_row, v, side = "left")` capped at the row's N'.
/// `y` `[batch, m]` sorted ascending per row (float64), `theta` `[batch, K]` (float64), `n_keep`
/// `[batch, 1]` Int64. On the CPU the three binary searches per atom run in one host pass
/// (libtorch's searchsorted was ~10 % of a DARL step); elsewhere, libtorch's searchsorted.
/// Both give the same integers (`host_counts_below_equal_searchsorted`).
fn counts_below(y: &Tensor, theta: &Tensor, n_keep: &Tensor, kappa: f64) -> [Tensor; 3] {
    if y.device() != tch::Device::Cpu {
        let count = |v: &Tensor| v.searchsorted(y, false, false, "left", None::<Tensor>).minimum(n_keep);
        return [count(&(theta - kappa)), count(theta), count(&(theta + kappa))];
    }
    let (b, m) = y.size2().expect("y is [batch, m]");
    let k = theta.size()[1];
    let host = |t: &Tensor| Vec::<f64>::try_from(t.contiguous().view(-1)).expect("float64 tensor");
    let (ys, th) = (host(y), host(theta));
    let caps = Vec::<i64>::try_from(n_keep.contiguous().view(-1)).expect("int64 tensor");
    let mut out = [vec![0i64; (b * k) as usize], vec![0i64; (b * k) as usize], vec![0i64; (b * k) as usize]];
    for (r, (row, thetas)) in ys.chunks_exact(m as usize).zip(th.chunks_exact(k as usize)).enumerate() {
        let cap = caps[r];
        for (j, &t) in thetas.iter().enumerate() {
            for (o, v) in out.iter_mut().zip([t - kappa, t, t + kappa]) {
                // libtorch's lower bound moves right while !(y[mid] >= v).
                o[r * k as usize + j] = (row.partition_point(|&x| !(x >= v)) as i64).min(cap);
            }
        }
    }
    out.map(|o| Tensor::from_slice(&o).view([b, k]))
}

/// The fast form of [`quantile_huber_loss`] for training: a surrogate whose gradient w.r.t.
/// `pred` equals the pairwise loss's (`(pred · g.detach()).sum()`); its value is not the loss.
pub fn quantile_huber_surrogate(
    pred: &Tensor,
    target: &Tensor,
    mask: &Tensor,
    taus: &Tensor,
    kappa: f64,
    members: i64,
    norm: LossNorm,
) -> Tensor {
    let g = tch::no_grad(|| quantile_huber_grad(pred, target, mask, taus, kappa, members, norm));
    (pred * g).sum(Kind::Float)
}

/// TD3+BC's actor loss (Eq. 1) per member: −λ·mean Q(s, π(s)) + mean (π(s) − a)²,
/// λ = α / mean|Q| (detached). `q` `[S·B]`, `pi`/`actions` `[S·B, act_dim]`. Returns
/// `(loss, λ)`, both `[S]`; λ stays a tensor (no host sync).
pub fn td3bc_actor_loss(q: &Tensor, pi: &Tensor, actions: &Tensor, alpha: f64, members: i64) -> (Tensor, Tensor) {
    let q = q.view([members, -1]); // [S, B]
    let dims = [1i64].as_slice();
    let lambda = (q.abs().mean_dim(dims, false, Kind::Float).detach().clamp_min(1e-8)).reciprocal() * alpha;
    let bc = (pi - actions).square().view([members, -1]).mean_dim(dims, false, Kind::Float);
    (-(q.mean_dim(dims, false, Kind::Float) * &lambda) + bc, lambda)
}

/// Behaviour cloning: mean squared error to the dataset action.
pub fn bc_loss(pi: &Tensor, actions: &Tensor) -> Tensor {
    (pi - actions).square().mean(Kind::Float)
}

/// TD3's twin-critic loss per member: Σ_c mean (Q_c − y)². `q` `[S·B, n_critics, 1]`,
/// `y` `[S·B]` → `[S]`.
pub fn twin_mse_loss(q: &Tensor, y: &Tensor, members: i64) -> Tensor {
    let (rows, nc, _) = q.size3().expect("q is [batch, n_critics, 1]");
    let diff = q.view([members, rows / members, nc]) - y.view([members, rows / members, 1]);
    diff.square().mean_dim([1i64].as_slice(), false, Kind::Float).sum_dim_intlist([1i64].as_slice(), false, Kind::Float)
}

/// TD3's target: r + γ(1 − terminal)·min_c Q'_c, `[batch]`. `q_next` `[batch, n_critics, 1]`.
pub fn twin_min_target(q_next: &Tensor, reward: &Tensor, terminal: &Tensor, gamma: f64) -> Tensor {
    let (b, nc, _) = q_next.size3().expect("q_next is [batch, n_critics, 1]");
    let (min, _) = q_next.view([b, nc]).min_dim(1, false);
    reward + (terminal.neg() + 1.0) * min * gamma
}

/// IQL's expectile loss of V: mean |τ − 1(u < 0)|·u², with u = Q̄ − V `[batch]` → scalar.
pub fn expectile_loss(u: &Tensor, tau: f64) -> Tensor {
    let weight = (u.lt(0.0).to_kind(Kind::Float) - tau).abs();
    (weight * u.square()).mean(Kind::Float)
}

/// Σ over the action dims of log N(a; μ, σ²), σ = exp(log σ): `[batch]`. `mean`/`actions`
/// `[batch, act_dim]`, `log_std` `[act_dim]` or `[batch, act_dim]`.
pub fn gaussian_log_prob(mean: &Tensor, log_std: &Tensor, actions: &Tensor) -> Tensor {
    let z = (actions - mean) / log_std.exp();
    let per_dim = z.square() * -0.5 - log_std - 0.5 * (2.0 * std::f64::consts::PI).ln();
    per_dim.sum_dim_intlist([1i64].as_slice(), false, Kind::Float)
}

/// CQL's conservative term of one critic: mean over the batch of
/// T·logsumexp(q_ood / T) − Q(s, a), with `q_ood` `[batch, n]` (the sampled actions' Q, each less
/// its log density when importance-sampled) and `q_data` `[batch]`.
pub fn cql_penalty(q_ood: &Tensor, q_data: &Tensor, temperature: f64) -> Tensor {
    let lse = (q_ood / temperature).logsumexp([1i64].as_slice(), false) * temperature;
    (lse - q_data).mean(Kind::Float)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn t(v: &[f32], shape: &[i64]) -> Tensor {
        Tensor::from_slice(v).reshape(shape)
    }

    #[test]
    fn quantile_huber_golden() {
        // Golden value from the .venv PyTorch, computed with explicit loops:
        //   pred = [[[0,.5,1],[.2,.4,2.5]],[[-1,0,1],[3,-.5,.25]]]; target = [[.1,.3,1.7,2.2],[-.3,.9,5,7]]
        //   keep = [4, 2]; taus = (arange(3)+.5)/3
        //   tot = Σ_b Σ_c Σ_j (1/keep[b]) Σ_{i<keep[b]} |τ_j − 1{u<0}|·huber(u),  u = target[b,i] − pred[b,c,j]
        //   print(tot / 12)  ->  0.30140626430511475
        let pred = t(&[0.0, 0.5, 1.0, 0.2, 0.4, 2.5, -1.0, 0.0, 1.0, 3.0, -0.5, 0.25], &[2, 2, 3]);
        let target = t(&[0.1, 0.3, 1.7, 2.2, -0.3, 0.9, 5.0, 7.0], &[2, 4]);
        let mask = t(&[1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0], &[2, 4]);
        let taus = quantile_midpoints(3, Device::Cpu);
        let l = quantile_huber_loss(&pred, &target, &mask, &taus, 1.0, LossNorm::Kept).double_value(&[]);
        assert!((l - 0.301_406_264_305_114_75).abs() < 1e-6, "{l}");
    }

    /// The host pass gives libtorch's searchsorted counts exactly, ties and caps included.
    #[test]
    fn host_counts_below_equal_searchsorted() {
        tch::manual_seed(4);
        let (b, m, k, kappa) = (40i64, 30i64, 17i64, 0.5);
        let f64k = (Kind::Double, Device::Cpu);
        // Rounded values so that targets tie with each other and with θ ± κ.
        let (y, _) = (Tensor::randint(12, [b, m], f64k) * 0.5).sort(-1, false);
        let theta = Tensor::randint(14, [b, k], f64k) * 0.5 - 0.5;
        let n_keep = Tensor::randint_low(1, m + 1, [b, 1], (Kind::Int64, Device::Cpu));
        let got = counts_below(&y, &theta, &n_keep, kappa);
        let want = [&theta - kappa, theta.shallow_clone(), &theta + kappa]
            .map(|v| v.searchsorted(&y, false, false, "left", None::<Tensor>).minimum(&n_keep));
        for (g, w) in got.iter().zip(&want) {
            assert_eq!(g.size(), vec![b, k]);
            assert!(g.equal(w), "host counts differ from searchsorted");
        }
        // Not vacuous: some counts are capped, some ties sit exactly on a target.
        assert!(want[2].eq_tensor(&n_keep).any().int64_value(&[]) == 1);
        let exact_tie = (y.unsqueeze(1) - theta.unsqueeze(2)).eq(0.0).any().int64_value(&[]);
        assert_eq!(exact_tie, 1);
    }

    #[test]
    fn closed_form_gradient_matches_autograd_of_the_pairwise_loss() {
        tch::manual_seed(3);
        let (b, nc, na, total) = (64i64, 5i64, 25i64, 125i64);
        let c_min = 10;
        let atoms = Tensor::randn([b, nc, na], (Kind::Float, Device::Cpu)) * 3.0 + 20.0;
        let drop = Tensor::randint_low(c_min, 60, [b], (Kind::Int64, Device::Cpu));
        let reward = Tensor::randn([b], (Kind::Float, Device::Cpu));
        let terminal = Tensor::randint(2, [b], (Kind::Float, Device::Cpu));
        let (y, mask) = truncated_target(&atoms, &drop, &reward, &terminal, 0.99, c_min);
        assert_eq!(y.size(), vec![b, total - c_min]);
        let pred = (Tensor::randn([b, nc, na], (Kind::Float, Device::Cpu)) * 3.0 + 20.0).set_requires_grad(true);
        let taus = quantile_midpoints(na, Device::Cpu);
        for (kappa, norm) in [(1.0, LossNorm::Kept), (0.5, LossNorm::Kept), (1.0, LossNorm::All)] {
            let loss = quantile_huber_loss(&pred, &y, &mask, &taus, kappa, norm);
            let g_ref = Tensor::run_backward(&[&loss], &[&pred], false, false).remove(0);
            let g_fast = quantile_huber_grad(&pred.detach(), &y, &mask, &taus, kappa, 1, norm);
            let err = (&g_ref - &g_fast).abs().max().double_value(&[]);
            let scale = g_ref.abs().max().double_value(&[]);
            assert!(err <= 1e-5 * scale.max(1e-3), "κ={kappa} {norm:?}: max err {err} (scale {scale})");
            let sur = quantile_huber_surrogate(&pred, &y, &mask, &taus, kappa, 1, norm);
            let g_sur = Tensor::run_backward(&[&sur], &[&pred], false, false).remove(0);
            assert!((&g_sur - &g_fast).abs().max().double_value(&[]) < 1e-9);
        }
    }

    #[test]
    fn truncated_target_drops_per_sample() {
        // python: atoms.reshape(2, 6).sort(-1) -> [[0,1,2,3,4,5], [-1,.5,1,1,2,9]]
        //         r[0] + .9*(1-0)*sorted[0] -> [1.0, 1.9, 2.8, 3.7, 4.6, 5.5]
        let atoms = t(&[5.0, 1.0, 3.0, 2.0, 4.0, 0.0, 1.0, 1.0, 2.0, 9.0, -1.0, 0.5], &[2, 2, 3]);
        let reward = t(&[1.0, -1.0], &[2]);
        let terminal = t(&[0.0, 1.0], &[2]);
        let drop = Tensor::from_slice(&[1i64, 3]);
        let (y, mask) = truncated_target(&atoms, &drop, &reward, &terminal, 0.9, 1);
        assert_eq!(y.size(), vec![2, 5]);
        let y0 = Vec::<f32>::try_from(y.get(0)).unwrap();
        for (a, b) in y0.iter().zip([1.0, 1.9, 2.8, 3.7, 4.6]) {
            assert!((a - b).abs() < 1e-6, "{y0:?}");
        }
        // Terminal sample: the target is the reward alone.
        assert_eq!(Vec::<f32>::try_from(y.get(1)).unwrap(), vec![-1.0; 5]);
        assert_eq!(Vec::<f32>::try_from(mask.get(0)).unwrap(), vec![1.0, 1.0, 1.0, 1.0, 1.0]);
        assert_eq!(Vec::<f32>::try_from(mask.get(1)).unwrap(), vec![1.0, 1.0, 1.0, 0.0, 0.0]);
    }

    #[test]
    fn td3bc_actor_loss_golden() {
        // python: q=[1,-3,2]; pi=[[.5,-.5],[.1,.2],[0,1]]; a=[[.4,-.4],[.3,.2],[0,0]]
        //   lmbda = 2.5 / q.abs().mean(); loss = -lmbda*q.mean() + F.mse_loss(pi, a)
        //   -> lmbda 1.25, loss 0.17666666209697723
        let q = t(&[1.0, -3.0, 2.0], &[3]);
        let pi = t(&[0.5, -0.5, 0.1, 0.2, 0.0, 1.0], &[3, 2]);
        let a = t(&[0.4, -0.4, 0.3, 0.2, 0.0, 0.0], &[3, 2]);
        let (loss, lambda) = td3bc_actor_loss(&q, &pi, &a, 2.5, 1);
        assert!((lambda.double_value(&[0]) - 1.25).abs() < 1e-6);
        assert!((loss.double_value(&[0]) - 0.176_666_662).abs() < 1e-6);
        // Packed: a second member's rows do not change the first member's loss.
        let (l2, lam2) = td3bc_actor_loss(
            &Tensor::cat(&[&q, &(&q * 10.0)], 0),
            &Tensor::cat(&[&pi, &pi], 0),
            &Tensor::cat(&[&a, &(&a * 0.0)], 0),
            2.5,
            2,
        );
        assert_eq!(l2.size(), vec![2]);
        assert!(l2.get(0).equal(&loss.get(0)) && lam2.get(0).equal(&lambda.get(0)));
        assert!((lam2.double_value(&[1]) - 0.125).abs() < 1e-6);
    }

    #[test]
    fn twin_target_uses_min_and_terminal_mask() {
        let q = t(&[1.0, 2.0, 5.0, 3.0], &[2, 2, 1]);
        let y = twin_min_target(&q, &t(&[0.5, 0.5], &[2]), &t(&[0.0, 1.0], &[2]), 0.5);
        assert_eq!(Vec::<f32>::try_from(&y).unwrap(), vec![1.0, 0.5]);
        let l = twin_mse_loss(&q, &t(&[1.0, 3.0], &[2]), 1).double_value(&[0]);
        // critic 0: ((1-1)^2 + (5-3)^2)/2 = 2; critic 1: ((2-1)^2 + (3-3)^2)/2 = 0.5
        assert!((l - 2.5).abs() < 1e-9);
    }
}
