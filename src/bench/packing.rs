//! Packed training in `darl bench`: DARL updates at S members × fp32/bf16, per packed step and
//! per member, against the GEMM bound; whether this CPU has AMX-BF16.

use super::{gemm_case, update_case, BenchResult, Result, Sizes};
use crate::config::Algo;

/// Whether this CPU advertises AMX-BF16 (`amx_bf16` in /proc/cpuinfo): oneDNN then runs bf16
/// matmuls on the tile units; without it they fall back to AVX-512-BF16 or emulation.
pub fn cpu_has_amx_bf16() -> bool {
    std::fs::read_to_string("/proc/cpuinfo").is_ok_and(|s| s.split_whitespace().any(|w| w == "amx_bf16"))
}

/// Packed DARL updates: steps/s per packed step and per member for S members × precision,
/// on the Hopper sizes, back to back in this process.
pub fn packing_table(
    sizes: &Sizes,
    seconds: f64,
    repeats: usize,
    members: &[usize],
) -> Result<(Vec<BenchResult>, String)> {
    let gemm = gemm_case()?;
    let g = |k: &str| gemm.extra.get(k).and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
    let mut rows = Vec::new();
    let mut md = String::from(
        "| members S | precision | packed steps/s | member-steps/s | vs S=1 fp32 | GFLOP/s (matmuls) | of the fp32 bound |\n| ---: | --- | ---: | ---: | ---: | ---: | ---: |\n",
    );
    let mut base = None;
    for precision in [crate::config::Precision::Fp32, crate::config::Precision::Bf16] {
        for &s in members {
            let sz = Sizes { precision, ..sizes.clone() };
            let r = update_case(
                &format!("darl-packed-{s}-{precision:?}").to_lowercase(),
                Algo::Darl,
                &sz,
                seconds,
                repeats,
                s,
            )?;
            let rate = r.steps_per_s.unwrap_or(f64::NAN);
            let member = rate * s as f64;
            let base_rate = *base.get_or_insert(member);
            let gflop = r.extra.get("gflop_per_step").and_then(|v| v.as_f64()).unwrap_or(f64::NAN) * rate;
            md.push_str(&format!(
                "| {s} | {} | {rate:.1} | {member:.1} | {:.2}× | {gflop:.0} | {:.0} % |\n",
                format!("{precision:?}").to_lowercase(),
                member / base_rate,
                100.0 * gflop / g("gflops_ensemble_5x256"),
            ));
            eprintln!("{}", serde_json::to_string(&r).unwrap_or_default());
            rows.push(r);
        }
    }
    md.push_str(&format!(
        "\nGEMM (`[5,256,256]` batched, {} threads): fp32 {:.0} GFLOP/s, bf16 {:.0} GFLOP/s ({:.1}×); AMX-BF16 on this CPU: {}.\n",
        tch::get_num_threads(),
        g("gflops_ensemble_5x256"),
        g("gflops_ensemble_5x256_bf16"),
        g("bf16_speedup"),
        if cpu_has_amx_bf16() { "yes" } else { "no" }
    ));
    rows.push(gemm);
    Ok((rows, md))
}
