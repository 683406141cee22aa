//! The `darl` command line (clap derive): argument types and the dispatch to library calls.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};

use crate::env::{resolve_task, GymVecEnv, VecEnv};
use crate::eval::{evaluate, EvalReport, Policy, RandomPolicy, ZeroPolicy};

mod bench;
mod commands;
mod experiments;
mod sweep;
pub use bench::BenchArgs;
use commands::{collect_cmd, context_cmd, eval_checkpoint, plot_cmd, readme_cmd, rollout_cmd, table_cmd, train_cmd};
pub use sweep::{Launcher, SweepAction, SweepArgs, SweepCommon};

pub const LONG_VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (libtorch ",
    env!("DARL_BUILD_TORCH_VERSION"),
    ", Python ",
    env!("DARL_BUILD_PYVERSION"),
    "; `darl info` checks CUDA)"
);

#[derive(Parser, Debug)]
#[command(name = "darl", version = LONG_VERSION, about = "DARL and offline-RL baselines: data, training, evaluation, tables")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Print versions (darl, libtorch, Python) and whether CUDA is usable.
    Info {
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Inspect and check offline datasets.
    Dataset {
        #[command(subcommand)]
        command: DatasetCommand,
    },
    /// Roll out a policy — a baseline (random/zero) or a trained checkpoint — and report
    /// returns and D4RL scores.
    #[command(
        override_usage = "darl eval --task TASK [--policy random|zero] [OPTIONS]\n       darl eval --checkpoint RUN_OR_CHECKPOINT_DIR [--task TASK] [OPTIONS]"
    )]
    Eval(EvalArgs),
    /// Train an offline agent (darl, n-darl, tqc, td3bc, bc, iql, cql) from a YAML config.
    Train(TrainArgs),
    /// Roll a trained checkpoint out episode by episode; optionally record a video.
    Rollout {
        /// A run directory (its newest valid checkpoint) or a checkpoint directory.
        #[arg(long)]
        checkpoint: PathBuf,
        /// Episodes to roll out (each printed with its return and score).
        #[arg(long, default_value_t = 1)]
        episodes: usize,
        /// Reset seed of episode 0 (episode i uses seed + i).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Write rgb frames of the episodes to this file (.mp4 needs imageio-ffmpeg; .gif works with Pillow).
        #[arg(long)]
        video: Option<PathBuf>,
        /// Frames per second of the video.
        #[arg(long, default_value_t = 30)]
        fps: u32,
    },
    /// Generate a D4RL-style dataset with D4RL's recipe (online SAC + rollouts).
    Collect(CollectArgs),
    /// Score table (rows = tasks, columns = algorithms) from the eval.json files under one or more dirs.
    Table {
        /// Directories searched recursively for eval.json (e.g. results/runs); several are
        /// read as one set of runs (a run named twice counts once), so columns of different
        /// sweeps can be compared: `darl table SWEEP_A SWEEP_B/runs/tqc-* --compare tqc`.
        #[arg(required = true, num_args = 1..)]
        runs_dirs: Vec<PathBuf>,
        /// md, latex or csv.
        #[arg(long, value_enum, default_value = "md")]
        format: crate::report::TableFormat,
        /// Add the paper's published columns (Table 3 / Table 4), labelled as such, beside rows
        /// whose runs all trained on the task's D4RL file.
        #[arg(long)]
        paper: bool,
        /// Write to this file instead of stdout.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Average a cell's runs even when their configs (beyond the seed), budgets or
        /// datasets differ (refused otherwise).
        #[arg(long)]
        mixed: bool,
        /// Instead of the scores: ALGO's last-10 mean against each other column, per task —
        /// beats / loses when the difference exceeds the larger std over seeds, else ties;
        /// no verdict below 3 seeds (md or csv).
        #[arg(long, value_name = "ALGO")]
        compare: Option<String>,
        /// Where a cell holds one seed twice (a copied run dir, or a rerun), keep the newer run
        /// (eval.json modification time) and say which was dropped (refused otherwise).
        #[arg(long)]
        dedupe: bool,
    },
    /// The context of a fresh table (what `make run` prints under it), every line read from
    /// files: the budget as a share of the full config's, the committed campaign's verdicts (one line per set) and where the curves are.
    Context {
        /// The fresh runs (directories searched for eval.json).
        #[arg(required = true, num_args = 1..)]
        runs_dirs: Vec<PathBuf>,
        /// The config whose `train.steps` is the full budget.
        #[arg(long)]
        full_config: PathBuf,
        /// A committed `darl table --compare` markdown table with a column pairing the runs'
        /// algorithms (e.g. results/table3-gen/compare.md).
        #[arg(long)]
        verdicts: PathBuf,
        /// The committed campaign's runs, for its budget and seeds in the campaign line.
        #[arg(long)]
        campaign: Option<PathBuf>,
        /// Where the fresh runs' curves were drawn (`darl plot --out`).
        #[arg(long, default_value = ".")]
        curves: PathBuf,
    },
    /// Rewrite the generated result tables of README.md and results/README.md (the blocks
    /// between `<!-- results: PATH -->` and `<!-- /results -->`) from the committed files they
    /// name (`make results`).
    Readme {
        /// Change nothing; exit 1 if a block differs from what would be written.
        #[arg(long)]
        check: bool,
    },
    /// Learning curves (mean ± std over seeds) per task as PNG, from the runs under a dir.
    Plot {
        /// A directory of run directories (each with eval.json), e.g. a sweep's runs/.
        runs_dir: PathBuf,
        /// Output directory (default RUNS_DIR/plots).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Fig. 3 instead of curves: bars of each variant's % difference to this one (e.g. n-darl).
        #[arg(long)]
        ablation: Option<String>,
        /// Drop diagnostics instead: per task, f(U)'s quantiles and the shares at C_min / C_max
        /// over training (`drops-<task>.png`), and `drops.csv` (second-half means per run).
        #[arg(long, conflicts_with = "ablation")]
        drops: bool,
        /// Draw a label's runs as one curve even when their configs, budgets or datasets differ.
        #[arg(long)]
        mixed: bool,
        /// Where a label holds one seed twice, keep the newer run (as `table --dedupe`).
        #[arg(long)]
        dedupe: bool,
    },
    /// Benchmarks: update steps/s per agent and size, uncertainty path, KD build, env, eval, memory.
    Bench(BenchArgs),
    /// Fig. 1: the 1-D toy — DARL's estimator and MC Dropout, ensemble, VAE over a (state,
    /// action) grid: 4-panel PNG, CSV, AUROC of far vs near cells.
    Toy {
        #[command(flatten)]
        common: experiments::EstimatorArgs,
    },
    /// Fig. 2 / Table A7: median uncertainty of a + b·N(0,1), b ∈ {0.01, 0.1, 0.3, 1}.
    Noise {
        /// Dataset path or name.
        #[arg(long)]
        dataset: String,
        /// Dataset pairs perturbed and scored.
        #[arg(long, default_value_t = 10_000)]
        samples: usize,
        #[command(flatten)]
        common: experiments::EstimatorArgs,
    },
    /// Drop counts f(U) under each calibration of U and each η, for a trained run's policy:
    /// dataset pairs, (s', π(s')) and the smoothed target actions (the calibration evidence).
    Calibrate {
        #[command(flatten)]
        args: experiments::CalibrateArgs,
    },
    /// Anomaly detection with DARL's estimator (the paper's Tables 1 and 2).
    Ood {
        /// An .npz with `x` and `y` (1 = anomaly), or the DAGMM KDDCUP layout `kdd`.
        #[arg(long)]
        data: PathBuf,
        /// Random 50/50 splits (mean ± std over them).
        #[arg(long, default_value_t = 10)]
        splits: usize,
        /// Seed of the random train/test splits.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// k of the k-th-neighbour distance R_k.
        #[arg(long, default_value_t = 5)]
        k: usize,
        /// Column scaling fitted on the training half's normal rows (robust = median/IQR).
        #[arg(long, value_enum, default_value = "robust")]
        scale: crate::experiments::ood::Scale,
        /// Share of test rows flagged (default: the data's anomaly share).
        #[arg(long)]
        anomaly_share: Option<f64>,
        /// Write the markdown table (with the paper's published rows) here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Run a sweep file's grid locally or on Slurm (`darl sweep status FILE` reports it).
    Sweep(SweepArgs),
}

