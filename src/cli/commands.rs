//! The `darl train|eval --checkpoint|rollout|collect` commands: flags → library calls.
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use super::*;

/// A config (file, or the algorithm's defaults when `path` is None) with the command line's
/// `--set` and flag overrides applied, validated.
fn train_config(path: Option<&Path>, a: &TrainArgs) -> Result<crate::config::Config> {
    use crate::config::{Config, ConfigError, DeviceChoice};
    let (text, label) = match path {
        Some(p) => (
            std::fs::read_to_string(p)
                .map_err(|e| ConfigError::Io { path: p.to_path_buf(), message: e.to_string() })?,
            p.to_path_buf(),
        ),
        None => {
            let (Some(algo), Some(task)) = (&a.algo, &a.task) else {
                bail!("darl train needs --config FILE, or --algo A with --task T (or --resume RUN_DIR)")
            };
            (Config::defaults_yaml(algo, task)?, PathBuf::from(format!("--algo {algo} --task {task}")))
        }
    };
    let text = Config::apply_sets(&text, &a.set, &label)?;
    let path = label.as_path();
    let mut cfg = Config::from_yaml(&text, path).map_err(|e| set_error(e, &a.set))?;
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    if let Some(d) = &a.dataset {
        // A file path is kept absolute, so that `--resume` works from any directory.
        let p = Path::new(d);
        cfg.dataset = Some(match p.is_file() {
            true => std::fs::canonicalize(p).map(|p| p.display().to_string()).unwrap_or_else(|_| d.clone()),
            false => d.clone(),
        });
    }
    if let Some(v) = a.steps {
        cfg.train.steps = v;
    }
    if let Some(v) = a.eval_every {
        cfg.train.eval_every = v;
    }
    if let Some(v) = a.eval_episodes {
        cfg.train.eval_episodes = v;
    }
    if let Some(v) = a.log_every {
        cfg.train.log_every = v;
    }
    if let Some(v) = a.checkpoint_every {
        cfg.train.checkpoint_every = v;
    }
    if a.no_tensorboard {
        cfg.train.tensorboard = false;
    }
    if let Some(d) = a.device {
        cfg.device = match d {
            DeviceArg::Cpu => DeviceChoice::Cpu,
            DeviceArg::Cuda => DeviceChoice::Cuda,
            DeviceArg::Auto => DeviceChoice::Auto,
        };
    }
    cfg.validate(path)?;
    Ok(cfg)
}

/// `--seeds 0,1,2` or `--seeds 0-5` (or a mix: `0-2,7`).
pub(super) fn parse_seeds(s: &str) -> Result<Vec<u64>> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let bad = || anyhow::anyhow!("--seeds {s}: `{part}` is not a seed or a range like 0-5");
        match part.split_once('-') {
            Some((lo, hi)) => {
                let (lo, hi): (u64, u64) =
                    (lo.trim().parse().map_err(|_| bad())?, hi.trim().parse().map_err(|_| bad())?);
                if hi < lo {
                    return Err(bad());
                }
                out.extend(lo..=hi);
            }
            None => out.push(part.parse().map_err(|_| bad())?),
        }
    }
    let mut sorted = out.clone();
    sorted.sort();
    sorted.dedup();
    if out.is_empty() || sorted.len() != out.len() {
        bail!("--seeds {s}: give one or more distinct seeds");
    }
    Ok(out)
}

