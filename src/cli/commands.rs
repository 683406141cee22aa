//! The `darl train|eval --checkpoint|rollout|collect` commands: flags → library calls.
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use super::*;

pub(super) fn train_cmd(a: TrainArgs) -> Result<()> {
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
    if let Some(note) = crate::train::busy_threads_note(plan.pack.first(), plan.device) {
        eprintln!("darl: note: {note}");
    }
    for m in &plan.members {
        for w in &m.plan.warnings {
            eprintln!("darl: warning: {}: {w}", m.run_dir.display());
        }
        if let Some(c) = &m.plan.checkpoint {
            eprintln!("darl: resuming from step {} ({})", c.step, c.dir.display());
        }
    }
    let dirs: Vec<PathBuf> = plan.members.iter().map(|m| m.run_dir.clone()).collect();
    let summaries = plan.train(Some(crate::train::stop_on_signals()?))?;
    print_summaries(&summaries, &dirs, a.json)
}

/// The library's request from the flags (`--member C=D` and `--seeds` parsed here).
fn train_request(a: &TrainArgs) -> Result<crate::train::TrainRequest> {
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
    let mut sets = crate::config::Set::parse_all(&a.set)?;
    sets.extend(flag_sets(a));
    Ok(crate::train::TrainRequest {
        config: a.config.clone(),
        resume: a.resume.clone(),
        algo: a.algo.clone(),
        task: a.task.clone(),
        seeds: a.seeds.as_deref().map(crate::train::parse_seeds).transpose()?,
        out: a.out.clone(),
        continue_runs: a.continue_runs,
        members,
        force: a.force,
        allow_slow_bf16: a.allow_slow_bf16 || std::env::var_os(crate::nets::ALLOW_SLOW_BF16_ENV).is_some(),
        sets,
    })
}

/// The train flags that stand for a config key, after the `--set` pairs (so a flag wins):
/// `--steps N` is `train.steps = N`. Their ranges are the knobs' own (checked once, by
/// `Config::load`), and an error names the flag as given.
fn flag_sets(a: &TrainArgs) -> Vec<crate::config::Set> {
    use crate::config::Set;
    let numbers = [
        ("--seed", "seed", a.seed),
        ("--steps", "train.steps", a.steps),
        ("--eval-every", "train.eval_every", a.eval_every),
        ("--eval-episodes", "train.eval_episodes", a.eval_episodes.map(|v| v as u64)),
        ("--log-every", "train.log_every", a.log_every),
        ("--checkpoint-every", "train.checkpoint_every", a.checkpoint_every),
    ];
    let mut sets: Vec<Set> =
        numbers.into_iter().filter_map(|(f, key, v)| v.map(|v| Set::new(key, v, format!("{f} {v}")))).collect();
    if let Some(d) = &a.dataset {
        // A file path is kept absolute, so that `--resume` works from any directory.
        let p = Path::new(d);
        let v = match p.is_file() {
            true => std::fs::canonicalize(p).map(|p| p.display().to_string()).unwrap_or_else(|_| d.clone()),
            false => d.clone(),
        };
        sets.push(Set::new("dataset", v, format!("--dataset {d}")));
    }
    if a.no_tensorboard {
        sets.push(Set::new("train.tensorboard", false, "--no-tensorboard"));
    }
    if let Some(d) = a.device {
        let name = match d {
            DeviceArg::Cpu => "cpu",
            DeviceArg::Cuda => "cuda",
            DeviceArg::Auto => "auto",
        };
        sets.push(Set::new("device", name, format!("--device {name}")));
    }
    sets
}

