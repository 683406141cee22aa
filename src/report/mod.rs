//! Results of many runs: score tables (Table 3/4 style, markdown/LaTeX/CSV, with the paper's
//! published numbers), the cells' comparisons, drop diagnostics, the README's result blocks, and
//! (in `plot`) learning-curve PNGs and Fig. 3's ablation bars.
mod cells;
pub mod compare;
pub mod context;
pub mod drops;
mod outputs;
mod plot;
pub mod readme;

pub use cells::{cell_runs, dedupe, duplicate_seeds, find_runs, mixed_cells, mixed_rows};
pub use outputs::{plot, table_text, Figures};
pub(crate) use plot::{draw_legend, font_available, PALETTE};
pub use plot::{plot_ablation, plot_curves};

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::runs::EvalSummary;
use crate::scores::mean_std;

/// Why a table, plot or README block cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error(transparent)]
    File(#[from] crate::fsx::PathError),
    /// An input file that is not what it should be (an eval.json, a metrics.csv, a table).
    #[error("{}: {message}", path.display())]
    Input { path: PathBuf, message: String },
    #[error("{}: cannot draw: {message}", path.display())]
    Plot { path: PathBuf, message: String },
    /// Nothing to report from the runs given.
    #[error("{0}")]
    Empty(String),
    /// Runs that cannot be averaged as they are (said with the fix).
    #[error("{0}")]
    Refused(String),
}

type Result<T, E = ReportError> = std::result::Result<T, E>;

fn input_err(path: &Path, message: impl std::fmt::Display) -> ReportError {
    ReportError::Input { path: path.to_path_buf(), message: message.to_string() }
}

/// A plotters failure while drawing `path`.
fn plot_err<E: std::fmt::Display>(path: &Path) -> impl FnOnce(E) -> ReportError + '_ {
    move |e| ReportError::Plot { path: path.to_path_buf(), message: e.to_string() }
}

/// One table cell: mean ± std over seeds of the last-10 and the best evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    pub last_mean: f64,
    pub last_std: f64,
    pub best_mean: f64,
    pub best_std: f64,
    pub seeds: usize,
    /// Normalised scores (true) or raw returns (tasks without D4RL references).
    pub normalized: bool,
    /// How far one evaluation scatters around its run's level: the root mean over seeds of
    /// the std of each seed's last 10 evaluations (the per-evaluation standard error, as far
    /// as `eval.json` shows it: episode returns are not stored). The verdict's floor.
    pub eval_noise: f64,
}

/// rows = tasks, columns = algorithms.
pub struct Table {
    pub algos: Vec<String>,
    pub rows: BTreeMap<String, BTreeMap<String, Cell>>,
    /// Tasks whose every run trained on the task's own D4RL file (`--paper` sets the published
    /// numbers beside these rows only; generated sets and other files are not D4RL's data).
    pub d4rl_rows: std::collections::BTreeSet<String>,
    /// Per task, what its runs trained on ([`row_data`]): the dataset's content hash and the
    /// matmul precision, e.g. `c9d697ec bf16`.
    pub data: BTreeMap<String, String>,
}

/// What a row's runs trained on: the first 8 hex digits of the dataset's content hash (the
/// arrays' sha256; `file 02bdac0c` — the file's bytes — for runs recorded before content
/// hashes; `?` without provenance) and the matmul precision, each set of distinct values
/// joined by `+` (a row on two contents or in two precisions shows both; a file hash beside a
/// content hash cannot be matched to it, so both show).
pub fn row_data(runs: &[&EvalSummary]) -> String {
    let mut hashes = std::collections::BTreeSet::new();
    let mut precisions = std::collections::BTreeSet::new();
    for s in runs {
        let p = s.provenance.as_ref();
        let short = |h: &str| h[..8.min(h.len())].to_string();
        hashes.insert(
            match (p.and_then(|p| p.dataset_content_sha256.as_deref()), p.and_then(|p| p.dataset_sha256.as_deref())) {
                (Some(c), _) => short(c),
                (None, Some(f)) => format!("file {}", short(f)),
                (None, None) => "?".into(),
            },
        );
        precisions.insert(p.map_or("?".to_string(), |p| p.precision.clone()));
    }
    let join = |v: std::collections::BTreeSet<String>| v.into_iter().collect::<Vec<_>>().join("+");
    format!("{} {}", join(hashes), join(precisions))
}