pub(super) fn train_cmd(a: TrainArgs) -> Result<()> {
    use crate::train::{MemberRun, RunPlan};
    for (flag, v) in [
        ("--steps", a.steps),
        ("--eval-every", a.eval_every),
        ("--log-every", a.log_every),
        ("--checkpoint-every", a.checkpoint_every),
        ("--eval-episodes", a.eval_episodes.map(|v| v as u64)),
    ] {
        if v == Some(0) {
            bail!("{flag} must be ≥ 1 (got 0 on the command line)");
        }
    }
    if let (Some(r), Some(o)) = (&a.resume, &a.out) {
        if r != o {
            bail!("--resume {} and --out {} name different run directories", r.display(), o.display());
        }
    }
    if a.seeds.is_some() && (a.seed.is_some() || a.resume.is_some()) {
        bail!("--seeds trains several runs: use it without --seed and --resume (--continue resumes each run)");
    }
    // (config, run dir, resume?) of every run this process trains.
    let mut runs: Vec<(crate::config::Config, PathBuf, bool)> = Vec::new();
    match (&a.config, &a.resume) {
        (Some(c), _) | (None, Some(c)) if a.config.is_some() || a.resume.is_some() => {
            let path = if a.config.is_some() { c.clone() } else { c.join("config.yaml") };
            let cfg = train_config(Some(&path), &a)?;
            match &a.seeds {
                Some(list) => {
                    for seed in parse_seeds(list)? {
                        let mut m = cfg.clone();
                        m.seed = seed;
                        let name =
                            crate::train::default_run_dir(&m).file_name().map(|n| n.to_owned()).unwrap_or_default();
                        let dir = match &a.out {
                            Some(parent) => parent.join(name),
                            None => crate::train::default_run_dir(&m),
                        };
                        runs.push((m, dir, a.continue_runs));
                    }
                }
                None => {
                    let dir = a
                        .resume
                        .clone()
                        .or_else(|| a.out.clone())
                        .unwrap_or_else(|| crate::train::default_run_dir(&cfg));
                    runs.push((cfg, dir, a.resume.is_some() || a.continue_runs));
                }
            }
        }
        _ if !a.member.is_empty() => {}
        _ if a.algo.is_some() => {
            let cfg = train_config(None, &a)?;
            let seeds = match &a.seeds {
                Some(list) => parse_seeds(list)?,
                None => vec![cfg.seed],
            };
            for seed in seeds {
                let mut m = cfg.clone();
                m.seed = seed;
                let dir = match (&a.out, a.seeds.is_some()) {
                    (Some(parent), true) => {
                        parent.join(crate::train::default_run_dir(&m).file_name().unwrap_or_default())
                    }
                    (Some(d), false) => d.clone(),
                    (None, _) => crate::train::default_run_dir(&m),
                };
                runs.push((m, dir, a.continue_runs));
            }
        }
        _ => bail!(
            "darl train needs --config FILE, or --algo A --task T (or --resume RUN_DIR, or --member CONFIG=RUN_DIR)"
        ),
    }
    for m in &a.member {
        let (c, d) = m.split_once('=').with_context(|| format!("--member {m}: expected CONFIG=RUN_DIR"))?;
        if c.trim().is_empty() || d.trim().is_empty() {
            bail!(
                "--member {m}: expected CONFIG=RUN_DIR with both parts (got an empty {})",
                if c.trim().is_empty() { "CONFIG" } else { "RUN_DIR" }
            );
        }
        runs.push((train_config(Some(Path::new(c)), &a)?, PathBuf::from(d), true));
    }
    // One (config, seed) trains once, as `--seeds 0,0` is refused.
    for (i, (cfg, dir, _)) in runs.iter().enumerate() {
        if let Some((_, other, _)) = runs[..i].iter().find(|r| r.0.to_yaml() == cfg.to_yaml()) {
            bail!(
                "{} and {} would train the same config with the same seed ({} s{}): each (config, seed) trains once",
                other.display(),
                dir.display(),
                cfg.label(),
                cfg.seed
            );
        }
    }
    if a.out.is_none() && a.resume.is_none() && a.member.is_empty() {
        // The default lies under the project, not the current directory: say where.
        for (_, dir, _) in &runs {
            eprintln!(
                "darl train: run dir {} (the project's results/runs; --out DIR puts it elsewhere)",
                dir.display()
            );
        }
    }
    let first = runs[0].0.clone();
    let device = crate::train::pick_device(first.device)?;
    warn_busy_threads(&first, device);
    let allow_bf16 = a.allow_slow_bf16 || std::env::var_os(crate::nets::ALLOW_SLOW_BF16_ENV).is_some();
    if device == tch::Device::Cpu
        && runs.iter().any(|r| r.0.train.precision == crate::config::Precision::Bf16)
        && !crate::nets::cpu_has_native_bf16()
        && !allow_bf16
    {
        bail!(
            "train.precision: bf16, but this CPU has no native bf16 matmuls (no AMX-BF16 or AVX512-BF16): they would be emulated, ~19x slower than fp32; use --set train.precision=fp32, or pass --allow-slow-bf16"
        );
    }
    // Everything about the run dirs is settled before the (slow) loads, and nothing is written
    // to them until the inputs are known to be good.
    let mut members = Vec::new();
    let mut locks = Vec::new();
    let mut created = Vec::new();
    for (i, (cfg, dir, _)) in runs.iter().enumerate() {
        let conflicts = first.pack_conflicts(cfg);
        if !conflicts.is_empty() {
            bail!(
                "{} and {} cannot train in one process: their configs differ in {} (packing allows seed, label, truncation.eta/c_min/c_max, the uncertainty settings and darl/tqc/n-darl)",
                runs[0].1.display(),
                dir.display(),
                conflicts.join(", ")
            );
        }
        if runs[..i].iter().any(|r| r.1 == *dir) {
            bail!("{}: named twice (each packed run needs its own directory)", dir.display());
        }
    }
    let setup = || -> Result<()> {
        for (cfg, dir, resume) in runs {
            // The dir and each missing ancestor (a --seeds parent), innermost first.
            let mut d = Some(dir.as_path());
            while let Some(p) = d.filter(|p| !p.as_os_str().is_empty() && !p.exists()) {
                if !created.iter().any(|c| c == p) {
                    created.push(p.to_path_buf());
                }
                d = p.parent();
            }
            let plan: RunPlan = crate::train::prepare(&cfg, &dir, resume, a.force).map_err(|e| match e {
                // `--seeds` forbids --resume: its way to continue is --continue.
                crate::train::TrainError::Exists { run_dir, detail } if a.seeds.is_some() => anyhow::anyhow!(
                    "{}: already holds a run ({detail}); pass --continue to continue the --seeds runs, or --force to start them over",
                    run_dir.display()
                ),
                e => e.into(),
            })?;
            locks.push(crate::train::lock_run(&dir)?);
            members.push(MemberRun { cfg, run_dir: dir, plan });
        }
        Ok(())
    };
    let result = setup().and_then(|_| train_members(std::mem::take(&mut members), &a));
    if result.is_err() {
        // A run that failed before writing anything leaves no empty directory behind.
        drop(locks);
        // Innermost first (each ancestor after its children), so emptied parents go too.
        created.sort_by_key(|d| std::cmp::Reverse(d.components().count()));
        for d in created {
            let only_lock =
                std::fs::read_dir(&d).map(|rd| rd.flatten().all(|e| e.file_name() == ".lock")).unwrap_or(false);
            if only_lock {
                let _ = std::fs::remove_file(d.join(".lock"));
                let _ = std::fs::remove_dir(&d);
            }
        }
    }
    result
}

