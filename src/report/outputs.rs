//! What `darl table` and `darl plot` make of run directories: the table text (or the
//! comparison of one column with the others) and the figures, each with its checks.
use std::path::{Path, PathBuf};

use super::{build_table, cell_runs, compare, render, ReportError, Result, TableFormat};

/// The score table of the runs under `dirs` ([`cell_runs`]: `dedupe`, `mixed`), or with
/// `compare` that column's verdicts against every other one (md or csv only).
pub fn table_text(
    dirs: &[PathBuf],
    format: TableFormat,
    paper: bool,
    compare: Option<&str>,
    dedupe: bool,
    mixed: bool,
) -> Result<String> {
    let runs = cell_runs(dirs, dedupe, mixed)?;
    let names = dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(", ");
    let table = build_table(&runs);
    let refused = |m: String| Err(ReportError::Refused(m));
    match compare {
        Some(base) if !table.algos.iter().any(|a| a == base) => {
            refused(format!("--compare {base}: no such column under {names} (columns: {})", table.algos.join(", ")))
        }
        Some(base) if table.algos.len() < 2 => {
            refused(format!("--compare {base}: {names} has no other column to compare with"))
        }
        Some(_) if paper || format == TableFormat::Latex => {
            refused("--compare writes md or csv, without --paper".into())
        }
        Some(base) => Ok(compare::render(&table, base, format == TableFormat::Csv)),
        None => Ok(render(&table, format, paper)),
    }
}

/// Which figures `darl plot` draws.
pub enum Figures<'a> {
    /// Learning curves, one figure per task.
    Curves,
    /// The drop-count figures of the darl runs.
    Drops,
    /// Each column's score change against column `base`, as bars.
    Ablation(&'a str),
}

/// Draws `figures` of the runs under `runs_dir` into `out` (default `runs_dir/plots`); the
/// lines to print: the ablation's rows, then each file written.
pub fn plot(
    runs_dir: &Path,
    out: Option<PathBuf>,
    figures: Figures<'_>,
    dedupe: bool,
    mixed: bool,
) -> Result<Vec<String>> {
    let runs = cell_runs(&[runs_dir.to_path_buf()], dedupe, mixed)?;
    let out = out.unwrap_or_else(|| runs_dir.join("plots"));
    let shown = |files: Vec<PathBuf>| files.iter().map(|f| f.display().to_string()).collect();
    match figures {
        Figures::Curves => Ok(shown(super::plot_curves(&runs, &out)?)),
        Figures::Drops => Ok(shown(super::drops::plot_drops(&runs, &out)?)),
        Figures::Ablation(base) => {
            crate::fsx::create_dir_all(&out)?;
            let file = out.join(format!("ablation-vs-{base}.png"));
            let rows = super::plot_ablation(&build_table(&runs), base, &file)?;
            let mut lines: Vec<String> = rows.iter().map(|(t, a, v)| format!("{t:<36} {a:<16} {v:+.1} %")).collect();
            lines.push(file.display().to_string());
            Ok(lines)
        }
    }
}
