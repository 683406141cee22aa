//! The lines `make run` prints under its fresh table (`darl context`): what the fresh runs are
//! measured against. Every line is read from files — the runs' own `eval.json`, the full
//! config's `train.steps`, a committed `--compare` table and the curves on disk — never typed, so
//! a changed verdict in the committed table changes the printed line.
use std::path::{Path, PathBuf};

use super::{build_table, input_err, Result};
use crate::runs::EvalSummary;

/// Where the context comes from.
pub struct Sources<'a> {
    /// The config whose `train.steps` is the full budget (the paper's 1M gradient steps in the
    /// shipped configs).
    pub full_config: &'a Path,
    /// A committed `darl table --compare` table (e.g. `results/table3-gen/compare.md`).
    pub verdicts: &'a Path,
    /// The committed campaign's runs, for its budget and seeds (optional).
    pub campaign: Option<&'a [(PathBuf, EvalSummary)]>,
    /// Where the fresh runs' curves were drawn.
    pub curves: &'a Path,
}

/// [`lines`] for the runs under `runs_dirs`, the campaign's runs read from its directory.
pub fn lines_for(
    runs_dirs: &[PathBuf],
    full_config: &Path,
    verdicts: &Path,
    campaign: Option<&Path>,
    curves: &Path,
) -> Result<Vec<String>> {
    let runs = super::find_runs(runs_dirs)?;
    if runs.is_empty() {
        let names: Vec<String> = runs_dirs.iter().map(|d| d.display().to_string()).collect();
        return Err(super::ReportError::Empty(format!("no eval.json under {}", names.join(", "))));
    }
    let campaign = match campaign {
        Some(c) => {
            let found = super::find_runs(&[c.to_path_buf()])?;
            // A campaign with no finished run cannot give the budget and seeds its line quotes.
            if found.is_empty() {
                return Err(super::ReportError::Empty(format!(
                    "--campaign {}: no eval.json under it (no finished run); name the campaign's sweep directory",
                    c.display()
                )));
            }
            Some(found)
        }
        None => None,
    };
    lines(&runs, &Sources { full_config, verdicts, campaign: campaign.as_deref(), curves })
}

/// The context lines for the fresh `runs`, in print order: budget, the campaign's verdicts
/// (one line per set), the curves. (Cells with n < 3 are named by the table itself.)
pub fn lines(runs: &[(PathBuf, EvalSummary)], src: &Sources) -> Result<Vec<String>> {
    let mut out = vec![budget_line(runs, src.full_config)?];
    let table = build_table(runs);
    let (column, rows) = verdict_column(src.verdicts, &table.algos)?;
    let campaign = match src.campaign {
        Some(c) if !c.is_empty() => format!(" at {}", budget_of(c)),
        _ => String::new(),
    };
    out.push(format!("campaign{campaign} ({}, {column}):", src.verdicts.display()));
    let here: Vec<&String> = table.rows.keys().collect();
    for (task, verdict) in &rows {
        let mark = if here.contains(&task) { "  <- this run's set" } else { "" };
        out.push(format!("  {task}: {verdict}{mark}"));
    }
    let dir = src.verdicts.parent().unwrap_or(Path::new("."));
    for task in &here {
        let fresh = src.curves.join(format!("{task}.png"));
        let committed = dir.join(format!("{task}.png"));
        let mut parts = Vec::new();
        if fresh.is_file() {
            parts.push(format!("this run {}", fresh.display()));
        }
        if committed.is_file() {
            parts.push(format!("the campaign {}", committed.display()));
        }
        if !parts.is_empty() {
            out.push(format!("curves ({task}): {}", parts.join("; ")));
        }
    }
    Ok(out)
}

/// "budget: 20,000 gradient steps a run = 2.0 % of the full 1,000,000 (train.steps of FILE)".
fn budget_line(runs: &[(PathBuf, EvalSummary)], full_config: &Path) -> Result<String> {
    let full = crate::config::Config::from_file(full_config).map_err(|e| input_err(full_config, e))?.train.steps;
    let steps: Vec<u64> = runs.iter().map(|r| r.1.steps).collect();
    let (lo, hi) = (steps.iter().min().copied().unwrap_or(0), steps.iter().max().copied().unwrap_or(0));
    let share = |s: u64| 100.0 * s as f64 / full.max(1) as f64;
    let what = if lo == hi {
        format!("{} gradient steps a run = {:.1} % of", thousands(lo), share(lo))
    } else {
        format!(
            "{} to {} gradient steps a run = {:.1} to {:.1} % of",
            thousands(lo),
            thousands(hi),
            share(lo),
            share(hi)
        )
    };
    Ok(format!("budget: {what} the full {} (train.steps of {})", thousands(full), full_config.display()))
}