/// SIGINT/SIGTERM set the returned flag: the run finishes its step, checkpoints and exits.
/// A second signal a second or more after the first exits at once (130, no checkpoint); one
/// that comes sooner is the same request delivered twice (a terminal's Ctrl-C reaches
/// `darl sweep` and its runs, and the sweep passes it on), so it is ignored.
fn stop_on_signals() -> Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
    use std::sync::Arc;
    fn monotonic_ms() -> i64 {
        let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: clock_gettime writes the struct we own; it is async-signal-safe.
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        ts.tv_sec * 1000 + ts.tv_nsec / 1_000_000 + 1 // ≥ 1: 0 means "no signal yet"
    }
    let stop = Arc::new(AtomicBool::new(false));
    let first_ms = Arc::new(AtomicI64::new(0));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let (stop, first_ms) = (stop.clone(), first_ms.clone());
        // SAFETY: the handler only touches atomics and calls clock_gettime and _exit, all
        // async-signal-safe.
        unsafe {
            signal_hook::low_level::register(sig, move || {
                let now = monotonic_ms();
                match first_ms.compare_exchange(0, now, Ordering::SeqCst, Ordering::SeqCst) {
                    Ok(_) => stop.store(true, Ordering::SeqCst),
                    Err(t0) if now - t0 >= 1000 => libc::_exit(130),
                    Err(_) => {}
                }
            })?;
        }
    }
    Ok(stop)
}

