//! The comparison tables `make bench` writes: darl against the PyTorch peers, and every update
//! case against the matrix-multiply bound.
use super::BenchResult;

/// Ratio table as markdown: darl, then each peer's number and darl / peer (eager first, then
/// `torch.compile`d when given); rows with no peer number show darl's alone. A compiled peer's
/// compile time (its warm-up, not counted in its steps/s) gets its own column.
pub fn compare_markdown(ours: &[BenchResult], eager: &[BenchResult], compiled: &[BenchResult]) -> String {
    let with_compiled = !compiled.is_empty();
    let mut s = String::from("| case | darl | peer (PyTorch eager) | darl / eager |");
    if with_compiled {
        s += " peer (torch.compile) | darl / compiled | compile time |";
    }
    s += "\n| --- | ---: | ---: | ---: |";
    if with_compiled {
        s += " ---: | ---: | ---: |";
    }
    s += "\n";
    for o in ours {
        let (v, unit, higher) = match (o.steps_per_s, o.ms_per_batch, o.wall_s) {
            (Some(x), _, _) => (x, "steps/s", true),
            (_, Some(x), _) => (x, "ms/batch", false),
            (_, _, Some(x)) => (x, "s", false),
            _ => continue,
        };
        let cell = |peer: &[BenchResult]| -> (String, String, Option<f64>) {
            let r = peer.iter().find(|p| p.case == o.case);
            let p = r.and_then(|p| match unit {
                "steps/s" => p.steps_per_s,
                "ms/batch" => p.ms_per_batch,
                _ => p.wall_s,
            });
            let compile_s = r.and_then(|p| p.extra.get("compile_s")).and_then(|c| c.as_f64());
            match p {
                Some(p) if p > 0.0 => {
                    let ratio = if higher { v / p } else { p / v };
                    (format!("{p:.2} {unit}"), format!("{ratio:.2}×"), compile_s)
                }
                _ => ("—".into(), "—".into(), None),
            }
        };
        let (ep, er, _) = cell(eager);
        s += &format!("| {} | {v:.2} {unit} | {ep} | {er} |", o.case);
        if with_compiled {
            let (cp, cr, cs) = cell(compiled);
            s += &format!(" {cp} | {cr} | {} |", cs.map_or("—".into(), |c| format!("{c:.0} s")));
        }
        s += "\n";
    }
    s
}

/// The update cases against the matrix-multiply bound: GFLOP per step ([`super::update_flops`]) at the
/// measured ensemble GEMM rate (the `gemm` case) gives the steps/s no implementation of the
/// same algorithm can exceed here; darl's and the peer's fractions of it.
pub fn bound_markdown(ours: &[BenchResult], peer: &[BenchResult], compiled: &[BenchResult]) -> Option<String> {
    let g = &ours.iter().find(|r| r.case == "gemm")?.extra;
    let (gemm, threads) = (g.get("gflops_ensemble_5x256")?.as_f64()?, g.get("threads")?.as_i64()?);
    let mut s = format!(
        "\n## Fraction of the matrix-multiply bound\n\nBound = measured GEMM rate ({gemm:.0} GFLOP/s, \
         `[5,256,256]` batched products, {} threads) / the update's GEMM FLOPs (forward, backward, delayed actor; \
         elementwise work and the k-NN query not counted).\n\n\
         | case | GFLOP/step | bound | darl | darl / bound | eager peer / bound | compiled peer / bound |\n\
         | --- | ---: | ---: | ---: | ---: | ---: | ---: |\n",
        threads
    );
    for o in ours {
        let (Some(v), Some(g)) = (o.steps_per_s, o.extra.get("gflop_per_step").and_then(|g| g.as_f64())) else {
            continue;
        };
        let bound = gemm / g;
        let frac = |peer: &[BenchResult]| {
            let p = peer.iter().find(|p| p.case == o.case).and_then(|p| p.steps_per_s);
            p.map_or("—".to_string(), |p| format!("{:.0} %", 100.0 * p / bound))
        };
        let (pf, cf) = (frac(peer), frac(compiled));
        s += &format!(
            "| {} | {g:.2} | {bound:.0} steps/s | {v:.1} steps/s | {:.0} % | {pf} | {cf} |\n",
            o.case,
            100.0 * v / bound
        );
    }
    Some(s)
}
