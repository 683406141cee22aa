//! `darl bench`: one case from flags, or the suite at Hopper (11/3) and HalfCheetah (17/6)
//! sizes, with darl / peer ratios when a peer's JSON is given.
use anyhow::Result;

use std::path::PathBuf;

use crate::bench::{self, human, machine_header, BenchResult, Sizes};

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// One case: darl, n-darl, tqc, td3bc, bc, iql, cql (an update), sac (the dataset recipe's SAC
    /// update), uncertainty, gemm, kd-build, env, eval,
    /// train-memory, packing (darl at S = 1, 2, 4, 8 members × fp32/bf16; --out writes the
    /// table). Without it: the whole suite at Hopper and HalfCheetah sizes.
    #[arg(long)]
    pub case: Option<String>,
    /// Observation size of the synthetic data (Hopper's 11).
    #[arg(long, default_value_t = 11)]
    pub obs_dim: i64,
    /// Action size of the synthetic data (Hopper's 3).
    #[arg(long, default_value_t = 3)]
    pub act_dim: i64,
    /// Critics (default: the shipped config's).
    #[arg(long)]
    pub critics: Option<i64>,
    /// Quantiles per critic (default: the shipped config's).
    #[arg(long)]
    pub quantiles: Option<i64>,
    /// Critic hidden widths, e.g. 256,256,256.
    #[arg(long, value_delimiter = ',')]
    pub critic_hidden: Option<Vec<i64>>,
    /// Actor hidden widths, e.g. 256,256.
    #[arg(long, value_delimiter = ',')]
    pub actor_hidden: Option<Vec<i64>>,
    /// Minibatch size per member.
    #[arg(long, default_value_t = 256)]
    pub batch: i64,
    /// Dataset size for update cases (DARL's KD-tree holds all of it).
    #[arg(long, default_value_t = 200_000)]
    pub dataset_size: usize,
    /// Timed seconds per update case (split into --repeats windows; the median is reported).
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Timed windows per case (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// A real dataset for the update and uncertainty cases (its dims replace --obs-dim/--act-dim).
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Gym task for env/eval cases.
    #[arg(long, default_value = "hopper")]
    pub task: String,
    /// A peer's results (bench/peer_pytorch.py --json): print darl / peer ratios.
    #[arg(long)]
    pub peer: Option<PathBuf>,
    /// The compiled peer's results (bench/peer_pytorch.py --compile --json): a second ratio.
    #[arg(long)]
    pub peer_compiled: Option<PathBuf>,
    /// Write the ratio table (markdown) here; with --case packing its table, with another
    /// --case its JSON record.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Packed runs per update case (seeds 0..N trained as one model); steps/s then counts
    /// packed steps and `member_steps_per_s` = N × that.
    #[arg(long, default_value_t = 1)]
    pub members: usize,
    /// Device of the update cases (darl, n-darl, tqc, td3bc, bc, iql, cql, packing): cpu or cuda.
    #[arg(long, default_value = "cpu", value_parser = ["cpu", "cuda"])]
    pub device: String,
    /// Matmul precision of the update cases: fp32 or bf16 (train.precision).
    #[arg(long, default_value = "fp32", value_parser = ["fp32", "bf16"])]
    pub precision: String,
    /// libtorch intra-op threads (0: libtorch's default, all cores). Sweeps train with 1.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Print JSON (one object for --case, else a list).
    #[arg(long)]
    pub json: bool,
}

fn sizes(a: &BenchArgs) -> Sizes {
    Sizes {
        obs_dim: a.obs_dim,
        act_dim: a.act_dim,
        critics: a.critics,
        quantiles: a.quantiles,
        critic_hidden: a.critic_hidden.clone(),
        actor_hidden: a.actor_hidden.clone(),
        batch: a.batch,
        dataset_size: a.dataset_size,
        dataset: a.dataset.clone(),
        precision: if a.precision == "bf16" { crate::config::Precision::Bf16 } else { crate::config::Precision::Fp32 },
        device: if a.device == "cuda" { tch::Device::Cuda(0) } else { tch::Device::Cpu },
    }
}

/// A record stamped with this binary's provenance.
fn stamped(mut r: BenchResult, s: &Sizes) -> BenchResult {
    r.provenance = Some(crate::provenance::Provenance::here(s.device, s.precision));
    r
}

pub(super) fn bench_cmd(a: BenchArgs) -> Result<()> {
    crate::train::set_threads(a.threads);
    let s = sizes(&a);
    if let Some(case) = a.case.clone() {
        return case_cmd(&a, case, s);
    }
    let results: Vec<BenchResult> =
        bench::suite(&s, a.seconds, a.repeats)?.into_iter().map(|r| stamped(r, &s)).collect();
    if a.json {
        println!("{}", serde_json::to_string_pretty(&results)?);
    }
    let read = |p: &Option<PathBuf>| p.as_ref().map_or(Ok(Vec::new()), |p| bench::read_results(p));
    let (peer, compiled) = (read(&a.peer)?, read(&a.peer_compiled)?);
    let bound = bench::bound_markdown(&results, &peer, &compiled).unwrap_or_default();
    let table = format!("{}\n{}{bound}", machine_header(), bench::compare_markdown(&results, &peer, &compiled));
    if !a.json {
        print!("{table}");
    }
    if let Some(p) = &a.out {
        crate::fsx::write(p, &table)?;
    }
    Ok(())
}

