//! `darl calibrate`: how each calibration of U (config::Calibration) turns a trained policy's
//! departure from the data into drop counts f(U) for a range of η. This is the measurement
//! behind the default calibration (docs/DEVIATIONS.md, "Calibration of U").
//!
//! For a checkpoint's actor π and `samples` dataset transitions it measures R_k exactly at three
//! query points: the dataset pairs themselves (leave-one-out), (s', π(s')) (Algorithm 1, line 6)
//! and (s', a') with a' the smoothed target action (π(s') + clip(σ·ε, ±c)). Every candidate is
//! fitted as training fits it (same features, same seed), so the candidates differ only in R_0
//! and the gain.
use rand::seq::index::sample;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use tch::{Device, Kind, Tensor};

use crate::agents::{drop_counts, linear_drop_counts};
use crate::agents::{percentile, Actor};
use crate::config::{Algo, Calibration, Config, DropRule, TruncationConfig, UncertaintyConfig};
use crate::uncertainty::DistanceUncertainty;

/// One calibration to measure.
#[derive(Debug, Clone)]
pub struct Candidate {
    pub name: String,
    pub cfg: UncertaintyConfig,
}

/// The candidates of the truncation issue, from a run's own uncertainty settings: the median
/// reference (the old default), a 95th-percentile reference, the two-point scale with its zero
/// at the median and at the 10th percentile, and the paper's raw U shifted to 0 at the 1st
/// percentile.
pub fn candidates(base: &UncertaintyConfig) -> Vec<Candidate> {
    let with = |name: &str, calibration: Calibration, q: f64| Candidate {
        name: name.into(),
        cfg: UncertaintyConfig { calibration, reference_quantile: q, ..base.clone() },
    };
    vec![
        with("reference-p50", Calibration::Reference, 0.5),
        with("reference-p95", Calibration::Reference, 0.95),
        with("two-point", Calibration::TwoPoint, 0.5),
        with("two-point-p10", Calibration::TwoPoint, 0.1),
        with("shifted-p01", Calibration::Shifted, 0.01),
    ]
}

#[derive(Debug, Clone, Serialize)]
pub struct CalibrationRow {
    pub calibration: String,
    /// `data` (dataset pairs, leave-one-out), `policy` (s', π(s')) or `target` (s', a').
    pub query: String,
    pub eta: f64,
    pub u_p50: f64,
    pub u_p95: f64,
    pub drop_mean: f64,
    pub drop_p05: f64,
    pub drop_p50: f64,
    pub drop_p95: f64,
    /// Shares of the queries at C_min and at C_max.
    pub at_min: f64,
    pub at_max: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct CalibrationReport {
    pub samples: usize,
    pub c_min: i64,
    pub c_max: i64,
    /// Per candidate: R_0, the dataset's median leave-one-out R_k, R_ood (two-point), gain.
    pub references: Vec<(String, crate::uncertainty::CalibrationStats, f64)>,
    pub rows: Vec<CalibrationRow>,
}

/// Inputs as training sees them: normalised states, actions and next states of the dataset's
/// transitions, `[m, obs_dim]` / `[m, act_dim]` / `[m, obs_dim]`.
pub struct Pairs<'a> {
    pub obs: &'a Tensor,
    pub actions: &'a Tensor,
    pub next_obs: &'a Tensor,
}

/// The sampled transitions and the three query points of a calibration.
struct Queries {
    n: usize,
    s: Tensor,
    a: Tensor,
    s2: Tensor,
    /// π(s').
    pi: Tensor,
    /// The smoothed target action a' = clip(π(s') + clip(σ·ε, ±c), ±max_action).
    target_a: Tensor,
}

fn queries(cfg: &Config, data: &Pairs<'_>, actor: &Actor, samples: usize, seed: u64) -> Queries {
    let m = data.obs.size()[0] as usize;
    let n = samples.min(m);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xca1b);
    let idx: Vec<i64> = sample(&mut rng, m, n).iter().map(|i| i as i64).collect();
    let device = data.obs.device();
    let idx = Tensor::from_slice(&idx).to_device(device);
    let (s, a, s2) =
        (data.obs.index_select(0, &idx), data.actions.index_select(0, &idx), data.next_obs.index_select(0, &idx));
    let (pi, target_a) = tch::no_grad(|| {
        let pi = actor.forward(&s2);
        tch::manual_seed(seed as i64);
        let eps = Tensor::randn(pi.size(), (Kind::Float, device));
        let noise = (eps * cfg.actor.policy_noise).clamp(-cfg.actor.noise_clip, cfg.actor.noise_clip);
        let t = (&pi + noise).clamp(-actor.max_action, actor.max_action);
        (pi, t)
    });
    Queries { n, s, a, s2, pi, target_a }
}

