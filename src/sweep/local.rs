//! The local launcher: the unfinished runs of a grid, N `darl train` processes at a time,
//! each resuming its own run; safe to rerun at any time. SIGINT/SIGTERM are passed on to the
//! runs (each checkpoints) before the sweep exits.
use std::collections::VecDeque;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};

use super::{status, train_args, Layout, RunSpec, RunStatus};

pub struct LocalOptions {
    pub jobs: usize,
    /// libtorch threads per run when its config leaves `train.threads` at 0 (OMP_NUM_THREADS).
    pub threads_per_job: usize,
}

/// Runs every unfinished run; returns each run's final status.
pub fn run(layout: &Layout, runs: &[RunSpec], opt: &LocalOptions) -> Result<Vec<(String, RunStatus)>> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone())?;
    }
    let exe = std::env::current_exe()?;
    let mut queue: VecDeque<&RunSpec> = VecDeque::new();
    for r in runs {
        match status(layout, r) {
            RunStatus::Done => println!("{:<48} done (skipped)", r.name),
            RunStatus::Running => println!("{:<48} running in another process (skipped)", r.name),
            _ => queue.push_back(r),
        }
    }
    let mut active: Vec<(&RunSpec, Child)> = Vec::new();
    while !queue.is_empty() || !active.is_empty() {
        while active.len() < opt.jobs.max(1) && !stop.load(Ordering::SeqCst) {
            let Some(r) = queue.pop_front() else { break };
            let log_path = layout.log(&r.name);
            let log = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&log_path)
                .with_context(|| format!("cannot open {}", log_path.display()))?;
            let _ = std::fs::remove_file(layout.exit_file(&r.name));
            let mut c = Command::new(&exe);
            c.args(train_args(layout, r)).stdin(Stdio::null()).stdout(log.try_clone()?).stderr(log);
            if r.config.train.threads == 0 {
                c.env("OMP_NUM_THREADS", opt.threads_per_job.max(1).to_string());
            }
            let child = c.spawn().with_context(|| format!("cannot start darl train for {}", r.name))?;
            println!("{:<48} started (log {})", r.name, log_path.display());
            active.push((r, child));
        }
        if stop.load(Ordering::SeqCst) {
            for (_, ch) in &active {
                // SAFETY: kill(2) on a child's pid; it cannot touch this process's memory.
                unsafe {
                    libc::kill(ch.id() as i32, libc::SIGTERM);
                }
            }
            queue.clear();
        }
        let mut i = 0;
        while i < active.len() {
            if let Some(st) = active[i].1.try_wait()? {
                let (r, _) = active.remove(i);
                let code = st.code().unwrap_or(128 + 9);
                std::fs::write(layout.exit_file(&r.name), format!("{code}\n"))?;
                let s = status(layout, r);
                match &s {
                    RunStatus::Failed(_) | RunStatus::Pending => {
                        println!("{:<48} failed (exit {code}; log {})", r.name, layout.log(&r.name).display())
                    }
                    other => println!("{:<48} {other}", r.name),
                }
            } else {
                i += 1;
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    if stop.load(Ordering::SeqCst) {
        anyhow::bail!("sweep stopped by a signal; the runs checkpointed — rerun the same command to continue");
    }
    Ok(runs.iter().map(|r| (r.name.clone(), status(layout, r))).collect())
}
