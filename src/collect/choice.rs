//! Which SAC policy a medium or expert set rolls out, chosen by an evaluation that can place it.
//!
//! SAC's periodic evaluation (5 episodes) is too noisy to place a policy on a steep part of
//! its curve: on one CPU hopper's quick evaluation said 53.9 at 60k env steps, and the set
//! rolled out from that policy scored 66.3 over its 1,545 episodes. So:
//! - **medium**: the candidates are the evaluated snapshots whose quick score lies within
//!   [`MEDIUM_BAND`] of D4RL's medium score, up to [`EXTRA_EVALS`] evaluations past the first
//!   one that reaches it (SAC trains that far, so there are candidates on both sides). Each is
//!   evaluated again with [`CHOICE_EPISODES`] sampled-action episodes, and they are tried in
//!   order of closeness to the target. A set is kept only when its own mean score lies within
//!   [`SET_BAND`] of the target; otherwise the next candidate is rolled out.
//! - **expert**: the [`EXPERT_CANDIDATES`] best snapshots by quick evaluation are evaluated
//!   with [`CHOICE_EPISODES`] episodes; the best must score at least [`EXPERT_BAR`].
//!
//! The evaluations are kept in the SAC run's directory (`evaluations.json`), so rerunning the
//! recipe reuses them; the choice itself goes to `<level>-choice.json` there and into the
//! set's record in `results/datasets.json`.
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{io_err, medium_point, medium_target_score, CollectError, EvalPoint};
use crate::scores::Family;

type Result<T, E = CollectError> = std::result::Result<T, E>;

/// How far (normalised score) a candidate's quick evaluation may be from D4RL's medium score.
pub const MEDIUM_BAND: f64 = 15.0;
/// How far a medium set's own mean score may be from D4RL's medium score.
pub const SET_BAND: f64 = 10.0;
/// Episodes (sampled actions, as the rollouts use) of a candidate's evaluation: the per-episode
/// score spread of a medium SAC policy is ~10–25 points, so the standard error is ~2–3.5.
pub const CHOICE_EPISODES: usize = 50;
/// Evaluations SAC trains past the first that reaches the medium score.
pub const EXTRA_EVALS: usize = 2;
/// At most this many medium candidates are evaluated (the closest by quick score).
pub const MAX_CANDIDATES: usize = 6;
/// An expert set's policy must score at least this (D4RL-normalised) over its evaluation.
pub const EXPERT_BAR: f64 = 75.0;
/// Expert candidates: the best snapshots by quick evaluation.
pub const EXPERT_CANDIDATES: usize = 3;

/// One snapshot's evaluation with [`CHOICE_EPISODES`] episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// SAC env step of the snapshot.
    pub step: u64,
    /// The run's own quick evaluation of it (`eval_episodes` episodes).
    pub quick_score: Option<f64>,
    pub episodes: usize,
    pub return_mean: f64,
    pub score_mean: Option<f64>,
    /// Standard error of the score mean (std / √episodes).
    pub score_se: Option<f64>,
}

/// The policy chosen for one level of one SAC run, as recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyChoice {
    pub level: String,
    /// D4RL's score for the level (medium) or the bar (expert); none for tasks without references.
    pub target: Option<f64>,
    /// The band the set's own score must lie in (medium), ± around `target`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub set_band: Option<f64>,
    /// The evaluated candidates, in the order they were tried.
    pub candidates: Vec<Candidate>,
    pub chosen_step: u64,
    /// The rolled-out set's own mean score (medium; none until it is made, and for expert).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub set_score: Option<f64>,
    /// Candidates whose rolled-out set missed the band: (step, the set's score).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub rejected: Vec<(u64, f64)>,
    /// Expert: the first env step whose quick evaluation reached the bar.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_step_at_bar: Option<u64>,
}

impl PolicyChoice {
    /// The choice in one line (datasets.md).
    pub fn line(&self) -> String {
        let c: Vec<String> = self
            .candidates
            .iter()
            .map(|c| {
                format!(
                    "{}k: quick {} → {} over {} ep.",
                    c.step / 1000,
                    c.quick_score.map_or("—".into(), |s| format!("{s:.1}")),
                    c.score_mean.map_or(format!("return {:.0}", c.return_mean), |s| format!("{s:.1}")),
                    c.episodes
                )
            })
            .collect();
        let mut s = format!("candidates {}; chosen {}k", c.join(", "), self.chosen_step / 1000);
        if let Some(v) = self.set_score {
            s += &format!(", set score {v:.1}");
        }
        if let (Some(t), Some(b)) = (self.target, self.set_band) {
            s += &format!(" (band {:.0}–{:.0})", t - b, t + b);
        }
        for (step, score) in &self.rejected {
            s += &format!("; {}k's set scored {score:.1}, rejected", step / 1000);
        }
        if let Some(f) = self.first_step_at_bar {
            s += &format!("; quick evaluation first ≥ {EXPERT_BAR:.0} at {}k", f / 1000);
        }
        s
    }

