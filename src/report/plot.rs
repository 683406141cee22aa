//! The plots of many runs: learning curves per task and Fig. 3's ablation bars (plotters),
//! with the palette and font set-up the drop plots share.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::{algo_order, plot_err, ReportError, Result, Table};
use crate::runs::EvalSummary;
use crate::scores::mean_std;

/// Line colours of every plot, in series order (matplotlib's first six).
pub(crate) const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Registers a system sans-serif font for plot text; without one, plots are drawn without text.
pub(crate) fn font_available() -> bool {
    static OK: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *OK.get_or_init(|| {
        let candidates = [
            "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/TTF/DejaVuSans.ttf",
            "/usr/share/fonts/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
            "/System/Library/Fonts/Supplemental/Arial.ttf",
        ];
        for c in candidates {
            if let Ok(bytes) = std::fs::read(c) {
                let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, leaked).is_ok() {
                    return true;
                }
            }
        }
        eprintln!(
            "darl: no TrueType font found (e.g. apt-get install fonts-dejavu-core); plots are drawn without text"
        );
        false
    })
}

/// The legend box of every plot (white, black border) at `pos`; plotters' own default is
/// `MiddleRight`.
pub(crate) fn draw_legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    pos: SeriesLabelPosition,
) -> std::result::Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).position(pos).draw()
}

/// One PNG per task: the mean evaluation score over seeds against gradient steps, with a ±std
/// band, one line per algorithm. Returns the files written.
/// A step count as an axis label: whole numbers with k / M (20000 → "20k", 2500 → "2.5k",
/// 1000000 → "1M", 500 → "500"), never a float's "20000.0".
pub fn step_label(x: f64) -> String {
    let trim = |v: f64, unit: &str| {
        let t = format!("{v:.1}");
        format!("{}{unit}", t.strip_suffix(".0").unwrap_or(&t))
    };
    let a = x.abs();
    if a >= 1e6 {
        trim(x / 1e6, "M")
    } else if a >= 1e3 {
        trim(x / 1e3, "k")
    } else {
        format!("{}", x.round() as i64)
    }
}

pub fn plot_curves(runs: &[(PathBuf, EvalSummary)], out_dir: &Path) -> Result<Vec<PathBuf>> {
    crate::fsx::create_dir_all(out_dir)?;
    let text = font_available();
    let mut by_task: BTreeMap<String, BTreeMap<String, Vec<&EvalSummary>>> = BTreeMap::new();
    for (_, s) in runs {
        by_task.entry(s.task.clone()).or_default().entry(s.algo.clone()).or_default().push(s);
    }
    let palette = PALETTE;
    let mut files = Vec::new();
    for (task, algos) in &by_task {
        // (algo, [(step, mean, std)])
        type Curve = Vec<(f64, f64, f64)>;
        let mut series: Vec<(String, Curve)> = Vec::new();
        let mut normalized = true;
        for (algo, v) in algos {
            let mut steps: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
            for s in v {
                for e in &s.evals {
                    normalized &= e.score_mean.is_some();
                    steps.entry(e.step).or_default().push(e.score_mean.unwrap_or(e.return_mean));
                }
            }
            let pts = steps.into_iter().map(|(k, xs)| {
                let (m, sd) = mean_std(&xs);
                (k as f64, m, sd)
            });
            series.push((algo.clone(), pts.collect()));
        }
        series.sort_by_key(|(a, _)| algo_order(a));
        let (mut x1, mut y0, mut y1) = (1.0f64, f64::INFINITY, f64::NEG_INFINITY);
        for (_, pts) in &series {
            for (x, m, s) in pts {
                x1 = x1.max(*x);
                y0 = y0.min(m - s);
                y1 = y1.max(m + s);
            }
        }
        if !y0.is_finite() {
            continue;
        }
        let pad = ((y1 - y0) * 0.08).max(1.0);
        let file = out_dir.join(format!("{}.png", task.replace('/', "_")));
        {
            let root = BitMapBackend::new(&file, (800, 500)).into_drawing_area();
            root.fill(&WHITE).map_err(plot_err(&file))?;
            let mut b = ChartBuilder::on(&root);
            // Room on the right for the last step label, which is centred on the axis' end.
            b.margin(15).margin_right(35);
            if text {
                b.caption(task, ("sans-serif", 24)).x_label_area_size(40).y_label_area_size(55);
            }
            let mut chart = b.build_cartesian_2d(0.0..x1, (y0 - pad)..(y1 + pad)).map_err(plot_err(&file))?;
            let mut mesh = chart.configure_mesh();
            let steps = |x: &f64| step_label(*x);
            if text {
                mesh.x_desc("gradient steps").x_label_formatter(&steps).y_desc(if normalized {
                    "normalised score"
                } else {
                    "return"
                });
            } else {
                mesh.disable_x_axis().disable_y_axis();
            }
            mesh.draw().map_err(plot_err(&file))?;
            for (i, (algo, pts)) in series.iter().enumerate() {
                let c = palette[i % palette.len()];
                let mut band: Vec<(f64, f64)> = pts.iter().map(|(x, m, s)| (*x, m + s)).collect();
                band.extend(pts.iter().rev().map(|(x, m, s)| (*x, m - s)));
                chart.draw_series(std::iter::once(Polygon::new(band, c.mix(0.18)))).map_err(plot_err(&file))?;
                let line = chart
                    .draw_series(LineSeries::new(pts.iter().map(|(x, m, _)| (*x, *m)), c.stroke_width(2)))
                    .map_err(plot_err(&file))?;
                if text {
                    let n = algos.get(algo).map_or(0, |v| v.len());
                    line.label(format!("{algo} (n={n})"))
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
                }
            }
            if text {
                draw_legend(&mut chart, SeriesLabelPosition::UpperLeft).map_err(plot_err(&file))?;
            }
            root.present().map_err(plot_err(&file))?;
        }
        files.push(file);
    }
    Ok(files)
}

