//! Fig. 2 / Table A7: out-of-distribution copies of a dataset's pairs, â = a + b·N(0,1) for
//! b ∈ {0.01, 0.1, 0.3, 1}; each estimator's median uncertainty per b, raw and rescaled so that
//! b = 0.01 → 1; a PNG and a CSV.
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::{out_err, ExperimentError, Result};
use plotters::prelude::*;
use serde::Serialize;
use tch::{Device, Kind, Tensor};

use super::{fit_all, to_vec};
use crate::config::UncertaintyConfig;
use crate::data::{Dataset, Matrix};
use crate::uncertainty::baselines::{BaselinesConfig, FitData};

pub const SCALES: [f64; 4] = [0.01, 0.1, 0.3, 1.0];

#[derive(Debug, Clone)]
pub struct NoiseOptions {
    /// Dataset pairs perturbed and scored (a random subset).
    pub samples: usize,
    pub seed: u64,
    pub uncertainty: UncertaintyConfig,
    pub baselines: BaselinesConfig,
}

#[derive(Debug, Serialize)]
pub struct NoiseRow {
    pub estimator: String,
    pub b: f64,
    pub median: f64,
    pub rescaled: f64,
}

#[derive(Debug, Serialize)]
pub struct NoiseReport {
    pub dataset: String,
    /// sha256 of the dataset's arrays (`Dataset::content_sha256`), as runs and
    /// `results/datasets.json` record it: which set the figure was made on.
    pub dataset_content_sha256: String,
    pub pairs_fitted: usize,
    pub pairs_scored: usize,
    pub rows: Vec<NoiseRow>,
    pub files: Vec<PathBuf>,
    pub wall_s: f64,
}

impl std::fmt::Display for NoiseReport {
    /// The estimator × noise table (median U and its rescaled value), then the files written.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "{:<12} {:>8} {:>14} {:>10}", "estimator", "b", "median U", "rescaled")?;
        for row in &self.rows {
            writeln!(f, "{:<12} {:>8} {:>14.5} {:>10.3}", row.estimator, row.b, row.median, row.rescaled)?;
        }
        self.files.iter().try_for_each(|p| writeln!(f, "{}", p.display()))
    }
}

fn rows_tensor(m: &Matrix, rows: &[usize]) -> Tensor {
    let mut v = Vec::with_capacity(rows.len() * m.dim);
    for &r in rows {
        v.extend_from_slice(m.row(r));
    }
    Tensor::from_slice(&v).view([rows.len() as i64, m.dim as i64])
}

