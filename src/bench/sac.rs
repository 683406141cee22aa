//! The SAC update of the dataset recipe (`darl collect`'s expert and medium runs), timed as the
//! offline updates are: Hopper sizes, batch 256, the recipe's networks (2 × 256), random
//! minibatches drawn before timing, median of `repeats` windows after a warm-up.
use std::time::Instant;

use tch::{Device, Kind, Tensor};

use super::{median, peak_rss_mib, BenchResult, Result};
use crate::agents::{Sac, SacBatch, SacConfig};

/// `darl bench --case sac`: updates/s of `agents::Sac` at one batch size on `obs_dim`/`act_dim`.
pub fn sac_case(obs_dim: i64, act_dim: i64, batch: i64, seconds: f64, repeats: usize) -> Result<BenchResult> {
    tch::manual_seed(0);
    let cfg = SacConfig { batch_size: batch, ..SacConfig::default() };
    let mut sac = Sac::new(obs_dim, act_dim, &cfg, Device::Cpu);
    let f = (Kind::Float, Device::Cpu);
    // A pool of minibatches drawn once: the timed loop runs the update only.
    let pool: Vec<SacBatch> = (0..16)
        .map(|_| SacBatch {
            obs: Tensor::randn([batch, obs_dim], f),
            actions: Tensor::rand([batch, act_dim], f) * 2.0 - 1.0,
            reward: Tensor::randn([batch], f),
            next_obs: Tensor::randn([batch, obs_dim], f),
            terminal: Tensor::zeros([batch], f),
            eps_next: Tensor::randn([batch, act_dim], f),
            eps: Tensor::randn([batch, act_dim], f),
        })
        .collect();
    let mut i = 0usize;
    let mut step = || {
        sac.update(&pool[i % pool.len()], false);
        i += 1;
    };
    let warm = Instant::now();
    while warm.elapsed().as_secs_f64() < (seconds * 0.1).max(0.5) {
        step();
    }
    let mut rates = Vec::new();
    for _ in 0..repeats.max(1) {
        let (t0, mut n) = (Instant::now(), 0u64);
        while t0.elapsed().as_secs_f64() < seconds / repeats.max(1) as f64 || n < 2 {
            step();
            n += 1;
        }
        rates.push(n as f64 / t0.elapsed().as_secs_f64());
    }
    let mut extra = serde_json::Map::new();
    extra.insert("repeats".into(), rates.iter().map(|r| (r * 10.0).round() / 10.0).collect::<Vec<_>>().into());
    extra.insert("hidden".into(), cfg.hidden.clone().into());
    extra.insert("batch".into(), batch.into());
    extra.insert("threads".into(), tch::get_num_threads().into());
    extra.insert("peak_rss_mib".into(), peak_rss_mib().into());
    Ok(BenchResult { case: "sac".into(), steps_per_s: Some(median(rates)), extra, ..Default::default() })
}
