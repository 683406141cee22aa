//! `darl sweep FILE [--launcher local|slurm]` and `darl sweep status FILE`.
use anyhow::{bail, Result};
use serde_json::json;

use std::path::PathBuf;

use crate::sweep::{self, local, slurm, Layout, RunStatus};
use clap::{Subcommand, ValueEnum};

#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct SweepArgs {
    #[command(subcommand)]
    pub action: Option<SweepAction>,
    /// The sweep file (configs/sweeps/*.yaml).
    pub file: Option<PathBuf>,
    #[command(flatten)]
    pub common: SweepCommon,
    /// local (parallel processes here) or slurm (an sbatch array).
    #[arg(long, value_enum, default_value = "local")]
    pub launcher: Launcher,
    /// Parallel runs (local launcher).
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Slurm partition.
    #[arg(long)]
    pub partition: Option<String>,
    /// Slurm time limit per run, HH:MM:SS (a run stopped by it resumes on resubmission).
    #[arg(long)]
    pub time: Option<String>,
    /// Slurm CPUs per run (also its libtorch threads).
    #[arg(long, default_value_t = 2)]
    pub cpus_per_task: usize,
    /// Slurm generic resources, e.g. gpu:1.
    #[arg(long)]
    pub gres: Option<String>,
    /// List the runs and their commands without running anything.
    #[arg(long)]
    pub dry_run: bool,
    /// Only these runs (repeatable), in the grid's order: a run name, or a pattern with `*`
    /// wildcards and `{a,b}` alternatives (`'darl-*-s0'`, `'{td3bc,bc}-hopper-*'`).
    #[arg(long)]
    pub only: Vec<String>,
    /// Let the runs train in bf16 on a CPU that emulates it (~19x slower than fp32; as
    /// `darl train --allow-slow-bf16`).
    #[arg(long)]
    pub allow_slow_bf16: bool,
    /// libtorch threads per local run (default: cores / jobs).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Train up to N compatible runs (same dataset, shapes and budget, and the same start
    /// step; they may differ in seed, η, C_min/C_max and darl/tqc/n-darl) as one packed model
    /// per process, locally or per Slurm array task.
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub pack: usize,
}

#[derive(clap::Args, Debug, Clone)]
pub struct SweepCommon {
    /// Output directory (default: the file's `out`, else results/sweeps/<name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Gradient steps for every run (scales the grid down).
    #[arg(long)]
    pub steps: Option<u64>,
}

#[derive(Subcommand, Debug)]
pub enum SweepAction {
    /// Each run's state (done, running, queued in Slurm, resumable, failed, pending).
    Status {
        /// The sweep file (configs/sweeps/*.yaml).
        file: PathBuf,
        #[command(flatten)]
        common: SweepCommon,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum Launcher {
    Local,
    Slurm,
}

pub(super) fn sweep_cmd(a: SweepArgs) -> Result<()> {
    if let Some(SweepAction::Status { file, common, json }) = a.action {
        return status_cmd(&file, &common, json);
    }
    let Some(file) = a.file.clone() else { bail!("darl sweep needs a sweep FILE (see configs/sweeps/)") };
    let (spec, layout, runs) = sweep::load(&file, a.common.out.as_deref(), a.common.steps, &a.only)?;
    if a.threads == Some(0) || a.jobs == 0 || a.pack == 0 {
        bail!("--jobs, --threads and --pack must be ≥ 1");
    }
    if a.dry_run {
        sweep::dry_run_lines(&layout, &runs, a.pack).iter().for_each(|l| println!("{l}"));
        return Ok(());
    }
    if a.allow_slow_bf16 {
        std::env::set_var(crate::nets::ALLOW_SLOW_BF16_ENV, "1");
    }
    sweep::begin(&spec, &layout, &runs, a.allow_slow_bf16)?.iter().for_each(|l| println!("{l}"));
    match a.launcher {
        Launcher::Local => launch_local(&a, &layout, &runs),
        Launcher::Slurm => launch_slurm(a, &file, &spec.name, &layout, &runs),
    }
}

/// Runs the sweep here, `--jobs` processes at a time; fails naming the runs that did not finish.
fn launch_local(a: &SweepArgs, layout: &Layout, runs: &[sweep::RunSpec]) -> Result<()> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads_per_job = a.threads.unwrap_or((cores / a.jobs).max(1));
    let opt = local::LocalOptions { jobs: a.jobs, pack: a.pack, threads_per_job };
    let done = local::run(layout, runs, &opt)?;
    let failed: Vec<&String> = done.iter().filter(|(_, s)| !matches!(s, RunStatus::Done)).map(|(n, _)| n).collect();
    println!("{} of {} runs done", done.len() - failed.len(), done.len());
    if !failed.is_empty() {
        bail!("{} runs did not finish: {:?} (logs in {})", failed.len(), failed, layout.out.join("logs").display());
    }
    Ok(())
}

/// Submits the sweep to Slurm and says how to follow it.
fn launch_slurm(
    a: SweepArgs,
    file: &std::path::Path,
    name: &str,
    layout: &Layout,
    runs: &[sweep::RunSpec],
) -> Result<()> {
    let opt = slurm::SlurmOptions {
        partition: a.partition,
        time: a.time,
        cpus_per_task: a.cpus_per_task,
        gres: a.gres,
        pack: a.pack,
    };
    slurm::submit(layout, name, runs, &opt)?;
    let out = a.common.out.as_ref().map(|o| format!(" --out {}", o.display())).unwrap_or_default();
    let steps = a.common.steps.map(|s| format!(" --steps {s}")).unwrap_or_default();
    println!("follow it with: darl sweep status {}{out}{steps}", file.display());
    Ok(())
}

fn status_cmd(file: &std::path::Path, c: &SweepCommon, as_json: bool) -> Result<()> {
    let (spec, layout, runs) = sweep::load(file, c.out.as_deref(), c.steps, &[])?;
    let rows = sweep::status_rows(&spec, &layout, &runs)?;
    if as_json {
        let v: Vec<_> = rows.iter().map(|(n, s)| json!({"run": n, "status": s})).collect();
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        print!("{}", sweep::status_text(&rows, &layout, &runs, c.steps.is_some()));
    }
    Ok(())
}
