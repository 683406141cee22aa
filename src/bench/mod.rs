//! `darl bench`: gradient steps/s of each agent's update at given sizes (median of repeats
//! after warm-up), the uncertainty path alone, KD-tree build, env stepping, evaluation overhead
//! and training memory — printed as JSON objects that `bench/peer_pytorch.py` mirrors.

mod flops;
mod markdown;
mod packing;
mod profile;
mod sac;
mod suite;

pub use flops::update_flops;
pub use markdown::{bound_markdown, compare_markdown};
pub use packing::{cpu_has_amx_bf16, packing_table};
pub use profile::{profile_case, profile_markdown};
pub use sac::sac_case;
pub use suite::{
    cpu_flags, cpu_line, darl_vs_tqc_markdown, human, machine_facts, machine_header, one_case, real_suite, suite,
    today, CaseRequest,
};

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::Device;

use crate::config::{Algo, Config};
use crate::data::{DeviceData, StateNorm};
use crate::data::{Matrix, Transitions};

/// Why a benchmark case cannot run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error(transparent)]
    File(#[from] crate::fsx::PathError),
    #[error(transparent)]
    Data(#[from] crate::data::DataError),
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    #[error(transparent)]
    Agent(#[from] crate::agents::AgentError),
    #[error(transparent)]
    Pack(#[from] crate::config::PackError),
    #[error(transparent)]
    Uncertainty(#[from] crate::uncertainty::UncertaintyError),
    #[error(transparent)]
    Env(#[from] crate::env::EnvError),
    #[error(transparent)]
    Eval(#[from] crate::eval::EvalError),
    #[error("tensor: {0}")]
    Tensor(#[from] tch::TchError),
    /// A results file that cannot be read, or the PyTorch peer's failure.
    #[error("{}: {message}", path.display())]
    Io { path: std::path::PathBuf, message: String },
    #[error(
        "unknown bench case '{0}': darl, n-darl, tqc, td3bc, bc, iql, cql, uncertainty, gemm, kd-build, env, eval, train-memory"
    )]
    UnknownCase(String),
    #[error("darl's and the peer's losses differ: {0}")]
    LossMismatch(String),
}

type Result<T, E = BenchError> = std::result::Result<T, E>;

fn io_err(path: &std::path::Path, message: impl std::fmt::Display) -> BenchError {
    BenchError::Io { path: path.to_path_buf(), message: message.to_string() }
}

/// Network and problem sizes of one update benchmark (defaults: the shipped configs').
#[derive(Debug, Clone)]
pub struct Sizes {
    pub obs_dim: i64,
    pub act_dim: i64,
    pub critics: Option<i64>,
    pub quantiles: Option<i64>,
    pub critic_hidden: Option<Vec<i64>>,
    pub actor_hidden: Option<Vec<i64>>,
    pub batch: i64,
    pub dataset_size: usize,
    /// A real dataset (D4RL layout) instead of synthetic transitions; its dims win.
    pub dataset: Option<std::path::PathBuf>,
    /// Precision of the networks' matmuls (train.precision).
    pub precision: crate::config::Precision,
    /// Where the update cases run.
    pub device: Device,
}

/// The transitions a case runs on: the given dataset's, or synthetic ones of the sizes.
fn transitions(s: &Sizes, m: usize) -> Result<Transitions> {
    match &s.dataset {
        Some(p) => {
            let d = crate::data::load(&crate::data::resolve_path(&p.display().to_string())?)?;
            Ok(d.transitions(crate::config::TimeLimits::Drop, 1000)?)
        }
        None => Ok(synthetic(m, s.obs_dim as usize, s.act_dim as usize, 0)),
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct BenchResult {
    pub case: String,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub steps_per_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub ms_per_batch: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub wall_s: Option<f64>,
    /// Free-form numbers of the case (repeats, ratios, sizes, peak RSS in MiB, …).
    #[serde(default)]
    pub extra: serde_json::Map<String, serde_json::Value>,
    /// Which binary, libtorch, device, threads and precision measured it (darl's records).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub provenance: Option<crate::provenance::Provenance>,
}

/// Peak resident set size of this process so far, MiB (getrusage).
pub fn peak_rss_mib() -> f64 {
    // SAFETY: getrusage fills the struct we pass.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    u.ru_maxrss as f64 / 1024.0
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// A random dataset of the given sizes (states N(0,1), actions U(−1,1), 1 % terminals).
pub fn synthetic(m: usize, od: usize, ad: usize, seed: u64) -> Transitions {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut normal = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.sample(rand_distr::StandardNormal)).collect() };
    let obs = normal(m * od);
    let next = normal(m * od);
    let rewards = normal(m);
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 1);
    let actions: Vec<f32> = (0..m * ad).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    let terminals: Vec<f32> = (0..m).map(|_| if rng.random_range(0..100) == 0 { 1.0 } else { 0.0 }).collect();
    Transitions {
        obs: Matrix { rows: m, dim: od, data: obs },
        actions: Matrix { rows: m, dim: ad, data: actions },
        rewards,
        next_obs: Matrix { rows: m, dim: od, data: next },
        terminals,
    }
}

/// The shipped config of `algo` with the benchmark's sizes applied.
pub fn bench_config(algo: Algo, s: &Sizes) -> Result<Config> {
    let path = std::path::PathBuf::from(env!("DARL_BUILD_ROOT"))
        .join(format!("configs/{}/hopper-medium-v2.yaml", algo.name()));
    let mut cfg = Config::from_file(&path)?;
    if let Some(v) = s.critics {
        cfg.critic.n_critics = v;
    }
    if let Some(v) = s.quantiles {
        cfg.critic.n_quantiles = v;
    }
    if let Some(v) = &s.critic_hidden {
        cfg.critic.hidden = v.clone();
    }
    if let Some(v) = &s.actor_hidden {
        cfg.actor.hidden = v.clone();
    }
    cfg.train.batch_size = s.batch;
    let atoms = cfg.critic.n_critics * cfg.critic.n_quantiles;
    if algo == Algo::Darl || algo == Algo::Tqc {
        // Keep the shipped drop fractions when the atom count changes.
        let (c_min, c_max) = (cfg.truncation.c_min, cfg.truncation.c_max);
        cfg.truncation.c_min = (c_min * atoms / 125).min(atoms - 1);
        cfg.truncation.c_max =
            if algo == Algo::Tqc { cfg.truncation.c_min } else { (c_max * atoms / 125).min(atoms - 1) };
    }
    cfg.train.precision = s.precision;
    cfg.validate(&path)?;
    Ok(cfg)
}

/// Update steps/s of `algo` at `sizes`: `warmup` steps, then `repeats` timed windows of
/// `seconds / repeats` each; the median window's rate.
/// With `members` > 1 the runs (seeds 0..members) train packed, and the rate counts packed
/// steps (`steps_per_s`); `member_steps_per_s` = members × that.
pub fn update_case(
    name: &str,
    algo: Algo,
    sizes: &Sizes,
    seconds: f64,
    repeats: usize,
    members: usize,
) -> Result<BenchResult> {
    let cfg = bench_config(algo, sizes)?;
    let cfgs: Vec<_> = (0..members.max(1) as u64).map(|s| crate::config::Config { seed: s, ..cfg.clone() }).collect();
    tch::manual_seed(0);
    let t = transitions(sizes, sizes.dataset_size)?;
    let (od, ad) = (t.obs.dim as i64, t.actions.dim as i64);
    let norm = StateNorm::fit(&t, true, cfg.train.state_norm_eps);
    let data = DeviceData::new(&t, &norm, sizes.device);
    let tf = Instant::now();
    let pack = crate::config::Pack::new(cfgs)?;
    let mut agent = crate::agents::build(&pack, od, ad, 1.0, &data.obs, &data.actions, sizes.device)?;
    // CUDA runs asynchronously: a window ends when the device has finished its work.
    let sync = || {
        if let Device::Cuda(i) = sizes.device {
            tch::Cuda::synchronize(i as i64);
        }
    };
    let fit_s = tf.elapsed().as_secs_f64();
    let mut rngs: Vec<ChaCha8Rng> = (0..pack.len() as u64).map(ChaCha8Rng::seed_from_u64).collect();
    let width = cfg.noise_width(ad);
    let mut sample =
        || crate::data::Batch::concat(rngs.iter_mut().map(|r| data.sample(r, sizes.batch, width)).collect());
    let mut step = 0u64;
    let warm = Instant::now();
    while warm.elapsed().as_secs_f64() < (seconds * 0.1).max(0.5) || step < 10 {
        step += 1;
        let b = sample();
        agent.update(&b, step, false);
    }
    let mut rates = Vec::new();
    for _ in 0..repeats.max(1) {
        let t0 = Instant::now();
        let mut n = 0u64;
        while t0.elapsed().as_secs_f64() < seconds / repeats.max(1) as f64 || n < 2 {
            step += 1;
            n += 1;
            let b = sample();
            agent.update(&b, step, false);
        }
        sync();
        rates.push(n as f64 / t0.elapsed().as_secs_f64());
    }
    let mut extra = serde_json::Map::new();
    extra.insert("repeats".into(), rates.iter().map(|r| (r * 10.0).round() / 10.0).collect::<Vec<_>>().into());
    extra.insert("critics".into(), cfg.critic.n_critics.into());
    extra.insert("quantiles".into(), cfg.critic.n_quantiles.into());
    extra.insert("critic_hidden".into(), cfg.critic.hidden.clone().into());
    extra.insert("actor_hidden".into(), cfg.actor.hidden.clone().into());
    extra.insert("batch".into(), sizes.batch.into());
    extra.insert("dataset_size".into(), t.len().into());
    extra.insert("fit_s".into(), fit_s.into());
    extra.insert("peak_rss_mib".into(), peak_rss_mib().into());
    extra.insert("threads".into(), tch::get_num_threads().into());
    extra.insert("gflop_per_step".into(), (update_flops(&cfg, od, ad, sizes.batch) * pack.len() as f64 / 1e9).into());
    let rate = median(rates);
    extra.insert("members".into(), pack.len().into());
    extra.insert("precision".into(), format!("{:?}", cfg.train.precision).to_lowercase().into());
    extra.insert("device".into(), format!("{:?}", sizes.device).to_lowercase().into());
    extra.insert("member_steps_per_s".into(), (rate * pack.len() as f64).into());
    Ok(BenchResult { case: name.into(), steps_per_s: Some(rate), extra, ..Default::default() })
}

/// Single-precision matrix-multiply rate of libtorch on this machine, GFLOP/s: the best of
/// several timed `[5, 256, 256] × [5, 256, 256]` batched products (the critic ensemble's
/// hidden layer at batch 256) and of 1024² products.
pub fn gemm_case() -> Result<BenchResult> {
    let opts = (tch::Kind::Float, Device::Cpu);
    let rate = |a: &tch::Tensor, b: &tch::Tensor, flop: f64| -> f64 {
        let mut best = 0.0f64;
        for _ in 0..7 {
            let t0 = Instant::now();
            for _ in 0..20 {
                let _ = a.matmul(b);
            }
            best = best.max(20.0 * flop / t0.elapsed().as_secs_f64() / 1e9);
        }
        best
    };
    let (a, b) = (tch::Tensor::randn([5, 256, 256], opts), tch::Tensor::randn([5, 256, 256], opts));
    let ens = rate(&a, &b, 2.0 * 5.0 * 256f64.powi(3));
    let bf = |t: &tch::Tensor| t.to_kind(tch::Kind::BFloat16);
    let ens_bf16 = rate(&bf(&a), &bf(&b), 2.0 * 5.0 * 256f64.powi(3));
    let (a, b) = (tch::Tensor::randn([1024, 1024], opts), tch::Tensor::randn([1024, 1024], opts));
    let big = rate(&a, &b, 2.0 * 1024f64.powi(3));
    let mut extra = serde_json::Map::new();
    extra.insert("gflops_ensemble_5x256".into(), ens.into());
    extra.insert("gflops_ensemble_5x256_bf16".into(), ens_bf16.into());
    extra.insert("bf16_speedup".into(), (ens_bf16 / ens).into());
    extra.insert("amx_bf16".into(), cpu_has_amx_bf16().into());
    extra.insert("gflops_1024".into(), big.into());
    extra.insert("threads".into(), tch::get_num_threads().into());
    Ok(BenchResult { case: "gemm".into(), extra, ..Default::default() })
}

/// The uncertainty path alone: features + k-th-NN query for `batch` targets against `m` points.
pub fn uncertainty_case(name: &str, sizes: &Sizes, m: usize, repeats: usize) -> Result<BenchResult> {
    let cfg = bench_config(Algo::Darl, sizes)?;
    tch::manual_seed(0);
    let t = transitions(sizes, m)?;
    let ad = t.actions.dim as i64;
    let norm = StateNorm::fit(&t, true, cfg.train.state_norm_eps);
    let data = DeviceData::new(&t, &norm, Device::Cpu);
    let tb = Instant::now();
    let u = crate::uncertainty::DistanceUncertainty::fit(&data.obs, &data.actions, &cfg.uncertainty, 0)?;
    let fit_s = tb.elapsed().as_secs_f64();
    let tr = &cfg.truncation;
    let floor_sq = crate::agents::drop_floor_sq(&u, tr.eta, tr.c_min, tr.c_max);
    let ceil_sq = crate::agents::drop_ceil_sq(&u, tr.eta, tr.c_min, tr.c_max);
    // The device k-NN on this CPU (what a CUDA step queries instead), for the crossover.
    let dk =
        crate::uncertainty::DeviceKnn::new(&u.features(&data.obs, &data.actions), cfg.uncertainty.k, sizes.device)?;
    // The feature net on the device too, so the device path is timed as a CUDA step runs it.
    let u_dev = sizes
        .device
        .is_cuda()
        .then(|| {
            crate::uncertainty::DistanceUncertainty::fit(
                &data.obs.to_device(sizes.device),
                &data.actions.to_device(sizes.device),
                &cfg.uncertainty,
                0,
            )
        })
        .transpose()?;
    let mut dev_times = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (mut times, mut train_times, mut searched, mut queried) = (Vec::new(), Vec::new(), 0usize, 0usize);
    for i in 0..repeats.max(5) + 3 {
        let b = data.sample(&mut rng, sizes.batch, ad);
        let a = (&b.actions + &b.noise * 0.2).clamp(-1.0, 1.0);
        let t0 = Instant::now();
        let r = u.raw(&b.next_obs, &a);
        let _ = r.double_value(&[0]);
        let exact_ms = t0.elapsed().as_secs_f64() * 1e3;
        // The training step's path: the same features, R_k clamped to [floor, ceiling] (where
        // f(U) is C_min below and C_max above).
        let t0 = Instant::now();
        let r = u.index.kth_distance_clamped(&u.features(&b.next_obs, &a), floor_sq, ceil_sq);
        let train_ms = t0.elapsed().as_secs_f64() * 1e3;
        let (s_dev, a_dev) = (b.next_obs.to_device(sizes.device), a.to_device(sizes.device));
        let t0 = Instant::now();
        let f = u_dev.as_ref().unwrap_or(&u).feature_tensor(&s_dev, &a_dev);
        let _ = dk.kth_distance(&f).double_value(&[0]);
        let dev_ms = t0.elapsed().as_secs_f64() * 1e3;
        if i >= 3 {
            dev_times.push(dev_ms);
            times.push(exact_ms);
            train_times.push(train_ms);
            searched += r.iter().filter(|&&x| x * x > floor_sq && x * x < ceil_sq).count();
            queried += r.len();
        }
    }
    let mut extra = serde_json::Map::new();
    extra.insert("train_path_ms_per_batch".into(), median(train_times).into());
    // Features + the device k-NN's exact R_k on `--device` (CPU: the crossover against the tree).
    extra.insert("device_knn_ms_per_batch".into(), median(dev_times).into());
    extra.insert("device".into(), format!("{:?}", sizes.device).to_lowercase().into());
    extra.insert("train_path_full_search_share".into(), (searched as f64 / queried.max(1) as f64).into());
    extra.insert("train_path_floor".into(), (floor_sq as f64).sqrt().into());
    extra.insert("train_path_ceiling".into(), (ceil_sq as f64).sqrt().into());
    extra.insert("m".into(), t.len().into());
    extra.insert(
        "data".into(),
        sizes.dataset.as_ref().map_or("synthetic N(0,1)".to_string(), |p| p.display().to_string()).into(),
    );
    extra.insert("k".into(), cfg.uncertainty.k.into());
    extra.insert("batch".into(), sizes.batch.into());
    extra.insert("fit_s".into(), fit_s.into());
    Ok(BenchResult { case: name.into(), ms_per_batch: Some(median(times)), extra, ..Default::default() })
}

/// The training step's uncertainty path of an [`uncertainty_case`] result as a row of its own.
pub fn train_path_row(r: &BenchResult) -> Option<BenchResult> {
    let ms = r.extra.get("train_path_ms_per_batch")?.as_f64()?;
    let mut extra = serde_json::Map::new();
    for k in ["m", "k", "batch", "train_path_full_search_share", "train_path_floor", "train_path_ceiling"] {
        if let Some(v) = r.extra.get(k) {
            extra.insert(k.into(), v.clone());
        }
    }
    Some(BenchResult { case: format!("{}-train-path", r.case), ms_per_batch: Some(ms), extra, ..Default::default() })
}

/// KD-tree construction over `m` random 8-D feature points.
pub fn kd_build_case(m: usize) -> Result<BenchResult> {
    use crate::config::FEATURE_DIM;
    use crate::uncertainty::{KnnIndex, Point};
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let pts: Vec<Point> =
        (0..m).map(|_| std::array::from_fn(|_| rng.sample::<f32, _>(rand_distr::StandardNormal))).collect();
    let t0 = Instant::now();
    let idx = KnnIndex::build(&pts, 5)?;
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    let mut extra = serde_json::Map::new();
    extra.insert("m".into(), idx.m.into());
    extra.insert("dim".into(), FEATURE_DIM.into());
    Ok(BenchResult {
        case: format!("kd-build-{}", m),
        wall_s: Some(ms / 1e3),
        ms_per_batch: None,
        extra,
        ..Default::default()
    })
}

/// Env steps/s with random actions over `n` vectorised gymnasium envs.
pub fn env_case(task: &str, n: usize, steps: usize) -> Result<BenchResult> {
    let task_s = crate::env::resolve_task(task)?;
    let mut env = crate::env::make_vec(&task_s, n)?;
    let spec = env.spec().clone();
    for i in 0..n {
        env.reset_one(i, i as u64)?;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mask = vec![true; n];
    let t0 = Instant::now();
    let mut done = 0;
    while done < steps {
        let a: Vec<f32> = (0..n * spec.act_dim).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let st = env.step(&a, &mask)?;
        for i in 0..n {
            if st.terminated[i] || st.truncated[i] {
                env.reset_one(i, (done + i) as u64)?;
            }
        }
        done += n;
    }
    let rate = done as f64 / t0.elapsed().as_secs_f64();
    let name = if n == 1 { format!("env-{task}-single") } else { format!("env-{task}-vec{n}") };
    Ok(BenchResult { case: name, steps_per_s: Some(rate), ..Default::default() })
}

/// A 10-episode evaluation of an (untrained) actor over 10 envs, against the simulator's own
/// time for the same number of steps (a pure-Python `env.step` loop).
pub fn eval_case(task: &str, episodes: usize, members: usize) -> Result<BenchResult> {
    let task_s = crate::env::resolve_task(task)?;
    let members = members.max(1);
    // As packed training evaluates: one block of envs per member, all stepped in one call.
    let mut env = crate::env::make_vec(&task_s, episodes.min(10) * members)?;
    let spec = env.spec().clone();
    let actors: Vec<crate::agents::Actor> = (0..members)
        .map(|i| {
            tch::manual_seed(i as i64);
            crate::agents::Actor::new(spec.obs_dim as i64, spec.act_dim as i64, &[256, 256], 1.0, Device::Cpu)
        })
        .collect();
    let norm = StateNorm { mean: vec![0.0; spec.obs_dim], std: vec![1.0; spec.obs_dim] };
    let mut policies: Vec<crate::agents::ActorPolicy> = actors
        .iter()
        .map(|actor| {
            let (mean, std) = norm.tensors(Device::Cpu);
            crate::agents::ActorPolicy { actor, mean, std, obs_dim: spec.obs_dim, label: "bench".into() }
        })
        .collect();
    let mut refs: Vec<&mut dyn crate::eval::Policy> =
        policies.iter_mut().map(|p| p as &mut dyn crate::eval::Policy).collect();
    let seeds: Vec<u64> = (0..members as u64).map(|i| 1000 * i).collect();
    // A first pass warms libtorch's per-shape kernels up (untrained actors end episodes early,
    // so one cold pass is mostly that); the second is measured.
    crate::eval::evaluate_blocks(env.as_mut(), &mut refs, episodes, &seeds)?;
    let rs = crate::eval::evaluate_blocks(env.as_mut(), &mut refs, episodes, &seeds)?;
    let env_steps: usize = rs.iter().map(|r| r.env_steps).sum();
    let (wall_s, policy_s) = (rs[0].wall_s, rs[0].policy_s);
    let sim_s = crate::env::time_steps(&task_s, env_steps, task_s.max_episode_steps)?;
    let mut extra = serde_json::Map::new();
    extra.insert("episodes".into(), episodes.into());
    extra.insert("members".into(), members.into());
    extra.insert("env_steps".into(), env_steps.into());
    extra.insert("sim_s".into(), sim_s.into());
    extra.insert("overhead_ratio".into(), (wall_s / sim_s.max(1e-9)).into());
    extra.insert("policy_s".into(), policy_s.into());
    let case =
        if members == 1 { format!("eval-{task}-{episodes}ep") } else { format!("eval-{task}-{episodes}ep-x{members}") };
    Ok(BenchResult { case, wall_s: Some(wall_s), extra, ..Default::default() })
}

/// The peer's losses on darl's inputs: quantile Huber (Eq. 4), the truncated target, the
/// TD3+BC actor loss and the twin MSE, each compared to 1e-5 (relative).
pub fn loss_check_case() -> Result<BenchResult> {
    use crate::agents::{quantile_huber_loss, quantile_midpoints, td3bc_actor_loss, truncated_target, twin_mse_loss};
    use tch::{Kind, Tensor};
    tch::manual_seed(11);
    let cpu = (Kind::Float, Device::Cpu);
    let (b, nc, na, c_min) = (32i64, 5i64, 25i64, 10i64);
    let next_atoms = Tensor::randn([b, nc, na], cpu) * 3.0 + 5.0;
    let drop = Tensor::randint_low(c_min, 60, [b], (Kind::Int64, Device::Cpu));
    let reward = Tensor::randn([b], cpu);
    let terminal = Tensor::randint(2, [b], cpu);
    let (target, mask) = truncated_target(&next_atoms, &drop, &reward, &terminal, 0.99, c_min);
    let pred = Tensor::randn([b, nc, na], cpu) * 3.0 + 5.0;
    let taus = quantile_midpoints(na, Device::Cpu);
    let qh = quantile_huber_loss(&pred, &target, &mask, &taus, 1.0, crate::config::LossNorm::Kept).double_value(&[]);
    let q = Tensor::randn([b], cpu) * 10.0;
    let pi = Tensor::rand([b, 3], cpu) * 2.0 - 1.0;
    let actions = Tensor::rand([b, 3], cpu) * 2.0 - 1.0;
    let (actor, lambda) = td3bc_actor_loss(&q, &pi, &actions, 2.5, 1);
    let (actor, lambda) = (actor.squeeze(), lambda.squeeze());
    let q2 = Tensor::randn([b, 2, 1], cpu);
    let y = Tensor::randn([b], cpu);
    let twin = twin_mse_loss(&q2, &y, 1).double_value(&[0]);
    let dir = tempfile_dir()?;
    let npz = dir.join("loss-inputs.npz");
    let scalar = |v: f64| Tensor::from(v);
    Tensor::write_npz(
        &[
            ("pred", &pred),
            ("target", &target),
            ("mask", &mask),
            ("taus", &taus),
            ("kappa", &scalar(1.0)),
            ("next_atoms", &next_atoms),
            ("drop", &drop),
            ("reward", &reward),
            ("terminal", &terminal),
            ("c_min", &Tensor::from(c_min)),
            ("q", &q),
            ("pi", &pi),
            ("actions", &actions),
            ("alpha", &scalar(2.5)),
            ("q2", &q2),
            ("y", &y),
        ],
        &npz,
    )?;
    let script = std::path::PathBuf::from(env!("DARL_BUILD_ROOT")).join("bench/peer_pytorch.py");
    let o = std::process::Command::new(crate::python::interpreter())
        .arg(&script)
        .arg("--check-loss")
        .arg(&npz)
        .output()
        .map_err(|e| io_err(&script, format!("cannot run: {e}")))?;
    let _ = std::fs::remove_dir_all(&dir);
    if !o.status.success() {
        return Err(io_err(&script, format!("--check-loss failed: {}", String::from_utf8_lossy(&o.stderr))));
    }
    let peer: serde_json::Value =
        serde_json::from_slice(&o.stdout).map_err(|e| io_err(&script, format!("--check-loss printed no JSON: {e}")))?;
    let ours = [
        ("quantile_huber", qh),
        ("truncated_target_sum", (&target * &mask).sum(Kind::Double).double_value(&[])),
        ("mask_sum", mask.sum(Kind::Double).double_value(&[])),
        ("td3bc_actor", actor.double_value(&[])),
        ("lambda", lambda.double_value(&[])),
        ("twin_mse", twin),
    ];
    let mut extra = serde_json::Map::new();
    let mut worst = 0.0f64;
    for (k, v) in ours {
        let p = peer[k].as_f64().unwrap_or(f64::NAN);
        let rel = (v - p).abs() / p.abs().max(1e-12);
        worst = worst.max(if rel.is_nan() { f64::INFINITY } else { rel });
        extra.insert(k.into(), serde_json::json!({"darl": v, "peer": p, "rel_err": rel}));
    }
    extra.insert("max_rel_err".into(), worst.into());
    extra.insert("match".into(), (worst <= 1e-5).into());
    Ok(BenchResult { case: "loss-check".into(), extra, ..Default::default() })
}

fn tempfile_dir() -> Result<std::path::PathBuf> {
    let d = std::env::temp_dir().join(format!("darl-bench-{}", std::process::id()));
    crate::fsx::create_dir_all(&d)?;
    Ok(d)
}

pub fn algo_of(case: &str) -> Result<Algo> {
    Ok(match case {
        "darl" => Algo::Darl,
        "n-darl" => Algo::NDarl,
        "tqc" => Algo::Tqc,
        "td3bc" => Algo::Td3bc,
        "bc" => Algo::Bc,
        "iql" => Algo::Iql,
        "cql" => Algo::Cql,
        other => return Err(BenchError::UnknownCase(other.into())),
    })
}

/// Peak memory of a short real training run on a synthetic `m`-transition dataset (run in a
/// child process by the suite, so the number is this run's alone), with `members` runs packed
/// (each with its own estimator and KD-tree: seeds 0..members).
pub fn memory_case(m: usize, steps: u64, members: usize) -> Result<BenchResult> {
    let sizes = Sizes {
        obs_dim: 11,
        act_dim: 3,
        critics: None,
        quantiles: None,
        critic_hidden: None,
        actor_hidden: None,
        batch: 256,
        dataset_size: m,
        dataset: None,
        precision: crate::config::Precision::Fp32,
        device: Device::Cpu,
    };
    let cfg = bench_config(Algo::Darl, &sizes)?;
    let t0 = Instant::now();
    let t = synthetic(m, 11, 3, 0);
    let norm = StateNorm::fit(&t, true, cfg.train.state_norm_eps);
    let data = DeviceData::new(&t, &norm, Device::Cpu);
    drop(t);
    let cfgs: Vec<Config> = (0..members.max(1) as u64).map(|s| Config { seed: s, ..cfg.clone() }).collect();
    let pack = crate::config::Pack::new(cfgs)?;
    let mut agent = crate::agents::build(&pack, 11, 3, 1.0, &data.obs, &data.actions, Device::Cpu)?;
    let mut rngs: Vec<ChaCha8Rng> = (0..pack.len() as u64).map(ChaCha8Rng::seed_from_u64).collect();
    for step in 1..=steps {
        let b = crate::data::Batch::concat(rngs.iter_mut().map(|r| data.sample(r, 256, 3)).collect());
        agent.update(&b, step, step % 100 == 0);
    }
    let mut extra = serde_json::Map::new();
    extra.insert("dataset_size".into(), m.into());
    extra.insert("steps".into(), steps.into());
    extra.insert("members".into(), pack.len().into());
    extra.insert("peak_rss_mib".into(), peak_rss_mib().into());
    extra.insert("peak_rss_mib_per_member".into(), (peak_rss_mib() / pack.len() as f64).into());
    extra.insert(
        "note".into(),
        "the dataset is generated in memory (no HDF5 read); the real loader's copy is freed after DeviceData is built"
            .into(),
    );
    Ok(BenchResult {
        case: if pack.len() == 1 { format!("train-memory-{m}") } else { format!("train-memory-{m}-x{}", pack.len()) },
        wall_s: Some(t0.elapsed().as_secs_f64()),
        extra,
        ..Default::default()
    })
}

pub fn read_results(path: &std::path::Path) -> Result<Vec<BenchResult>> {
    let text = crate::fsx::read_to_string(path)?;
    serde_json::from_str(&text).map_err(|e| io_err(path, format!("not a JSON list of bench results: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ratio_table_has_eager_and_compiled_columns() {
        let r = |case: &str, sps: f64, compile: Option<f64>| {
            let mut extra = serde_json::Map::new();
            if let Some(c) = compile {
                extra.insert("compile_s".into(), serde_json::json!(c));
            }
            BenchResult { case: case.into(), steps_per_s: Some(sps), extra, ..Default::default() }
        };
        let ours = [r("darl-hopper", 50.0, None), r("tqc-hopper", 40.0, None)];
        let eager = [r("darl-hopper", 10.0, None), r("tqc-hopper", 20.0, None)];
        let compiled = [r("darl-hopper", 25.0, Some(84.0))];
        let t = compare_markdown(&ours, &eager, &compiled);
        let row = t.lines().find(|l| l.starts_with("| darl-hopper")).unwrap();
        assert_eq!(row, "| darl-hopper | 50.00 steps/s | 10.00 steps/s | 5.00× | 25.00 steps/s | 2.00× | 84 s |");
        let row = t.lines().find(|l| l.starts_with("| tqc-hopper")).unwrap();
        assert!(row.ends_with("| 2.00× | — | — | — |"), "{row}");
        // Without a compiled peer the table keeps its four columns.
        assert!(compare_markdown(&ours, &eager, &[]).lines().next().unwrap().matches('|').count() == 5);
    }
}
