//! Which runs a table or plot averages, and whether they may be averaged: every `eval.json`
//! under the given directories, one seed once per cell (copied or rerun seeds refused or
//! deduplicated), and cells / rows whose runs trained on different configs or data refused.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::{input_err, ReportError, Result};
use crate::runs::EvalSummary;

/// The runs under `dirs` that a table or plot averages, one seed once per cell: none found
/// is an error; a cell holding one seed twice (a copied run dir, or a rerun) is refused naming
/// both directories, unless `dedupe` keeps the newer of each (said on stderr); cells or rows
/// whose runs trained on different configs or data are refused unless `mixed` (then each is
/// a warning on stderr).
pub fn cell_runs(dirs: &[PathBuf], dedupe: bool, mixed: bool) -> Result<Vec<(PathBuf, EvalSummary)>> {
    let runs = find_runs(dirs)?;
    if runs.is_empty() {
        let names: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
        return Err(ReportError::Empty(format!("no eval.json under {}", names.join(", "))));
    }
    let dups = duplicate_seeds(&runs);
    let runs = match (dups.is_empty(), dedupe) {
        (true, _) => runs,
        (false, false) => {
            let lines: Vec<String> = dups
                .iter()
                .map(|((task, label, seed), v)| {
                    let dirs: Vec<String> = v.iter().map(|p| p.parent().unwrap_or(p).display().to_string()).collect();
                    format!("cell ({task}, {label}) has seed {seed} {} times: {}", v.len(), dirs.join(" and "))
                })
                .collect();
            return Err(ReportError::Refused(format!(
                "{} (a seed counts once; remove the copies, or pass --dedupe to keep the newer of each)",
                lines.join("; ")
            )));
        }
        (false, true) => {
            let (kept, notes) = self::dedupe(runs);
            for n in notes {
                eprintln!("darl: --dedupe: {n}");
            }
            kept
        }
    };
    let mut bad = mixed_cells(&runs);
    bad.extend(mixed_rows(&runs));
    if !bad.is_empty() && !mixed {
        return Err(ReportError::Refused(format!(
            "{} (one cell averages seeds of one config on one dataset; use separate directories or labels, or pass --mixed)",
            bad.join("; ")
        )));
    }
    for b in &bad {
        eprintln!("darl: warning (--mixed): {b}");
    }
    Ok(runs)
}