/// Fig. 3: per task, each variant's percentage difference to `base` in last-10 mean score,
/// 100·(v − base)/|base|, as grouped bars. Returns the PNG and the numbers (task, algo, %).
pub fn plot_ablation(table: &Table, base: &str, file: &Path) -> Result<Vec<(String, String, f64)>> {
    let others: Vec<&String> = table.algos.iter().filter(|a| a.as_str() != base).collect();
    let mut rows = Vec::new();
    for (task, cells) in &table.rows {
        let Some(b) = cells.get(base) else { continue };
        for a in &others {
            if let Some(c) = cells.get(a.as_str()) {
                rows.push((
                    task.clone(),
                    a.to_string(),
                    100.0 * (c.last_mean - b.last_mean) / b.last_mean.abs().max(1e-9),
                ));
            }
        }
    }
    if rows.is_empty() {
        return Err(ReportError::Empty(format!("no task has both {base} and another variant")));
    }
    let tasks: Vec<String> = table.rows.keys().filter(|t| rows.iter().any(|r| &r.0 == *t)).cloned().collect();
    let (lo, hi) = rows.iter().fold((0.0f64, 0.0f64), |(l, h), r| (l.min(r.2), h.max(r.2)));
    let pad = ((hi - lo) * 0.1).max(1.0);
    let text = font_available();
    let root = BitMapBackend::new(file, ((200 + 90 * tasks.len() as u32).max(640), 500)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err(file))?;
    let mut b = ChartBuilder::on(&root);
    b.margin(15);
    if text {
        b.caption(format!("difference to {base} (%), last-10 mean score"), ("sans-serif", 20))
            .x_label_area_size(110)
            .y_label_area_size(55);
    }
    let n = tasks.len() as f64;
    let mut chart = b.build_cartesian_2d(0.0..n, (lo - pad)..(hi + pad)).map_err(plot_err(file))?;
    let labels = tasks.clone();
    let fmt = |x: &f64| labels.get(x.floor() as usize).cloned().unwrap_or_default();
    let mut mesh = chart.configure_mesh();
    mesh.disable_x_mesh().x_labels(tasks.len()).x_label_formatter(&fmt);
    if !text {
        mesh.disable_x_axis().disable_y_axis();
    }
    mesh.draw().map_err(plot_err(file))?;
    let palette = [RGBColor(255, 127, 14), RGBColor(214, 39, 40), RGBColor(44, 160, 44), RGBColor(148, 103, 189)];
    let w = 0.8 / others.len().max(1) as f64;
    for (k, a) in others.iter().enumerate() {
        let c = palette[k % palette.len()];
        let bars = rows.iter().filter(|r| &r.1 == *a).filter_map(|(t, _, v)| {
            let i = tasks.iter().position(|x| x == t)? as f64;
            let x0 = i + 0.1 + k as f64 * w;
            Some(Rectangle::new([(x0, 0.0), (x0 + w * 0.9, *v)], c.filled()))
        });
        let s = chart.draw_series(bars).map_err(plot_err(file))?;
        if text {
            s.label(a.as_str()).legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], c.filled()));
        }
    }
    if text {
        draw_legend(&mut chart, SeriesLabelPosition::MiddleRight).map_err(plot_err(file))?;
    }
    root.present().map_err(plot_err(file))?;
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::step_label;

    #[test]
    fn step_labels_are_whole_with_units() {
        let got: Vec<String> =
            [0.0, 500.0, 2500.0, 20000.0, 100000.0, 1e6, 1.5e6].iter().map(|&x| step_label(x)).collect();
        assert_eq!(got, ["0", "500", "2.5k", "20k", "100k", "1M", "1.5M"]);
    }
}
