//! Generated README tables: blocks between `<!-- results: PATH -->` and `<!-- /results -->` in
//! README.md and results/README.md are rewritten from the committed result file PATH
//! (relative to the project root): a `table.csv` (`darl table --format csv`) is rendered as a
//! markdown table, a `.md` file's first table is copied without its "(paper)" columns, and the
//! JSON of `darl toy --json` and `darl noise --json` becomes a small table of its measured
//! numbers (so the README types none of them; `darl ood` writes its own .md table). `darl readme` writes
//! them; `darl readme --check` (the test `readme_tables_match_results`) fails when a block
//! differs from what would be written.
use std::path::Path;

use super::{compare, input_err, ReportError};

type Result<T, E = ReportError> = std::result::Result<T, E>;

/// Why a block's source cannot be rendered (said with the file it is in).
#[derive(Debug)]
struct Bad(String);

fn bad<T>(m: impl Into<String>) -> std::result::Result<T, Bad> {
    Err(Bad(m.into()))
}

const OPEN: &str = "<!-- results: ";
const CLOSE: &str = "<!-- /results -->";

/// The markdown of one block's source file.
pub fn render_source(root: &Path, rel: &str) -> Result<String> {
    let path = root.join(rel);
    let text = std::fs::read_to_string(&path).map_err(|e| input_err(&path, format!("cannot read: {e}")))?;
    if rel.ends_with(".csv") {
        from_csv(&text).map_err(|Bad(m)| input_err(&path, format!("not a `darl table --format csv` file: {m}")))
    } else if rel.ends_with(".md") {
        Ok(from_md(&text))
    } else if rel.ends_with(".json") {
        from_json(&text).map_err(|Bad(m)| input_err(&path, format!("not a `darl toy/noise --json` file: {m}")))
    } else {
        Err(input_err(Path::new(rel), "a results block reads a table.csv, a table.md or an experiment's .json"))
    }
}

/// The experiment JSONs, told apart by their keys: `auroc` (toy: AUROC per estimator), `rows` of
/// {estimator, b, rescaled} (noise: the rescaled median U per noise scale b). Read as untyped
/// JSON: the experiments' result structs live above `report` (they call into it).
fn from_json(text: &str) -> std::result::Result<String, Bad> {
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| Bad(e.to_string()))?;
    let num = |x: &serde_json::Value, k: &str| {
        x.get(k).and_then(|n| n.as_f64()).ok_or_else(|| Bad(format!("no number `{k}`")))
    };
    if let Some(auroc) = v.get("auroc").and_then(|a| a.as_object()) {
        let mut rows: Vec<(&String, f64)> = auroc.iter().filter_map(|(k, x)| Some((k, x.as_f64()?))).collect();
        rows.sort_by(|a, b| b.1.total_cmp(&a.1));
        let mut out = "| estimator | AUROC (far vs near cells) |\n| --- | ---: |\n".to_string();
        for (name, a) in rows {
            out += &format!("| {name} | {a:.3} |\n");
        }
        return Ok(out);
    }
    let rows =
        v.get("rows").and_then(|r| r.as_array()).ok_or(Bad("neither `auroc` (toy) nor `rows` (noise)".into()))?;
    // estimator → [(b, rescaled)], in file order.
    let mut table: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for r in rows {
        let name = r.get("estimator").and_then(|e| e.as_str()).ok_or(Bad("a row without `estimator`".into()))?;
        let cell = (num(r, "b")?, num(r, "rescaled")?);
        match table.iter_mut().find(|(n, _)| n == name) {
            Some((_, cells)) => cells.push(cell),
            None => table.push((name.to_string(), vec![cell])),
        }
    }
    let bs: Vec<f64> = table.first().map(|(_, c)| c.iter().map(|x| x.0).collect()).unwrap_or_default();
    if table.iter().any(|(_, c)| c.iter().map(|x| x.0).ne(bs.iter().copied())) {
        return bad("the estimators have different noise scales b");
    }
    let mut out = format!(
        "| estimator | {} |\n|{}\n",
        bs.iter().map(|b| format!("b = {b}")).collect::<Vec<_>>().join(" | "),
        " --- |".to_string() + &" ---: |".repeat(bs.len())
    );
    for (name, cells) in &table {
        out +=
            &format!("| {name} | {} |\n", cells.iter().map(|c| format!("{:.2}×", c.1)).collect::<Vec<_>>().join(" | "));
    }
    Ok(out)
}

