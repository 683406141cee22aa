//! The benchmark suite at Hopper (11/3) and HalfCheetah (17/6) sizes, and how its records
//! are shown: a line per number, the machine line and the table's header.
use super::{
    algo_of, env_case, eval_case, gemm_case, kd_build_case, loss_check_case, memory_case, packing_table,
    train_path_row, uncertainty_case, update_case, BenchError, BenchResult, Result, Sizes,
};

/// One named case (`darl bench --case`): its sizes, timing and packing, and the gym task of
/// the env and eval cases.
#[derive(Debug, Clone)]
pub struct CaseRequest {
    pub case: String,
    pub sizes: Sizes,
    pub seconds: f64,
    pub repeats: usize,
    /// Packed runs per update case.
    pub members: usize,
    pub task: String,
}

/// Runs one case. The packing case also gives its markdown table, headed by the machine and
/// `invocation` (the command line that wrote it).
pub fn one_case(r: &CaseRequest, invocation: &str) -> Result<(BenchResult, Option<String>)> {
    let s = &r.sizes;
    let result = match r.case.as_str() {
        "uncertainty" => uncertainty_case("uncertainty", s, s.dataset_size, r.repeats * 4)?,
        "kd-build" => kd_build_case(s.dataset_size)?,
        "env" => env_case(&r.task, 10, 20_000)?,
        "eval" => eval_case(&r.task, 10, r.members)?,
        "train-memory" => memory_case(s.dataset_size, 300, r.members)?,
        "loss-check" => loss_check_case()?,
        "gemm" => gemm_case()?,
        "sac" => super::sac_case(s.obs_dim, s.act_dim, s.batch, r.seconds, r.repeats)?,
        "profile" | "profile-tqc" => {
            let (algo, label) = if r.case == "profile" {
                (crate::config::Algo::Darl, "darl")
            } else {
                (crate::config::Algo::Tqc, "tqc")
            };
            let steps = (r.seconds * 40.0).max(200.0) as u64;
            let res = super::profile_case(&format!("profile-{label}"), algo, s, steps, 200)?;
            let md = format!(
                "# darl bench: one {label} update, stage by stage\n\nMachine: {}. Written by `{invocation}`: {} updates after 200 of warm-up, \
                 batch {}, dataset {}, the shipped networks, {} precision, logging every {} steps as training does; wall time per stage \
                 (`darl::profile` timers around each stage of the update; CPU ops are synchronous).\n\n{}",
                cpu_line(),
                steps,
                s.batch,
                res.extra.get("dataset_size").cloned().unwrap_or_default(),
                format!("{:?}", s.precision).to_lowercase(),
                res.extra.get("log_every").cloned().unwrap_or_default(),
                super::profile_markdown(&res)
            );
            return Ok((res, Some(md)));
        }
        "packing" => {
            let (rows, table) = packing_table(s, r.seconds, r.repeats, &[1, 2, 4, 8])?;
            let md = format!(
                "# darl bench: packed training\n\nMachine: {}. Written by `{invocation}`: DARL updates at Hopper sizes (batch {} per member, dataset {} \
                 synthetic transitions, shipped networks), S runs (seeds 0..S) trained as one model, median of {} \
                 windows of {:.0} s after warm-up, back to back in one process. member-steps/s = S × packed steps/s \
                 (what a sweep gets per run); \"vs S=1 fp32\" divides by the single fp32 run's rate; the bound is the \
                 fp32 batched-GEMM rate below.\n\n{table}",
                cpu_line(),
                s.batch,
                s.dataset_size,
                r.repeats,
                r.seconds / r.repeats.max(1) as f64
            );
            return Ok((rows.into_iter().next_back().unwrap_or_default(), Some(md)));
        }
        algo => update_case(algo, algo_of(algo)?, s, r.seconds, r.repeats, r.members)?,
    };
    Ok((result, None))
}

