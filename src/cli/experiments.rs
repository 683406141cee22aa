//! `darl toy`, `darl noise`, `darl ood`: the uncertainty experiments' flags → library calls.
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::data;

/// What `toy` and `noise` share: where to write, the seed, the baselines' training steps.
#[derive(clap::Args, Debug)]
pub struct EstimatorArgs {
    /// Output directory (default: ./toy or ./noise in the current directory; the committed
    /// figures in the project's results/ are rewritten only when named here).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of the data, the estimators' networks and the baselines' training.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Training steps of each baseline.
    #[arg(long, default_value_t = 3000)]
    pub steps: usize,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// `--out`, or `./<name>` in the current directory, which may not be the project's committed
/// `results/<name>` (that takes an explicit `--out`). Printed when defaulted.
fn experiment_out(out: Option<PathBuf>, name: &str) -> Result<PathBuf> {
    if let Some(o) = out {
        return Ok(o);
    }
    let dir = std::env::current_dir().context("cannot read the current directory")?.join(name);
    let committed = crate::sweep::project_path(&format!("results/{name}"));
    let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => a == b,
    };
    if same(&dir, &committed) {
        anyhow::bail!(
            "{}: the default output is the project's committed figures; pass --out {} to regenerate them",
            dir.display(),
            committed.display()
        );
    }
    eprintln!("darl {name}: writing to {}", dir.display());
    Ok(dir)
}

pub(super) fn toy_cmd(a: EstimatorArgs) -> Result<()> {
    let EstimatorArgs { out, seed, steps, json } = a;
    use crate::experiments::toy;
    let base = crate::uncertainty::baselines::BaselinesConfig { steps, ..Default::default() };
    let opt = toy::ToyOptions { seed, baselines: base, ..Default::default() };
    let r = toy::run(&opt, &experiment_out(out, "toy")?)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        for (k, v) in &r.auroc {
            println!("{k:<12} AUROC far vs near {v:.4}");
        }
        println!("({}; {} near and {} far cells; {:.0} s)", r.definition, r.near_cells, r.far_cells, r.wall_s);
        for f in &r.files {
            println!("{}", f.display());
        }
    }
    Ok(())
}

pub(super) fn noise_cmd(dataset: &str, samples: usize, a: EstimatorArgs) -> Result<()> {
    let EstimatorArgs { out, seed, steps, json } = a;
    use crate::experiments::noise;
    let out = experiment_out(out, "noise")?;
    let ds = data::load(&data::resolve_path(dataset)?)?;
    let base = crate::uncertainty::baselines::BaselinesConfig { steps, ..Default::default() };
    let opt = noise::NoiseOptions { samples, seed, uncertainty: Default::default(), baselines: base };
    let r = noise::run(&ds, &opt, &out)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        println!("{:<12} {:>8} {:>14} {:>10}", "estimator", "b", "median U", "rescaled");
        for row in &r.rows {
            println!("{:<12} {:>8} {:>14.5} {:>10.3}", row.estimator, row.b, row.median, row.rescaled);
        }
        for f in &r.files {
            println!("{}", f.display());
        }
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
pub(super) fn ood_cmd(
    data: &Path,
    splits: usize,
    seed: u64,
    k: usize,
    scale: crate::experiments::ood::Scale,
    anomaly_share: Option<f64>,
    out: Option<PathBuf>,
    json: bool,
) -> Result<()> {
    if splits == 0 || k == 0 {
        anyhow::bail!("--splits and --k must be ≥ 1 (got --splits {splits}, --k {k})");
    }
    let opt = crate::experiments::ood::OodOptions {
        splits,
        seed,
        scale,
        anomaly_share,
        uncertainty: crate::config::UncertaintyConfig { k, ..Default::default() },
    };
    let r = crate::experiments::ood::run(data, &opt)?;
    let md = crate::experiments::ood::markdown(&r);
    if let Some(p) = &out {
        std::fs::write(p, &md).with_context(|| format!("cannot write {}", p.display()))?;
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        print!("{md}");
        println!("({:.1} s)", r.wall_s);
    }
    Ok(())
}

pub(super) fn calibrate_cmd(
    ck: &Path,
    samples: usize,
    etas: &[f64],
    seed: u64,
    out: Option<&Path>,
    json: bool,
    distances: bool,
) -> Result<()> {
    use crate::experiments::calibration;
    if samples == 0 || etas.is_empty() || etas.iter().any(|e| !(*e >= 0.0) || !e.is_finite()) {
        anyhow::bail!("--samples must be ≥ 1 and every --eta finite and ≥ 0");
    }
    let (cfg, st, actor, device) = crate::train::load_actor(ck)?;
    let task = crate::env::gym::resolve_task(&cfg.task)?;
    let ds = data::load(&data::resolve_path(cfg.dataset.as_deref().unwrap_or(&cfg.task))?)?;
    let spec = crate::env::spec(&task)?;
    let tr = ds.transitions(cfg.train.time_limits, spec.max_episode_steps)?;
    let d = crate::data::DeviceData::new(&tr, &st.norm, device);
    let cands = calibration::candidates(&cfg.uncertainty);
    let pairs = calibration::Pairs { obs: &d.obs, actions: &d.actions, next_obs: &d.next_obs };
    if distances {
        let r = calibration::distances(&cfg, pairs, &actor, etas, samples, seed)?;
        if let Some(p) = out {
            std::fs::write(p, serde_json::to_string_pretty(&r)?)
                .with_context(|| format!("cannot write {}", p.display()))?;
        }
        if json {
            println!("{}", serde_json::to_string_pretty(&r)?);
        } else {
            println!("{} at step {}: {} transitions sampled", ck.display(), st.step, r.samples);
            print!("{}", calibration::distances_text(&r));
        }
        return Ok(());
    }
    let r = calibration::run(&cfg, pairs, &actor, &cands, etas, samples, seed)?;
    if let Some(p) = out {
        std::fs::write(p, calibration::to_csv(&r)).with_context(|| format!("cannot write {}", p.display()))?;
    }
    match json {
        true => println!("{}", serde_json::to_string_pretty(&r)?),
        false => print_calibration(&r, &cfg, ck, st.step),
    }
    Ok(())
}

/// The calibration's table for a person: the sample, the drop range, the references, the rows.
fn print_calibration(
    r: &crate::experiments::calibration::CalibrationReport,
    cfg: &crate::config::Config,
    ck: &Path,
    step: u64,
) {
    println!("{} at step {step}: {} transitions sampled, C_min {} C_max {}", ck.display(), r.samples, r.c_min, r.c_max);
    if cfg.algo != crate::config::Algo::Darl {
        println!(
            "note: a {} run has no adaptive truncation; the rows score its policy's queries with darl's default drop range (C_min {}, C_max {}), which this run never used",
            cfg.algo.name(),
            r.c_min,
            r.c_max
        );
    }
    for (name, s, gain) in &r.references {
        println!("{name:<14} R_0 {:.4}  median R_k {:.4}  R_ood {:.4}  gain {gain:.3}", s.r0, s.r_median, s.r_ood);
    }
    print!("{}", crate::experiments::calibration::to_text(r));
}
