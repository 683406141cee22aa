//! The Slurm launcher: an `sbatch` array script (one index per unfinished run, each a
//! `darl train --resume`), submission with the job id recorded in `slurm/jobs.json`, and the
//! queue state from `squeue` so that a resubmission sends only runs neither done nor queued.
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::Command;

use serde::{Deserialize, Serialize};

use super::{status, Layout, RunSpec, RunStatus, SweepError};

#[derive(Debug, Clone, Default)]
pub struct SlurmOptions {
    pub partition: Option<String>,
    pub time: Option<String>,
    pub cpus_per_task: usize,
    pub gres: Option<String>,
    /// Runs per array index (`--pack`).
    pub pack: usize,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Submission {
    pub job_id: String,
    /// Array index → run name (a packed index: its run names, space-separated).
    pub runs: Vec<String>,
    pub script: PathBuf,
}

fn jobs_path(layout: &Layout) -> PathBuf {
    layout.out.join("slurm/jobs.json")
}

/// The sweep's Slurm submissions (`slurm/jobs.json`; none when the file does not exist). A file
/// that cannot be read or parsed is an error naming it: read as "no jobs", the next submission
/// would overwrite the record of every earlier one.
pub fn submissions(layout: &Layout) -> Result<Vec<Submission>, SweepError> {
    let path = jobs_path(layout);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(SweepError::Io { path, message: format!("cannot read: {e}") }),
    };
    serde_json::from_str(&text).map_err(|e| SweepError::Io {
        path,
        message: format!(
            "not a list of Slurm submissions ({e}); fix or remove it (it records the jobs already submitted)"
        ),
    })
}

fn sh_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// The array script for `names` (index i runs `names[i]`).
pub fn script(layout: &Layout, sweep: &str, names: &[String], opt: &SlurmOptions) -> Result<String, SweepError> {
    let exe = super::current_exe()?;
    let out = layout.out.display().to_string();
    let mut s = String::from("#!/bin/bash\n");
    s += &format!("#SBATCH --job-name=darl-{sweep}\n");
    s += &format!("#SBATCH --array=0-{}\n", names.len().saturating_sub(1));
    s += &format!("#SBATCH --output={out}/slurm/%A_%a.out\n");
    s += &format!("#SBATCH --cpus-per-task={}\n", opt.cpus_per_task.max(1));
    if let Some(p) = &opt.partition {
        s += &format!("#SBATCH --partition={p}\n");
    }
    if let Some(t) = &opt.time {
        s += &format!("#SBATCH --time={t}\n");
    }
    if let Some(g) = &opt.gres {
        s += &format!("#SBATCH --gres={g}\n");
    }
    s += "# Written by `darl sweep --launcher slurm`: one array index per run, or per pack of runs\n";
    s += "# (--pack: space-separated names, trained as one model); each resumes its runs from their\n";
    s += "# newest checkpoints, so a requeued or resubmitted index continues where it stopped.\n";
    s += "set -u\n";
    s += &format!("RUNS=({})\n", names.iter().map(|n| sh_quote(n)).collect::<Vec<_>>().join(" "));
    s += "read -r -a PACK <<< \"${RUNS[$SLURM_ARRAY_TASK_ID]}\"\n";
    s += "R=${PACK[0]}\n";
    s += &format!("OUT={}\n", sh_quote(&out));
    s += "export OMP_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}\n";
    s += "if [ ${#PACK[@]} -eq 1 ]; then\n";
    s += "  ARGS=(--config \"$OUT/configs/$R.yaml\" --resume \"$OUT/runs/$R\")\n";
    s += "else\n";
    s += "  ARGS=()\n";
    s += "  for P in \"${PACK[@]}\"; do ARGS+=(--member \"$OUT/configs/$P.yaml=$OUT/runs/$P\"); done\n";
    s += "fi\n";
    s += &format!("{} train \"${{ARGS[@]}}\" >> \"$OUT/logs/$R.log\" 2>&1\n", sh_quote(&exe.display().to_string()));
    s += "code=$?\nfor P in \"${PACK[@]}\"; do echo $code > \"$OUT/logs/$P.exit\"; done\nexit $code\n";
    Ok(s)
}

