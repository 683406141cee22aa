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

pub(super) fn toy_cmd(a: EstimatorArgs) -> Result<()> {
    let EstimatorArgs { out, seed, steps, json } = a;
    use crate::experiments::toy;
    let base = crate::uncertainty::baselines::BaselinesConfig { steps, ..Default::default() };
    let opt = toy::ToyOptions { seed, baselines: base, ..Default::default() };
    let r = toy::run(&opt, &crate::experiments::output_dir(out, "toy")?)?;
    match json {
        true => println!("{}", serde_json::to_string_pretty(&r)?),
        false => print!("{r}"),
    }
    Ok(())
}

pub(super) fn noise_cmd(dataset: &str, samples: usize, a: EstimatorArgs) -> Result<()> {
    let EstimatorArgs { out, seed, steps, json } = a;
    use crate::experiments::noise;
    let out = crate::experiments::output_dir(out, "noise")?;
    let ds = data::load(&data::resolve_path(dataset)?)?;
    let base = crate::uncertainty::baselines::BaselinesConfig { steps, ..Default::default() };
    let opt = noise::NoiseOptions { samples, seed, uncertainty: Default::default(), baselines: base };
    let r = noise::run(&ds, &opt, &out)?;
    match json {
        true => println!("{}", serde_json::to_string_pretty(&r)?),
        false => print!("{r}"),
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

/// `darl calibrate`'s flags.
#[derive(clap::Args, Debug)]
pub struct CalibrateArgs {
    /// A run directory or checkpoint directory (its actor, config and dataset are used).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Dataset transitions sampled.
    #[arg(long, default_value_t = 10_000)]
    pub samples: usize,
    /// η values, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,10,100,1000")]
    pub eta: Vec<f64>,
    /// Seed of the sampled transitions and the out-of-distribution reference.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also write the rows as CSV here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    /// Instead: quantiles of the raw nearest-neighbour feature distance d (k = 1) at the three
    /// query points, and the linear-distance rule's drop shares per --eta (how that rule's η
    /// is chosen); --out then writes the report as JSON.
    #[arg(long)]
    pub distances: bool,
    /// Measure under another `uncertainty.*` or `truncation.*` setting than the run trained
    /// with (repeatable): `--set uncertainty.net=authors`. The actor is the run's own.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
}

pub(super) fn calibrate_cmd(a: &CalibrateArgs) -> Result<()> {
    let CalibrateArgs { checkpoint: ck, samples, eta: etas, seed, out, json, distances, sets } = a;
    let (samples, seed, json, distances, out) = (*samples, *seed, *json, *distances, out.as_deref());
    use crate::experiments::calibration;
    if samples == 0 || etas.is_empty() || etas.iter().any(|e| !(*e >= 0.0) || !e.is_finite()) {
        anyhow::bail!("--samples must be ≥ 1 and every --eta finite and ≥ 0");
    }
    if let Some(bad) = sets.iter().find(|kv| !(kv.starts_with("uncertainty.") || kv.starts_with("truncation."))) {
        anyhow::bail!(
            "--set {bad}: calibrate overrides only uncertainty.* and truncation.* keys (the actor is the run's own)"
        );
    }
    let crate::train::LoadedActor { mut cfg, state: st, actor, device, .. } = crate::train::LoadedActor::load(ck)?;
    if !sets.is_empty() {
        // Through the one door: a bad value names its --set argument, not a line of the YAML.
        let source = crate::config::Source::Yaml { text: cfg.to_yaml(), origin: ck.to_path_buf() };
        cfg = crate::config::Config::load(&source, &crate::config::Set::parse_all(sets)?)?;
    }
    let task = crate::env::resolve_task(&cfg.task)?;
    let ds = data::load(&data::resolve_path(cfg.dataset.as_deref().unwrap_or(&cfg.task))?)?;
    let tr = ds.transitions(cfg.train.time_limits, crate::env::spec(&task)?.max_episode_steps)?;
    let d = crate::data::DeviceData::new(&tr, &st.norm, device);
    let pairs = calibration::Pairs { obs: &d.obs, actions: &d.actions, next_obs: &d.next_obs };
    let write =
        |p: &Path, text: String| std::fs::write(p, text).with_context(|| format!("cannot write {}", p.display()));
    if distances {
        let r = calibration::distances(&cfg, pairs, &actor, etas, samples, seed)?;
        out.map(|p| write(p, serde_json::to_string_pretty(&r)?)).transpose()?;
        match json {
            true => println!("{}", serde_json::to_string_pretty(&r)?),
            false => print!(
                "{} at step {}: {} transitions sampled\n{}{}",
                ck.display(),
                st.step,
                r.samples,
                calibration::non_adaptive_note(cfg.algo, "drop tables"),
                calibration::distances_text(&r)
            ),
        }
        return Ok(());
    }
    let r = calibration::run(&cfg, pairs, &actor, &calibration::candidates(&cfg.uncertainty), etas, samples, seed)?;
    out.map(|p| write(p, calibration::to_csv(&r))).transpose()?;
    match json {
        true => println!("{}", serde_json::to_string_pretty(&r)?),
        false => print!("{}", calibration::report_text(&r, cfg.algo, ck, st.step)),
    }
    Ok(())
}
