//! `darl table DIR --compare ALGO`: per task, ALGO's last-10 mean against every other column,
//! with the verdict rule the project's claims use: ALGO **beats** X when its last-10 mean is
//! above X's by more than the larger of the two standard deviations (over seeds), **loses**
//! when below by more than that, and **ties** otherwise. A pair with fewer than
//! [`MIN_SEEDS`] seeds on either side gets no verdict ("n < 3"), so a README that quotes this
//! table cannot rank one-seed cells. The bar has a **floor** (printed as `floor` where it sets
//! the bar): [`MIN_GAP`] normalised points, or the evaluation noise of a last-10 mean where that
//! is larger ([`Cell::eval_noise`] / √10: how far one evaluation scatters around its run's
//! level, over the 10 evaluations averaged). Two cells on one plateau with near-zero spread over
//! seeds then tie, rather than a 0.1 gap being called a win.
use super::{Cell, Table};

/// Seeds each cell needs before a verdict is given.
pub const MIN_SEEDS: usize = 3;

/// The least bar between two cells of normalised scores: gaps of half a D4RL point or less are
/// ties whatever the spread over seeds (on a plateau, seeds agree to 0.0–0.05 while
/// evaluations still differ by tenths). Cells of raw returns have no fixed minimum.
pub const MIN_GAP: f64 = 0.5;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Beats,
    Ties,
    Loses,
    /// Fewer than [`MIN_SEEDS`] seeds in one of the two cells.
    TooFewSeeds,
}

impl Verdict {
    pub fn word(self) -> &'static str {
        match self {
            Verdict::Beats => "beats",
            Verdict::Ties => "ties",
            Verdict::Loses => "loses",
            Verdict::TooFewSeeds => "n < 3",
        }
    }
}

/// One (task, other column) comparison: `delta` = base − other last-10 mean, `bar` = the
/// larger of the two stds, or the floor where that is larger (`floored`).
#[derive(Debug, Clone, PartialEq)]
pub struct Pair {
    pub task: String,
    pub other: String,
    pub delta: f64,
    pub bar: f64,
    /// The bar is the evaluation-noise floor, not a std over seeds.
    pub floored: bool,
    pub n_base: usize,
    pub n_other: usize,
    pub verdict: Verdict,
}

/// The rule, on two cells: (Δ, bar, whether the bar is the floor, verdict).
pub fn verdict(base: &Cell, other: &Cell) -> (f64, f64, bool, Verdict) {
    let delta = base.last_mean - other.last_mean;
    let spread = base.last_std.max(other.last_std);
    let noise = base.eval_noise.max(other.eval_noise) / 10f64.sqrt();
    let floor = if base.normalized && other.normalized { noise.max(MIN_GAP) } else { noise };
    let (bar, floored) = if floor > spread { (floor, true) } else { (spread, false) };
    let v = if base.seeds < MIN_SEEDS || other.seeds < MIN_SEEDS {
        Verdict::TooFewSeeds
    } else if delta > bar {
        Verdict::Beats
    } else if delta < -bar {
        Verdict::Loses
    } else {
        Verdict::Ties
    };
    (delta, bar, floored, v)
}

/// Every task where `base` has a cell, against each other column present in that row.
pub fn compare(t: &Table, base: &str) -> Vec<Pair> {
    let mut out = Vec::new();
    for (task, cells) in &t.rows {
        let Some(b) = cells.get(base) else { continue };
        for other in t.algos.iter().filter(|a| a.as_str() != base) {
            if let Some(o) = cells.get(other) {
                let (delta, bar, floored, verdict) = verdict(b, o);
                out.push(Pair {
                    task: task.clone(),
                    other: other.clone(),
                    delta,
                    bar,
                    floored,
                    n_base: b.seeds,
                    n_other: o.seeds,
                    verdict,
                });
            }
        }
    }
    out
}