/// Run names of a sweep that Slurm still has queued or running (from `squeue`).
pub fn queued(layout: &Layout) -> Result<BTreeMap<String, String>, SweepError> {
    let subs = submissions(layout)?;
    let mut out = BTreeMap::new();
    if subs.is_empty() {
        return Ok(out);
    }
    let ids: Vec<&str> = subs.iter().map(|s| s.job_id.as_str()).collect();
    let o = Command::new("squeue")
        .args(["-h", "-r", "-o", "%i %T", "-j", &ids.join(",")])
        .output()
        .map_err(super::cmd_err("cannot run squeue (is Slurm installed and on PATH?)"))?;
    // An unknown (finished, purged) job id makes squeue fail: that just means nothing is queued.
    for line in String::from_utf8_lossy(&o.stdout).lines() {
        let mut it = line.split_whitespace();
        let (Some(id), Some(state)) = (it.next(), it.next()) else { continue };
        let Some((job, idx)) = id.split_once('_') else { continue };
        let Ok(idx) = idx.parse::<usize>() else { continue };
        if let Some(names) = subs.iter().find(|s| s.job_id == job).and_then(|s| s.runs.get(idx)) {
            for name in names.split_whitespace() {
                out.insert(name.to_string(), state.to_string());
            }
        }
    }
    Ok(out)
}

/// Submits the runs that are neither done nor queued; returns the new job id, if any.
/// With `opt.pack` > 1, compatible runs share an array index (see [`super::packs`]).
pub fn submit(
    layout: &Layout,
    sweep: &str,
    runs: &[RunSpec],
    opt: &SlurmOptions,
) -> Result<Option<String>, SweepError> {
    let q = queued(layout)?;
    let todo_runs: Vec<&RunSpec> = runs
        .iter()
        .filter(|r| !q.contains_key(&r.name) && !matches!(status(layout, r), RunStatus::Done | RunStatus::Running))
        .collect();
    let todo: Vec<String> = super::packs(layout, &todo_runs, opt.pack)
        .into_iter()
        .map(|p| p.iter().map(|r| r.name.as_str()).collect::<Vec<_>>().join(" "))
        .collect();
    for r in runs {
        if let Some(st) = q.get(&r.name) {
            println!("{:<48} queued in Slurm ({st})", r.name);
        } else if !todo_runs.iter().any(|t| t.name == r.name) {
            println!("{:<48} {}", r.name, status(layout, r));
        }
    }
    if todo.is_empty() {
        println!("nothing to submit");
        return Ok(None);
    }
    let dir = layout.out.join("slurm");
    crate::fsx::create_dir_all(&dir)?;
    let n = submissions(layout)?.len();
    let path = dir.join(format!("array-{n}.sh"));
    crate::fsx::write(&path, script(layout, sweep, &todo, opt)?)?;
    let o = Command::new("sbatch")
        .arg("--parsable")
        .arg(&path)
        .output()
        .map_err(super::cmd_err("cannot run sbatch (is Slurm installed and on PATH?)"))?;
    if !o.status.success() {
        return Err(SweepError::Command {
            what: format!("sbatch {}", path.display()),
            message: format!("failed: {}", String::from_utf8_lossy(&o.stderr).trim()),
        });
    }
    let job_id = String::from_utf8_lossy(&o.stdout).trim().split(';').next().unwrap_or("").to_string();
    let mut subs = submissions(layout)?;
    subs.push(Submission { job_id: job_id.clone(), runs: todo.clone(), script: path.clone() });
    let json = serde_json::to_string_pretty(&subs)
        .map_err(|e| SweepError::Io { path: jobs_path(layout), message: e.to_string() })?;
    crate::fsx::write(&jobs_path(layout), json)?;
    for (i, r) in todo.iter().enumerate() {
        println!("{r:<48} submitted as {job_id}_{i}");
    }
    println!(
        "submitted job {job_id} ({} runs in {} array tasks, script {})",
        todo_runs.len(),
        todo.len(),
        path.display()
    );
    Ok(Some(job_id))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// No jobs.json is no submission; an unreadable or unparsable one is an error naming the
    /// file (it used to read as "no jobs", and the next submission overwrote the record).
    #[test]
    fn an_unreadable_jobs_file_is_an_error_not_an_empty_list() {
        let d = tempfile::tempdir().unwrap();
        let layout = Layout { out: d.path().to_path_buf() };
        assert!(submissions(&layout).unwrap().is_empty());
        std::fs::create_dir_all(d.path().join("slurm")).unwrap();
        std::fs::write(jobs_path(&layout), "[{\"job_id\": \"12\"").unwrap();
        let e = submissions(&layout).unwrap_err().to_string();
        assert!(e.contains("slurm/jobs.json") && e.contains("not a list of Slurm submissions"), "{e}");
        let ok = Submission { job_id: "7".into(), runs: vec!["a".into()], script: "s.sh".into() };
        std::fs::write(jobs_path(&layout), serde_json::to_string(&vec![ok]).unwrap()).unwrap();
        assert_eq!(submissions(&layout).unwrap()[0].job_id, "7");
    }
}
