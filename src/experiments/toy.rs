//! Fig. 1: the paper's 1-D environment (state in [−100, 100], action in [−1.2, 1.2] is the
//! move, reward +1 for moving right and −1 otherwise, 100-step episodes), 20,000 samples from
//! the 50/50 per-step mixture of π1 = 1 + 0.1·N(0,1) and π2 = −1 + 0.1·N(0,1); the four
//! estimators over a (state, action) grid, as a 4-panel heatmap, a CSV and AUROCs.
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use plotters::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use tch::Tensor;

use super::{auroc, colour, fit_all, out_err, to_vec, Result};
use crate::config::UncertaintyConfig;
use crate::uncertainty::baselines::{BaselinesConfig, FitData};

pub const STATE_MAX: f32 = 100.0;
pub const ACTION_MAX: f32 = 1.2;
const EPISODE: usize = 100;

#[derive(Debug, Clone)]
pub struct ToyOptions {
    pub samples: usize,
    pub seed: u64,
    pub grid_states: usize,
    pub grid_actions: usize,
    /// Grid cells whose action is within `near` of a behaviour mode (±1) are "near"; at least
    /// `far` from both modes, "far"; the band between is left out of the AUROC.
    pub near: f32,
    pub far: f32,
    pub uncertainty: UncertaintyConfig,
    pub baselines: BaselinesConfig,
}

impl Default for ToyOptions {
    fn default() -> Self {
        ToyOptions {
            samples: 20_000,
            seed: 0,
            grid_states: 101,
            grid_actions: 61,
            near: 0.2,
            far: 0.4,
            uncertainty: UncertaintyConfig::default(),
            baselines: BaselinesConfig::default(),
        }
    }
}

/// The toy dataset: rows of (s, a, r, s', a'); s0 ~ U(−100, 100) per episode, a' is the
/// behaviour's next action (an extra draw after the last step of an episode).
pub struct ToyData {
    pub states: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub next_states: Vec<f32>,
    pub next_actions: Vec<f32>,
}

fn behaviour(rng: &mut ChaCha8Rng) -> f32 {
    let mode = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let eps: f32 = rng.sample(rand_distr::StandardNormal);
    (mode + 0.1 * eps).clamp(-ACTION_MAX, ACTION_MAX)
}

pub fn dataset(samples: usize, seed: u64) -> ToyData {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut d = ToyData {
        states: Vec::new(),
        actions: Vec::new(),
        rewards: Vec::new(),
        next_states: Vec::new(),
        next_actions: Vec::new(),
    };
    while d.states.len() < samples {
        let mut s: f32 = rng.random_range(-STATE_MAX..STATE_MAX);
        let mut a = behaviour(&mut rng);
        for _ in 0..EPISODE.min(samples - d.states.len()) {
            let s2 = (s + a).clamp(-STATE_MAX, STATE_MAX);
            let a2 = behaviour(&mut rng);
            d.states.push(s);
            d.actions.push(a);
            d.rewards.push(if a > 0.0 { 1.0 } else { -1.0 });
            d.next_states.push(s2);
            d.next_actions.push(a2);
            (s, a) = (s2, a2);
        }
    }
    d
}

#[derive(Debug, Serialize)]
pub struct ToyReport {
    pub auroc: std::collections::BTreeMap<String, f64>,
    pub definition: String,
    pub near_cells: usize,
    pub far_cells: usize,
    pub samples: usize,
    pub seed: u64,
    pub files: Vec<PathBuf>,
    pub wall_s: f64,
}

impl std::fmt::Display for ToyReport {
    /// Each estimator's AUROC, the definition and cell counts, the files written.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (k, v) in &self.auroc {
            writeln!(f, "{k:<12} AUROC far vs near {v:.4}")?;
        }
        writeln!(
            f,
            "({}; {} near and {} far cells; {:.0} s)",
            self.definition, self.near_cells, self.far_cells, self.wall_s
        )?;
        self.files.iter().try_for_each(|p| writeln!(f, "{}", p.display()))
    }
}

/// Distance of an action from the nearer behaviour mode.
fn mode_distance(a: f32) -> f32 {
    (a - 1.0).abs().min((a + 1.0).abs())
}