/// Rows with a successor in the same episode (D4RL's rule: not a time-out, not the last row),
/// as FitData with states normalised by the dataset mean/std.
pub fn fit_data(ds: &Dataset) -> Result<FitData> {
    let n = ds.observations.rows;
    let rows: Vec<usize> = (0..n.saturating_sub(1)).filter(|&i| !ds.timeouts[i]).collect();
    if rows.len() < 10 {
        return Err(ExperimentError::Input(format!("{}: only {} usable transitions", ds.path.display(), rows.len())));
    }
    let next: Vec<usize> = rows.iter().map(|i| i + 1).collect();
    let s = rows_tensor(&ds.observations, &rows);
    let mean = s.mean_dim([0i64].as_slice(), true, Kind::Float);
    let std = s.std_dim([0i64].as_slice(), false, true) + 1e-3;
    let norm = |t: Tensor| (t - &mean) / &std;
    let not_done: Vec<f32> = rows.iter().map(|&i| if ds.terminals[i] { 0.0 } else { 1.0 }).collect();
    Ok(FitData {
        states: norm(s.shallow_clone()),
        actions: rows_tensor(&ds.actions, &rows),
        rewards: Tensor::from_slice(&rows.iter().map(|&i| ds.rewards[i]).collect::<Vec<_>>()),
        next_states: norm(rows_tensor(&ds.observations, &next)),
        next_actions: rows_tensor(&ds.actions, &next),
        not_done: Tensor::from_slice(&not_done),
    })
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

pub fn run(ds: &Dataset, opt: &NoiseOptions, out: &Path) -> Result<NoiseReport> {
    let t0 = Instant::now();
    crate::fsx::create_dir_all(out)?;
    let d = fit_data(ds)?;
    let estimators = fit_all(&d, &opt.uncertainty, &opt.baselines, opt.seed)?;
    tch::manual_seed(opt.seed as i64 + 1);
    let m = (opt.samples as i64).min(d.len());
    let idx = Tensor::randperm(d.len(), (Kind::Int64, Device::Cpu)).narrow(0, 0, m);
    let (s, a) = (d.states.index_select(0, &idx), d.actions.index_select(0, &idx));
    let noise = Tensor::randn(a.size(), (Kind::Float, Device::Cpu)); // the same draw for every b
    let mut rows = Vec::new();
    for e in &estimators {
        let mut base = f64::NAN;
        for &b in &SCALES {
            let ahat = &a + &noise * b;
            let u = to_vec(&e.score(&s, &ahat))?;
            let med = median(u);
            // DARL's U = l_H·log R_k is a log-distance (can be negative): its rescaled value is
            // the ratio of median R_k, exp((U_b − U_0.01) / l_H); the others are ratios.
            if b == SCALES[0] {
                base = med;
            }
            let rescaled =
                if e.name() == "darl" { ((med - base) / crate::config::FEATURE_DIM as f64).exp() } else { med / base };
            rows.push(NoiseRow { estimator: e.name().into(), b, median: med, rescaled });
        }
    }
    let stem = ds.path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "dataset".into());
    let csv = out.join(format!("noise_{stem}.csv"));
    let mut f = std::io::BufWriter::new(crate::fsx::create(&csv)?);
    writeln!(f, "estimator,b,median_uncertainty,rescaled").map_err(out_err(&csv))?;
    for r in &rows {
        writeln!(f, "{},{},{},{}", r.estimator, r.b, r.median, r.rescaled).map_err(out_err(&csv))?;
    }
    f.flush().map_err(out_err(&csv))?;
    let png = out.join(format!("noise_{stem}.png"));
    plot(&png, &stem, &rows)?;
    Ok(NoiseReport {
        dataset: ds.path.display().to_string(),
        dataset_content_sha256: ds.content_sha256(),
        pairs_fitted: d.len() as usize,
        pairs_scored: m as usize,
        rows,
        files: vec![png, csv],
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

/// Rescaled median uncertainty against b (log–log), one line per estimator.
fn plot(file: &Path, title: &str, rows: &[NoiseRow]) -> Result<()> {
    let text = crate::report::font_available();
    let (lo, hi) = rows.iter().fold((1.0f64, 1.0f64), |(l, h), r| (l.min(r.rescaled), h.max(r.rescaled)));
    let root = BitMapBackend::new(file, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(out_err(file))?;
    let mut b = ChartBuilder::on(&root);
    b.margin(15);
    if text {
        b.caption(format!("{title}: median uncertainty of a + b·N(0,1), rescaled to b = 0.01"), ("sans-serif", 18))
            .x_label_area_size(40)
            .y_label_area_size(60);
    }
    let mut chart = b
        .build_cartesian_2d((0.007f64..1.4).log_scale(), ((lo * 0.8).max(1e-3)..hi * 1.25).log_scale())
        .map_err(out_err(file))?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("noise scale b").y_desc("median uncertainty (b = 0.01 → 1)");
    } else {
        mesh.disable_x_axis().disable_y_axis();
    }
    mesh.draw().map_err(out_err(file))?;
    let palette = [RGBColor(214, 39, 40), RGBColor(31, 119, 180), RGBColor(44, 160, 44), RGBColor(148, 103, 189)];
    let names: Vec<String> = rows.iter().map(|r| r.estimator.clone()).fold(Vec::new(), |mut v, n| {
        if !v.contains(&n) {
            v.push(n);
        }
        v
    });
    for (i, name) in names.iter().enumerate() {
        let c = palette[i % palette.len()];
        let pts: Vec<(f64, f64)> =
            rows.iter().filter(|r| &r.estimator == name).map(|r| (r.b, r.rescaled.max(1e-3))).collect();
        chart.draw_series(pts.iter().map(|p| Circle::new(*p, 4, c.filled()))).map_err(out_err(file))?;
        let s = chart.draw_series(LineSeries::new(pts, c.stroke_width(2))).map_err(out_err(file))?;
        if text {
            s.label(name.as_str()).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        }
    }
    if text {
        crate::report::draw_legend(&mut chart, SeriesLabelPosition::MiddleRight).map_err(out_err(file))?;
    }
    root.present().map_err(out_err(file))?;
    Ok(())
}
