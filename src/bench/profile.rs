//! `darl bench --case profile`: where one update's time goes, stage by stage (sampling,
//! features, k-NN, target critics, drop counts, sort and truncation, critic forward, loss,
//! backward + Adam, actor, Polyak, logging), measured with [`crate::profile`]'s timers over
//! the same loop as the update cases, logging every `train.log_every` steps as training does.
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::{bench_config, transitions, BenchResult, Result, Sizes};
use crate::config::Algo;
use crate::data::{DeviceData, StateNorm};
use crate::profile::stage;

/// Profiles `steps` updates of `algo` after a warm-up; the record's `stages` lists each stage
/// with its ms per update (`[name, ms]`, in the order they run), and `other_ms` is the loop's
/// time that no stage holds.
pub fn profile_case(name: &str, algo: Algo, sizes: &Sizes, steps: u64, warmup: u64) -> Result<BenchResult> {
    let cfg = bench_config(algo, sizes)?;
    tch::manual_seed(0);
    let t = transitions(sizes, sizes.dataset_size)?;
    let (od, ad) = (t.obs.dim as i64, t.actions.dim as i64);
    let norm = StateNorm::fit(&t, true, cfg.train.state_norm_eps);
    let data = DeviceData::new(&t, &norm, sizes.device);
    let mut agent = crate::agents::build(
        &crate::config::Pack::single(cfg.clone()),
        od,
        ad,
        1.0,
        &data.obs,
        &data.actions,
        sizes.device,
    )?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let log_every = cfg.train.log_every.max(1);
    let mut run = |agent: &mut Box<dyn crate::agents::Agent>, from: u64, n: u64| {
        for step in from..from + n {
            let b = stage("sampling", || data.sample(&mut rng, sizes.batch, ad));
            agent.update(&b, step, step.is_multiple_of(log_every));
        }
    };
    run(&mut agent, 1, warmup);
    crate::profile::enable(true);
    let t0 = Instant::now();
    run(&mut agent, warmup + 1, steps);
    let wall = t0.elapsed().as_secs_f64();
    let stages = crate::profile::take();
    crate::profile::enable(false);
    let per = |s: f64| s * 1e3 / steps as f64;
    let mut extra = serde_json::Map::new();
    // [stage, ms per update] pairs in the order the update first runs them.
    let list: Vec<serde_json::Value> =
        stages.iter().map(|(n, s, _)| serde_json::json!([n, (per(*s) * 1e3).round() / 1e3])).collect();
    let held: f64 = stages.iter().map(|(_, s, _)| s).sum();
    extra.insert("stages".into(), list.into());
    extra.insert("other_ms".into(), per(wall - held).into());
    extra.insert("step_ms".into(), per(wall).into());
    extra.insert("steps".into(), steps.into());
    extra.insert("log_every".into(), log_every.into());
    extra.insert("dataset_size".into(), t.len().into());
    extra.insert("threads".into(), tch::get_num_threads().into());
    extra.insert("precision".into(), format!("{:?}", cfg.train.precision).to_lowercase().into());
    Ok(BenchResult { case: name.into(), steps_per_s: Some(steps as f64 / wall), extra, ..Default::default() })
}

/// The profile as a markdown table: stage, ms per update, share of the update.
pub fn profile_markdown(r: &BenchResult) -> String {
    let step = r.extra.get("step_ms").and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
    let mut md = String::from("| stage | ms / update | share |\n| --- | ---: | ---: |\n");
    let mut rows: Vec<(String, f64)> = r
        .extra
        .get("stages")
        .and_then(|v| v.as_array())
        .map(|a| {
            a.iter()
                .filter_map(|p| Some((p.get(0)?.as_str()?.to_string(), p.get(1)?.as_f64().unwrap_or(f64::NAN))))
                .collect()
        })
        .unwrap_or_default();
    rows.push(("(not in a stage)".into(), r.extra.get("other_ms").and_then(|v| v.as_f64()).unwrap_or(f64::NAN)));
    for (k, ms) in rows {
        md += &format!("| {k} | {ms:.2} | {:.1} % |\n", 100.0 * ms / step);
    }
    md += &format!("| **update** | **{step:.2}** | {:.1} steps/s |\n", r.steps_per_s.unwrap_or(f64::NAN));
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every stage of a darl update shows, in the order it runs, and the stages hold nearly all
    /// of the loop's time.
    #[test]
    fn the_profile_names_each_stage_and_accounts_for_the_step() {
        let sizes = Sizes {
            obs_dim: 5,
            act_dim: 2,
            critics: Some(3),
            quantiles: Some(5),
            critic_hidden: Some(vec![32, 32]),
            actor_hidden: Some(vec![32, 32]),
            batch: 64,
            dataset_size: 3000,
            dataset: None,
            precision: crate::config::Precision::Fp32,
            device: tch::Device::Cpu,
        };
        let r = profile_case("p", Algo::Darl, &sizes, 30, 2).unwrap();
        let stages: Vec<String> =
            r.extra["stages"].as_array().unwrap().iter().map(|p| p[0].as_str().unwrap().to_string()).collect();
        let want = [
            "sampling",
            "target action",
            "features",
            "k-NN",
            "target critics",
            "critic forward",
            "drop counts",
            "sort and truncation",
            "critic loss",
            "critic backward + Adam",
        ];
        assert_eq!(&stages[..want.len()], &want, "{stages:?}");
        assert!(stages.iter().any(|s| s == "Polyak") && stages.iter().any(|s| s.starts_with("actor")), "{stages:?}");
        let (other, step) = (r.extra["other_ms"].as_f64().unwrap(), r.extra["step_ms"].as_f64().unwrap());
        assert!(other >= 0.0 && other < 0.2 * step, "{other} of {step} ms outside the stages");
        let md = profile_markdown(&r);
        assert!(md.contains("| k-NN |") && md.contains("**update**"), "{md}");
    }
}