/// "B = 100,000, 3 seeds a cell" (ranges where the campaign's runs differ).
fn budget_of(runs: &[(PathBuf, EvalSummary)]) -> String {
    let steps: std::collections::BTreeSet<u64> = runs.iter().map(|r| r.1.steps).collect();
    let seeds: std::collections::BTreeSet<usize> =
        build_table(runs).rows.values().flat_map(|r| r.values().map(|c| c.seeds)).collect();
    let list = |v: Vec<String>| v.join(" / ");
    format!(
        "B = {}, {} seeds a cell",
        list(steps.iter().map(|s| thousands(*s)).collect()),
        list(seeds.iter().map(|s| s.to_string()).collect())
    )
}

/// The column of a `--compare` markdown table that pairs two of `algos` ("darl vs td3bc"), and
/// its cells by task.
fn verdict_column(path: &Path, algos: &[String]) -> Result<(String, Vec<(String, String)>)> {
    let text = std::fs::read_to_string(path).map_err(|e| input_err(path, format!("cannot read: {e}")))?;
    let mut rows = text
        .lines()
        .filter(|l| l.trim_start().starts_with('|'))
        .map(|l| l.trim().trim_matches('|').split('|').map(|c| c.trim().to_string()).collect::<Vec<_>>());
    let header = rows.next().ok_or_else(|| input_err(path, "no table (a `darl table --compare` markdown file)"))?;
    let pairs = |h: &str| -> bool {
        h.split_once(" vs ").is_some_and(|(a, b)| algos.iter().any(|x| x == a) && algos.iter().any(|x| x == b))
    };
    let col = header.iter().position(|h| pairs(h)).ok_or_else(|| {
        input_err(
            path,
            format!(
                "no column compares two of the runs' algorithms ({}); columns: {}",
                algos.join(", "),
                header[1..].join(", ")
            ),
        )
    })?;
    let mut cells = Vec::new();
    for (i, r) in rows.enumerate() {
        if r.iter().all(|c| c.chars().all(|ch| ch == '-' || ch == ':')) {
            continue; // the |---| line
        }
        let cell = r.get(col).ok_or_else(|| input_err(path, format!("table row {} has no column {col}", i + 2)))?;
        cells.push((r[0].clone(), cell.clone()));
    }
    if cells.is_empty() {
        return Err(input_err(path, "the table has no rows"));
    }
    Ok((header[col].clone(), cells))
}

/// 1000000 → "1,000,000".
fn thousands(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, ch) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(ch);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thousands_groups_digits() {
        assert_eq!(thousands(0), "0");
        assert_eq!(thousands(999), "999");
        assert_eq!(thousands(20_000), "20,000");
        assert_eq!(thousands(1_000_000), "1,000,000");
    }

    #[test]
    fn the_verdict_column_is_the_one_pairing_the_runs_algorithms() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("compare.md");
        std::fs::write(
            &p,
            "| task | darl vs bc | darl vs td3bc |\n| --- | --- | --- |\n| a | beats (Δ +1.0, bar 0.1) | ties (Δ +0.1, bar 2.4) |\n| b | beats (x) | loses (y) |\n\nΔ: note\n",
        )
        .unwrap();
        let algos = vec!["darl".to_string(), "td3bc".to_string()];
        let (col, rows) = verdict_column(&p, &algos).unwrap();
        assert_eq!(col, "darl vs td3bc");
        assert_eq!(rows, vec![("a".into(), "ties (Δ +0.1, bar 2.4)".into()), ("b".into(), "loses (y)".into())]);
        let e = verdict_column(&p, &["tqc".to_string(), "bc".to_string()]).unwrap_err().to_string();
        assert!(e.contains("compare.md") && e.contains("darl vs td3bc"), "{e}");
    }
}
