//! The paper's anomaly-detection benchmarks (Tables 1 and 2): DARL's distance-aware estimator
//! fitted on the normal rows of a random training half, test rows flagged when their
//! uncertainty is in the top q; precision / recall / F1 over random splits.
use std::path::Path;
use std::time::Instant;

use super::{ExperimentError, Result};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use tch::{Device, Kind, Tensor};

use crate::config::{Calibration, UncertaintyConfig};
use crate::uncertainty::DistanceUncertainty;

/// A labelled table: `x` row-major `[n, d]`, `y` true for anomalies.
pub struct OodTable {
    pub x: Vec<f32>,
    pub n: usize,
    pub d: usize,
    pub y: Vec<bool>,
}

/// Reads `x`/`y` (Thyroid layout) or `kdd` (label in the last column) from an `.npz`.
pub fn load(path: &Path) -> Result<OodTable> {
    let (x, n, d, y) = crate::data::read_labelled_npz(path)?;
    Ok(OodTable { x, n, d, y })
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Scale {
    /// No rescaling.
    None,
    /// (x − mean) / std of the training normal rows (std 0 → 1).
    Z,
    /// (x − median) / IQR of the training normal rows (IQR 0 → std → 1).
    Robust,
}

#[derive(Debug, Clone)]
pub struct OodOptions {
    pub splits: usize,
    pub seed: u64,
    pub scale: Scale,
    /// Flagged share of test rows (default: the anomaly share of the whole data).
    pub anomaly_share: Option<f64>,
    pub uncertainty: UncertaintyConfig,
}

#[derive(Debug, Clone, Serialize)]
pub struct SplitScore {
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct OodReport {
    pub data: String,
    pub rows: usize,
    pub features: usize,
    pub anomaly_share: f64,
    pub flagged_share: f64,
    pub splits: usize,
    pub k: usize,
    pub scale: Scale,
    pub precision_mean: f64,
    pub precision_std: f64,
    pub recall_mean: f64,
    pub recall_std: f64,
    pub f1_mean: f64,
    pub f1_std: f64,
    pub per_split: Vec<SplitScore>,
    pub wall_s: f64,
}

/// Per-column (center, scale) from the given rows.
fn column_stats(x: &[f32], d: usize, rows: &[usize], how: Scale) -> (Vec<f32>, Vec<f32>) {
    if how == Scale::None {
        return (vec![0.0; d], vec![1.0; d]);
    }
    let mut center = vec![0.0f32; d];
    let mut scale = vec![1.0f32; d];
    let mut col = vec![0.0f32; rows.len()];
    for j in 0..d {
        for (c, &r) in col.iter_mut().zip(rows) {
            *c = x[r * d + j];
        }
        let n = col.len() as f64;
        let mean = col.iter().map(|v| *v as f64).sum::<f64>() / n;
        let std = (col.iter().map(|v| (*v as f64 - mean).powi(2)).sum::<f64>() / n).sqrt();
        let (c, s) = match how {
            Scale::Z => (mean, std),
            _ => {
                col.sort_by(|a, b| a.total_cmp(b));
                let q = |p: f64| col[((col.len() - 1) as f64 * p).round() as usize] as f64;
                let iqr = q(0.75) - q(0.25);
                (q(0.5), if iqr > 1e-9 { iqr } else { std })
            }
        };
        center[j] = c as f32;
        scale[j] = if s > 1e-9 { s as f32 } else { 1.0 };
    }
    (center, scale)
}

fn gather(t: &OodTable, rows: &[usize], center: &[f32], scale: &[f32]) -> Tensor {
    let d = t.d;
    let mut v = Vec::with_capacity(rows.len() * d);
    for &r in rows {
        v.extend(t.x[r * d..(r + 1) * d].iter().zip(center.iter().zip(scale)).map(|(x, (c, s))| (x - c) / s));
    }
    Tensor::from_slice(&v).view([rows.len() as i64, d as i64])
}

/// Precision, recall, F1 of flagging the `share` highest scores (anomaly = positive).
pub fn flag_top(scores: &[f64], truth: &[bool], share: f64) -> SplitScore {
    let mut sorted = scores.to_vec();
    sorted.sort_by(|a, b| a.total_cmp(b));
    // numpy.quantile(scores, 1 − q) (linear), then "score > threshold".
    let pos = (sorted.len() - 1) as f64 * (1.0 - share);
    let (lo, frac) = (pos.floor() as usize, pos - pos.floor());
    let thr = sorted[lo] + (sorted[(lo + 1).min(sorted.len() - 1)] - sorted[lo]) * frac;
    let (mut tp, mut flagged, mut pos_n) = (0usize, 0usize, 0usize);
    for (s, &t) in scores.iter().zip(truth) {
        let f = *s > thr;
        flagged += f as usize;
        pos_n += t as usize;
        tp += (f && t) as usize;
    }
    let precision = if flagged > 0 { tp as f64 / flagged as f64 } else { 0.0 };
    let recall = if pos_n > 0 { tp as f64 / pos_n as f64 } else { 0.0 };
    let f1 = if precision + recall > 0.0 { 2.0 * precision * recall / (precision + recall) } else { 0.0 };
    SplitScore { precision, recall, f1 }
}

/// One random 50/50 split: fit on the training half's normal rows, score the test half.
fn one_split(t: &OodTable, opt: &OodOptions, split: usize, share: f64) -> Result<SplitScore> {
    let mut idx: Vec<usize> = (0..t.n).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(opt.seed.wrapping_add(split as u64));
    idx.shuffle(&mut rng);
    let (train, test) = idx.split_at(t.n / 2);
    let normal: Vec<usize> = train.iter().copied().filter(|&r| !t.y[r]).collect();
    if normal.len() <= opt.uncertainty.k {
        return Err(ExperimentError::Input(format!(
            "split {split}: only {} normal training rows for k = {}",
            normal.len(),
            opt.uncertainty.k
        )));
    }
    let (center, scale) = column_stats(&t.x, t.d, &normal, opt.scale);
    let xs = gather(t, &normal, &center, &scale);
    let none = |n: i64| Tensor::zeros([n, 0], (Kind::Float, Device::Cpu));
    // Rows have no actions, so there is no two-point reference; only the raw R_k is used here.
    let cfg = UncertaintyConfig { calibration: Calibration::Reference, ..opt.uncertainty.clone() };
    let u = DistanceUncertainty::fit(&xs, &none(xs.size()[0]), &cfg, opt.seed.wrapping_add(split as u64))?;
    let xt = gather(t, test, &center, &scale);
    let raw = u.raw(&xt, &none(xt.size()[0]));
    let scores: Vec<f64> = Vec::<f32>::try_from(raw.to_kind(Kind::Float))?.into_iter().map(f64::from).collect();
    let truth: Vec<bool> = test.iter().map(|&r| t.y[r]).collect();
    Ok(flag_top(&scores, &truth, share))
}

pub fn run(path: &Path, opt: &OodOptions) -> Result<OodReport> {
    let t0 = Instant::now();
    let t = load(path)?;
    if t.n < 4 || t.d == 0 {
        return Err(ExperimentError::Input(format!(
            "{}: needs at least 4 rows and 1 feature, got {} × {}",
            path.display(),
            t.n,
            t.d
        )));
    }
    let anomaly_share = t.y.iter().filter(|v| **v).count() as f64 / t.n as f64;
    let share = opt.anomaly_share.unwrap_or(anomaly_share);
    if !(share > 0.0 && share < 1.0) {
        return Err(ExperimentError::Input(format!(
            "the flagged share must be in (0, 1), got {share} (set --anomaly-share)"
        )));
    }
    let mut per = Vec::new();
    for s in 0..opt.splits {
        per.push(one_split(&t, opt, s, share)?);
    }
    let ms = |f: fn(&SplitScore) -> f64| crate::scores::mean_std(&per.iter().map(f).collect::<Vec<_>>());
    let (pm, ps) = ms(|s| s.precision);
    let (rm, rs) = ms(|s| s.recall);
    let (fm, fs) = ms(|s| s.f1);
    Ok(OodReport {
        data: path.display().to_string(),
        rows: t.n,
        features: t.d,
        anomaly_share,
        flagged_share: share,
        splits: opt.splits,
        k: opt.uncertainty.k,
        scale: opt.scale,
        precision_mean: pm,
        precision_std: ps,
        recall_mean: rm,
        recall_std: rs,
        f1_mean: fm,
        f1_std: fs,
        per_split: per,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

/// Published rows of one table: (method, precision, recall, F1), as printed.
type PublishedRows = Vec<(&'static str, &'static str, &'static str, &'static str)>;

/// The paper's published rows (Tables 1 and 2) for a data file, by its name.
fn published(data: &str) -> Option<(&'static str, PublishedRows)> {
    let name = Path::new(data).file_name()?.to_string_lossy().to_lowercase();
    if name.contains("kdd") {
        Some((
            "Table 1 (KDDCUP)",
            vec![
                ("OC-SVM", "0.7457", "0.8523", "0.7954"),
                ("DCN", "0.7696", "0.7829", "0.7762"),
                ("DSEBM", "0.8619", "0.6446", "0.7399"),
                ("DAGMM", "0.9297", "0.9442", "0.9369"),
                ("MemAE", "0.9627", "0.9655", "0.9641"),
                ("GOAD", "-", "-", "0.9840"),
                ("Our Method", "0.9787", "0.9965", "0.9875"),
            ],
        ))
    } else if name.contains("thyroid") {
        Some((
            "Table 2 (Thyroid)",
            vec![
                ("OC-SVM", "0.3639", "0.4239", "0.3887"),
                ("DCN", "0.3319", "0.3196", "0.3251"),
                ("DSEBM", "0.1319", "0.1319", "0.1319"),
                ("DAGMM", "0.4766", "0.4834", "0.4782"),
                ("GOAD", "-", "-", "0.745"),
                ("Our Method", "0.6132", "0.8935", "0.7273"),
            ],
        ))
    } else {
        None
    }
}

/// Markdown: the paper's rows (labelled as published) and darl's measured row.
pub fn markdown(r: &OodReport) -> String {
    let mut s = String::new();
    let title = published(&r.data).map(|(t, _)| t).unwrap_or("anomaly detection");
    s += &format!(
        "{title}: {} rows × {} features, anomaly share {:.2} %; darl flags the top {:.2} % of test scores; {} random 50/50 splits, k = {}, scaling {:?}.\n\n",
        r.rows,
        r.features,
        100.0 * r.anomaly_share,
        100.0 * r.flagged_share,
        r.splits,
        r.k,
        r.scale
    );
    s += "| method | precision | recall | F1 |\n| --- | ---: | ---: | ---: |\n";
    if let Some((_, rows)) = published(&r.data) {
        for (m, p, rc, f) in rows {
            s += &format!("| {m} (paper, published) | {p} | {rc} | {f} |\n");
        }
    }
    s += &format!(
        "| **darl (measured)** | {:.4} ± {:.4} | {:.4} ± {:.4} | **{:.4} ± {:.4}** |\n",
        r.precision_mean, r.precision_std, r.recall_mean, r.recall_std, r.f1_mean, r.f1_std
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn top_share_flags_and_scores() {
        // 10 rows, 2 anomalies with the highest scores: a perfect detector at q = 0.2.
        let scores: Vec<f64> = (0..10).map(|i| i as f64).collect();
        let truth: Vec<bool> = (0..10).map(|i| i >= 8).collect();
        let s = flag_top(&scores, &truth, 0.2);
        assert_eq!((s.precision, s.recall, s.f1), (1.0, 1.0, 1.0));
        // The anomalies scored lowest: nothing right.
        let truth: Vec<bool> = (0..10).map(|i| i < 2).collect();
        assert_eq!(flag_top(&scores, &truth, 0.2).f1, 0.0);
    }

    #[test]
    fn separated_clusters_are_found() {
        // Normal rows near the origin, anomalies far away.
        let mut x = Vec::new();
        let mut y = Vec::new();
        for i in 0..400 {
            let a = i % 10 == 0;
            let off = if a { 8.0 } else { 0.0 };
            x.extend([off + (i as f32 * 0.37).sin(), off + (i as f32 * 0.11).cos(), (i as f32 * 0.07).sin()]);
            y.push(a);
        }
        let t = OodTable { x, n: 400, d: 3, y };
        let opt = OodOptions {
            splits: 3,
            seed: 0,
            scale: Scale::Z,
            anomaly_share: None,
            uncertainty: UncertaintyConfig { k: 5, reference_samples: 100, ..Default::default() },
        };
        for s in 0..3 {
            // Every anomaly is flagged; precision is bounded by the test half's own share of
            // anomalies against the flagged 10 %.
            let r = one_split(&t, &opt, s, 0.1).unwrap();
            assert!(r.recall == 1.0 && r.precision > 0.85, "split {s}: {r:?}");
        }
    }
}