/// One line per trained run (or their summaries as JSON).
fn print_summaries(summaries: &[crate::runs::EvalSummary], dirs: &[PathBuf], json: bool) -> Result<()> {
    if !json {
        summaries.iter().zip(dirs).for_each(|(s, dir)| println!("{}", s.line(dir)));
        return Ok(());
    }
    // Through a Value, as always: its keys print sorted.
    let v = if let [one] = summaries { serde_json::to_value(one)? } else { serde_json::to_value(summaries)? };
    println!("{}", serde_json::to_string_pretty(&v)?);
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
    let loaded = crate::train::LoadedActor::load(ck)?;
    let task = resolve_task(&loaded.cfg.task)?;
    let mut env = GymVecEnv::with_render(&task, 1, video.map(|_| "rgb_array"))?;
    let mut policy = loaded.policy(loaded.cfg.algo.name().into());
    let r = crate::eval::rollout(&mut env, &mut policy, episodes, seed, video.is_some())?;
    for (ep, (ret, len)) in r.returns.iter().zip(&r.lengths).enumerate() {
        let score = task.family.map(|f| format!(", score {:.1}", f.normalize(*ret))).unwrap_or_default();
        println!("episode {ep} (seed {}): return {ret:.1}, length {len}{score}", seed + ep as u64);
    }
    if let Some(path) = video {
        let (n, h, w) = r.frame_shape;
        crate::env::write_video(path, r.frames, n, h, w, fps)?;
        println!("wrote {n} frames to {}", path.display());
    }
    Ok(())
}

pub(super) fn eval_checkpoint(a: EvalArgs) -> Result<()> {
    let Some(ck) = &a.checkpoint else { bail!("--checkpoint is required") };
    let loaded = crate::train::LoadedActor::load(ck)?;
    let task = resolve_task(a.task.as_deref().unwrap_or(&loaded.cfg.task))?;
    let n = if a.num_envs == 0 { a.episodes.min(10) } else { a.num_envs.min(a.episodes) };
    let mut env = crate::env::make_vec(&task, n)?;
    loaded.check_env(env.spec())?;
    let mut policy = loaded.policy(format!("{}@{}", loaded.cfg.algo.name(), loaded.state.step));
    let r = evaluate(env.as_mut(), &mut policy, a.episodes, a.seed)?;
    let report = EvalReport::new(&task, &policy.name(), a.seed, n, &r);
    print_eval(&report, a.json)
}

pub(super) fn collect_cmd(a: CollectArgs) -> Result<()> {
    if let Some(r) = &a.recipe {
        if a.force {
            bail!("--force has no meaning with --recipe (a recipe makes only the sets that are missing): remove a set's file to make it again");
        }
        return recipe_cmd(r, &a);
    }
    let (Some(task), Some(level)) = (&a.task, a.level) else {
        bail!("darl collect needs --task and --level (or --recipe)")
    };
    let o = collect_options(&a, task, level)?;
    let t0 = std::time::Instant::now();
    let path = crate::collect::collect(&o)?;
    println!("{}", crate::collect::summary_line(&path, o.task.family, t0.elapsed().as_secs_f64())?);
    Ok(())
}

/// The library's options from the command line: the flags as a one-off recipe set (so both
/// ways of collecting build their options in [`crate::collect::SetRecipe::options`]),
/// written to `--out` when given.
fn collect_options(
    a: &CollectArgs,
    task: &str,
    level: crate::collect::Level,
) -> Result<crate::collect::CollectOptions> {
    if a.size == 0 || a.eval_every == 0 || a.checkpoint_every == 0 || a.eval_episodes == 0 {
        bail!("--size, --eval-every, --checkpoint-every and --eval-episodes must be ≥ 1");
    }
    let set = crate::collect::SetRecipe {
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
    let run = crate::collect::RecipeRun {
        recipe: path.to_path_buf(),
        only: a.only.clone(),
        data_dir: a.data_dir.clone().unwrap_or_else(|| root.join("data")),
        records_dir: a.records_dir.clone().unwrap_or_else(|| root.join("results")),
        checkpoint_every: a.checkpoint_every,
        threads: a.threads,
        progress: std::io::IsTerminal::is_terminal(&std::io::stderr()),
    };
    let (json, md) = crate::collect::make_sets(&run, |rec| println!("{}", rec.line()))?;
    println!("{}\n{}", json.display(), md.display());
    Ok(())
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
    let text = crate::report::table_text(runs_dirs, format, paper, compare, dedupe, mixed)?;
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
    for line in crate::report::context::lines_for(runs_dirs, full_config, verdicts, campaign, curves)? {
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
    use crate::report::Figures;
    let figures = match (drops, ablation) {
        (true, _) => Figures::Drops,
        (false, Some(base)) => Figures::Ablation(base),
        (false, None) => Figures::Curves,
    };
    crate::report::plot(runs_dir, out, figures, dedupe, mixed)?.iter().for_each(|l| println!("{l}"));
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
