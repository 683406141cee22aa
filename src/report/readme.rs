//! Generated README tables: blocks between `<!-- results: PATH -->` and `<!-- /results -->` in
//! README.md and results/README.md are rewritten from the committed result file PATH
//! (relative to the project root): a `table.csv` (`darl table --format csv`) is rendered as a
//! markdown table, a `.md` file's first table is copied without its "(paper)" columns. `darl readme` writes
//! them; `darl readme --check` (the test `readme_tables_match_results`) fails when a block
//! differs from what would be written.
use std::path::Path;

use anyhow::{bail, Context, Result};

const OPEN: &str = "<!-- results: ";
const CLOSE: &str = "<!-- /results -->";

/// The markdown of one block's source file.
pub fn render_source(root: &Path, rel: &str) -> Result<String> {
    let path = root.join(rel);
    let text = std::fs::read_to_string(&path).with_context(|| format!("{}: cannot read", path.display()))?;
    if rel.ends_with(".csv") {
        from_csv(&text).with_context(|| format!("{}: not a `darl table --format csv` file", path.display()))
    } else if rel.ends_with(".md") {
        Ok(from_md(&text))
    } else {
        bail!("{rel}: a results block reads a table.csv or a table.md")
    }
}

/// `task, <algo>_last_mean, _last_std, _best_mean, _best_std, _seeds, …, paper_*` → one row per
/// task, one column per algorithm ("last ± std / best ± std (n)", the row's best last-10 bold).
fn from_csv(text: &str) -> Result<String> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().context("empty")?.split(',').collect();
    let algos: Vec<&str> = header.iter().filter_map(|h| h.strip_suffix("_last_mean")).collect();
    if header.first() != Some(&"task") || algos.is_empty() {
        bail!("no task / <algo>_last_mean columns");
    }
    let col = |name: String| header.iter().position(|h| *h == name);
    let mut out = format!("| task | {} |\n|{}\n", algos.join(" | "), " --- |".repeat(algos.len() + 1));
    for line in lines.filter(|l| !l.trim().is_empty()) {
        let f: Vec<&str> = line.split(',').collect();
        let get = |a: &str, k: &str| -> Option<f64> { col(format!("{a}_{k}")).and_then(|i| f.get(i)?.parse().ok()) };
        let best = algos.iter().filter_map(|a| get(a, "last_mean")).fold(f64::NEG_INFINITY, f64::max);
        let present = algos.iter().filter(|a| get(a, "last_mean").is_some()).count();
        let cells: Vec<String> = algos
            .iter()
            .map(|a| {
                match (
                    get(a, "last_mean"),
                    get(a, "last_std"),
                    get(a, "best_mean"),
                    get(a, "best_std"),
                    get(a, "seeds"),
                ) {
                    (Some(lm), Some(ls), Some(bm), Some(bs), Some(n)) => {
                        let c = format!("{lm:.1} ± {ls:.1} / {bm:.1} ± {bs:.1} (n={n})");
                        if lm == best && present > 1 {
                            format!("**{c}**")
                        } else {
                            c
                        }
                    }
                    _ => "-".into(),
                }
            })
            .collect();
        out += &format!("| {} | {} |\n", f[0], cells.join(" | "));
    }
    Ok(out)
}

/// The first table of a markdown file (a `darl table` file, a bench report), without its
/// "(paper)" columns.
fn from_md(text: &str) -> String {
    let rows: Vec<Vec<String>> = text
        .lines()
        .skip_while(|l| !l.trim_start().starts_with('|'))
        .take_while(|l| l.trim_start().starts_with('|'))
        .map(|l| l.trim().trim_matches('|').split('|').map(|c| c.trim().to_string()).collect())
        .collect();
    let Some(head) = rows.first() else { return String::new() };
    let keep: Vec<usize> = (0..head.len()).filter(|&i| !head[i].ends_with("(paper)")).collect();
    rows.iter()
        .map(|r| {
            format!(
                "| {} |\n",
                keep.iter().map(|&i| r.get(i).map_or("", |s| s.as_str())).collect::<Vec<_>>().join(" | ")
            )
        })
        .collect()
}

/// `text` with every results block rewritten from its source.
pub fn rewrite(text: &str, root: &Path) -> Result<String> {
    let mut out = String::new();
    let mut rest = text;
    while let Some(i) = rest.find(OPEN) {
        let after = &rest[i + OPEN.len()..];
        let end_tag = after.find("-->").context("an unclosed `<!-- results:` marker")?;
        let rel = after[..end_tag].trim().to_string();
        let body_start = i + OPEN.len() + end_tag + 3;
        let close = rest[body_start..].find(CLOSE).with_context(|| format!("block {rel}: no `{CLOSE}`"))?;
        out += &rest[..body_start];
        out += "\n";
        out += &render_source(root, &rel)?;
        rest = &rest[body_start + close..];
    }
    out += rest;
    Ok(out)
}

/// The files whose blocks `darl readme` maintains.
pub const FILES: [&str; 2] = ["README.md", "results/README.md"];

/// Rewrites (or with `check`, compares) the blocks of [`FILES`] under `root`. Returns the files
/// that changed (or would change).
pub fn update(root: &Path, check: bool) -> Result<Vec<String>> {
    let mut changed = Vec::new();
    for f in FILES {
        let p = root.join(f);
        let text = std::fs::read_to_string(&p).with_context(|| format!("{}: cannot read", p.display()))?;
        let new = rewrite(&text, root).with_context(|| format!("{}", p.display()))?;
        if new != text {
            changed.push(f.to_string());
            if !check {
                std::fs::write(&p, new).with_context(|| format!("cannot write {}", p.display()))?;
            }
        }
    }
    Ok(changed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_are_rewritten_from_csv_and_md_sources() {
        let dir = tempfile::tempdir().unwrap();
        let csv = "task,bc_last_mean,bc_last_std,bc_best_mean,bc_best_std,bc_seeds,darl_last_mean,darl_last_std,darl_best_mean,darl_best_std,darl_seeds\n\
                   hopper-x,4.04,0.4,6.7,0.6,3,5.96,0.1,7.5,0.1,3\n";
        std::fs::write(dir.path().join("t.csv"), csv).unwrap();
        std::fs::write(
            dir.path().join("t.md"),
            "Cells: …\n\n| task | bc | DARL (paper) |\n| --- | --- | --- |\n| h | 1.0 | 32.3 |\n\nA second table:\n\n| x | y |\n| --- | --- |\n| 9 | 8 |\n",
        )
        .unwrap();
        let text =
            "a\n<!-- results: t.csv -->\nstale\n<!-- /results -->\nb\n<!-- results: t.md -->\n<!-- /results -->\n";
        let new = rewrite(text, dir.path()).unwrap();
        assert!(new.contains("| hopper-x | 4.0 ± 0.4 / 6.7 ± 0.6 (n=3) | **6.0 ± 0.1 / 7.5 ± 0.1 (n=3)** |"), "{new}");
        assert!(!new.contains("stale") && new.starts_with("a\n") && new.contains("<!-- /results -->\nb\n"), "{new}");
        assert!(new.contains("| task | bc |\n") && !new.contains("32.3"), "{new}");
        assert!(!new.contains("| 9 | 8 |"), "only the first table of a .md: {new}");
        // Idempotent.
        assert_eq!(rewrite(&new, dir.path()).unwrap(), new);
        assert!(rewrite("<!-- results: t.csv -->\n", dir.path()).is_err());
    }
}