/// Markdown (`csv = false`): one row per task, one column per other algorithm
/// ("beats (Δ +6.5, bar 2.4)"); CSV: one line per pair. (LaTeX is not offered for this view.)
pub fn render(t: &Table, base: &str, csv: bool) -> String {
    let pairs = compare(t, base);
    let others: Vec<&String> = t.algos.iter().filter(|a| a.as_str() != base).collect();
    if csv {
        let mut out = "task,base,other,verdict,delta,bar,bar_is_floor,n_base,n_other\n".to_string();
        for p in &pairs {
            out += &format!(
                "{},{base},{},{},{},{},{},{},{}\n",
                p.task,
                p.other,
                p.verdict.word(),
                p.delta,
                p.bar,
                p.floored,
                p.n_base,
                p.n_other
            );
        }
        out
    } else {
        let mut out = format!(
            "| task | {} |\n|{}\n",
            others.iter().map(|o| format!("{base} vs {o}")).collect::<Vec<_>>().join(" | "),
            " --- |".repeat(others.len() + 1)
        );
        for task in t.rows.keys().filter(|k| t.rows[*k].contains_key(base)) {
            let cells: Vec<String> = others
                .iter()
                .map(|o| match pairs.iter().find(|p| &p.task == task && &p.other == *o) {
                    None => "-".into(),
                    Some(p) => format!(
                        "{} (Δ {:+.1}, {} {:.1})",
                        p.verdict.word(),
                        p.delta,
                        if p.floored { "floor" } else { "bar" },
                        p.bar
                    ),
                })
                .collect();
            out += &format!("| {task} | {} |\n", cells.join(" | "));
        }
        out += &format!(
            "\nΔ: {base}'s last-10 mean minus the other's; the bar is the larger of the two stds over seeds. \
             beats / loses: |Δ| above the bar; ties: within it; {}: fewer than {MIN_SEEDS} seeds in a cell, no verdict. \
             floor: both stds over seeds are below the bar's floor, which is then the bar: {MIN_GAP} normalised points, \
             or the evaluation noise of a last-10 mean where larger (the larger of the two cells' root-mean-square \
             over seeds of the std of a seed's last 10 evaluations, over √10).\n",
            Verdict::TooFewSeeds.word()
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    fn cell(mean: f64, std: f64, seeds: usize) -> Cell {
        Cell {
            last_mean: mean,
            last_std: std,
            best_mean: mean,
            best_std: std,
            seeds,
            normalized: true,
            eval_noise: 0.0,
        }
    }

    fn noisy(mean: f64, std: f64, noise: f64) -> Cell {
        Cell { eval_noise: noise, ..cell(mean, std, 3) }
    }

    /// The rule against a brute-force restatement on a grid of means, stds and seed counts.
    #[test]
    fn verdict_follows_the_larger_std_rule() {
        for &(ma, sa, na) in &[(13.9, 2.4, 3), (7.4, 0.2, 3), (15.3, 1.3, 3), (16.9, 1.1, 3), (10.0, 0.0, 1)] {
            for &(mb, sb, nb) in &[(7.4, 0.2, 3), (16.9, 1.1, 3), (15.6, 0.7, 3), (13.9, 2.4, 2), (12.0, 3.0, 5)] {
                let (d, bar, floored, v) = verdict(&cell(ma, sa, na), &cell(mb, sb, nb));
                let want_bar = sa.max(sb).max(MIN_GAP);
                assert_eq!(floored, MIN_GAP > sa.max(sb));
                assert_eq!(d, ma - mb);
                assert_eq!(bar, want_bar);
                let want = if na < 3 || nb < 3 {
                    Verdict::TooFewSeeds
                } else if ma - mb > want_bar {
                    Verdict::Beats
                } else if mb - ma > want_bar {
                    Verdict::Loses
                } else {
                    Verdict::Ties
                };
                assert_eq!(v, want, "{ma}±{sa} (n={na}) vs {mb}±{sb} (n={nb})");
            }
        }
        // The committed cases: hopper random darl 13.9 ± 2.4 vs td3bc 7.4 ± 0.2 beats; hopper
        // medium-replay darl 15.3 ± 1.3 vs td3bc 16.9 ± 1.1 loses, vs n-darl 15.6 ± 0.7 ties.
        assert_eq!(verdict(&cell(13.9, 2.4, 3), &cell(7.4, 0.2, 3)).3, Verdict::Beats);
        assert_eq!(verdict(&cell(15.3, 1.3, 3), &cell(16.9, 1.1, 3)).3, Verdict::Loses);
        assert_eq!(verdict(&cell(15.3, 1.3, 3), &cell(15.6, 0.7, 3)).3, Verdict::Ties);
        // The no-verdict word names the threshold the rule uses.
        assert_eq!(Verdict::TooFewSeeds.word(), format!("n < {MIN_SEEDS}"));
    }

    /// The case: two cells on one plateau, stds over seeds 0.0 and 0.05, Δ −0.1: the
    /// floor is the bar and the pair ties. Evaluation noise above the fixed floor raises it
    /// (noise / √10); stds over seeds above the floor leave the std rule as it was.
    #[test]
    fn a_gap_inside_the_floor_ties() {
        let (d, bar, floored, v) = verdict(&noisy(31.42, 0.0, 0.06), &noisy(31.52, 0.05, 0.07));
        assert!((d + 0.1).abs() < 1e-9 && floored && bar == MIN_GAP && v == Verdict::Ties, "{d} {bar} {floored} {v:?}");
        // Noise of 3.0 per evaluation: a last-10 mean's is 3/√10 ≈ 0.95, above MIN_GAP.
        let (_, bar, floored, v) = verdict(&noisy(32.4, 0.2, 3.0), &noisy(31.5, 0.3, 1.0));
        assert!(floored && (bar - 3.0 / 10f64.sqrt()).abs() < 1e-12 && v == Verdict::Ties, "{bar}");
        let (_, _, _, v) = verdict(&noisy(32.6, 0.2, 3.0), &noisy(31.5, 0.3, 1.0));
        assert_eq!(v, Verdict::Beats);
        // Stds over seeds above the floor: the bar is the std, not floored.
        let (_, bar, floored, _) = verdict(&noisy(32.0, 2.4, 0.3), &noisy(31.3, 0.05, 0.2));
        assert!(!floored && bar == 2.4);
        // Raw returns have no fixed minimum: only the noise floors them.
        let raw = |m: f64, s: f64| Cell { normalized: false, ..noisy(m, s, 0.0) };
        assert_eq!(verdict(&raw(10.0, 0.01), &raw(9.9, 0.02)).3, Verdict::Beats);
        let mut rows = BTreeMap::new();
        rows.insert(
            "t".to_string(),
            BTreeMap::from([("a".to_string(), noisy(31.52, 0.0, 0.07)), ("darl".to_string(), noisy(31.42, 0.0, 0.06))]),
        );
        let t = Table {
            algos: vec!["a".into(), "darl".into()],
            rows,
            d4rl_rows: Default::default(),
            data: Default::default(),
        };
        let md = render(&t, "darl", false);
        assert!(md.contains("| t | ties (Δ -0.1, floor 0.5) |") && md.contains("floor: both stds"), "{md}");
        let csv = render(&t, "darl", true);
        assert!(csv.contains("t,darl,a,ties,") && csv.contains(",true,3,3\n"), "{csv}");
    }

    #[test]
    fn compare_covers_every_present_pair_and_renders_each_verdict() {
        let mut rows = BTreeMap::new();
        rows.insert(
            "a-task".to_string(),
            BTreeMap::from([
                ("td3bc".to_string(), cell(7.4, 0.2, 3)),
                ("tqc".to_string(), cell(13.0, 1.0, 3)),
                ("darl".to_string(), cell(13.9, 2.4, 3)),
            ]),
        );
        rows.insert(
            "b-task".to_string(),
            BTreeMap::from([("td3bc".to_string(), cell(16.9, 1.1, 3)), ("darl".to_string(), cell(15.3, 1.3, 1))]),
        );
        rows.insert("c-task".to_string(), BTreeMap::from([("td3bc".to_string(), cell(1.0, 0.0, 3))]));
        let t = Table {
            algos: vec!["td3bc".into(), "tqc".into(), "darl".into()],
            rows,
            d4rl_rows: Default::default(),
            data: Default::default(),
        };
        let pairs = compare(&t, "darl");
        let got: Vec<(&str, &str, Verdict)> =
            pairs.iter().map(|p| (p.task.as_str(), p.other.as_str(), p.verdict)).collect();
        assert_eq!(
            got,
            vec![
                ("a-task", "td3bc", Verdict::Beats),
                ("a-task", "tqc", Verdict::Ties),
                ("b-task", "td3bc", Verdict::TooFewSeeds)
            ]
        );
        let md = render(&t, "darl", false);
        assert!(md.starts_with("| task | darl vs td3bc | darl vs tqc |\n"), "{md}");
        assert!(md.contains("| a-task | beats (Δ +6.5, bar 2.4) | ties (Δ +0.9, bar 2.4) |"), "{md}");
        assert!(md.contains("| b-task | n < 3 (Δ -1.6, bar 1.3) | - |"), "{md}");
        assert!(!md.contains("c-task"), "{md}");
        let csv = render(&t, "darl", true);
        assert_eq!(csv.lines().count(), 4, "{csv}");
        assert!(csv.contains("\na-task,darl,td3bc,beats,"), "{csv}");
    }
}