    pub fn read(path: &Path) -> Result<Option<Self>> {
        match std::fs::read_to_string(path) {
            Ok(t) => serde_json::from_str(&t).map(Some).map_err(|e| io_err(path, format!("not a policy choice: {e}"))),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(io_err(path, format!("cannot read: {e}"))),
        }
    }

    pub fn write(&self, path: &Path) -> Result<()> {
        let json = serde_json::to_string_pretty(self).map_err(|e| io_err(path, e))?;
        crate::checkpoint::write_atomic(path, json.as_bytes())?;
        Ok(())
    }
}

/// SAC's stop rule for the medium levels: [`EXTRA_EVALS`] evaluations past the first that
/// reaches the medium score (tasks without a reference train to their budget).
pub fn medium_window_done(evals: &[EvalPoint], family: Option<Family>) -> bool {
    family.and_then(medium_target_score).is_some()
        && medium_point(evals, family, false).is_some_and(|i| evals.len() > i + EXTRA_EVALS)
}

/// The medium candidates: indices into `evals` (in the window that ends [`EXTRA_EVALS`] past
/// the first evaluation reaching the target) whose quick score lies within [`MEDIUM_BAND`],
/// closest first, at most [`MAX_CANDIDATES`]. When none does (SAC jumped across the band
/// between two evaluations), the two evaluations on either side of the crossing.
pub fn medium_candidates(evals: &[EvalPoint], target: f64, crossing: usize) -> Vec<usize> {
    let end = (crossing + EXTRA_EVALS).min(evals.len().saturating_sub(1));
    let gap = |i: usize| evals[i].score_mean.map_or(f64::INFINITY, |s| (s - target).abs());
    let mut c: Vec<usize> = (0..=end).filter(|&i| gap(i) <= MEDIUM_BAND).collect();
    c.sort_by(|&a, &b| gap(a).total_cmp(&gap(b)).then(a.cmp(&b)));
    c.truncate(MAX_CANDIDATES);
    if c.is_empty() {
        c = (crossing.saturating_sub(1)..=crossing).collect();
    }
    c
}

/// The expert candidates: the [`EXPERT_CANDIDATES`] best evaluations by quick score (or
/// return, without references), best first.
pub fn expert_candidates(evals: &[EvalPoint]) -> Vec<usize> {
    let key = |e: &EvalPoint| e.score_mean.unwrap_or(e.return_mean);
    let mut c: Vec<usize> = (0..evals.len()).collect();
    c.sort_by(|&a, &b| key(&evals[b]).total_cmp(&key(&evals[a])).then(a.cmp(&b)));
    c.truncate(EXPERT_CANDIDATES);
    c
}

/// Candidates in the order a medium set tries them: closest evaluated score to the target
/// first (ties: the earlier step).
pub fn medium_order(cands: &[Candidate], target: f64) -> Vec<Candidate> {
    let gap = |c: &Candidate| c.score_mean.map_or(f64::INFINITY, |s| (s - target).abs());
    let mut v = cands.to_vec();
    v.sort_by(|a, b| gap(a).total_cmp(&gap(b)).then(a.step.cmp(&b.step)));
    v
}

/// The expert choice among evaluated candidates: the best; refused under [`EXPERT_BAR`].
pub fn expert_pick(cands: &[Candidate], env_id: &str) -> Result<Candidate> {
    let key = |c: &Candidate| c.score_mean.unwrap_or(c.return_mean);
    let best = cands
        .iter()
        .max_by(|a, b| key(a).total_cmp(&key(b)).then(b.step.cmp(&a.step)))
        .ok_or_else(|| CollectError::Refused("the SAC run has no evaluation yet".into()))?;
    match best.score_mean {
        Some(s) if s < EXPERT_BAR => Err(CollectError::Refused(format!(
            "{env_id}: SAC's best policy (env step {}) scores {s:.1} over {} episodes, under the expert bar of {EXPERT_BAR:.0}; \
             the set is not made. Train longer (--steps, or the recipe's steps) or change the SAC settings (critic_lr, warmup)",
            best.step, best.episodes
        ))),
        _ => Ok(best.clone()),
    }
}

/// Whether a medium set's own score is at the medium level: Err(line) naming the set, its score
/// and the band when it is not.
pub fn check_set_score(set: &str, score: f64, target: f64) -> std::result::Result<(), String> {
    if (score - target).abs() <= SET_BAND {
        Ok(())
    } else {
        Err(format!(
            "{set}: the rolled-out set scores {score:.1}, outside the medium band {:.0}–{:.0} (D4RL's {target:.0} ± {SET_BAND:.0})",
            target - SET_BAND,
            target + SET_BAND
        ))
    }
}

