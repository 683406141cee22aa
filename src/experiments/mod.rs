//! The paper's uncertainty experiments as commands: the 1-D toy of Fig. 1 (`toy`), the noise
//! scales of Fig. 2 / Table A7 (`noise`) and the anomaly benchmarks of Tables 1–2 (`ood`);
//! shared helpers (AUROC, a colour map, fitting all four estimators).
pub mod calibration;
pub mod noise;
pub mod ood;
pub mod toy;

use std::path::{Path, PathBuf};

use tch::Tensor;

use crate::config::UncertaintyConfig;
use crate::uncertainty::baselines::{
    ensemble::ModelEnsemble, mc_dropout::McDropout, vae::BehaviourVae, BaselinesConfig, DistanceEstimator, Estimator,
    FitData,
};
use crate::uncertainty::DistanceUncertainty;

/// Why an experiment cannot run or write its results.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error(transparent)]
    File(#[from] crate::fsx::PathError),
    #[error(transparent)]
    Data(#[from] crate::data::DataError),
    #[error(transparent)]
    Uncertainty(#[from] crate::uncertainty::UncertaintyError),
    #[error("tensor: {0}")]
    Tensor(#[from] tch::TchError),
    /// A result file that cannot be written or drawn.
    #[error("{}: {message}", path.display())]
    Output { path: PathBuf, message: String },
    /// Input the experiment cannot use (said with the fix).
    #[error("{0}")]
    Input(String),
}

pub(crate) type Result<T, E = ExperimentError> = std::result::Result<T, E>;

/// Where an experiment writes: `out`, or `./<name>` in the current directory, which may not be
/// the project's committed `results/<name>` (regenerating those takes an explicit `out`).
/// Printed when defaulted.
pub fn output_dir(out: Option<PathBuf>, name: &str) -> Result<PathBuf> {
    if let Some(o) = out {
        return Ok(o);
    }
    let cwd = std::env::current_dir()
        .map_err(|e| ExperimentError::Input(format!("cannot read the current directory: {e}")))?;
    let dir = cwd.join(name);
    let committed = PathBuf::from(env!("DARL_BUILD_ROOT")).join("results").join(name);
    let same = match (dir.canonicalize(), committed.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => dir == committed,
    };
    if same {
        return Err(ExperimentError::Input(format!(
            "{}: the default output is the project's committed figures; pass --out {} to regenerate them",
            dir.display(),
            committed.display()
        )));
    }
    eprintln!("darl {name}: writing to {}", dir.display());
    Ok(dir)
}

/// A write or plotters failure on `path`.
pub(crate) fn out_err<E: std::fmt::Display>(path: &Path) -> impl FnOnce(E) -> ExperimentError + '_ {
    move |e| ExperimentError::Output { path: path.to_path_buf(), message: e.to_string() }
}

/// DARL's estimator and the three baselines, fitted on the same data (in that order).
pub fn fit_all(
    d: &FitData,
    unc: &UncertaintyConfig,
    base: &BaselinesConfig,
    seed: u64,
) -> Result<Vec<Box<dyn Estimator>>> {
    tch::manual_seed(seed as i64);
    let device = d.states.device();
    let darl = DistanceUncertainty::fit(&d.states, &d.actions, unc, seed)?;
    Ok(vec![
        Box::new(DistanceEstimator(darl)),
        Box::new(McDropout::fit(d, base, device)?),
        Box::new(ModelEnsemble::fit(d, base, device)?),
        Box::new(BehaviourVae::fit(d, base, device)?),
    ])
}

/// Area under the ROC curve of `scores` for telling `positive` (higher expected) from the
/// rest: the Mann–Whitney statistic with tied ranks averaged.
pub fn auroc(scores: &[f64], positive: &[bool]) -> f64 {
    let mut idx: Vec<usize> = (0..scores.len()).collect();
    idx.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]));
    let mut ranks = vec![0.0; scores.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && scores[idx[j + 1]] == scores[idx[i]] {
            j += 1;
        }
        let r = (i + j) as f64 / 2.0 + 1.0;
        for &k in &idx[i..=j] {
            ranks[k] = r;
        }
        i = j + 1;
    }
    let n_pos = positive.iter().filter(|p| **p).count() as f64;
    let n_neg = positive.len() as f64 - n_pos;
    if n_pos == 0.0 || n_neg == 0.0 {
        return f64::NAN;
    }
    let sum_pos: f64 = ranks.iter().zip(positive).filter(|(_, p)| **p).map(|(r, _)| r).sum();
    (sum_pos - n_pos * (n_pos + 1.0) / 2.0) / (n_pos * n_neg)
}

/// A viridis-like colour for t ∈ [0, 1].
pub fn colour(t: f64) -> plotters::style::RGBColor {
    const STOPS: [(f64, [f64; 3]); 5] = [
        (0.0, [68.0, 1.0, 84.0]),
        (0.25, [59.0, 82.0, 139.0]),
        (0.5, [33.0, 145.0, 140.0]),
        (0.75, [94.0, 201.0, 98.0]),
        (1.0, [253.0, 231.0, 37.0]),
    ];
    let t = t.clamp(0.0, 1.0);
    let k = STOPS.iter().position(|(p, _)| *p >= t).unwrap_or(4).max(1);
    let ((p0, c0), (p1, c1)) = (STOPS[k - 1], STOPS[k]);
    let w = (t - p0) / (p1 - p0);
    let c = |i: usize| (c0[i] + (c1[i] - c0[i]) * w).round() as u8;
    plotters::style::RGBColor(c(0), c(1), c(2))
}

/// A 1-D float tensor as f64 values; a tensor that does not convert (another device, a
/// non-1-D shape) is an error, never an empty list (which would feed an empty AUROC).
pub fn to_vec(t: &Tensor) -> Result<Vec<f64>, ExperimentError> {
    let v = Vec::<f32>::try_from(t.to_device(tch::Device::Cpu).to_kind(tch::Kind::Float).contiguous())?;
    Ok(v.into_iter().map(f64::from).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tensor that does not convert is an error, not an empty list for the AUROC.
    #[test]
    fn to_vec_refuses_what_does_not_convert() {
        assert_eq!(to_vec(&Tensor::from_slice(&[1.0f32, 2.5])).unwrap(), vec![1.0, 2.5]);
        assert!(to_vec(&Tensor::ones([2, 3], (tch::Kind::Float, tch::Device::Cpu))).is_err());
    }

    #[test]
    fn auroc_matches_brute_force_pair_counts() {
        // P(score_pos > score_neg) + ½ P(tie), counted over all pairs.
        let s = [0.1, 0.4, 0.35, 0.8, 0.4, 0.9];
        let p = [false, false, true, true, true, false];
        let (mut num, mut den) = (0.0, 0.0);
        for i in 0..6 {
            for j in 0..6 {
                if p[i] && !p[j] {
                    den += 1.0;
                    num += if s[i] > s[j] {
                        1.0
                    } else if s[i] == s[j] {
                        0.5
                    } else {
                        0.0
                    };
                }
            }
        }
        assert!((auroc(&s, &p) - num / den).abs() < 1e-12);
        assert_eq!(auroc(&[1.0, 2.0], &[false, true]), 1.0);
    }
}