pub fn run(opt: &ToyOptions, out: &Path) -> Result<ToyReport> {
    let t0 = Instant::now();
    crate::fsx::create_dir_all(out)?;
    let d = dataset(opt.samples, opt.seed);
    let n = d.states.len() as i64;
    let mean = d.states.iter().map(|v| *v as f64).sum::<f64>() / n as f64;
    let std = (d.states.iter().map(|v| (*v as f64 - mean).powi(2)).sum::<f64>() / n as f64).sqrt().max(1e-6);
    let norm = |v: &[f32]| Tensor::from_slice(v).view([-1, 1]).g_sub_scalar(mean).g_div_scalar(std);
    let col = |v: &[f32]| Tensor::from_slice(v).view([-1, 1]);
    let fit = FitData {
        states: norm(&d.states),
        actions: col(&d.actions),
        rewards: Tensor::from_slice(&d.rewards),
        next_states: norm(&d.next_states),
        next_actions: col(&d.next_actions),
        not_done: Tensor::ones([n], (tch::Kind::Float, tch::Device::Cpu)),
    };
    let estimators = fit_all(&fit, &opt.uncertainty, &opt.baselines, opt.seed)?;
    // The grid, state-major.
    let (gs, ga) = (opt.grid_states.max(2), opt.grid_actions.max(2));
    let lin = |i: usize, n: usize, m: f32| -m + 2.0 * m * i as f32 / (n - 1) as f32;
    let (mut cs, mut ca) = (Vec::new(), Vec::new());
    for i in 0..gs {
        for j in 0..ga {
            cs.push(lin(i, gs, STATE_MAX));
            ca.push(lin(j, ga, ACTION_MAX));
        }
    }
    let (gst, gat) = (norm(&cs), col(&ca));
    let scores: Vec<(String, Vec<f64>)> = estimators
        .iter()
        .map(|e| Ok((e.name().to_string(), to_vec(&e.score(&gst, &gat))?)))
        .collect::<Result<_, super::ExperimentError>>()?;
    // AUROC of "far" (positive) against "near" cells.
    let region: Vec<Option<bool>> = ca
        .iter()
        .map(|a| {
            let m = mode_distance(*a);
            if m <= opt.near {
                Some(false)
            } else if m >= opt.far {
                Some(true)
            } else {
                None
            }
        })
        .collect();
    let keep: Vec<usize> = (0..region.len()).filter(|&i| region[i].is_some()).collect();
    let positive: Vec<bool> = keep.iter().map(|&i| region[i] == Some(true)).collect();
    let mut aurocs = std::collections::BTreeMap::new();
    for (name, s) in &scores {
        let v: Vec<f64> = keep.iter().map(|&i| s[i]).collect();
        aurocs.insert(name.clone(), auroc(&v, &positive));
    }
    // CSV of the grid.
    let csv = out.join("toy_grid.csv");
    let mut f = std::io::BufWriter::new(crate::fsx::create(&csv)?);
    writeln!(f, "state,action,region,{}", scores.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>().join(","))
        .map_err(out_err(&csv))?;
    for i in 0..cs.len() {
        let r = match region[i] {
            Some(true) => "far",
            Some(false) => "near",
            None => "between",
        };
        let vals: Vec<String> = scores.iter().map(|(_, s)| format!("{}", s[i])).collect();
        writeln!(f, "{},{},{r},{}", cs[i], ca[i], vals.join(",")).map_err(out_err(&csv))?;
    }
    f.flush().map_err(out_err(&csv))?;
    let png = out.join("toy_uncertainty.png");
    heatmap(&png, &scores, &aurocs, (&cs, &ca), (gs, ga), &d)?;
    Ok(ToyReport {
        auroc: aurocs,
        definition: format!(
            "near: grid cells whose action is within {} of a behaviour mode (±1, the policies' std is 0.1); far: at least {} from both modes; AUROC of telling far (positive) from near cells by the uncertainty; the band between is left out; every state in [−100, 100] is visited by the data",
            opt.near, opt.far
        ),
        near_cells: positive.iter().filter(|p| !**p).count(),
        far_cells: positive.iter().filter(|p| **p).count(),
        samples: d.states.len(),
        seed: opt.seed,
        files: vec![png, csv],
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

/// Four panels; colour = the cell's rank within its panel (each estimator has its own scale),
/// dataset points (a subsample) in white on top.
fn heatmap(
    file: &Path,
    scores: &[(String, Vec<f64>)],
    aurocs: &std::collections::BTreeMap<String, f64>,
    (cs, ca): (&[f32], &[f32]),
    (gs, ga): (usize, usize),
    d: &ToyData,
) -> Result<()> {
    let text = crate::report::font_available();
    let root = BitMapBackend::new(file, (1200, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(out_err(file))?;
    let panels = root.split_evenly((2, 2));
    let (ds, da) = (2.0 * STATE_MAX as f64 / (gs - 1) as f64, 2.0 * ACTION_MAX as f64 / (ga - 1) as f64);
    for ((name, s), area) in scores.iter().zip(panels.iter()) {
        let mut order: Vec<usize> = (0..s.len()).collect();
        order.sort_by(|&a, &b| s[a].total_cmp(&s[b]));
        let mut rank = vec![0.0; s.len()];
        for (r, &i) in order.iter().enumerate() {
            rank[i] = r as f64 / (s.len() - 1) as f64;
        }
        let mut b = ChartBuilder::on(area);
        b.margin(10);
        if text {
            let title = format!("{name}  (AUROC far vs near {:.3})", aurocs.get(name).copied().unwrap_or(f64::NAN));
            b.caption(title, ("sans-serif", 20)).x_label_area_size(35).y_label_area_size(45);
        }
        let mut chart = b
            .build_cartesian_2d(
                -(STATE_MAX as f64) - ds / 2.0..STATE_MAX as f64 + ds / 2.0,
                -(ACTION_MAX as f64) - da / 2.0..ACTION_MAX as f64 + da / 2.0,
            )
            .map_err(out_err(file))?;
        let mut mesh = chart.configure_mesh();
        mesh.disable_mesh();
        if text {
            mesh.x_desc("state").y_desc("action");
        } else {
            mesh.disable_x_axis().disable_y_axis();
        }
        mesh.draw().map_err(out_err(file))?;
        chart
            .draw_series((0..s.len()).map(|i| {
                let (x, y) = (cs[i] as f64, ca[i] as f64);
                Rectangle::new([(x - ds / 2.0, y - da / 2.0), (x + ds / 2.0, y + da / 2.0)], colour(rank[i]).filled())
            }))
            .map_err(out_err(file))?;
        let step = (d.states.len() / 1500).max(1);
        chart
            .draw_series(
                (0..d.states.len())
                    .step_by(step)
                    .map(|i| Circle::new((d.states[i] as f64, d.actions[i] as f64), 1, WHITE.mix(0.7).filled())),
            )
            .map_err(out_err(file))?;
    }
    root.present().map_err(out_err(file))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toy_dataset_follows_the_recipe() {
        let d = dataset(2_000, 3);
        assert_eq!(d.states.len(), 2_000);
        // Actions cluster at ±1 with std 0.1; moves are the actions (clipped at the walls).
        let near = d.actions.iter().filter(|a| mode_distance(**a) < 0.4).count();
        assert!(near as f64 > 0.999 * 2_000.0, "{near}");
        let right = d.actions.iter().filter(|a| **a > 0.0).count() as f64 / 2_000.0;
        assert!((right - 0.5).abs() < 0.05, "{right}");
        for i in 0..2_000 {
            let want = (d.states[i] + d.actions[i]).clamp(-STATE_MAX, STATE_MAX);
            assert_eq!(d.next_states[i], want);
            assert_eq!(d.rewards[i], if d.actions[i] > 0.0 { 1.0 } else { -1.0 });
            if i % EPISODE != EPISODE - 1 {
                assert_eq!(d.states[i + 1], d.next_states[i], "row {i}");
                assert_eq!(d.actions[i + 1], d.next_actions[i]);
            }
        }
    }
}