/// The first candidate whose rolled-out set is at the medium level ([`first_in_band`]).
#[derive(Debug)]
pub struct InBand<T> {
    pub chosen: Candidate,
    /// The set's own mean score.
    pub set_score: f64,
    /// What `make` gave for it (the rows to write).
    pub rows: T,
    /// Candidates tried before it whose sets missed the band: (step, the set's score).
    pub rejected: Vec<(u64, f64)>,
}

/// Tries the candidates in order: `make(step)` rolls out a set and gives its own score and
/// rows; the first whose score passes [`check_set_score`] is returned with the rejected ones
/// (their rows are dropped, never written). All missing is an error naming each.
pub fn first_in_band<T>(
    set: &str,
    order: &[Candidate],
    target: f64,
    mut make: impl FnMut(&Candidate) -> Result<(f64, T)>,
) -> Result<InBand<T>> {
    let mut rejected = Vec::new();
    for c in order {
        let (score, rows) = make(c)?;
        match check_set_score(set, score, target) {
            Ok(()) => return Ok(InBand { chosen: c.clone(), set_score: score, rows, rejected }),
            Err(line) => {
                eprintln!("darl collect: {line}; not recorded (policy of env step {})", c.step);
                rejected.push((c.step, score));
                if let Some(next) = order.get(rejected.len()) {
                    eprintln!("darl collect: trying the next-closest checkpoint, env step {}", next.step);
                }
            }
        }
    }
    let tried: Vec<String> = rejected.iter().map(|(s, v)| format!("{}k → {v:.1}", s / 1000)).collect();
    Err(CollectError::Refused(format!(
        "{set}: no candidate policy gives a set within {:.0}–{:.0} (tried {}); the set is not made. \
         Evaluate more often (the recipe's eval_every) so that SAC's curve has points inside the band",
        target - SET_BAND,
        target + SET_BAND,
        tried.join(", ")
    )))
}