/// Quantiles of the raw distance d from a query's features to the nearest dataset pair's (k = 1,
/// darl's feature net with the run's seed): what the `linear-distance` drop rule reads.
#[derive(Debug, Clone, Serialize)]
pub struct DistanceRow {
    /// `data` (dataset pairs, leave-one-out), `policy` (s', π(s')) or `target` (s', a').
    pub query: String,
    pub p05: f64,
    pub p25: f64,
    pub p50: f64,
    pub p75: f64,
    pub p95: f64,
    pub p99: f64,
}

/// The `linear-distance` rule's drop counts at one η and query point.
#[derive(Debug, Clone, Serialize)]
pub struct LinearRow {
    pub query: String,
    pub eta: f64,
    pub drop_mean: f64,
    /// Shares (0–1) of the queries at C_min, strictly between C_min and C_max, and at C_max.
    pub at_min: f64,
    pub between: f64,
    pub at_max: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct DistanceReport {
    pub samples: usize,
    /// The feature network d was measured in (`uncertainty.net`).
    pub feature_net: crate::config::FeatureNetKind,
    /// The drop range the rows use: the run's own for a linear-distance darl run, else the
    /// authors' shares of the pooled atoms (20 % and 60 %: 50 / 150 of 250, 25 / 75 of 125).
    pub c_min: i64,
    pub c_max: i64,
    pub total: i64,
    pub quantiles: Vec<DistanceRow>,
    pub rows: Vec<LinearRow>,
}

/// `darl calibrate --distances`: d's quantiles at the three query points of a trained run's
/// policy, and the linear rule's drop shares for each η (how η is chosen for that rule).
pub fn distances(
    cfg: &Config,
    data: Pairs<'_>,
    actor: &Actor,
    etas: &[f64],
    samples: usize,
    seed: u64,
) -> super::Result<DistanceReport> {
    let Queries { n, s, a, s2, pi, target_a } = queries(cfg, &data, actor, samples, seed);
    let total = cfg.critic.n_critics * cfg.critic.n_quantiles;
    let (c_min, c_max) = if cfg.algo == Algo::Darl && cfg.truncation.rule == DropRule::LinearDistance {
        (cfg.truncation.c_min, cfg.truncation.c_max)
    } else {
        ((total as f64 * 0.2).round() as i64, (total as f64 * 0.6).round() as i64)
    };
    let u = DistanceUncertainty::fit(
        data.obs,
        data.actions,
        &UncertaintyConfig { k: 1, ..cfg.uncertainty.clone() },
        cfg.seed,
    )?;
    let r_data = u.index.kth_distance_loo(&u.features(&s, &a));
    let r_pol = u.index.kth_distance(&u.features(&s2, &pi));
    let r_tgt = u.index.kth_distance(&u.features(&s2, &target_a));
    let (mut quantiles, mut rows) = (Vec::new(), Vec::new());
    for (query, r) in [("data", &r_data), ("policy", &r_pol), ("target", &r_tgt)] {
        let d = Tensor::from_slice(r);
        let q = |p: f64| percentile(&d, p);
        quantiles.push(DistanceRow {
            query: query.into(),
            p05: q(0.05),
            p25: q(0.25),
            p50: q(0.5),
            p75: q(0.75),
            p95: q(0.95),
            p99: q(0.99),
        });
        for &eta in etas {
            let drop = linear_drop_counts(&d, eta, c_min, c_max, total);
            let share = |t: Tensor| t.to_kind(Kind::Float).mean(Kind::Float).double_value(&[]);
            rows.push(LinearRow {
                query: query.into(),
                eta,
                drop_mean: drop.to_kind(Kind::Float).mean(Kind::Float).double_value(&[]),
                at_min: share(drop.eq(c_min)),
                between: share(drop.gt(c_min).logical_and(&drop.lt(c_max))),
                at_max: share(drop.eq(c_max)),
            });
        }
    }
    Ok(DistanceReport { samples: n, feature_net: cfg.uncertainty.net, c_min, c_max, total, quantiles, rows })
}

/// The distance report as text: the quantile table, then one row per query × η.
pub fn distances_text(r: &DistanceReport) -> String {
    let net = serde_yaml::to_string(&r.feature_net).unwrap_or_default();
    let mut out = format!(
        "d in the {} feature net (uncertainty.net)\n{:<7} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}\n",
        net.trim(),
        "query",
        "d_p05",
        "d_p25",
        "d_p50",
        "d_p75",
        "d_p95",
        "d_p99"
    );
    for q in &r.quantiles {
        out += &format!(
            "{:<7} {:>9.5} {:>9.5} {:>9.5} {:>9.5} {:>9.5} {:>9.5}\n",
            q.query, q.p05, q.p25, q.p50, q.p75, q.p95, q.p99
        );
    }
    out += &format!(
        "\nlinear-distance drops (C_min {}, C_max {} of {} atoms):\n{:<7} {:>9} {:>9} {:>9} {:>9} {:>9}\n",
        r.c_min, r.c_max, r.total, "query", "eta", "drop_mean", "at_min", "between", "at_max"
    );
    for x in &r.rows {
        out += &format!(
            "{:<7} {:>9} {:>9.3} {:>9.4} {:>9.4} {:>9.4}\n",
            x.query, x.eta, x.drop_mean, x.at_min, x.between, x.at_max
        );
    }
    out
}

pub fn run(
    cfg: &Config,
    data: Pairs<'_>,
    actor: &Actor,
    cands: &[Candidate],
    etas: &[f64],
    samples: usize,
    seed: u64,
) -> super::Result<CalibrationReport> {
    let Queries { n, s, a, s2, pi, target_a } = queries(cfg, &data, actor, samples, seed);
    // A tqc / n-darl run's policy is measured against darl's default drop range.
    let tr = if cfg.algo == Algo::Darl { cfg.truncation.clone() } else { TruncationConfig::default() };
    let (c_min, c_max) = (tr.c_min, tr.c_max);
    let mut rows = Vec::new();
    let mut references = Vec::new();
    for c in cands {
        let u = DistanceUncertainty::fit(data.obs, data.actions, &c.cfg, cfg.seed)?;
        references.push((c.name.clone(), u.reference, u.gain));
        let r_data = u.index.kth_distance_loo(&u.features(&s, &a));
        let r_pol = u.index.kth_distance(&u.features(&s2, &pi));
        let r_tgt = u.index.kth_distance(&u.features(&s2, &target_a));
        for (query, r) in [("data", &r_data), ("policy", &r_pol), ("target", &r_tgt)] {
            let cal = u.calibrate(&u.raw_from_distances(r, Device::Cpu));
            for &eta in etas {
                let d = drop_counts(&cal, eta, c_min, c_max);
                let df = d.to_kind(Kind::Float);
                let share = |t: Tensor| t.to_kind(Kind::Float).mean(Kind::Float).double_value(&[]);
                rows.push(CalibrationRow {
                    calibration: c.name.clone(),
                    query: query.into(),
                    eta,
                    u_p50: percentile(&cal, 0.5),
                    u_p95: percentile(&cal, 0.95),
                    drop_mean: df.mean(Kind::Float).double_value(&[]),
                    drop_p05: percentile(&df, 0.05),
                    drop_p50: percentile(&df, 0.5),
                    drop_p95: percentile(&df, 0.95),
                    at_min: share(d.eq(c_min)),
                    at_max: share(d.eq(c_max)),
                });
            }
        }
    }
    Ok(CalibrationReport { samples: n, c_min, c_max, references, rows })
}

const COLUMNS: [&str; 11] = [
    "calibration",
    "query",
    "eta",
    "u_p50",
    "u_p95",
    "drop_mean",
    "drop_p05",
    "drop_p50",
    "drop_p95",
    "at_min",
    "at_max",
];

impl CalibrationRow {
    /// The row's cells in [`COLUMNS`] order, formatted once for both outputs.
    fn cells(&self) -> [String; 11] {
        [
            self.calibration.clone(),
            self.query.clone(),
            self.eta.to_string(),
            format!("{:.4}", self.u_p50),
            format!("{:.4}", self.u_p95),
            format!("{:.3}", self.drop_mean),
            self.drop_p05.to_string(),
            self.drop_p50.to_string(),
            self.drop_p95.to_string(),
            format!("{:.4}", self.at_min),
            format!("{:.4}", self.at_max),
        ]
    }
}

/// The line that says a run of `algo` never truncated adaptively, so `what` (drop counts it
/// is shown) describe darl's rule on its policy, not anything the run did; empty for darl.
pub fn non_adaptive_note(algo: Algo, what: &str) -> String {
    if algo == Algo::Darl {
        return String::new();
    }
    format!(
        "note: a {} run has no adaptive truncation: the {what} below apply darl's rule to this run's policy, which this run never used\n",
        algo.name()
    )
}

/// The report for a person: the sample and drop range, a note where the run (`algo`) never
/// truncated adaptively, each reference's R values, then the rows ([`to_text`]). `source` is
/// the checkpoint as named, `step` its step.
pub fn report_text(r: &CalibrationReport, algo: Algo, source: &std::path::Path, step: u64) -> String {
    let mut out = format!(
        "{} at step {step}: {} transitions sampled, C_min {} C_max {}\n",
        source.display(),
        r.samples,
        r.c_min,
        r.c_max
    );
    if algo != Algo::Darl {
        out += &format!(
            "note: a {} run has no adaptive truncation; the rows score its policy's queries with darl's default drop range (C_min {}, C_max {}), which this run never used\n",
            algo.name(),
            r.c_min,
            r.c_max
        );
    }
    for (name, s, gain) in &r.references {
        out += &format!(
            "{name:<14} R_0 {:.4}  median R_k {:.4}  R_ood {:.4}  gain {gain:.3}\n",
            s.r0, s.r_median, s.r_ood
        );
    }
    out + &to_text(r)
}

/// The report as CSV (one row per calibration × query × η).
pub fn to_csv(r: &CalibrationReport) -> String {
    let mut out = format!("{}\n", COLUMNS.join(","));
    for x in &r.rows {
        out += &format!("{}\n", x.cells().join(","));
    }
    out
}

/// The same rows as an aligned text table.
pub fn to_text(r: &CalibrationReport) -> String {
    let line = |c: &[String]| {
        let mut l = format!("{:<14} {:<7}", c[0], c[1]);
        for v in &c[2..] {
            l += &format!(" {v:>9}");
        }
        l + "\n"
    };
    let mut out = line(&COLUMNS.map(String::from));
    for x in &r.rows {
        out += &line(&x.cells());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A policy far from narrow behaviour actions gets more atoms dropped than the data, and
    /// every candidate keeps the dataset pairs mostly at C_min at η = 1.
    #[test]
    fn far_policies_are_truncated_more_than_the_data() {
        tch::manual_seed(3);
        let cpu = (Kind::Float, Device::Cpu);
        let (m, od, ad) = (3000, 4, 2);
        let obs = Tensor::randn([m, od], cpu);
        let actions = Tensor::randn([m, ad], cpu) * 0.1;
        let next_obs = obs.roll([1], [0]);
        let cfg = Config::from_yaml(
            "algo: darl\ntask: t\ntruncation: {eta: 100.0, c_min: 2, c_max: 20}\nuncertainty: {reference_samples: 500}\n",
            std::path::Path::new("t.yaml"),
        )
        .unwrap();
        // A fresh actor: its actions are not the behaviour's.
        let actor = Actor::new(od, ad, &[16], 1.0, Device::Cpu);
        let cands = candidates(&cfg.uncertainty);
        let r = run(
            &cfg,
            Pairs { obs: &obs, actions: &actions, next_obs: &next_obs },
            &actor,
            &cands,
            &[1.0, 100.0],
            400,
            0,
        )
        .unwrap();
        assert_eq!(r.rows.len(), cands.len() * 3 * 2);
        let get = |c: &str, q: &str, eta: f64| {
            r.rows.iter().find(|x| x.calibration == c && x.query == q && x.eta == eta).unwrap().clone()
        };
        for c in &cands {
            let (data, pol) = (get(&c.name, "data", 100.0), get(&c.name, "policy", 100.0));
            assert!(pol.drop_mean > data.drop_mean, "{}: policy {} vs data {}", c.name, pol.drop_mean, data.drop_mean);
        }
        // Two-point at η = 1: at most one atom per unit of U_c, so the data stay at C_min.
        assert!(get("two-point", "data", 1.0).at_min > 0.99);
        assert!(to_csv(&r).lines().count() == r.rows.len() + 1);
        assert!(to_text(&r).lines().count() == r.rows.len() + 1 && to_text(&r).starts_with("calibration"));
    }
}