/// Loads the data and env of `members` (one run or a pack) and trains them.
fn train_members(members: Vec<crate::train::MemberRun>, a: &TrainArgs) -> Result<()> {
    for m in &members {
        for w in &m.plan.warnings {
            eprintln!("darl: warning: {}: {w}", m.run_dir.display());
        }
        if let Some((step, dir)) = &m.plan.checkpoint {
            eprintln!("darl: resuming from step {step} ({})", dir.display());
        }
    }
    let stop = stop_on_signals()?;
    let dirs: Vec<PathBuf> = members.iter().map(|m| m.run_dir.clone()).collect();
    let summaries = crate::train::load_and_train(members, Some(stop))?;
    if a.json {
        let v =
            if summaries.len() == 1 { serde_json::to_value(&summaries[0])? } else { serde_json::to_value(&summaries)? };
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        let sc = |v: Option<f64>| v.map(|x| format!("{x:.1}")).unwrap_or_else(|| "n/a".into());
        for (summary, run_dir) in summaries.iter().zip(&dirs) {
            println!(
                "{} on {} (seed {}): {} steps in {:.0} s{} ({:.0} steps/s); score final {} last10 {} best {}; return final {:.1}; run dir {}",
                summary.algo,
                summary.task,
                summary.seed,
                summary.steps,
                summary.wall_s,
                match summary.wall_from_step {
                    0 => String::new(),
                    from => format!(" (timed from step {from})"),
                },
                summary.steps_per_s,
                sc(summary.final_score),
                sc(summary.last10_score),
                sc(summary.best_score),
                summary.final_return,
                run_dir.display()
            );
        }
    }
    Ok(())
}

pub(super) fn rollout_cmd(ck: &Path, episodes: usize, seed: u64, video: Option<&Path>, fps: u32) -> Result<()> {
    if let Some(path) = video {
        // Checked before the rollout, not after it: the file must be creatable.
        let existed = path.exists();
        std::fs::OpenOptions::new()
            .append(true)
            .create(true)
            .open(path)
            .map_err(|e| anyhow::anyhow!("--video {}: cannot write there: {e}", path.display()))?;
        if !existed {
            let _ = std::fs::remove_file(path);
        }
    }
    let (cfg, st, actor, device) = crate::train::load_actor(ck)?;
    let task = resolve_task(&cfg.task)?;
    let mut env = GymVecEnv::with_render(&task, 1, video.map(|_| "rgb_array"))?;
    let (mean, std) = st.norm.tensors(device);
    let mut policy =
        crate::eval::ActorPolicy { actor: &actor, mean, std, obs_dim: st.obs_dim, label: cfg.algo.name().into() };
    let r = crate::eval::rollout(&mut env, &mut policy, episodes, seed, video.is_some())?;
    for (ep, (ret, len)) in r.returns.iter().zip(&r.lengths).enumerate() {
        let score = task.family.map(|f| format!(", score {:.1}", f.normalize(*ret))).unwrap_or_default();
        println!("episode {ep} (seed {}): return {ret:.1}, length {len}{score}", seed + ep as u64);
    }
    if let Some(path) = video {
        let (n, h, w) = r.frame_shape;
        crate::env::gym::write_video(path, r.frames, n, h, w, fps)?;
        println!("wrote {n} frames to {}", path.display());
    }
    Ok(())
}