/// The evaluations kept in a SAC run's directory (`evaluations.json`).
pub fn read_evaluations(path: &Path) -> Result<Vec<Candidate>> {
    match std::fs::read_to_string(path) {
        Ok(t) => serde_json::from_str(&t).map_err(|e| io_err(path, format!("not a list of evaluations: {e}"))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(e) => Err(io_err(path, format!("cannot read: {e}"))),
    }
}

pub fn write_evaluations(path: &Path, v: &[Candidate]) -> Result<()> {
    let json = serde_json::to_string_pretty(v).map_err(|e| io_err(path, e))?;
    crate::checkpoint::write_atomic(path, json.as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(step: u64, score: f64) -> EvalPoint {
        EvalPoint {
            step,
            buffer_len: step as usize,
            return_mean: score * 30.0,
            score_mean: Some(score),
            det_return_mean: 0.0,
            losses: None,
        }
    }

    fn cand(step: u64, quick: f64, score: f64) -> Candidate {
        Candidate {
            step,
            quick_score: Some(quick),
            episodes: CHOICE_EPISODES,
            return_mean: score * 30.0,
            score_mean: Some(score),
            score_se: Some(2.0),
        }
    }

    /// Hopper's quick evaluations on an AVX-512 EPYC (issue 62): 25.6, 23.6, 34.9 at 45k–55k,
    /// then 53.9 at 60k, whose set scored 66.3. The first evaluation to reach 44 is 60k; the
    /// old rule rolled it out. Here the 50-episode scores are those of a curve with that jump
    /// (the 60k policy really at 66), and the choice lands in the band.
    #[test]
    fn medium_choice_lands_in_the_band_on_a_curve_with_a_jump() {
        let f = Some(Family::Hopper);
        let target = medium_target_score(Family::Hopper).unwrap();
        let quick = [(40_000, 14.0), (45_000, 25.6), (50_000, 23.6), (55_000, 34.9), (60_000, 53.9), (65_000, 72.0)];
        let mut evals: Vec<EvalPoint> = quick.iter().map(|&(s, q)| ev(s, q)).collect();
        assert!(!medium_window_done(&evals[..5], f), "trains past the crossing");
        evals.push(ev(70_000, 61.0));
        assert!(medium_window_done(&evals, f));
        let crossing = medium_point(&evals, f, false).unwrap();
        assert_eq!(evals[crossing].step, 60_000);
        let idx = medium_candidates(&evals, target, crossing);
        let steps: Vec<u64> = idx.iter().map(|&i| evals[i].step).collect();
        // Within 29–59 by quick score, closest first; 65k (72) is out, 45k (25.6) too.
        assert_eq!(steps, vec![55_000, 60_000]);
        // What 50 episodes say of them: the 60k policy is at 66.3, the 55k one at 41.
        let truth = |step: u64| if step == 60_000 { 66.3 } else { 41.0 };
        let cands: Vec<Candidate> =
            idx.iter().map(|&i| cand(evals[i].step, evals[i].score_mean.unwrap(), truth(evals[i].step))).collect();
        let order = medium_order(&cands, target);
        assert_eq!(order[0].step, 55_000);
        let InBand { chosen, set_score: score, rejected, .. } =
            first_in_band("hopper-medium-gen-v2", &order, target, |c| Ok((truth(c.step), ()))).unwrap();
        assert_eq!(chosen.step, 55_000);
        assert!((score - target).abs() <= SET_BAND, "{score}");
        assert!(rejected.is_empty());
    }

    #[test]
    fn a_set_whose_own_score_misses_the_band_is_refused_and_the_next_is_tried() {
        let target = 44.0;
        let order = vec![cand(60_000, 53.9, 50.0), cand(55_000, 34.9, 38.0)];
        // The closest by evaluation rolls out a set at 66.3: refused; the next gives 40.2.
        let sets = |c: &Candidate| if c.step == 60_000 { 66.3 } else { 40.2 };
        let InBand { chosen, set_score: score, rejected, .. } =
            first_in_band("s", &order, target, |c| Ok((sets(c), ()))).unwrap();
        assert_eq!((chosen.step, score), (55_000, 40.2));
        assert_eq!(rejected, vec![(60_000, 66.3)]);
        // Every set missing: refused, naming the set, the band and each try.
        let e = first_in_band("hopper-medium-gen-v2", &order, target, |_| Ok((66.3, ()))).unwrap_err().to_string();
        assert!(e.contains("hopper-medium-gen-v2") && e.contains("34–54") && e.contains("60k → 66.3"), "{e}");
        let line = check_set_score("hopper-medium-gen-v2", 66.3, target).unwrap_err();
        assert!(line.contains("66.3") && line.contains("34–54"), "{line}");
        assert!(check_set_score("x", 53.9, target).is_ok() && check_set_score("x", 33.9, target).is_err());
        assert!(check_set_score("x", 54.1, target).is_err());
    }

    #[test]
    fn without_a_quick_score_in_the_band_the_crossing_pair_is_evaluated() {
        let evals = vec![ev(5_000, 10.0), ev(10_000, 20.0), ev(15_000, 75.0), ev(20_000, 80.0), ev(25_000, 85.0)];
        let c = medium_candidates(&evals, 44.0, 2);
        assert_eq!(c, vec![1, 2]);
        // The window: evaluations after crossing + EXTRA_EVALS are never candidates.
        let evals = vec![ev(5_000, 50.0), ev(10_000, 70.0), ev(15_000, 70.0), ev(20_000, 44.0)];
        assert_eq!(medium_candidates(&evals, 44.0, 0), vec![0]);
    }

    #[test]
    fn expert_needs_the_bar_over_its_evaluation() {
        let cands = vec![cand(900_000, 90.0, 71.0), cand(950_000, 85.0, 74.9)];
        let e = expert_pick(&cands, "Hopper-v4").unwrap_err().to_string();
        assert!(e.contains("74.9") && e.contains("950000") && e.contains("75"), "{e}");
        let cands = vec![cand(900_000, 90.0, 76.0), cand(950_000, 85.0, 91.0)];
        assert_eq!(expert_pick(&cands, "Hopper-v4").unwrap().step, 950_000);
        let evals = vec![ev(5_000, 10.0), ev(10_000, 90.0), ev(15_000, 80.0), ev(20_000, 95.0)];
        assert_eq!(expert_candidates(&evals), vec![3, 1, 2]);
    }

    #[test]
    fn a_choice_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("medium-choice.json");
        assert_eq!(PolicyChoice::read(&p).unwrap(), None);
        let c = PolicyChoice {
            level: "medium".into(),
            target: Some(44.0),
            set_band: Some(SET_BAND),
            candidates: vec![cand(55_000, 34.9, 41.0)],
            chosen_step: 55_000,
            set_score: Some(42.5),
            rejected: vec![(60_000, 66.3)],
            first_step_at_bar: None,
        };
        c.write(&p).unwrap();
        assert_eq!(PolicyChoice::read(&p).unwrap(), Some(c.clone()));
        let l = c.line();
        assert!(
            l.contains("55k: quick 34.9 → 41.0 over 50 ep.")
                && l.contains("set score 42.5")
                && l.contains("60k's set scored 66.3"),
            "{l}"
        );
    }
}