pub fn build_table(runs: &[(PathBuf, EvalSummary)]) -> Table {
    let mut groups: BTreeMap<(String, String), Vec<&EvalSummary>> = BTreeMap::new();
    for (_, s) in runs {
        groups.entry((s.task.clone(), s.algo.clone())).or_default().push(s);
    }
    let mut algos: Vec<String> = groups.keys().map(|(_, a)| a.clone()).collect();
    // Known algorithms in the paper's order, other labels (darl-eta1000, …) after them by name;
    // sorting by the full key puts equal labels side by side, so dedup leaves one column each.
    algos.sort_by(|a, b| (algo_order(a), a).cmp(&(algo_order(b), b)));
    algos.dedup();
    let mut rows: BTreeMap<String, BTreeMap<String, Cell>> = BTreeMap::new();
    let mut d4rl_rows: std::collections::BTreeSet<String> =
        groups.keys().map(|(t, _)| t.clone()).filter(|t| paper_row(t).is_some()).collect();
    for ((task, _), v) in &groups {
        if !v.iter().all(|s| crate::data::is_d4rl_file(task, Path::new(&s.dataset))) {
            d4rl_rows.remove(task);
        }
    }
    let mut by_task: BTreeMap<&str, Vec<&EvalSummary>> = BTreeMap::new();
    for (_, s) in runs {
        by_task.entry(&s.task).or_default().push(s);
    }
    let data = by_task.into_iter().map(|(t, v)| (t.to_string(), row_data(&v))).collect();
    for ((task, algo), v) in groups {
        let normalized = v.iter().all(|s| s.last10_score.is_some());
        let pick = |s: &EvalSummary, last: bool| match (normalized, last) {
            (true, true) => s.last10_score.unwrap_or(f64::NAN),
            (true, false) => s.best_score.unwrap_or(f64::NAN),
            (false, true) => s.last10_return,
            (false, false) => s.best_return,
        };
        let last: Vec<f64> = v.iter().map(|s| pick(s, true)).collect();
        let best: Vec<f64> = v.iter().map(|s| pick(s, false)).collect();
        let (lm, ls) = mean_std(&last);
        let (bm, bs) = mean_std(&best);
        let eval_noise = eval_noise(&v, normalized);
        rows.entry(task).or_default().insert(
            algo,
            Cell { last_mean: lm, last_std: ls, best_mean: bm, best_std: bs, seeds: v.len(), normalized, eval_noise },
        );
    }
    Table { algos, rows, d4rl_rows, data }
}

/// [`Cell::eval_noise`]: sqrt of the mean over seeds of the variance of each seed's last 10
/// evaluations (0 where no seed has two).
fn eval_noise(v: &[&EvalSummary], normalized: bool) -> f64 {
    let vars: Vec<f64> = v
        .iter()
        .filter_map(|s| {
            let xs: Vec<f64> =
                s.evals.iter().filter_map(|e| if normalized { e.score_mean } else { Some(e.return_mean) }).collect();
            let tail = &xs[xs.len().saturating_sub(10)..];
            (tail.len() >= 2).then(|| mean_std(tail).1.powi(2))
        })
        .collect();
    if vars.is_empty() {
        0.0
    } else {
        (vars.iter().sum::<f64>() / vars.len() as f64).sqrt()
    }
}

fn algo_order(a: &str) -> usize {
    ["bc", "td3bc", "cql", "iql", "tqc", "n-darl", "darl"].iter().position(|x| *x == a).unwrap_or(99)
}