pub(super) fn eval_checkpoint(a: EvalArgs) -> Result<()> {
    use crate::eval::ActorPolicy;
    let Some(ck) = &a.checkpoint else { bail!("--checkpoint is required") };
    let dir = crate::train::checkpoint_dir(ck)?;
    let (cfg, st, actor, device) = crate::train::load_actor(&dir)?;
    let task = resolve_task(a.task.as_deref().unwrap_or(&cfg.task))?;
    let n = if a.num_envs == 0 { a.episodes.min(10) } else { a.num_envs.min(a.episodes) };
    let mut env = crate::env::make_vec(&task, n)?;
    if env.spec().obs_dim != st.obs_dim || env.spec().act_dim != st.act_dim {
        bail!(
            "{}: checkpoint is for obs_dim {} / act_dim {}, but {} has {} / {}",
            dir.display(),
            st.obs_dim,
            st.act_dim,
            task.env_id,
            env.spec().obs_dim,
            env.spec().act_dim
        );
    }
    let (mean, std) = st.norm.tensors(device);
    let mut policy = ActorPolicy {
        actor: &actor,
        mean,
        std,
        obs_dim: st.obs_dim,
        label: format!("{}@{}", cfg.algo.name(), st.step),
    };
    let r = evaluate(env.as_mut(), &mut policy, a.episodes, a.seed)?;
    let report = EvalReport::new(&task, &policy.name(), a.seed, n, &r);
    print_eval(&report, a.json)
}