/// The suite; the memory case runs in a child process so that its peak RSS is its own.
pub fn suite(base: &Sizes, seconds: f64, repeats: usize) -> Result<Vec<BenchResult>> {
    let mut out = Vec::new();
    let check = loss_check_case()?;
    if check.extra.get("match").and_then(|v| v.as_bool()) != Some(true) {
        return Err(BenchError::LossMismatch(serde_json::to_string(&check.extra).unwrap_or_default()));
    }
    let mut push = |r: BenchResult| {
        eprintln!("{}", serde_json::to_string(&r).unwrap_or_default());
        out.push(r);
    };
    for (env, od, ad) in [("hopper", 11, 3), ("halfcheetah", 17, 6)] {
        for algo in ["darl", "n-darl", "tqc", "td3bc"] {
            let s = Sizes { obs_dim: od, act_dim: ad, ..base.clone() };
            push(update_case(&format!("{algo}-{env}"), algo_of(algo)?, &s, seconds, repeats, 1)?);
        }
    }
    push(check);
    let hopper = Sizes { obs_dim: 11, act_dim: 3, ..base.clone() };
    let mut unc = vec![uncertainty_case("uncertainty-hopper", &hopper.clone(), 1_000_000, 20)?];
    // The same on real states: the default dataset of `make run` (hopper random, 1M).
    let real = std::path::PathBuf::from(env!("DARL_BUILD_ROOT")).join("data/hopper-random-gen-v2.hdf5");
    if real.exists() {
        let s = Sizes { dataset: Some(real), ..hopper };
        unc.push(uncertainty_case("uncertainty-hopper-random-gen", &s, 1_000_000, 20)?);
    }
    for r in unc {
        let train = train_path_row(&r);
        push(r);
        train.into_iter().for_each(&mut push);
    }
    push(gemm_case()?);
    push(kd_build_case(1_000_000)?);
    push(env_case("hopper", 1, 5_000)?);
    push(env_case("hopper", 10, 20_000)?);
    push(eval_case("hopper", 10, 1)?);
    push(eval_case("hopper", 10, 4)?);
    let exe = std::env::current_exe().map_err(|e| BenchError::Io { path: "darl".into(), message: e.to_string() })?;
    let o = std::process::Command::new(&exe)
        .args(["bench", "--case", "train-memory", "--dataset-size", "2000000", "--json"])
        .output()
        .map_err(|e| BenchError::Io { path: exe.clone(), message: e.to_string() })?;
    if o.status.success() {
        let mut r: BenchResult = serde_json::from_slice(&o.stdout)
            .map_err(|e| BenchError::Io { path: exe.clone(), message: format!("train-memory output: {e}") })?;
        r.case = "train-memory-2M".into();
        push(r);
    } else {
        eprintln!("train-memory case failed: {}", String::from_utf8_lossy(&o.stderr));
    }
    Ok(out)
}

/// The campaigns' workload (`darl bench --case real`): the darl, tqc and td3bc updates on a
/// real generated set and on synthetic rows of its size (Hopper dims), at this process's thread
/// count; cases are named `<algo>-<data>-<threads>t`, as the peer's `--cases … --name` names
/// them, so [`super::compare_markdown`] pairs them.
pub fn real_suite(base: &Sizes, seconds: f64, repeats: usize) -> Result<Vec<BenchResult>> {
    let dataset = base.dataset.clone().ok_or_else(|| BenchError::Io {
        path: "--dataset".into(),
        message: "the real case needs --dataset (e.g. data/hopper-random-gen-v2.hdf5)".into(),
    })?;
    let label = dataset.file_stem().map_or("real".into(), |s| s.to_string_lossy().replace("-v2", ""));
    let threads = tch::get_num_threads();
    let real = Sizes { dataset: Some(dataset), ..base.clone() };
    let synth = Sizes { dataset: None, dataset_size: 1_000_000, obs_dim: 11, act_dim: 3, ..base.clone() };
    let mut out = Vec::new();
    for (data, sizes) in [(label.as_str(), &real), ("synthetic-1M", &synth)] {
        for algo in ["darl", "tqc", "td3bc"] {
            let r = update_case(&format!("{algo}-{data}-{threads}t"), algo_of(algo)?, sizes, seconds, repeats, 1)?;
            eprintln!("{}", serde_json::to_string(&r).unwrap_or_default());
            out.push(r);
        }
    }
    Ok(out)
}

/// darl / tqc per data set of a [`real_suite`] (the uncertainty path's cost at equal networks).
pub fn darl_vs_tqc_markdown(rs: &[BenchResult]) -> String {
    let mut s = String::from("\n| data, threads | darl / tqc |\n| --- | ---: |\n");
    for d in rs.iter().filter(|r| r.case.starts_with("darl-")) {
        let rest = &d.case["darl-".len()..];
        let t = rs.iter().find(|r| r.case == format!("tqc-{rest}"));
        if let (Some(a), Some(b)) = (d.steps_per_s, t.and_then(|t| t.steps_per_s)) {
            s += &format!("| {rest} | {:.2} |\n", a / b);
        }
    }
    s
}