#[derive(clap::Args, Debug)]
pub struct CollectArgs {
    /// hopper, halfcheetah, walker2d (or their D4RL names), or any gymnasium Box-space id.
    #[arg(long, required_unless_present = "recipe")]
    pub task: Option<String>,
    /// random, medium, expert, medium-replay or medium-expert.
    #[arg(long, value_enum, required_unless_present = "recipe")]
    pub level: Option<crate::collect::Level>,
    /// Make every missing set of a dataset recipe (configs/datasets.yaml) with its own settings,
    /// reusing finished SAC runs and resuming interrupted ones; records them in
    /// results/datasets.json and results/datasets.md. Rerun it until every set exists.
    #[arg(long, conflicts_with_all = ["task", "level", "out"])]
    pub recipe: Option<PathBuf>,
    /// With --recipe: only these sets (repeatable).
    #[arg(long, requires = "recipe")]
    pub only: Vec<String>,
    /// With --recipe: where datasets.json and datasets.md go (default <project>/results).
    #[arg(long, requires = "recipe")]
    pub records_dir: Option<PathBuf>,
    /// Transitions to write (medium-replay: the SAC buffer up to the medium policy instead).
    #[arg(long, default_value_t = 1_000_000)]
    pub size: usize,
    /// Seed of the SAC run and of the rollouts.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// SAC env-step budget (expert trains this long; medium stops earlier at its target).
    #[arg(long, default_value_t = 1_000_000)]
    pub steps: u64,
    /// SAC evaluation period in env steps (each evaluation also saves a policy snapshot).
    #[arg(long, default_value_t = 5_000)]
    pub eval_every: u64,
    /// Episodes per SAC evaluation (sampled actions, as the data are collected).
    #[arg(long, default_value_t = 5)]
    pub eval_episodes: usize,
    /// SAC checkpoint period in env steps (a killed run resumes from the last one).
    #[arg(long, default_value_t = 25_000)]
    pub checkpoint_every: u64,
    /// Uniform-random warm-up env steps before SAC updates start.
    #[arg(long, default_value_t = 10_000)]
    pub warmup: usize,
    /// SAC's initial entropy temperature α (then tuned automatically towards −|A|).
    #[arg(long, default_value_t = 1.0)]
    pub init_alpha: f64,
    /// SAC's critic learning rate (actor and α use 3e-4).
    #[arg(long, default_value_t = 3e-4)]
    pub critic_lr: f64,
    /// Output file (default data/<env>-<level>-gen-v2.hdf5).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Regenerate even if the output exists.
    #[arg(long)]
    pub force: bool,
    /// Where generated files and policies go (default <project>/data).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// libtorch intra-op threads for SAC (0 = all cores; 2 beat 1 here).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// YAML config (see configs/). With --resume it defaults to the run's own config.yaml.
    #[arg(long, required_unless_present_any = ["resume", "member", "algo"], conflicts_with = "algo")]
    pub config: Option<PathBuf>,
    /// Train without a YAML: this algorithm's defaults (darl, n-darl, tqc, td3bc, bc, iql, cql, or the
    /// presets darl-authors and darl-authors-s: DARL as its authors' code runs it) plus
    /// --task (and --dataset, --set, …); the resolved config is saved as always.
    #[arg(long, requires = "task")]
    pub algo: Option<String>,
    /// The task with --algo (a D4RL name, a generated set's name, or a gymnasium id).
    #[arg(long, requires = "algo")]
    pub task: Option<String>,
    /// Override any config field, validated like the YAML (repeatable): `--set truncation.eta=100`.
    #[arg(long, value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Train these seeds of the config as one packed model (`0,1,2`, `0-5`): each writes its own
    /// run directory, under --out (a parent directory) or results/runs/.
    #[arg(long, value_name = "LIST")]
    pub seeds: Option<String>,
    /// With --seeds: continue each run from its newest valid checkpoint (starting those with none).
    #[arg(long = "continue")]
    pub continue_runs: bool,
    /// Another run to pack into this process, continued or started (repeatable; what
    /// `darl sweep --pack` uses). Configs may differ only in seed, label, η, C_min/C_max and the
    /// algorithm among darl / tqc / n-darl.
    #[arg(long, value_name = "CONFIG=RUN_DIR")]
    pub member: Vec<String>,
    /// Continue the run in RUN_DIR from its newest valid checkpoint (exactly: same metrics and
    /// weights as an uninterrupted run); starts it if it has none.
    #[arg(long, value_name = "RUN_DIR")]
    pub resume: Option<PathBuf>,
    /// Start over in a directory that holds a run, or resume under a changed config.
    #[arg(long)]
    pub force: bool,
    /// Train with `train.precision: bf16` on a CPU without native bf16 matmuls (no AMX-BF16 or
    /// AVX512-BF16), where they are emulated and ~19× slower than fp32; refused otherwise.
    #[arg(long)]
    pub allow_slow_bf16: bool,
    /// Write no TensorBoard event files (`train.tensorboard: false`; on by default, in
    /// `RUN_DIR/tb/`).
    #[arg(long)]
    pub no_tensorboard: bool,
    /// Dataset path or name, overriding the config's.
    #[arg(long)]
    pub dataset: Option<String>,
    /// Seed (network init, minibatches, noise; evaluation uses seed + 100).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Gradient steps, overriding train.steps.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Evaluate every N steps (train.eval_every).
    #[arg(long)]
    pub eval_every: Option<u64>,
    /// Episodes per evaluation (train.eval_episodes).
    #[arg(long)]
    pub eval_episodes: Option<usize>,
    /// Write a metrics row every N steps (train.log_every).
    #[arg(long)]
    pub log_every: Option<u64>,
    /// Checkpoint every N steps (train.checkpoint_every).
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
    /// Run directory (default results/runs/<algo>-<task>-s<seed>/).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// cpu, cuda or auto (overrides the config's device).
    #[arg(long, value_enum)]
    pub device: Option<DeviceArg>,
    /// Print the final summary as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum DeviceArg {
    Cpu,
    Cuda,
    Auto,
}