/// The paper's published numbers: (column, value) per task of Table 3 and Table 4.
pub fn paper_row(task: &str) -> Option<(&'static str, Vec<(&'static str, &'static str)>)> {
    let base = task.trim_end_matches("-v2").trim_end_matches("-v1").trim_end_matches("-gen");
    let t3 = ["BEAR", "BRAC", "UWAC", "TD3BC", "CQL", "IQL", "DARL"];
    let t4 = ["BC", "BEAR", "CQL", "DARL"];
    let row: (&str, &[&str]) = match base {
        "halfcheetah-random" => ("3", &["12.6±1.0", "24.3±0.7", "2.3±0.0", "11.7±1.3", "31.3±3.5", "-", "32.4±2.2"]),
        "halfcheetah-medium" => {
            ("3", &["42.8±0.1", "51.9±0.3", "43.7±0.4", "48.8±0.2", "46.9±0.4", "47.4±0.2", "69.8±3.8"])
        }
        "halfcheetah-expert" => ("3", &["92.6±0.6", "39.0±13.8", "94.7±1.1", "93.4±4.2", "97.3±1.1", "-", "98.9±4.0"]),
        "halfcheetah-medium-expert" => {
            ("3", &["45.7±4.2", "52.3±0.1", "47.0±6.0", "87.3±1.8", "95.0±1.4", "86.7±5.3", "95.7±3.6"])
        }
        "halfcheetah-medium-replay" => {
            ("3", &["39.4±0.8", "48.6±0.4", "38.9±1.1", "44.8±0.3", "45.3±0.3", "44.2±1.2", "59.6±3.3"])
        }
        "hopper-random" => ("3", &["3.6±3.6", "8.1±0.6", "2.6±0.3", "8.3±0.4", "5.3±0.6", "-", "32.3±2.9"]),
        "hopper-medium" => ("3", &["55.3±3.2", "77.8±6.1", "52.6±4.0", "58.5±0.7", "61.9±6.4", "66.2±5.7", "63.7±2.6"]),
        "hopper-expert" => ("3", &["39.4±20.5", "78.1±52.3", "111.0±0.8", "110.1±0.1", "106.5±9.1", "-", "108±1.3"]),
        "hopper-medium-expert" => {
            ("3", &["66.2±8.5", "81.3±8.0", "54.8±3.2", "99.5±5.1", "96.9±15.1", "91.5±14.3", "110.6±0.7"])
        }
        "hopper-medium-replay" => {
            ("3", &["57.7±16.5", "62.7±30.4", "31.1±14.8", "60.3±13.7", "86.3±7.3", "94.7±8.6", "96.7±6.9"])
        }
        "walker2d-random" => ("3", &["4.3±1.2", "1.3±1.4", "1.5±0.3", "0.8±0.5", "5.4±1.7", "-", "21.7±2.7"]),
        "walker2d-medium" => {
            ("3", &["59.8±40.0", "59.7±39.9", "66.0±9.0", "84.2±0.2", "79.5±3.2", "78.3±8.7", "84.5±0.2"])
        }
        "walker2d-expert" => {
            ("3", &["110.1±0.6", "55.2±62.2", "108.4±0.5", "110.9±0.2", "109.3±0.1", "-", "111.2±0.4"])
        }
        "walker2d-medium-expert" => {
            ("3", &["107.0±2.9", "9.3±18.9", "85.7±14.0", "110.4±0.2", "109.1±0.2", "109.6±1.0", "110±0.6"])
        }
        "walker2d-medium-replay" => {
            ("3", &["12.2±4.7", "40.1±47.9", "27.1±9.6", "73.7±7.4", "76.8±10.0", "73.8±7.1", "99.4±4.1"])
        }
        "pen-human" => ("4", &["25.8", "-1.0", "55.8", "70.4±8.2"]),
        "hammer-human" => ("4", &["3.1", "0.3", "2.1", "3.2±1.1"]),
        "door-human" => ("4", &["2.8", "-0.3", "9.1", "2.3±0.3"]),
        "relocate-human" => ("4", &["0.0", "-0.3", "0.35", "0.2±0.0"]),
        "pen-cloned" => ("4", &["38.3", "26.5", "40.3", "41.6±4.7"]),
        "hammer-cloned" => ("4", &["0.7", "0.3", "5.7", "0.4±0.1"]),
        "door-cloned" => ("4", &["0.0", "-0.1", "3.5", "3.5±0.7"]),
        "relocate-cloned" => ("4", &["0.1", "-0.3", "-0.1", "0.0±0.0"]),
        _ => return None,
    };
    let cols: &[&'static str] = if row.0 == "3" { &t3 } else { &t4 };
    Some((if row.0 == "3" { "Table 3" } else { "Table 4" }, cols.iter().copied().zip(row.1.iter().copied()).collect()))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TableFormat {
    Md,
    Latex,
    Csv,
}

/// Renders the table. Cells read "last ± std / best ± std (n)"; the best last-10 mean of a
/// row is bold when every cell of the row has at least [`compare::MIN_SEEDS`] seeds (no
/// ranking from fewer), and a table with such cells ends with a line naming them (md, and as a
/// comment in LaTeX). With `paper`, the published columns follow, labelled as such.
pub fn render(t: &Table, format: TableFormat, paper: bool) -> String {
    let paper_cols: Vec<&str> = if paper {
        let mut v: Vec<&str> = Vec::new();
        for task in t.rows.keys().filter(|k| t.d4rl_rows.contains(*k)) {
            if let Some((_, cols)) = paper_row(task) {
                for (c, _) in cols {
                    if !v.contains(&c) {
                        v.push(c);
                    }
                }
            }
        }
        v
    } else {
        vec![]
    };
    let fmt_cell = |c: &Cell, bold: bool, latex: bool| {
        let core =
            format!("{:.1} ± {:.1} / {:.1} ± {:.1} (n={})", c.last_mean, c.last_std, c.best_mean, c.best_std, c.seeds);
        let core = if latex { core.replace('±', "$\\pm$") } else { core };
        match (bold, latex) {
            (true, false) => format!("**{core}**"),
            (true, true) => format!("\\textbf{{{core}}}"),
            _ => core,
        }
    };
    let mut out = String::new();
    let header: Vec<String> = std::iter::once("task".to_string())
        .chain(t.algos.iter().cloned())
        .chain(paper_cols.iter().map(|c| format!("{c} (paper)")))
        .chain((format == TableFormat::Md).then(|| "data".to_string()))
        .collect();
    match format {
        TableFormat::Md => {
            out.push_str("Cells: last-10-evaluation mean ± std / best evaluation mean ± std over seeds (n); normalised D4RL scores, or raw returns for tasks without references. Bold: best last-10 mean in the row, in rows whose every cell has n ≥ 3. \"(paper)\" columns are the published numbers of the DARL paper on the real D4RL data, shown only for rows whose runs all trained on that task's D4RL file. data: the first 8 hex digits of the sha256 of the dataset's arrays that the row's runs trained on (`file …`: of the file's bytes, for runs recorded before content hashes; `?`: runs recorded before provenance) and their matmul precision; values joined by + differ: two contents or precisions, or a content hash beside the file hash of runs that recorded only that (the same arrays or not: the record cannot say).\n\n");
            out.push_str(&format!("| {} |\n", header.join(" | ")));
            out.push_str(&format!("|{}\n", " --- |".repeat(header.len())));
        }
        TableFormat::Latex => {
            out.push_str(&format!("\\begin{{tabular}}{{l{}}}\n\\hline\n", "c".repeat(header.len() - 1)));
            out.push_str(&format!("{} \\\\\n\\hline\n", header.join(" & ")));
        }
        TableFormat::Csv => {
            let mut h = vec!["task".to_string()];
            for a in &t.algos {
                for k in ["last_mean", "last_std", "best_mean", "best_std", "seeds"] {
                    h.push(format!("{a}_{k}"));
                }
            }
            h.extend(paper_cols.iter().map(|c| format!("paper_{c}")));
            h.push("data".into());
            out.push_str(&format!("{}\n", h.join(",")));
        }
    }
    for (task, cells) in &t.rows {
        let best = cells.values().map(|c| c.last_mean).fold(f64::NEG_INFINITY, f64::max);
        let ranked = cells.len() > 1 && cells.values().all(|c| c.seeds >= compare::MIN_SEEDS);
        let pub_row =
            if t.d4rl_rows.contains(task) { paper_row(task).map(|(_, v)| v).unwrap_or_default() } else { Vec::new() };
        let pub_val = |c: &str| pub_row.iter().find(|(k, _)| *k == c).map(|(_, v)| *v).unwrap_or("-");
        match format {
            TableFormat::Csv => {
                let mut f = vec![task.clone()];
                for a in &t.algos {
                    match cells.get(a) {
                        Some(c) => f.extend(
                            [c.last_mean, c.last_std, c.best_mean, c.best_std]
                                .iter()
                                .map(|x| format!("{x}"))
                                .chain([c.seeds.to_string()]),
                        ),
                        None => f.extend(std::iter::repeat_n(String::new(), 5)),
                    }
                }
                f.extend(paper_cols.iter().map(|c| pub_val(c).to_string()));
                f.push(t.data.get(task).cloned().unwrap_or_default());
                out.push_str(&format!("{}\n", f.join(",")));
            }
            _ => {
                let latex = format == TableFormat::Latex;
                let mut f = vec![if latex { task.replace('_', "\\_") } else { task.clone() }];
                for a in &t.algos {
                    f.push(match cells.get(a) {
                        Some(c) => fmt_cell(c, ranked && c.last_mean == best, latex),
                        None => "-".into(),
                    });
                }
                f.extend(paper_cols.iter().map(|c| {
                    if latex {
                        pub_val(c).replace('±', "$\\pm$")
                    } else {
                        pub_val(c).to_string()
                    }
                }));
                if !latex {
                    f.push(t.data.get(task).cloned().unwrap_or_default());
                }
                if latex {
                    out.push_str(&format!("{} \\\\\n", f.join(" & ")));
                } else {
                    out.push_str(&format!("| {} |\n", f.join(" | ")));
                }
            }
        }
    }
    if format == TableFormat::Latex {
        out.push_str("\\hline\n\\end{tabular}\n");
    }
    if let Some(note) = few_seeds_note(t) {
        match format {
            TableFormat::Md => out.push_str(&format!("\n{note}\n")),
            TableFormat::Latex => out.push_str(&format!("% {note}\n")),
            TableFormat::Csv => {}
        }
    }
    out
}

/// The line a table with cells of fewer than [`compare::MIN_SEEDS`] seeds ends with, naming
/// them; `None` when every cell has enough.
pub fn few_seeds_note(t: &Table) -> Option<String> {
    let few: Vec<String> = t
        .rows
        .iter()
        .flat_map(|(task, cells)| {
            cells
                .iter()
                .filter(|(_, c)| c.seeds < compare::MIN_SEEDS)
                .map(move |(a, c)| format!("{a} on {task} (n={})", c.seeds))
        })
        .collect();
    if few.is_empty() {
        return None;
    }
    let n1 = t.rows.values().flat_map(|r| r.values()).all(|c| c.seeds == 1 || c.seeds >= compare::MIN_SEEDS);
    let why = if n1 { "no ranking from one seed" } else { "no ranking from fewer than 3 seeds" };
    Some(format!("n < {}: {}: {why}, so those rows have no bold cell.", compare::MIN_SEEDS, few.join(", ")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runs::EvalRecord;

    fn run(task: &str, algo: &str, seed: u64, last10: f64, best: f64) -> (PathBuf, EvalSummary) {
        let evals = vec![
            EvalRecord { step: 10, return_mean: 1.0, score_mean: Some(last10 - 1.0) },
            EvalRecord { step: 20, return_mean: 2.0, score_mean: Some(last10 + 1.0) },
        ];
        (
            PathBuf::from(format!("{task}/{algo}/{seed}/eval.json")),
            EvalSummary {
                task: task.into(),
                algo: algo.into(),
                seed,
                steps: 20,
                // D4RL's file name for the task (hopper-medium-v2 → hopper_medium-v2.hdf5).
                dataset: format!("/d4rl/{}.hdf5", task.replacen('-', "_", 1)),
                final_score: Some(last10),
                last10_score: Some(last10),
                best_score: Some(best),
                final_return: 0.0,
                last10_return: 0.0,
                best_return: 0.0,
                evals,
                wall_s: 1.0,
                steps_per_s: 1.0,
                wall_from_step: 0,
                provenance: None,
            },
        )
    }

    fn runs() -> Vec<(PathBuf, EvalSummary)> {
        vec![
            run("hopper-medium-v2", "darl", 0, 60.0, 70.0),
            run("hopper-medium-v2", "darl", 1, 64.0, 74.0),
            run("hopper-medium-v2", "td3bc", 0, 50.0, 55.0),
            run("walker2d-random-v2", "darl", 0, 5.0, 6.0),
        ]
    }

    /// A seed reached through two run directories is found, and `dedupe` keeps one per seed.
    #[test]
    fn a_seed_counted_twice_is_found_and_deduped() {
        let mut rs = runs();
        assert!(duplicate_seeds(&rs).is_empty());
        let mut copy = run("hopper-medium-v2", "darl", 1, 90.0, 95.0);
        copy.0 = PathBuf::from("copy/eval.json");
        rs.push(copy);
        let d = duplicate_seeds(&rs);
        assert_eq!(d.len(), 1);
        assert_eq!(d[0].0, ("hopper-medium-v2".to_string(), "darl".to_string(), 1));
        assert_eq!(d[0].1.len(), 2);
        let (kept, notes) = dedupe(rs);
        assert_eq!((kept.len(), notes.len()), (4, 1), "{notes:?}");
        assert_eq!(build_table(&kept).rows["hopper-medium-v2"]["darl"].seeds, 2);
    }

    /// The noise a cell carries: the root mean over seeds of each seed's last-10 std.
    #[test]
    fn eval_noise_is_the_rms_of_the_seeds_last_10_stds() {
        let with = |seed: u64, scores: &[f64]| {
            let mut r = run("t", "a", seed, 0.0, 0.0);
            r.1.evals = scores
                .iter()
                .enumerate()
                .map(|(i, &s)| EvalRecord { step: i as u64, return_mean: s * 10.0, score_mean: Some(s) })
                .collect();
            r
        };
        // Seed 0: 12 evals, the first two outside the last 10 (which alternate 1, 3: std 1).
        // Seed 1: 10 evals alternating 5, 8: std 1.5. RMS = sqrt((1 + 2.25) / 2).
        let s0 = with(0, &[100.0, -50.0, 1.0, 3.0, 1.0, 3.0, 1.0, 3.0, 1.0, 3.0, 1.0, 3.0]);
        let s1 = with(1, &[5.0, 8.0, 5.0, 8.0, 5.0, 8.0, 5.0, 8.0, 5.0, 8.0]);
        let c = &build_table(&[s0, s1]).rows["t"]["a"];
        assert!((c.eval_noise - (3.25f64 / 2.0).sqrt()).abs() < 1e-12, "{}", c.eval_noise);
    }

    #[test]
    fn cells_are_mean_and_std_over_seeds() {
        let t = build_table(&runs());
        let c = &t.rows["hopper-medium-v2"]["darl"];
        assert_eq!(c.seeds, 2);
        assert!((c.last_mean - 62.0).abs() < 1e-12 && (c.last_std - 2.0).abs() < 1e-12);
        assert!((c.best_mean - 72.0).abs() < 1e-12 && (c.best_std - 2.0).abs() < 1e-12);
        assert_eq!(t.algos, vec!["td3bc".to_string(), "darl".to_string()]);
    }

    #[test]
    fn markdown_bolds_the_row_best_and_adds_paper_columns() {
        // With 3 seeds in every cell the row's best last-10 mean is bold, and no note follows.
        let mut three: Vec<_> = runs().into_iter().filter(|r| r.1.task == "hopper-medium-v2").collect();
        three.push(run("hopper-medium-v2", "darl", 2, 62.0, 72.0));
        three.extend((1..3).map(|s| run("hopper-medium-v2", "td3bc", s, 50.0, 55.0)));
        let md = render(&build_table(&three), TableFormat::Md, false);
        assert!(md.contains("**62.0 ± 1.6 / 72.0 ± 1.6 (n=3)**"), "{md}");
        assert!(md.contains("| 50.0 ± 0.0 / 55.0 ± 0.0 (n=3) |") && !md.contains("n < 3"), "{md}");
        // With fewer than 3 seeds in a cell the row is not ranked, and the table says which cells.
        let md = render(&build_table(&runs()), TableFormat::Md, true);
        assert!(md.contains("| 62.0 ± 2.0 / 72.0 ± 2.0 (n=2) |") && !md.contains("**"), "{md}");
        assert!(md.contains("| 50.0 ± 0.0 / 55.0 ± 0.0 (n=1) |"), "{md}");
        assert!(
            md.contains("n < 3: darl on hopper-medium-v2 (n=2), td3bc on hopper-medium-v2 (n=1), darl on walker2d-random-v2 (n=1): no ranking from fewer than 3 seeds"),
            "{md}"
        );
        assert!(md.contains("DARL (paper)") && md.contains("63.7±2.6"), "{md}");
        // The same runs on a generated set (or any other file) get no published numbers.
        let generated: Vec<_> = runs()
            .into_iter()
            .map(|(p, mut s)| {
                s.dataset = "data/hopper-medium-gen-v2.hdf5".into();
                (p, s)
            })
            .collect();
        let md = render(&build_table(&generated), TableFormat::Md, true);
        assert!(!md.contains("(paper)|") && !md.contains("63.7±2.6"), "{md}");
    }

    #[test]
    fn cells_that_mix_budgets_or_configs_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let mut rs = Vec::new();
        for (seed, steps, lr) in [(0u64, 20u64, "0.0003"), (1, 20, "0.0003"), (2, 300, "0.0003"), (3, 20, "0.001")] {
            let (_, mut s) = run("hopper-medium-v2", "darl", seed, 60.0, 70.0);
            s.steps = steps;
            let d = dir.path().join(format!("s{seed}"));
            std::fs::create_dir_all(&d).unwrap();
            std::fs::write(d.join("config.yaml"), format!("algo: darl\nseed: {seed}\nactor:\n  lr: {lr}\n")).unwrap();
            rs.push((d.join("eval.json"), s));
        }
        assert!(mixed_cells(&rs[..2]).is_empty(), "seeds only differ in the seed");
        let m = mixed_cells(&rs);
        assert_eq!(m.len(), 2, "{m:?}");
        assert!(m[0].contains("train.steps") && m[0].contains("s2"), "{m:?}");
        assert!(m[1].contains("actor.lr") && m[1].contains("s3"), "{m:?}");
    }

    #[test]
    fn each_label_is_one_column_even_when_tasks_have_different_labels() {
        // fig4-gen's shape: darl-eta100 on three tasks, darl-eta1000 on one task in between.
        let mut rs = Vec::new();
        for task in ["a-random-gen-v2", "b-medium-replay-gen-v2", "c-random-gen-v2"] {
            rs.push(run(task, "darl-eta100", 0, 10.0, 12.0));
        }
        rs.push(run("b-medium-replay-gen-v2", "darl-eta1000", 0, 20.0, 22.0));
        rs.push(run("b-medium-replay-gen-v2", "darl", 0, 15.0, 16.0));
        rs.push(run("a-random-gen-v2", "td3bc", 0, 5.0, 6.0));
        let t = build_table(&rs);
        assert_eq!(t.algos, ["td3bc", "darl", "darl-eta100", "darl-eta1000"]);
        let md = render(&t, TableFormat::Md, false);
        let header = md.lines().find(|l| l.starts_with("| task")).unwrap();
        assert_eq!(header.matches("darl-eta100 |").count(), 1, "{header}");
    }

    #[test]
    fn cells_compare_dataset_contents_and_fall_back_to_file_hashes() {
        let prov = |content: Option<&str>, file: &str| {
            let mut p = crate::provenance::Provenance::here(tch::Device::Cpu, crate::config::Precision::Fp32);
            p.dataset_content_sha256 = content.map(String::from);
            p.dataset_sha256 = Some(file.into());
            Some(p)
        };
        let cell = |provs: Vec<Option<crate::provenance::Provenance>>| {
            let rs: Vec<_> = provs
                .into_iter()
                .enumerate()
                .map(|(seed, p)| {
                    let (path, mut s) = run("hopper-random-gen-v2", "darl", seed as u64, 30.0, 31.0);
                    s.provenance = p;
                    (path, s)
                })
                .collect();
            mixed_cells(&rs)
        };
        // Same arrays in two files whose bytes differ (metadata): one cell.
        assert!(cell(vec![prov(Some("c1"), "f1"), prov(Some("c1"), "f2")]).is_empty());
        // Different arrays: named, even when the files' hashes happen to agree.
        let m = cell(vec![prov(Some("c1"), "f1"), prov(Some("c2"), "f1")]);
        assert!(m.len() == 1 && m[0].contains("dataset content"), "{m:?}");
        // A run without a content hash (older eval.json): the file hashes decide.
        let m = cell(vec![prov(None, "f1"), prov(Some("c1"), "f2")]);
        assert!(m.len() == 1 && m[0].contains("dataset file"), "{m:?}");
        assert!(cell(vec![prov(None, "f1"), prov(Some("c1"), "f1")]).is_empty());
        assert!(cell(vec![None, prov(Some("c1"), "f1")]).is_empty(), "no provenance: nothing to compare");
    }

    /// A row whose columns trained on different dataset contents is named (one cell each, so
    /// `mixed_cells` sees nothing); the same contents in every column, or a run without a
    /// content hash, raise nothing.
    #[test]
    fn rows_whose_columns_trained_on_different_data_are_named() {
        let with = |algo: &str, content: Option<&str>| {
            let (p, mut s) = run("hopper-medium-replay-gen-v2", algo, 0, 30.0, 31.0);
            let mut pv = crate::provenance::Provenance::here(tch::Device::Cpu, crate::config::Precision::Fp32);
            pv.dataset_content_sha256 = content.map(String::from);
            s.provenance = Some(pv);
            (p, s)
        };
        let same = vec![with("darl", Some("c1")), with("tqc-matched", Some("c1")), with("td3bc", None)];
        assert!(mixed_rows(&same).is_empty() && mixed_cells(&same).is_empty());
        let other = vec![with("darl", Some("c1")), with("tqc-matched", Some("c2"))];
        assert!(mixed_cells(&other).is_empty(), "each cell alone is consistent");
        let m = mixed_rows(&other);
        assert!(m.len() == 1 && m[0].contains("hopper-medium-replay-gen-v2") && m[0].contains("2 different"), "{m:?}");
    }

    /// Each row says what its runs trained on: one content hash and precision, both values
    /// where a row mixes them, the file hash for runs recorded before content hashes.
    #[test]
    fn rows_name_their_dataset_content_and_precision() {
        let with = |task: &str, algo: &str, content: Option<&str>, file: &str, bf16: bool| {
            let (p, mut s) = run(task, algo, 0, 30.0, 31.0);
            let prec = if bf16 { crate::config::Precision::Bf16 } else { crate::config::Precision::Fp32 };
            let mut pv = crate::provenance::Provenance::here(tch::Device::Cpu, prec);
            pv.dataset_content_sha256 = content.map(String::from);
            pv.dataset_sha256 = Some(file.into());
            s.provenance = Some(pv);
            (p, s)
        };
        let rs = vec![
            with("hopper-x", "darl", Some("c9d697ec8019e300"), "aaaa1111bbbb", true),
            with("hopper-x", "td3bc", Some("c9d697ec8019e300"), "ffff0000", true),
            with("walker-x", "darl", Some("0e466c67ae8b"), "1", true),
            with("walker-x", "bc", Some("3274fcc4532e"), "2", false),
            with("cheetah-x", "bc", None, "02bdac0c88c42b14", false),
        ];
        let t = build_table(&rs);
        assert_eq!(t.data["hopper-x"], "c9d697ec bf16", "one file's arrays, the file hashes differ");
        assert_eq!(t.data["walker-x"], "0e466c67+3274fcc4 bf16+fp32");
        assert_eq!(t.data["cheetah-x"], "file 02bdac0c fp32");
        let md = render(&t, TableFormat::Md, false);
        assert!(md.contains("| task | bc | td3bc | darl | data |"), "{md}");
        assert!(md.contains("| c9d697ec bf16 |\n"), "{md}");
        let csv = render(&t, TableFormat::Csv, false);
        assert!(csv.lines().next().unwrap().ends_with(",data"), "{csv}");
        assert!(csv.contains(",file 02bdac0c fp32\n"), "{csv}");
        assert!(!render(&t, TableFormat::Latex, false).contains("c9d697ec"), "LaTeX keeps the paper's columns");
    }

    #[test]
    fn latex_is_a_balanced_tabular_with_one_row_per_task() {
        let tex = render(&build_table(&runs()), TableFormat::Latex, false);
        assert_eq!(tex.matches("\\begin{tabular}").count(), 1);
        assert_eq!(tex.matches("\\end{tabular}").count(), 1);
        let body: Vec<&str> = tex.lines().filter(|l| l.ends_with("\\\\") && !l.starts_with("task")).collect();
        assert_eq!(body.len(), 2, "{tex}");
        let cols = tex.lines().next().unwrap().matches('c').count() + 1; // l + c…
        for l in &body {
            assert_eq!(l.matches(" & ").count() + 1, cols, "{l}");
        }
        assert_eq!(tex.matches('{').count(), tex.matches('}').count());
    }

    #[test]
    fn plots_one_png_per_task() {
        let dir = std::env::temp_dir().join(format!("darl-plot-{}", std::process::id()));
        let files = plot_curves(&runs(), &dir).unwrap();
        assert_eq!(files.len(), 2);
        for f in &files {
            let bytes = std::fs::read(f).unwrap();
            assert_eq!(&bytes[1..4], b"PNG");
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
