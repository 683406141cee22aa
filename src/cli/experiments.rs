//! `darl toy`, `darl noise`, `darl ood`: the uncertainty experiments' flags → library calls.
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::data;

/// What `toy` and `noise` share: where to write, the seed, the baselines' training steps.
#[derive(clap::Args, Debug)]
pub struct EstimatorArgs {
    /// Output directory (default: results/toy or results/noise in the project).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Training steps of each baseline.
    #[arg(long, default_value_t = 3000)]
    pub steps: usize,
    #[arg(long)]
    pub json: bool,
}

pub(super) fn toy_cmd(a: EstimatorArgs) -> Result<()> {
    let EstimatorArgs { out, seed, steps, json } = a;
    use crate::experiments::toy;
    let base = crate::uncertainty::baselines::BaselinesConfig { steps, ..Default::default() };
    let opt = toy::ToyOptions { seed, baselines: base, ..Default::default() };
    let r = toy::run(&opt, &out.unwrap_or_else(|| crate::sweep::project_path("results/toy")))?;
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
    let ds = data::load(&data::resolve_path(dataset)?)?;
    let base = crate::uncertainty::baselines::BaselinesConfig { steps, ..Default::default() };
    let opt = noise::NoiseOptions { samples, seed, uncertainty: Default::default(), baselines: base };
    let r = noise::run(&ds, &opt, &out.unwrap_or_else(|| crate::sweep::project_path("results/noise")))?;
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
    let opt = crate::experiments::ood::OodOptions {
        splits: splits.max(1),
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