/// All `eval.json` files below the `dirs` (any depth), read as one set of runs: a file reached
/// through two of them (or a directory named twice) counts once.
pub fn find_runs(dirs: &[PathBuf]) -> Result<Vec<(PathBuf, EvalSummary)>> {
    let mut out = Vec::new();
    let mut seen = std::collections::HashSet::new();
    let mut stack = dirs.to_vec();
    while let Some(d) = stack.pop() {
        let rd = std::fs::read_dir(&d).map_err(|e| input_err(&d, format!("cannot read: {e}")))?;
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.file_name().is_some_and(|n| n == "eval.json")
                && seen.insert(std::fs::canonicalize(&p).unwrap_or_else(|_| p.clone()))
            {
                let text = crate::fsx::read_to_string(&p)?;
                let s: EvalSummary =
                    serde_json::from_str(&text).map_err(|e| input_err(&p, format!("not a darl eval.json: {e}")))?;
                out.push((p, s));
            }
        }
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

/// Runs that one cell (task, label) would count twice: two run directories of the same seed,
/// whether copied (`cp -r`) or trained twice. One entry per (task, label, seed) with its run
/// directories, oldest `eval.json` first (modification time, then path).
pub fn duplicate_seeds(runs: &[(PathBuf, EvalSummary)]) -> Vec<((String, String, u64), Vec<PathBuf>)> {
    let mut by: BTreeMap<(String, String, u64), Vec<PathBuf>> = BTreeMap::new();
    for (p, s) in runs {
        by.entry((s.task.clone(), s.algo.clone(), s.seed)).or_default().push(p.clone());
    }
    let mtime = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    by.into_iter()
        .filter(|(_, v)| v.len() > 1)
        .map(|(k, mut v)| {
            v.sort_by(|a, b| mtime(a).cmp(&mtime(b)).then_with(|| a.cmp(b)));
            (k, v)
        })
        .collect()
}

/// `runs` with each duplicated seed ([`duplicate_seeds`]) reduced to its newest run; returns
/// the kept runs and one line per dropped run directory.
pub fn dedupe(runs: Vec<(PathBuf, EvalSummary)>) -> (Vec<(PathBuf, EvalSummary)>, Vec<String>) {
    let mut drop = std::collections::HashSet::new();
    let mut notes = Vec::new();
    for ((task, label, seed), v) in duplicate_seeds(&runs) {
        let keep = v.last().cloned().unwrap_or_default();
        for old in &v[..v.len() - 1] {
            notes.push(format!(
                "cell ({task}, {label}) seed {seed}: kept {} (newer), dropped {}",
                keep.parent().unwrap_or(&keep).display(),
                old.parent().unwrap_or(old).display()
            ));
            drop.insert(old.clone());
        }
    }
    (runs.into_iter().filter(|(p, _)| !drop.contains(p)).collect(), notes)
}

/// Why runs that `table` / `plot` would average into one cell (same task and label) are not
/// seeds of one experiment: their configs differ in a key other than the seed (read from each
/// run dir's `config.yaml`), or their budgets, dataset paths or dataset hashes differ. Returns
/// one line per offending cell; empty = consistent.
pub fn mixed_cells(runs: &[(PathBuf, EvalSummary)]) -> Vec<String> {
    let mut groups: BTreeMap<(String, String), Vec<&(PathBuf, EvalSummary)>> = BTreeMap::new();
    for r in runs {
        groups.entry((r.1.task.clone(), r.1.algo.clone())).or_default().push(r);
    }
    let config = |p: &Path| p.parent().and_then(|d| std::fs::read_to_string(d.join("config.yaml")).ok());
    let mut out = Vec::new();
    for ((task, algo), v) in groups {
        let (p0, s0) = v[0];
        let c0 = config(p0);
        for (p, s) in &v[1..] {
            let mut keys: Vec<String> = match (&c0, config(p)) {
                (Some(a), Some(b)) => {
                    crate::config::differing_keys(a, &b).into_iter().filter(|k| k != "seed").collect()
                }
                _ => Vec::new(),
            };
            let mut add = |k: &str| {
                if !keys.iter().any(|x| x == k) {
                    keys.push(k.into());
                }
            };
            if s.steps != s0.steps {
                add("train.steps");
            }
            if s.dataset != s0.dataset {
                add("dataset");
            }
            // The arrays' hash where both runs recorded one; else the file's bytes (runs from
            // before content hashes), which also differ when only the metadata does.
            let content = |s: &EvalSummary| s.provenance.as_ref().and_then(|p| p.dataset_content_sha256.clone());
            let file = |s: &EvalSummary| s.provenance.as_ref().and_then(|p| p.dataset_sha256.clone());
            match (content(s0), content(s), file(s0), file(s)) {
                (Some(a), Some(b), _, _) if a != b => add("dataset content (sha256 of the arrays)"),
                (Some(_), Some(_), _, _) => {} // same arrays: a file hash that differs is metadata
                (_, _, Some(a), Some(b)) if a != b => add("dataset file (sha256 of its bytes)"),
                _ => {}
            }
            if !keys.is_empty() {
                out.push(format!(
                    "cell ({task}, {algo}): {} and {} differ in {}",
                    p0.parent().unwrap_or(p0).display(),
                    p.parent().unwrap_or(p).display(),
                    keys.join(", ")
                ));
            }
        }
    }
    out
}

/// Rows (tasks) whose columns trained on different dataset contents: two runs of one task
/// with different recorded content hashes (`dataset_content_sha256`), in any columns — e.g.
/// darl on the recorded file and another column on a set regenerated on another CPU. Runs
/// without a content hash (made before it was recorded) are not compared. One line per row.
pub fn mixed_rows(runs: &[(PathBuf, EvalSummary)]) -> Vec<String> {
    let mut by_task: BTreeMap<String, BTreeMap<String, Vec<String>>> = BTreeMap::new();
    for (p, s) in runs {
        if let Some(h) = s.provenance.as_ref().and_then(|p| p.dataset_content_sha256.clone()) {
            let dir = p.parent().unwrap_or(p).display().to_string();
            by_task.entry(s.task.clone()).or_default().entry(h).or_default().push(format!("{} ({dir})", s.algo));
        }
    }
    by_task
        .into_iter()
        .filter(|(_, hs)| hs.len() > 1)
        .map(|(task, hs)| {
            let parts: Vec<String> = hs
                .iter()
                .map(|(h, rs)| {
                    format!("content {} in {}", &h[..12.min(h.len())], rs.first().cloned().unwrap_or_default())
                })
                .collect();
            format!("row {task}: its columns trained on {} different dataset contents: {}", hs.len(), parts.join("; "))
        })
        .collect()
}
