//! The truncation decision, made once from a run's config: how many of the pooled N_C·N_A
//! target atoms each sample drops (Algorithm 1, line 7), and from what.
use tch::{Device, Tensor};

use super::losses::{drop_counts, linear_drop_counts};
use crate::config::{Algo, Config, DropRule};
use crate::uncertainty::DistanceUncertainty;

/// What a run drops: nothing (n-darl, td3bc, bc), a fixed C (tqc) or an adaptive f(U) (darl).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Truncation {
    /// No atom dropped.
    None,
    /// The same C atoms for every sample (TQC).
    Fixed(i64),
    /// f(U) atoms between `c_min` and `c_max`, by `rule` at scale `eta`.
    Adaptive { rule: DropRule, eta: f64, c_min: i64, c_max: i64 },
}

impl Truncation {
    pub fn from_config(cfg: &Config) -> Self {
        let t = &cfg.truncation;
        match cfg.algo {
            Algo::Darl => Truncation::Adaptive { rule: t.rule, eta: t.eta, c_min: t.c_min, c_max: t.c_max },
            Algo::Tqc => Truncation::Fixed(t.c_min),
            Algo::NDarl | Algo::Td3bc | Algo::Bc => Truncation::None,
        }
    }

    /// Whether the drop count follows the uncertainty (then the run needs a fitted estimator).
    pub fn is_adaptive(&self) -> bool {
        matches!(self, Truncation::Adaptive { .. })
    }

    /// The fewest and the most atoms a sample drops.
    pub fn range(&self) -> (i64, i64) {
        match *self {
            Truncation::None => (0, 0),
            Truncation::Fixed(c) => (c, c),
            Truncation::Adaptive { c_min, c_max, .. } => (c_min, c_max),
        }
    }

    /// The drop count of each of `b` targets, `[b]` Int64 on `device`, and for an adaptive rule
    /// the uncertainty it saw, for the logs: (Eq. 3's raw U = l_H log R_k, the rule's input: U_c
    /// for `log-distance`, the raw distance d for `linear-distance`), `[b]` each. `r` are the
    /// targets' k-th-neighbour feature distances (None without an estimator); `total` = N_C·N_A.
    pub fn drops(
        &self,
        u: Option<&DistanceUncertainty>,
        r: Option<&[f32]>,
        b: i64,
        total: i64,
        device: Device,
    ) -> (Tensor, Option<(Tensor, Tensor)>) {
        let (c_min, _) = self.range();
        let fixed = || Tensor::full([b], c_min, (tch::Kind::Int64, device));
        match (*self, u, r) {
            (Truncation::Adaptive { rule, eta, c_min, c_max }, Some(u), Some(r)) => {
                let raw = u.raw_from_distances(r, device);
                let (drop, seen) = match rule {
                    DropRule::LogDistance => {
                        let cal = u.calibrate(&raw);
                        (drop_counts(&cal, eta, c_min, c_max), cal)
                    }
                    DropRule::LinearDistance => {
                        let d = Tensor::from_slice(r).to_device(device);
                        (linear_drop_counts(&d, eta, c_min, c_max, total), d)
                    }
                };
                (drop, Some((raw, seen)))
            }
            _ => (fixed(), None),
        }
    }
}