#[derive(Subcommand, Debug)]
pub enum DatasetCommand {
    /// Transitions, episodes, dims, dtypes, terminal/timeout counts and return statistics.
    Info {
        /// An HDF5 path (D4RL or Minari layout), a D4RL task name or a Minari dataset id.
        path: String,
        /// Task whose D4RL references score the returns and whose env checks the dims.
        #[arg(long)]
        task: Option<String>,
        /// Count transitions keeping time-limit rows (bootstrap through them) instead of D4RL's rule.
        #[arg(long)]
        keep_timeouts: bool,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// D4RL's state-replay check: set (qpos, qvel), compare observations; step actions, compare
    /// next observations. Fails when fewer than 99.9 % of observations are reproduced to 1e-5.
    Check {
        /// The dataset: a path, or a name found under the project's data/.
        path: String,
        /// Task whose environment replays the states (e.g. hopper-medium-v2).
        #[arg(long)]
        task: String,
        /// Rows to check (0 = all).
        #[arg(long, default_value_t = 20_000)]
        limit: usize,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum BaselinePolicy {
    Random,
    Zero,
}

#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// Task name (hopper-medium-v2, pen-human-v1, …) or any gymnasium id with Box spaces;
    /// with --checkpoint it defaults to the run's task.
    #[arg(long, required_unless_present = "checkpoint")]
    pub task: Option<String>,
    /// A run directory (its newest valid checkpoint) or a checkpoint directory: evaluate the trained actor.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Baseline policy to roll out.
    #[arg(long, value_enum, default_value = "random")]
    pub policy: BaselinePolicy,
    /// Number of episodes.
    #[arg(long, default_value_t = 10)]
    pub episodes: usize,
    /// Episode i is reset with seed + i; the random policy is seeded with it too.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Environments stepped together (one Python call per batch step); 0 = min(episodes, 10).
    #[arg(long, default_value_t = 0)]
    pub num_envs: usize,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

pub fn run(cli: Cli) -> Result<()> {
    // Every command but `info` needs Python: check it first so that a missing venv or
    // package is reported as one line, before any other context is attached.
    if !matches!(
        cli.command,
        Command::Info { .. }
            | Command::Table { .. }
            | Command::Context { .. }
            | Command::Plot { .. }
            | Command::Sweep(_)
            | Command::Toy { .. }
    ) {
        crate::python::ensure()?;
    }
    match cli.command {
        Command::Info { json } => info(json),
        Command::Dataset { command } => match command {
            DatasetCommand::Info { path, task, keep_timeouts, json } => {
                dataset_info(&path, task.as_deref(), keep_timeouts, json)
            }
            DatasetCommand::Check { path, task, limit, json } => dataset_check(&path, &task, limit, json),
        },
        Command::Eval(a) if a.episodes == 0 => bail!("--episodes must be at least 1"),
        Command::Eval(a) if a.checkpoint.is_some() => eval_checkpoint(a),
        Command::Eval(a) => eval_baseline(a),
        Command::Train(a) => train_cmd(a),
        Command::Rollout { checkpoint, episodes, seed, video, fps } => {
            if episodes == 0 || fps == 0 {
                bail!("--episodes and --fps must be ≥ 1");
            }
            rollout_cmd(&checkpoint, episodes, seed, video.as_deref(), fps)
        }
        Command::Collect(a) => collect_cmd(a),
        Command::Table { runs_dirs, format, paper, out, mixed, compare, dedupe } => {
            table_cmd(&runs_dirs, format, paper, out.as_deref(), mixed, compare.as_deref(), dedupe)
        }
        Command::Context { runs_dirs, full_config, verdicts, campaign, curves } => {
            context_cmd(&runs_dirs, &full_config, &verdicts, campaign.as_deref(), &curves)
        }
        Command::Readme { check } => readme_cmd(check),
        Command::Sweep(a) => sweep::sweep_cmd(a),
        Command::Bench(a) => bench::bench_cmd(a),
        Command::Toy { common } => experiments::toy_cmd(common),
        Command::Noise { dataset, samples, common } => experiments::noise_cmd(&dataset, samples, common),
        Command::Calibrate { args } => experiments::calibrate_cmd(&args),
        Command::Ood { data, splits, seed, k, scale, anomaly_share, out, json } => {
            experiments::ood_cmd(&data, splits, seed, k, scale, anomaly_share, out, json)
        }
        Command::Plot { runs_dir, out, ablation, drops, mixed, dedupe } => {
            plot_cmd(&runs_dir, out, ablation.as_deref(), drops, mixed, dedupe)
        }
    }
}

fn info(as_json: bool) -> Result<()> {
    let v = crate::bench::machine_facts();
    if as_json {
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        print!("{}", field_lines(&v, &[]));
        crate::python::ensure()?;
    }
    Ok(())
}

/// A JSON object's fields as `key: value` lines, the keys right-aligned, less those in `skip`.
fn field_lines(v: &serde_json::Value, skip: &[&str]) -> String {
    let fields = v.as_object().into_iter().flatten().filter(|(k, _)| !skip.contains(&k.as_str()));
    fields.map(|(k, val)| format!("{k:>22}: {val}\n")).collect()
}

fn dataset_info(spec: &str, task: Option<&str>, keep_timeouts: bool, as_json: bool) -> Result<()> {
    let v = crate::collect::dataset_info(spec, task, keep_timeouts)?;
    match as_json {
        true => println!("{}", serde_json::to_string_pretty(&v)?),
        false => print!("{}", field_lines(&v, &["metadata"])),
    }
    Ok(())
}

fn dataset_check(spec: &str, task: &str, limit: usize, as_json: bool) -> Result<()> {
    let (v, failed) = crate::collect::dataset_check(spec, task, limit)?;
    match as_json {
        true => println!("{}", serde_json::to_string_pretty(&v)?),
        false => print!("{}", field_lines(&v, &[])),
    }
    failed.map_or(Ok(()), |why| bail!("{why}"))
}

fn eval_baseline(a: EvalArgs) -> Result<()> {
    let task = resolve_task(a.task.as_deref().unwrap_or_default())?;
    let n = if a.num_envs == 0 { a.episodes.min(10) } else { a.num_envs.min(a.episodes) };
    let mut env = GymVecEnv::new(&task, n).with_context(|| format!("building {} × {}", n, task.env_id))?;
    let spec = env.spec().clone();
    let mut policy: Box<dyn Policy> = match a.policy {
        BaselinePolicy::Random => Box::new(RandomPolicy::new(&spec, a.seed)),
        BaselinePolicy::Zero => Box::new(ZeroPolicy { act_dim: spec.act_dim }),
    };
    let r = evaluate(&mut env, policy.as_mut(), a.episodes, a.seed)?;
    let report = EvalReport::new(&task, &policy.name(), a.seed, n, &r);
    print_eval(&report, a.json)
}

pub fn print_eval(r: &EvalReport, as_json: bool) -> Result<()> {
    match as_json {
        true => println!("{}", serde_json::to_string_pretty(r)?),
        false => println!("{r}"),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// Every argument of every subcommand (positional ones too) says what it does in `--help`.
    #[test]
    fn every_argument_has_help_text() {
        fn walk(cmd: &clap::Command, path: &str, missing: &mut Vec<String>) {
            for arg in cmd.get_arguments() {
                let id = arg.get_id().as_str();
                if id == "help" || id == "version" {
                    continue;
                }
                if arg.get_help().is_none() && arg.get_long_help().is_none() {
                    missing.push(format!("{path} {id}"));
                }
            }
            for sub in cmd.get_subcommands() {
                if sub.get_about().is_none() && sub.get_long_about().is_none() {
                    missing.push(format!("{path} {} (the subcommand)", sub.get_name()));
                }
                walk(sub, &format!("{path} {}", sub.get_name()), missing);
            }
        }
        let mut missing = Vec::new();
        walk(&super::Cli::command(), "darl", &mut missing);
        assert!(missing.is_empty(), "arguments without help text:\n{}", missing.join("\n"));
    }
}
