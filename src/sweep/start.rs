//! What a sweep does before it launches: load and select its runs, list them (`--dry-run`),
//! run its `prepare` steps, write the runs' configs, say each group's precision and take the
//! finished runs of its `reuse:` sweeps.
use std::path::{Path, PathBuf};

use super::{
    cmd_err, current_exe, expand, load_spec, name_matches, out_dir, pack_args, packs, project_path, reuse_finished,
    Layout, RunSpec, SweepError, SweepOverrides, SweepSpec,
};

/// The sweep file's spec, its layout under `out` (default: the file's own, [`out_dir`]) and
/// its runs at `steps` (default: the configs'), only those matching an `only` pattern when
/// any is given ([`name_matches`]; none matching is an error).
pub fn load(
    file: &Path,
    out: Option<&Path>,
    steps: Option<u64>,
    only: &[String],
) -> Result<(SweepSpec, Layout, Vec<RunSpec>), SweepError> {
    let spec = load_spec(file)?;
    let out = out_dir(&spec, out);
    let mut runs = expand(&spec, file, &out, &SweepOverrides { steps })?;
    if !only.is_empty() {
        runs.retain(|r| only.iter().any(|o| name_matches(o, &r.name)));
        if runs.is_empty() {
            return Err(SweepError::NoMatch { only: only.to_vec(), file: file.to_path_buf() });
        }
    }
    Ok((spec, Layout { out }, runs))
}

/// `--dry-run`: each process the sweep would start (packs of up to `pack` runs), as the run
/// name and its `darl` command line.
pub fn dry_run_lines(layout: &Layout, runs: &[RunSpec], pack: usize) -> Vec<String> {
    let all: Vec<&RunSpec> = runs.iter().collect();
    let line = |p: Vec<&RunSpec>| format!("{:<48} darl {}", p[0].name, pack_args(layout, &p).join(" "));
    packs(layout, &all, pack).into_iter().map(line).collect()
}

/// Readies the sweep's directory before a launch: the `prepare` steps, each run's
/// `config.yaml`, and the runs taken from the `reuse:` sweeps. The lines to print: the sweep,
/// each group's precision (and that bf16 runs will refuse, unless `allow_slow_bf16`), the
/// `reuse:` sweeps that have no runs yet, and each run reused.
pub fn begin(
    spec: &SweepSpec,
    layout: &Layout,
    runs: &[RunSpec],
    allow_slow_bf16: bool,
) -> Result<Vec<String>, SweepError> {
    prepare(spec, &layout.out)?;
    layout.write_configs(runs)?;
    let mut lines = vec![format!("sweep {}: {} runs in {}", spec.name, runs.len(), layout.out.display())];
    lines.extend(precision_lines(runs).into_iter().map(|l| format!("precision: {l}")));
    if !allow_slow_bf16 && refuses_bf16(runs) {
        lines.push(
            "precision: bf16 runs will refuse to start here (pass --allow-slow-bf16, or set train.precision: fp32)"
                .into(),
        );
    }
    let reuse: Vec<PathBuf> = spec.reuse.iter().map(|d| project_path(d)).collect();
    for d in reuse.iter().filter(|d| !d.join("runs").is_dir()) {
        lines.push(format!("reuse: {} has no runs yet; nothing taken from it", d.display()));
    }
    let checks = super::done_on_other_data(layout, runs);
    let unverified = checks.iter().filter(|(_, c)| matches!(c, super::DataCheck::Unverified(_))).count();
    for (name, c) in &checks {
        if let super::DataCheck::Differs(why) = c {
            lines.push(format!("{name:<48} {why}"));
        }
    }
    if unverified > 0 {
        lines.push(format!(
            "data: {unverified} finished runs trained on a file that now hashes otherwise, before runs recorded their arrays' hash (`darl sweep status` lists them)"
        ));
    }
    for (name, src) in reuse_finished(layout, runs, &reuse)? {
        lines.push(format!("{name:<48} reused: the same run finished in {}", src.display()));
    }
    Ok(lines)
}

/// Runs the sweep's `prepare` commands (in this process's binary), in order.
pub fn prepare(spec: &SweepSpec, out: &Path) -> Result<(), SweepError> {
    let exe = current_exe()?;
    for cmd in &spec.prepare {
        let args: Vec<String> = cmd.iter().map(|a| a.replace("{out}", &out.display().to_string())).collect();
        eprintln!("darl sweep: prepare: darl {}", args.join(" "));
        let what = format!("prepare step `darl {}`", args.join(" "));
        let st = std::process::Command::new(&exe).args(&args).status().map_err(cmd_err(what.clone()))?;
        if !st.success() {
            return Err(SweepError::Command { what, message: format!("failed ({st})") });
        }
    }
    Ok(())
}

/// The precision each group (label on task) trains in, and whether this CPU runs it natively:
/// one line per group, in the runs' order.
pub fn precision_lines(runs: &[RunSpec]) -> Vec<String> {
    let native_bf16 = crate::nets::cpu_has_native_bf16();
    let mut lines: Vec<(String, &'static str)> = Vec::new();
    for r in runs {
        let p = match r.config.train.precision {
            crate::config::Precision::Fp32 => "fp32 (native)",
            crate::config::Precision::Bf16 if native_bf16 => "bf16 (native: AMX-BF16 / AVX512-BF16)",
            crate::config::Precision::Bf16 => "bf16 (EMULATED on this CPU: ~19x slower than fp32)",
        };
        let key = format!("{} on {}", r.config.label(), r.config.task);
        if !lines.iter().any(|(k, _)| *k == key) {
            lines.push((key, p));
        }
    }
    lines.into_iter().map(|(k, p)| format!("{k}: {p}")).collect()
}

/// Whether some run asks for bf16 on a CPU that would emulate it (`darl train` refuses those
/// unless bf16 is allowed).
pub fn refuses_bf16(runs: &[RunSpec]) -> bool {
    !crate::nets::cpu_has_native_bf16()
        && runs.iter().any(|r| r.config.train.precision == crate::config::Precision::Bf16)
}