/// `--case NAME`: its record (a line, or JSON), or for `packing` its markdown table; `--out`
/// writes the table, else the record's JSON.
fn case_cmd(a: &BenchArgs, case: String, s: Sizes) -> Result<()> {
    anyhow::ensure!(a.members >= 1, "--members must be ≥ 1 (got 0)");
    if case == "real" {
        return real_cmd(a, &s);
    }
    if case == "offline" {
        return offline_cmd(a, &s);
    }
    if a.device == "cuda" {
        crate::train::pick_device(crate::config::DeviceChoice::Cuda)?;
    }
    let (seconds, repeats, members, task) = (a.seconds, a.repeats, a.members, a.task.clone());
    let req = bench::CaseRequest { case, sizes: s.clone(), seconds, repeats, members, task };
    // The packing table names the command line that wrote it, as typed.
    let (r, md) = bench::one_case(&req, &std::env::args().collect::<Vec<_>>().join(" "))?;
    let r = stamped(r, &s);
    let json = serde_json::to_string_pretty(&r)?;
    let Some(md) = md else {
        println!("{}", if a.json { json.clone() } else { human(&r) });
        if let Some(p) = &a.out {
            crate::fsx::write(p, format!("{json}\n"))?;
        }
        return Ok(());
    };
    println!("{md}");
    if let Some(out) = &a.out {
        std::fs::write(out, &md).map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
    }
    if a.json {
        println!("{json}");
    }
    Ok(())
}

/// `--case offline`: the IQL and CQL updates (issue 59) at these sizes, against the peers of
/// `bench/peer_offline.py --case offline`; `--out` writes the markdown table.
fn offline_cmd(a: &BenchArgs, s: &Sizes) -> Result<()> {
    let mut results = Vec::new();
    for algo in ["iql", "cql"] {
        let r = bench::update_case(algo, bench::algo_of(algo)?, s, a.seconds, a.repeats, 1)?;
        eprintln!("{}", human(&r));
        results.push(stamped(r, s));
    }
    let (peer, compiled) = peers(a)?;
    let md = format!(
        "## IQL and CQL updates, {} thread(s), {}\n\nMachine: {} ({}); measured {}. Hopper sizes ({} × {}), batch {}, \
         {} synthetic rows, the shipped networks (IQL: actor, value and twin critics of 2 × 256; CQL: actor and twin \
         critics of 3 × 256, 10 sampled actions of each of 3 kinds), median of {} windows. The peers: \
         `bench/peer_offline.py --case offline`, the same update in PyTorch (eager, and under `torch.compile`).\n\n{}",
        tch::get_num_threads(),
        a.precision,
        bench::cpu_line(),
        bench::cpu_flags(),
        bench::today(),
        s.obs_dim,
        s.act_dim,
        s.batch,
        s.dataset_size,
        a.repeats,
        bench::compare_markdown(&results, &peer, &compiled),
    );
    emit(a, &results, &md)
}

/// The eager and the compiled peer's records (`--peer`, `--peer-compiled`; empty when not given).
fn peers(a: &BenchArgs) -> Result<(Vec<BenchResult>, Vec<BenchResult>)> {
    let read = |p: &Option<PathBuf>| p.as_ref().map_or(Ok(Vec::new()), |p| bench::read_results(p));
    Ok((read(&a.peer)?, read(&a.peer_compiled)?))
}

/// A table command's output: the records as JSON with `--json`, else the markdown; `--out`
/// writes the markdown.
fn emit(a: &BenchArgs, results: &[BenchResult], md: &str) -> Result<()> {
    if a.json {
        println!("{}", serde_json::to_string_pretty(results)?);
    } else {
        print!("{md}");
    }
    if let Some(p) = &a.out {
        crate::fsx::write(p, md)?;
    }
    Ok(())
}

/// `--case real`: the campaigns' workload at this thread count, with the peers' ratios and
/// darl / tqc; `--out` writes the markdown table.
fn real_cmd(a: &BenchArgs, s: &Sizes) -> Result<()> {
    let results: Vec<BenchResult> =
        bench::real_suite(s, a.seconds, a.repeats)?.into_iter().map(|r| stamped(r, s)).collect();
    let (peer, compiled) = peers(a)?;
    let md = format!(
        "## The campaigns' workload, {} thread(s), {}\n\nMachine: {} ({}); measured {}. Rows `<algo>-<data>-<threads>t`: \
         the update on the real generated set named and on 1M synthetic rows at Hopper sizes, batch 256, the shipped \
         networks, {} precision, median of {} windows.\n\n{}{}",
        tch::get_num_threads(),
        a.precision,
        bench::cpu_line(),
        bench::cpu_flags(),
        bench::today(),
        a.precision,
        a.repeats,
        bench::compare_markdown(&results, &peer, &compiled),
        bench::darl_vs_tqc_markdown(&results)
    );
    emit(a, &results, &md)
}
