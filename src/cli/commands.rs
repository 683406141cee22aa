//! The `darl train|eval --checkpoint|rollout|collect` commands: flags → library calls.
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use super::*;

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
    let plan = crate::train::plan(&train_request(&a)?)?;
    if plan.default_dirs {
        // The default lies under the project, not the current directory: say where.
        for m in &plan.members {
            eprintln!(
                "darl train: run dir {} (the project's results/runs; --out DIR puts it elsewhere)",
                m.run_dir.display()
            );
        }
    }
    warn_busy_threads(&plan.members[0].cfg, plan.device);
    for m in &plan.members {
        for w in &m.plan.warnings {
            eprintln!("darl: warning: {}: {w}", m.run_dir.display());
        }
        if let Some(c) = &m.plan.checkpoint {
            eprintln!("darl: resuming from step {} ({})", c.step, c.dir.display());
        }
    }
    let dirs: Vec<PathBuf> = plan.members.iter().map(|m| m.run_dir.clone()).collect();
    let summaries = plan.train(Some(stop_on_signals()?))?;
    print_summaries(&summaries, &dirs, a.json)
}

/// The library's request from the flags (`--member C=D` and `--seeds` parsed here).
fn train_request(a: &TrainArgs) -> Result<crate::train::TrainRequest> {
    use crate::config::DeviceChoice;
    let mut members = Vec::new();
    for m in &a.member {
        let (c, d) = m.split_once('=').with_context(|| format!("--member {m}: expected CONFIG=RUN_DIR"))?;
        if c.trim().is_empty() || d.trim().is_empty() {
            bail!(
                "--member {m}: expected CONFIG=RUN_DIR with both parts (got an empty {})",
                if c.trim().is_empty() { "CONFIG" } else { "RUN_DIR" }
            );
        }
        members.push((PathBuf::from(c), PathBuf::from(d)));
    }
    let overrides = crate::train::Overrides {
        sets: a.set.clone(),
        seed: a.seed,
        dataset: a.dataset.clone(),
        steps: a.steps,
        eval_every: a.eval_every,
        eval_episodes: a.eval_episodes,
        log_every: a.log_every,
        checkpoint_every: a.checkpoint_every,
        no_tensorboard: a.no_tensorboard,
        device: a.device.map(|d| match d {
            DeviceArg::Cpu => DeviceChoice::Cpu,
            DeviceArg::Cuda => DeviceChoice::Cuda,
            DeviceArg::Auto => DeviceChoice::Auto,
        }),
    };
    Ok(crate::train::TrainRequest {
        config: a.config.clone(),
        resume: a.resume.clone(),
        algo: a.algo.clone(),
        task: a.task.clone(),
        seeds: a.seeds.as_deref().map(parse_seeds).transpose()?,
        out: a.out.clone(),
        continue_runs: a.continue_runs,
        members,
        force: a.force,
        allow_slow_bf16: a.allow_slow_bf16 || std::env::var_os(crate::nets::ALLOW_SLOW_BF16_ENV).is_some(),
        overrides,
    })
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

/// One line per trained run (or their summaries as JSON).
fn print_summaries(summaries: &[crate::runs::EvalSummary], dirs: &[PathBuf], json: bool) -> Result<()> {
    if json {
        let v =
            if summaries.len() == 1 { serde_json::to_value(&summaries[0])? } else { serde_json::to_value(summaries)? };
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        let sc = |v: Option<f64>| v.map(|x| format!("{x:.1}")).unwrap_or_else(|| "n/a".into());
        for (summary, run_dir) in summaries.iter().zip(dirs) {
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
    let mut policy = crate::agents::policy::ActorPolicy {
        actor: &actor,
        mean,
        std,
        obs_dim: st.obs_dim,
        label: cfg.algo.name().into(),
    };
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
    use crate::agents::policy::ActorPolicy;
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

/// The library's options from the command line: the flags as a one-off recipe set (so both
/// ways of collecting build their options in [`crate::collect::recipe::SetRecipe::options`]),
/// written to `--out` when given.
fn collect_options(
    a: &CollectArgs,
    task: &str,
    level: crate::collect::Level,
) -> Result<crate::collect::CollectOptions> {
    if a.size == 0 || a.eval_every == 0 || a.checkpoint_every == 0 || a.eval_episodes == 0 {
        bail!("--size, --eval-every, --checkpoint-every and --eval-episodes must be ≥ 1");
    }
    let set = crate::collect::recipe::SetRecipe {
        name: String::new(),
        task: task.to_string(),
        level,
        size: a.size,
        seed: a.seed,
        steps: a.steps,
        warmup: a.warmup,
        critic_lr: a.critic_lr,
        init_alpha: a.init_alpha,
        eval_every: a.eval_every,
        eval_episodes: a.eval_episodes,
    };
    let data_dir = a.data_dir.clone().unwrap_or_else(|| PathBuf::from(env!("DARL_BUILD_ROOT")).join("data"));
    let progress = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let mut o = set.options(&data_dir, a.checkpoint_every, a.threads, progress)?;
    (o.out, o.force) = (a.out.clone(), a.force);
    Ok(o)
}

/// `darl collect --recipe FILE [--only NAME…]`: each selected set in order, made when missing
/// (with the recipe's settings in place of the command line's), then recorded.
fn recipe_cmd(path: &Path, a: &CollectArgs) -> Result<()> {
    let root = PathBuf::from(env!("DARL_BUILD_ROOT"));
    let run = crate::collect::recipe::RecipeRun {
        recipe: path.to_path_buf(),
        only: a.only.clone(),
        data_dir: a.data_dir.clone().unwrap_or_else(|| root.join("data")),
        records_dir: a.records_dir.clone().unwrap_or_else(|| root.join("results")),
        checkpoint_every: a.checkpoint_every,
        threads: a.threads,
        progress: std::io::IsTerminal::is_terminal(&std::io::stderr()),
    };
    let (json, md) = crate::collect::recipe::make_sets(&run, |rec| {
        println!(
            "{}: {} transitions, {} episodes, score {} (SAC env steps {})",
            rec.name,
            rec.transitions,
            rec.episodes,
            rec.score_mean.map_or("n/a".into(), |m| format!("{m:.1}")),
            rec.sac_env_steps
        )
    })?;
    println!("{}\n{}", json.display(), md.display());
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
    let runs = crate::report::cell_runs(runs_dirs, dedupe, mixed)?;
    let dirs = runs_dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(", ");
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

/// `darl plot RUNS_DIR [--drops | --ablation BASE]`: learning curves (one figure per task), the
/// drop-count figures, or the ablation bars; prints the files it wrote.
pub(super) fn plot_cmd(
    runs_dir: &Path,
    out: Option<PathBuf>,
    ablation: Option<&str>,
    drops: bool,
    mixed: bool,
    dedupe: bool,
) -> Result<()> {
    let runs = crate::report::cell_runs(&[runs_dir.to_path_buf()], dedupe, mixed)?;
    let out = out.unwrap_or_else(|| runs_dir.join("plots"));
    if drops {
        for f in crate::report::drops::plot_drops(&runs, &out)? {
            println!("{}", f.display());
        }
        return Ok(());
    }
    if let Some(base) = ablation {
        crate::fsx::create_dir_all(&out)?;
        let file = out.join(format!("ablation-vs-{base}.png"));
        let rows = crate::report::plot_ablation(&crate::report::build_table(&runs), base, &file)?;
        for (t, a, v) in rows {
            println!("{t:<36} {a:<16} {v:+.1} %");
        }
        println!("{}", file.display());
        return Ok(());
    }
    for f in crate::report::plot_curves(&runs, &out)? {
        println!("{}", f.display());
    }
    Ok(())
}

/// `darl readme [--check]`: rewrite (or check) README's result blocks from the committed results.
pub(super) fn readme_cmd(check: bool) -> Result<()> {
    let root = Path::new(env!("DARL_BUILD_ROOT"));
    let changed = crate::report::readme::update(root, check)?;
    match (check, changed.is_empty()) {
        (_, true) => println!("README result blocks match the committed results"),
        (true, false) => {
            bail!("result blocks of {} differ from the committed results; run `make results`", changed.join(", "))
        }
        (false, false) => println!("rewrote the result blocks of {}", changed.join(", ")),
    }
    Ok(())
}