pub(super) fn collect_cmd(a: CollectArgs) -> Result<()> {
    if let Some(r) = &a.recipe {
        return recipe_cmd(r, &a);
    }
    let (Some(task), Some(level)) = (&a.task, a.level) else {
        bail!("darl collect needs --task and --level (or --recipe)")
    };
    let o = collect_options(&a, task, level)?;
    let t0 = std::time::Instant::now();
    let path = crate::collect::collect(&o)?;
    let ds = data::load(&path)?;
    let rets: Vec<f64> = ds.episodes().iter().map(|e| e.ret).collect();
    let s = summarize(&rets, o.task.family);
    println!(
        "{}: {} rows, {} episodes, return {:.1} ± {:.1}, score {} ({:.0} s)",
        path.display(),
        ds.rows(),
        rets.len(),
        s.return_mean,
        s.return_std,
        s.score_mean.map(|m| format!("{m:.1}")).unwrap_or_else(|| "n/a".into()),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The library's options from the command line (`task` / `level` given separately, as the
/// recipe supplies them too).
fn collect_options(
    a: &CollectArgs,
    task: &str,
    level: crate::collect::Level,
) -> Result<crate::collect::CollectOptions> {
    let task = resolve_task(task)?;
    if a.size == 0 || a.eval_every == 0 || a.checkpoint_every == 0 || a.eval_episodes == 0 {
        bail!("--size, --eval-every, --checkpoint-every and --eval-episodes must be ≥ 1");
    }
    let sac = crate::agents::sac::SacConfig {
        warmup_steps: a.warmup,
        buffer_size: a.steps as usize,
        critic_lr: a.critic_lr,
        init_alpha: a.init_alpha,
        ..Default::default()
    };
    Ok(crate::collect::CollectOptions {
        task,
        level,
        size: a.size,
        seed: a.seed,
        steps: a.steps,
        eval_every: a.eval_every,
        eval_episodes: a.eval_episodes,
        checkpoint_every: a.checkpoint_every,
        out: a.out.clone(),
        force: a.force,
        sac,
        progress: std::io::IsTerminal::is_terminal(&std::io::stderr()),
        data_dir: a.data_dir.clone().unwrap_or_else(|| PathBuf::from(env!("DARL_BUILD_ROOT")).join("data")),
        threads: a.threads,
    })
}

/// `darl collect --recipe FILE [--only NAME…]`: each selected set in order, made when missing
/// (with the recipe's settings in place of the command line's), then recorded.
fn recipe_cmd(path: &Path, a: &CollectArgs) -> Result<()> {
    use crate::collect::recipe::{self, DatasetRecord, Recipe};
    let r = Recipe::from_file(path)?;
    let results = a.records_dir.clone().unwrap_or_else(|| PathBuf::from(env!("DARL_BUILD_ROOT")).join("results"));
    std::fs::create_dir_all(&results).with_context(|| format!("cannot create {}", results.display()))?;
    let (json_path, md_path) = (results.join("datasets.json"), results.join("datasets.md"));
    let mut recs = recipe::read_records(&json_path)?;
    for set in r.select(&a.only)? {
        let args = CollectArgs {
            task: None,
            level: None,
            recipe: None,
            only: vec![],
            records_dir: None,
            size: set.size,
            seed: set.seed,
            steps: set.steps,
            eval_every: set.eval_every,
            eval_episodes: set.eval_episodes,
            checkpoint_every: a.checkpoint_every,
            warmup: set.warmup,
            init_alpha: set.init_alpha,
            critic_lr: set.critic_lr,
            out: None,
            force: false,
            data_dir: a.data_dir.clone(),
            threads: a.threads,
        };
        let mut o = collect_options(&args, &set.task, set.level)?;
        let out = recipe::set_path(&o.data_dir, set);
        if crate::collect::default_out(&o, set.level) != out {
            bail!(
                "{}: set {}: the file would be {}, but collect names a {} {} set {}",
                path.display(),
                set.name,
                out.display(),
                set.task,
                set.level.name(),
                crate::collect::default_out(&o, set.level).display()
            );
        }
        let existed = out.exists();
        eprintln!("darl collect: set {} ({})", set.name, if existed { "exists" } else { "making it" });
        let t0 = std::time::Instant::now();
        o.out = Some(out.clone());
        crate::collect::collect(&o)?;
        let wall = t0.elapsed().as_secs_f64();
        let ds = data::load(&out)?;
        let spec = crate::env::make_vec(&o.task, 1)?.spec().clone();
        let tr = ds.transitions(crate::config::TimeLimits::Drop, spec.max_episode_steps)?;
        let rets: Vec<f64> = ds.episodes().iter().map(|e| e.ret).collect();
        let s = summarize(&rets, o.task.family);
        let sac_env_steps = ds.metadata.get("training_steps").and_then(|v| v.trim().parse().ok()).unwrap_or(0);
        let previous = recs.get(&set.name).filter(|p| p.recipe == *set);
        let sha = crate::provenance::file_sha256(&out).with_context(|| format!("cannot read {}", out.display()))?;
        // Provenance of the binary that made the file: this one when it made it now; the
        // recorded one when the file is the one recorded (same hash); else unknown.
        let provenance = if existed {
            previous.filter(|p| p.dataset_sha256.as_deref() == Some(sha.as_str())).and_then(|p| p.provenance.clone())
        } else {
            let mut p = crate::provenance::Provenance::here(tch::Device::Cpu, crate::config::Precision::Fp32);
            p.dataset_sha256 = Some(sha.clone());
            Some(p)
        };
        let recorded = previous.cloned();
        let previous = previous.and_then(|p| p.wall_s);
        let rec = DatasetRecord {
            name: set.name.clone(),
            transitions: tr.len(),
            rows: ds.rows(),
            episodes: rets.len(),
            return_mean: s.return_mean,
            score_mean: s.score_mean,
            sac_env_steps,
            wall_s: if existed { previous } else { Some(wall) },
            recipe: set.clone(),
            dataset_sha256: Some(sha),
            provenance,
            content_sha256: Some(ds.content_sha256()),
            recipe_file: Some(path.display().to_string()),
        };
        if let Some(w) = recorded.as_ref().and_then(|p| recipe::differs_from_record(p, &rec)) {
            eprintln!("darl: warning: {w}");
        }
        println!(
            "{}: {} transitions, {} episodes, score {} (SAC env steps {})",
            set.name,
            rec.transitions,
            rec.episodes,
            rec.score_mean.map_or("n/a".into(), |m| format!("{m:.1}")),
            sac_env_steps
        );
        recs.insert(set.name.clone(), rec);
        recipe::write_records(&json_path, &md_path, &r, &recs)?;
    }
    println!("{}\n{}", json_path.display(), md_path.display());
    Ok(())
}

/// `train.threads: 0` (libtorch's default: every core) on a CPU where other work is already
/// runnable: say that one thread is faster there (2-core EPYC, DARL update beside one other
/// 1-thread training: 22.9 steps/s at 1 thread, 16.4–22.5 at 2; with both cores busy a 0-thread
/// run has been seen at a tenth of a 1-thread one). The thread count is part of what a run
/// computes (a threaded GEMM splits sums differently), so it is not changed behind the user's back.
fn warn_busy_threads(cfg: &crate::config::Config, device: tch::Device) {
    // For a person at a terminal: logs of sweeps and scripts (which set their threads) stay clean.
    if cfg.train.threads != 0 || device != tch::Device::Cpu || !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        return;
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    // /proc/loadavg's 4th field: runnable / total scheduling entities (this process included).
    let runnable = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| {
            s.split_whitespace().nth(3).and_then(|f| f.split('/').next()).and_then(|r| r.parse::<usize>().ok())
        })
        .unwrap_or(1);
    let others = runnable.saturating_sub(1);
    if cores > 1 && others >= 1 {
        eprintln!(
            "darl: note: {others} other runnable process(es) on {cores} cores; train.threads: 0 uses all {cores} cores, which beside other work runs slower than --set train.threads=1 (and a run's numbers depend on its thread count: keep one count per campaign)"
        );
    }
}

/// A config error caused by a `--set KEY=VALUE` names that argument, not a line of the YAML
/// the value was merged into (which holds a valid value).
fn set_error(e: crate::config::ConfigError, sets: &[String]) -> anyhow::Error {
    use crate::config::ConfigError;
    let key_of = |kv: &str| kv.split_once('=').map(|(k, _)| k.trim().to_string()).unwrap_or_default();
    let (key, message) = match &e {
        ConfigError::Parse { message, .. } => {
            (message.split(':').next().unwrap_or_default().trim().to_string(), message.clone())
        }
        ConfigError::Invalid { key, message, .. } => (key.clone(), message.clone()),
        _ => return e.into(),
    };
    match sets.iter().rev().find(|kv| !key.is_empty() && key_of(kv) == key) {
        Some(kv) => {
            // serde_yaml's position points into the merged text: drop it.
            let message = message.split(" at line ").next().unwrap_or(&message).to_string();
            let message = message.strip_prefix(&format!("{key}: ")).unwrap_or(&message).to_string();
            anyhow::anyhow!("--set {kv}: {message}")
        }
        None => e.into(),
    }
}

/// `darl table DIR… [--compare ALGO]`: the score table, or ALGO's verdicts against the others.
pub fn table_cmd(
    runs_dirs: &[PathBuf],
    format: crate::report::TableFormat,
    paper: bool,
    out: Option<&Path>,
    mixed: bool,
    compare: Option<&str>,
    dedupe: bool,
) -> Result<()> {
    let runs = crate::report::find_runs(runs_dirs)?;
    let dirs = runs_dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(", ");
    if runs.is_empty() {
        bail!("no eval.json under {dirs}");
    }
    let runs = refuse_duplicates(runs, dedupe)?;
    refuse_mixed(&runs, mixed)?;
    let table = crate::report::build_table(&runs);
    let text = match compare {
        Some(base) if !table.algos.iter().any(|a| a == base) => {
            bail!("--compare {base}: no such column under {dirs} (columns: {})", table.algos.join(", "))
        }
        Some(base) if table.algos.len() < 2 => {
            bail!("--compare {base}: {dirs} has no other column to compare with")
        }
        Some(_) if paper || format == crate::report::TableFormat::Latex => {
            bail!("--compare writes md or csv, without --paper")
        }
        Some(base) => crate::report::compare::render(&table, base, format == crate::report::TableFormat::Csv),
        None => crate::report::render(&table, format, paper),
    };
    match out {
        Some(p) => std::fs::write(p, text).with_context(|| format!("cannot write {}", p.display()))?,
        None => print!("{text}"),
    }
    Ok(())
}

pub(super) fn context_cmd(
    runs_dirs: &[PathBuf],
    full_config: &Path,
    verdicts: &Path,
    campaign: Option<&Path>,
    curves: &Path,
) -> Result<()> {
    let runs = crate::report::find_runs(runs_dirs)?;
    if runs.is_empty() {
        bail!(
            "no eval.json under {}",
            runs_dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(", ")
        );
    }
    let campaign = campaign.map(|c| crate::report::find_runs(&[c.to_path_buf()])).transpose()?;
    let src = crate::report::context::Sources { full_config, verdicts, campaign: campaign.as_deref(), curves };
    for line in crate::report::context::lines(&runs, &src)? {
        println!("{line}");
    }
    Ok(())
}