/// `task, <algo>_last_mean, _last_std, _best_mean, _best_std, _seeds, …, paper_*` → one row per
/// task, one column per algorithm ("last ± std / best ± std (n)"). As in `darl table`, a row's
/// best last-10 is bold only when the row has two or more cells and every one of them has at
/// least [`compare::MIN_SEEDS`] seeds: a ranking at n < 3 is not drawn.
fn from_csv(text: &str) -> std::result::Result<String, Bad> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().ok_or(Bad("empty".into()))?.split(',').collect();
    let algos: Vec<&str> = header.iter().filter_map(|h| h.strip_suffix("_last_mean")).collect();
    if header.first() != Some(&"task") || algos.is_empty() {
        return bad("no task / <algo>_last_mean columns");
    }
    let col = |name: String| header.iter().position(|h| *h == name);
    // The row's data (`darl table`'s last column: content hash and precision), where present.
    let data = col("data".into());
    let extra = if data.is_some() { " data |" } else { "" };
    let mut out = format!(
        "| task | {} |{extra}\n|{}\n",
        algos.join(" | "),
        " --- |".repeat(algos.len() + 1 + data.is_some() as usize)
    );
    for line in lines.filter(|l| !l.trim().is_empty()) {
        let f: Vec<&str> = line.split(',').collect();
        let get = |a: &str, k: &str| -> Option<f64> { col(format!("{a}_{k}")).and_then(|i| f.get(i)?.parse().ok()) };
        let best = algos.iter().filter_map(|a| get(a, "last_mean")).fold(f64::NEG_INFINITY, f64::max);
        let present: Vec<&&str> = algos.iter().filter(|a| get(a, "last_mean").is_some()).collect();
        let ranked = present.len() > 1
            && present.iter().all(|a| get(a, "seeds").is_some_and(|n| n >= compare::MIN_SEEDS as f64));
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
                        if lm == best && ranked {
                            format!("**{c}**")
                        } else {
                            c
                        }
                    }
                    _ => "-".into(),
                }
            })
            .collect();
        let d = data.map(|i| format!(" {} |", f.get(i).copied().unwrap_or(""))).unwrap_or_default();
        out += &format!("| {} | {} |{d}\n", f[0], cells.join(" | "));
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
/// `file` names the text in errors (a marker without its end).
pub fn rewrite(text: &str, root: &Path, file: &Path) -> Result<String> {
    let mut out = String::new();
    let mut rest = text;
    while let Some(i) = rest.find(OPEN) {
        let after = &rest[i + OPEN.len()..];
        let end_tag = after.find("-->").ok_or_else(|| input_err(file, "an unclosed `<!-- results:` marker"))?;
        let rel = after[..end_tag].trim().to_string();
        let body_start = i + OPEN.len() + end_tag + 3;
        let close =
            rest[body_start..].find(CLOSE).ok_or_else(|| input_err(file, format!("block {rel}: no `{CLOSE}`")))?;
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
        let text = crate::fsx::read_to_string(&p)?;
        let new = rewrite(&text, root, &p)?;
        if new != text {
            changed.push(f.to_string());
            if !check {
                crate::fsx::write(&p, new)?;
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
        let new = rewrite(text, dir.path(), Path::new("README.md")).unwrap();
        assert!(new.contains("| hopper-x | 4.0 ± 0.4 / 6.7 ± 0.6 (n=3) | **6.0 ± 0.1 / 7.5 ± 0.1 (n=3)** |"), "{new}");
        assert!(!new.contains("stale") && new.starts_with("a\n") && new.contains("<!-- /results -->\nb\n"), "{new}");
        assert!(new.contains("| task | bc |\n") && !new.contains("32.3"), "{new}");
        assert!(!new.contains("| 9 | 8 |"), "only the first table of a .md: {new}");
        // Idempotent.
        assert_eq!(rewrite(&new, dir.path(), Path::new("README.md")).unwrap(), new);
        assert!(rewrite("<!-- results: t.csv -->\n", dir.path(), Path::new("README.md")).is_err());
    }

    #[test]
    fn csv_rows_with_a_cell_under_min_seeds_have_no_bold() {
        let head = "task,td3bc_last_mean,td3bc_last_std,td3bc_best_mean,td3bc_best_std,td3bc_seeds,\
                    tqc_last_mean,tqc_last_std,tqc_best_mean,tqc_best_std,tqc_seeds\n";
        // td3bc (n = 3) beats tqc (n = 2): no bold, as `darl table` draws it.
        let few = from_csv(&format!("{head}hopper-x,21.1,2.8,31.3,0.3,3,19.1,2.2,32.6,0.7,2\n")).unwrap();
        assert!(few.contains("| hopper-x | 21.1 ± 2.8 / 31.3 ± 0.3 (n=3) | 19.1 ± 2.2 / 32.6 ± 0.7 (n=2) |"), "{few}");
        assert!(!few.contains("**"), "{few}");
        // The same row with tqc at n = 3 is ranked; a row with one cell (the other empty) is not.
        let full =
            from_csv(&format!("{head}hopper-x,21.1,2.8,31.3,0.3,3,19.1,2.2,32.6,0.7,3\nw,1.0,0.1,2.0,0.1,3,,,,,\n"))
                .unwrap();
        assert!(full.contains("| **21.1 ± 2.8 / 31.3 ± 0.3 (n=3)** | 19.1"), "{full}");
        assert!(full.contains("| w | 1.0 ± 0.1 / 2.0 ± 0.1 (n=3) | - |"), "{full}");
    }

    /// A table.csv's `data` column (content hash and precision) is the block's last column.
    #[test]
    fn csv_data_column_is_kept() {
        let csv = "task,bc_last_mean,bc_last_std,bc_best_mean,bc_best_std,bc_seeds,data\nhopper-x,4.04,0.4,6.7,0.6,3,c9d697ec bf16\n";
        let md = from_csv(csv).unwrap();
        assert_eq!(
            md,
            "| task | bc | data |\n| --- | --- | --- |\n| hopper-x | 4.0 ± 0.4 / 6.7 ± 0.6 (n=3) | c9d697ec bf16 |\n"
        );
    }

    #[test]
    fn experiment_jsons_become_tables() {
        let toy = r#"{"auroc": {"darl": 1.0, "vae": 0.9646, "mc_dropout": 0.2682}, "seed": 0}"#;
        assert_eq!(
            from_json(toy).unwrap(),
            "| estimator | AUROC (far vs near cells) |\n| --- | ---: |\n| darl | 1.000 |\n| vae | 0.965 |\n| mc_dropout | 0.268 |\n"
        );
        let noise = r#"{"rows": [{"estimator": "darl", "b": 0.01, "median": -10.0, "rescaled": 1.0},
            {"estimator": "darl", "b": 1.0, "median": -2.7, "rescaled": 2.4825},
            {"estimator": "vae", "b": 0.01, "median": 3.0, "rescaled": 1.0},
            {"estimator": "vae", "b": 1.0, "median": 70.0, "rescaled": 24.61}]}"#;
        assert_eq!(
            from_json(noise).unwrap(),
            "| estimator | b = 0.01 | b = 1 |\n| --- | ---: | ---: |\n| darl | 1.00× | 2.48× |\n| vae | 1.00× | 24.61× |\n"
        );
        // A noise file whose estimators disagree on b, and a file of another kind (an ood summary:
        // its table comes from `darl ood --out X.md`), are refused.
        let bad = noise.replace(r#""b": 1.0, "median": 70.0"#, r#""b": 0.3, "median": 70.0"#);
        assert!(from_json(&bad).is_err());
        assert!(from_json(r#"{"x": 1}"#).is_err());
        assert!(from_json(r#"{"rows": 3772, "features": 6, "f1_mean": 0.7035}"#).is_err());
    }
}