/// This CPU's vector and matrix extensions that matter here, e.g. "AVX-512, native bf16, no AMX".
pub fn cpu_flags() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let flags: std::collections::BTreeSet<&str> =
        info.lines().find(|l| l.starts_with("flags")).map_or_else(Default::default, |l| l.split_whitespace().collect());
    let has = |f: &str| flags.contains(f);
    format!(
        "{}, {}, {}",
        if has("avx512f") {
            "AVX-512"
        } else if has("avx2") {
            "AVX2 (no AVX-512)"
        } else {
            "no AVX2"
        },
        if has("avx512_bf16") || has("amx_bf16") { "native bf16" } else { "bf16 emulated" },
        if has("amx_bf16") { "AMX-BF16" } else { "no AMX" }
    )
}

/// Today's date (UTC), `YYYY-MM-DD`.
pub fn today() -> String {
    let days =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs() / 86_400) as i64;
    // Civil from days (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    format!("{:04}-{m:02}-{d:02}", yoe + era * 400 + i64::from(m <= 2))
}

/// One case's record as a line per number: `case: steps/s …, ms/batch …`, then the extras.
pub fn human(r: &BenchResult) -> String {
    let mut head = Vec::new();
    for (name, v) in [("steps/s", r.steps_per_s), ("ms/batch", r.ms_per_batch), ("wall s", r.wall_s)] {
        if let Some(v) = v {
            head.push(format!("{name} {v:.2}"));
        }
    }
    let mut out = format!("{}: {}\n", r.case, if head.is_empty() { "-".to_string() } else { head.join(", ") });
    for (k, v) in &r.extra {
        let v = match v.as_f64() {
            Some(x) if v.is_f64() => format!("{x:.3}"),
            _ => v.to_string(),
        };
        out.push_str(&format!("  {k}: {v}\n"));
    }
    out.trim_end().to_string()
}

/// CPU model, cores, libtorch and its intra-op threads.
pub fn cpu_line() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!(
        "{cpu}, {cores} cores; libtorch {} (CPU), {} intra-op threads",
        env!("DARL_BUILD_TORCH_VERSION"),
        tch::get_num_threads()
    )
}

/// `darl info`: this binary's build (versions, commit), its interpreter, CUDA, and how this
/// CPU runs bf16 matmuls, as one JSON object.
pub fn machine_facts() -> serde_json::Value {
    let cuda = tch::Cuda::is_available();
    let devices = if cuda { tch::Cuda::device_count() } else { 0 };
    let paths = crate::python::PyPaths::resolve();
    serde_json::json!({
        "darl": env!("CARGO_PKG_VERSION"),
        "libtorch": env!("DARL_BUILD_TORCH_VERSION"),
        "libtorch_cuda_linked": env!("DARL_BUILD_TORCH_CUDA") == "1",
        "cuda_available": cuda,
        "cuda_devices": devices,
        "python": env!("DARL_BUILD_PYVERSION"),
        "interpreter": paths.interpreter,
        "venv": paths.venv,
        "py_dir": paths.py_dir,
        "python_ok": crate::python::ensure().map(|_| true).unwrap_or(false),
        "git_commit": env!("DARL_BUILD_GIT_COMMIT"),
        "git_dirty": env!("DARL_BUILD_GIT_DIRTY") == "true",
        // train.precision bf16: oneDNN runs bf16 matmuls on AMX tiles where the CPU has them
        // (`darl bench --case gemm` measures the speed-up), on tensor cores under CUDA.
        "bf16_matmuls": if cuda {
            "tensor cores (CUDA)"
        } else if super::cpu_has_amx_bf16() {
            "AMX-BF16 (this CPU)"
        } else {
            "no AMX-BF16 on this CPU: oneDNN falls back to AVX-512-BF16 or emulation (slower than fp32 where neither exists)"
        },
    })
}

/// Where the numbers come from: CPU, cores, libtorch, threads, and the commands.
pub fn machine_header() -> String {
    format!(
        "# darl bench\n\nMachine: {}. Written by `make bench` \
         (`.venv/bin/python bench/peer_pytorch.py --json > results/bench-peer.json`, the same with `--compile` \
         > results/bench-peer-compiled.json, then `target/release/darl bench --json --peer results/bench-peer.json \
         --peer-compiled results/bench-peer-compiled.json --out results/bench.md`). Update cases: \
         batch 256, dataset 200,000 synthetic transitions, the shipped configs' networks, median of 5 windows \
         after warm-up; for steps/s higher is better, for ms and s lower is better (the ratio is always \
         darl's speed-up). `uncertainty-*`: features + exact R_k for 256 targets against 1M pairs; \
         `*-train-path`: what DARL's unlogged update computes instead, clamp(R_k, floor, ceiling) with the floor at the \
         largest R_k whose drop count is still C_min and the ceiling at the smallest whose count is C_max (radius \
         searches settle the queries outside that band, the full k-NN search runs only for the rest), which gives the \
         same drop counts (tested bit-identical).\n",
        cpu_line()
    )
}
