//! Drop diagnostics of darl runs (`darl plot RUNS_DIR --drops`): the per-batch drop quantiles
//! and the shares of targets at C_min / C_max from each run's `metrics.csv`, drawn per task and
//! label over training, and summarised per run over the second half of training.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::{input_err, plot_err, ReportError};

use crate::runs::EvalSummary;
use crate::scores::mean_std;

/// The metrics columns read here, in this order.
const COLUMNS: [&str; 6] = ["drop_p05", "drop_p50", "drop_p95", "drop_at_min", "drop_at_max", "drop_mean"];

/// One logged row's drop columns: (step, [drop_p05, drop_p50, drop_p95, drop_at_min, drop_at_max, drop_mean]).
pub type DropSample = (u64, [f64; 6]);

/// One run's logged drop columns, row by row.
pub fn read_drops(metrics: &Path) -> Result<Vec<DropSample>, ReportError> {
    let text = std::fs::read_to_string(metrics).map_err(|e| input_err(metrics, format!("cannot read: {e}")))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let idx: Vec<usize> = COLUMNS
        .iter()
        .map(|c| {
            col(c).ok_or_else(|| input_err(metrics, format!("no column {c} (a run from before the drop diagnostics)")))
        })
        .collect::<Result<_, _>>()?;
    let mut out = Vec::new();
    let rows: Vec<&str> = lines.collect();
    for (i, line) in rows.iter().enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != header.len() {
            let at = format!("line {} has {} fields, the header {}", i + 2, f.len(), header.len());
            // A torn last line (a run killed mid-write; resume cuts it too) is left out, saying so.
            if i + 1 == rows.len() {
                eprintln!("darl: warning: {}: {at}: a cut-off last row, left out", metrics.display());
                continue;
            }
            return Err(input_err(metrics, format!("{at}: not a complete metrics row")));
        }
        let Some(step) = f.first().and_then(|s| s.parse::<u64>().ok()) else { continue };
        let v: Vec<f64> = idx.iter().map(|&i| f.get(i).and_then(|s| s.parse().ok()).unwrap_or(f64::NAN)).collect();
        if v.iter().all(|x| x.is_finite()) {
            out.push((step, [v[0], v[1], v[2], v[3], v[4], v[5]]));
        }
    }
    Ok(out)
}

/// Per run: means over the rows logged in the second half of its training.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DropSummary {
    pub label: String,
    pub task: String,
    pub seed: u64,
    pub steps: u64,
    pub rows: usize,
    pub drop_at_min: f64,
    pub drop_at_max: f64,
    pub drop_p50: f64,
    pub drop_p95: f64,
    pub drop_mean: f64,
}

fn metrics_of(eval_json: &Path) -> PathBuf {
    eval_json.with_file_name("metrics.csv")
}

/// [`read_drops`] of a run's metrics, None for a run whose metrics.csv has no drop columns
/// (runs from before the diagnostics): those are skipped, every other failure (unreadable
/// file, a malformed row) is the error, naming the file.
fn drops_of(eval_json: &Path) -> Result<Option<Vec<DropSample>>, ReportError> {
    let metrics = metrics_of(eval_json);
    let header = std::fs::read_to_string(&metrics)
        .map_err(|e| input_err(&metrics, format!("cannot read: {e}")))?
        .lines()
        .next()
        .unwrap_or_default()
        .to_string();
    if !COLUMNS.iter().all(|c| header.split(',').any(|h| h == *c)) {
        return Ok(None);
    }
    read_drops(&metrics).map(Some)
}

/// The second-half summary of every run that has drop columns (others are skipped).
pub fn summarise(runs: &[(PathBuf, EvalSummary)]) -> Result<Vec<DropSummary>, ReportError> {
    let mut out = Vec::new();
    for (p, s) in runs {
        let Some(rows) = drops_of(p)? else { continue };
        let half: Vec<&[f64; 6]> = rows.iter().filter(|(st, _)| *st * 2 > s.steps).map(|(_, v)| v).collect();
        if half.is_empty() {
            continue;
        }
        let m = |i: usize| half.iter().map(|v| v[i]).sum::<f64>() / half.len() as f64;
        out.push(DropSummary {
            label: s.algo.clone(),
            task: s.task.clone(),
            seed: s.seed,
            steps: s.steps,
            rows: half.len(),
            drop_p50: m(1),
            drop_p95: m(2),
            drop_at_min: m(3),
            drop_at_max: m(4),
            drop_mean: m(5),
        });
    }
    out.sort_by(|a, b| (&a.task, &a.label, a.seed).cmp(&(&b.task, &b.label, b.seed)));
    Ok(out)
}

