//! `darl table DIR --compare ALGO`: per task, ALGO's last-10 mean against every other column,
//! with the verdict rule the project's claims use: ALGO **beats** X when its last-10 mean is
//! above X's by more than the larger of the two standard deviations (over seeds), **loses**
//! when below by more than that, and **ties** otherwise. A pair with fewer than
//! [`MIN_SEEDS`] seeds on either side gets no verdict ("n < 3"), so a README that quotes this
//! table cannot rank one-seed cells.
use super::{Cell, Table};

/// Seeds each cell needs before a verdict is given.
pub const MIN_SEEDS: usize = 3;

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
/// larger of the two stds.
#[derive(Debug, Clone, PartialEq)]
pub struct Pair {
    pub task: String,
    pub other: String,
    pub delta: f64,
    pub bar: f64,
    pub n_base: usize,
    pub n_other: usize,
    pub verdict: Verdict,
}

/// The rule, on two cells.
pub fn verdict(base: &Cell, other: &Cell) -> (f64, f64, Verdict) {
    let delta = base.last_mean - other.last_mean;
    let bar = base.last_std.max(other.last_std);
    let v = if base.seeds < MIN_SEEDS || other.seeds < MIN_SEEDS {
        Verdict::TooFewSeeds
    } else if delta > bar {
        Verdict::Beats
    } else if delta < -bar {
        Verdict::Loses
    } else {
        Verdict::Ties
    };
    (delta, bar, v)
}

/// Every task where `base` has a cell, against each other column present in that row.
pub fn compare(t: &Table, base: &str) -> Vec<Pair> {
    let mut out = Vec::new();
    for (task, cells) in &t.rows {
        let Some(b) = cells.get(base) else { continue };
        for other in t.algos.iter().filter(|a| a.as_str() != base) {
            if let Some(o) = cells.get(other) {
                let (delta, bar, verdict) = verdict(b, o);
                out.push(Pair {
                    task: task.clone(),
                    other: other.clone(),
                    delta,
                    bar,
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
        let mut out = "task,base,other,verdict,delta,larger_std,n_base,n_other\n".to_string();
        for p in &pairs {
            out += &format!(
                "{},{base},{},{},{},{},{},{}\n",
                p.task,
                p.other,
                p.verdict.word(),
                p.delta,
                p.bar,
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
                    Some(p) => format!("{} (Δ {:+.1}, bar {:.1})", p.verdict.word(), p.delta, p.bar),
                })
                .collect();
            out += &format!("| {task} | {} |\n", cells.join(" | "));
        }
        out += &format!(
            "\nΔ: {base}'s last-10 mean minus the other's; the bar is the larger of the two stds over seeds. \
             beats / loses: |Δ| above the bar; ties: within it; {}: fewer than {MIN_SEEDS} seeds in a cell, no verdict.\n",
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
        Cell { last_mean: mean, last_std: std, best_mean: mean, best_std: std, seeds, normalized: true }
    }

    /// The rule against a brute-force restatement on a grid of means, stds and seed counts.
    #[test]
    fn verdict_follows_the_larger_std_rule() {
        for &(ma, sa, na) in &[(13.9, 2.4, 3), (7.4, 0.2, 3), (15.3, 1.3, 3), (16.9, 1.1, 3), (10.0, 0.0, 1)] {
            for &(mb, sb, nb) in &[(7.4, 0.2, 3), (16.9, 1.1, 3), (15.6, 0.7, 3), (13.9, 2.4, 2), (12.0, 3.0, 5)] {
                let (d, bar, v) = verdict(&cell(ma, sa, na), &cell(mb, sb, nb));
                assert_eq!(d, ma - mb);
                assert_eq!(bar, f64::max(sa, sb));
                let want = if na < 3 || nb < 3 {
                    Verdict::TooFewSeeds
                } else if ma - mb > sa.max(sb) {
                    Verdict::Beats
                } else if mb - ma > sa.max(sb) {
                    Verdict::Loses
                } else {
                    Verdict::Ties
                };
                assert_eq!(v, want, "{ma}±{sa} (n={na}) vs {mb}±{sb} (n={nb})");
            }
        }
        // The committed cases: hopper random darl 13.9 ± 2.4 vs td3bc 7.4 ± 0.2 beats; hopper
        // medium-replay darl 15.3 ± 1.3 vs td3bc 16.9 ± 1.1 loses, vs n-darl 15.6 ± 0.7 ties.
        assert_eq!(verdict(&cell(13.9, 2.4, 3), &cell(7.4, 0.2, 3)).2, Verdict::Beats);
        assert_eq!(verdict(&cell(15.3, 1.3, 3), &cell(16.9, 1.1, 3)).2, Verdict::Loses);
        assert_eq!(verdict(&cell(15.3, 1.3, 3), &cell(15.6, 0.7, 3)).2, Verdict::Ties);
        // The no-verdict word names the threshold the rule uses.
        assert_eq!(Verdict::TooFewSeeds.word(), format!("n < {MIN_SEEDS}"));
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
        let t = Table { algos: vec!["td3bc".into(), "tqc".into(), "darl".into()], rows, d4rl_rows: Default::default() };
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