pub fn summary_csv(rows: &[DropSummary]) -> String {
    let mut s = String::from("label,task,seed,steps,rows,drop_at_min,drop_at_max,drop_p50,drop_p95,drop_mean\n");
    for r in rows {
        s.push_str(&format!(
            "{},{},{},{},{},{:.4},{:.4},{:.2},{:.2},{:.3}\n",
            r.label, r.task, r.seed, r.steps, r.rows, r.drop_at_min, r.drop_at_max, r.drop_p50, r.drop_p95, r.drop_mean
        ));
    }
    s
}

/// One PNG per task (`drops-<task>.png`): top, the drop count's 5th/50th/95th percentile over
/// training (mean over seeds) per label; bottom, the shares of targets at C_min (solid) and
/// at C_max (dashed). Also writes `drops.csv` (the second-half summary). Returns the files.
pub fn plot_drops(runs: &[(PathBuf, EvalSummary)], out_dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    crate::fsx::create_dir_all(out_dir)?;
    let text = super::font_available();
    // task → label → step → values over seeds
    type ByStep = BTreeMap<u64, Vec<[f64; 6]>>;
    let mut by_task: BTreeMap<String, BTreeMap<String, ByStep>> = BTreeMap::new();
    for (p, s) in runs {
        let Some(rows) = drops_of(p)? else { continue };
        if rows.is_empty() {
            continue; // td3bc / bc: the columns exist but are empty
        }
        let per = by_task.entry(s.task.clone()).or_default().entry(s.algo.clone()).or_default();
        for (st, v) in rows {
            per.entry(st).or_default().push(v);
        }
    }
    if by_task.is_empty() {
        return Err(ReportError::Empty("no run below has drop columns in its metrics.csv (darl runs log them)".into()));
    }
    let palette = super::PALETTE;
    let mut files = Vec::new();
    for (task, labels) in &by_task {
        let mean_at = |per: &BTreeMap<u64, Vec<[f64; 6]>>, i: usize| -> Vec<(f64, f64)> {
            per.iter().map(|(st, vs)| (*st as f64, mean_std(&vs.iter().map(|v| v[i]).collect::<Vec<_>>()).0)).collect()
        };
        let x1 = labels.values().flat_map(|p| p.keys()).max().copied().unwrap_or(1).max(1) as f64;
        let y1 = labels.values().flat_map(|p| p.values().flatten().map(|v| v[2])).fold(1.0f64, f64::max) * 1.08;
        let file = out_dir.join(format!("drops-{}.png", task.replace('/', "_")));
        {
            let root = BitMapBackend::new(&file, (900, 700)).into_drawing_area();
            root.fill(&WHITE).map_err(plot_err(&file))?;
            let (top, bottom) = root.split_vertically(400);
            let mut b = ChartBuilder::on(&top);
            b.margin(12);
            if text {
                b.caption(format!("{task}: atoms dropped per target"), ("sans-serif", 20))
                    .x_label_area_size(30)
                    .y_label_area_size(50);
            }
            let mut c = b.build_cartesian_2d(0.0..x1, 0.0..y1).map_err(plot_err(&file))?;
            let mut mesh = c.configure_mesh();
            if text {
                mesh.y_desc("f(U): p05 / p50 / p95");
            } else {
                mesh.disable_x_axis().disable_y_axis();
            }
            mesh.draw().map_err(plot_err(&file))?;
            for (k, (label, per)) in labels.iter().enumerate() {
                let col = palette[k % palette.len()];
                let (p05, p50, p95) = (mean_at(per, 0), mean_at(per, 1), mean_at(per, 2));
                let mut band: Vec<(f64, f64)> = p95.clone();
                band.extend(p05.iter().rev().cloned());
                c.draw_series(std::iter::once(Polygon::new(band, col.mix(0.15)))).map_err(plot_err(&file))?;
                let l = c.draw_series(LineSeries::new(p50, col.stroke_width(2))).map_err(plot_err(&file))?;
                if text {
                    l.label(label.clone())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
                }
            }
            if text {
                super::draw_legend(&mut c, SeriesLabelPosition::MiddleRight).map_err(plot_err(&file))?;
            }
            let mut b = ChartBuilder::on(&bottom);
            b.margin(12);
            if text {
                b.x_label_area_size(35).y_label_area_size(50);
            }
            let mut c = b.build_cartesian_2d(0.0..x1, 0.0..1.02).map_err(plot_err(&file))?;
            let mut mesh = c.configure_mesh();
            if text {
                mesh.x_desc("gradient steps").y_desc("share at C_min (solid) / C_max (dashed)");
            } else {
                mesh.disable_x_axis().disable_y_axis();
            }
            mesh.draw().map_err(plot_err(&file))?;
            for (k, (_, per)) in labels.iter().enumerate() {
                let col = palette[k % palette.len()];
                c.draw_series(LineSeries::new(mean_at(per, 3), col.stroke_width(2))).map_err(plot_err(&file))?;
                c.draw_series(DashedLineSeries::new(mean_at(per, 4), 6, 4, col.stroke_width(2)))
                    .map_err(plot_err(&file))?;
            }
            root.present().map_err(plot_err(&file))?;
        }
        files.push(file);
    }
    let csv = out_dir.join("drops.csv");
    crate::fsx::write(&csv, summary_csv(&summarise(runs)?))?;
    files.push(csv);
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn second_half_summary_reads_the_named_columns() {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("r");
        std::fs::create_dir_all(&run).unwrap();
        // Columns in another order than COLUMNS, plus one the reader ignores.
        let mut csv = String::from("step,drop_at_max,x,drop_p95,drop_p05,drop_p50,drop_at_min,drop_mean\n");
        for st in [100u64, 200, 300, 400] {
            let f = st as f64;
            csv.push_str(&format!(
                "{st},{},{},{},1,{},{},{}\n",
                f / 1000.0,
                7,
                f / 10.0,
                f / 20.0,
                1.0 - f / 1000.0,
                f / 15.0
            ));
        }
        std::fs::write(run.join("metrics.csv"), csv).unwrap();
        let s = EvalSummary {
            task: "t".into(),
            algo: "darl-eta10".into(),
            seed: 3,
            steps: 400,
            dataset: "d".into(),
            final_score: None,
            last10_score: None,
            best_score: None,
            final_return: 0.0,
            last10_return: 0.0,
            best_return: 0.0,
            evals: vec![],
            wall_s: 0.0,
            steps_per_s: 0.0,
            wall_from_step: 0,
            provenance: None,
        };
        let rows = summarise(&[(run.join("eval.json"), s.clone())]).unwrap();
        assert_eq!(rows.len(), 1);
        let r = &rows[0];
        // Second half: steps 300 and 400 (step·2 > 400).
        assert_eq!((r.rows, r.seed, r.label.as_str()), (2, 3, "darl-eta10"));
        assert!((r.drop_p95 - 35.0).abs() < 1e-9, "{}", r.drop_p95);
        assert!((r.drop_at_min - 0.65).abs() < 1e-9, "{}", r.drop_at_min);
        assert!((r.drop_at_max - 0.35).abs() < 1e-9);
        assert!(summary_csv(&rows).starts_with("label,task,seed,steps,rows,drop_at_min"));
        // A metrics.csv without the columns is an error naming the column.
        std::fs::write(run.join("metrics.csv"), "step,drop_mean\n1,2\n").unwrap();
        let e = read_drops(&run.join("metrics.csv")).unwrap_err().to_string();
        assert!(e.contains("drop_p05"), "{e}");
        // ... which `summarise` skips (an older run), while a malformed row in the middle is an
        // error naming the file and the line, not a skipped run.
        assert!(summarise(&[(run.join("eval.json"), s.clone())]).unwrap().is_empty());
        let header = "step,drop_p05,drop_p50,drop_p95,drop_at_min,drop_at_max,drop_mean";
        std::fs::write(
            run.join("metrics.csv"),
            format!("{header}\n100,1,2,3,0.5,0.5,2\n200,1,2\n300,1,2,3,0.5,0.5,2\n"),
        )
        .unwrap();
        let e = summarise(&[(run.join("eval.json"), s.clone())]).unwrap_err().to_string();
        assert!(e.contains("metrics.csv") && e.contains("line 3"), "{e}");
    }
}
