//! The local launcher: the unfinished runs of a grid, N `darl train` processes at a time,
//! each resuming its own run; safe to rerun at any time. SIGINT/SIGTERM are passed on to the
//! runs (each checkpoints) before the sweep exits.
use std::collections::VecDeque;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use super::{cmd_err, current_exe, io_err, pack_args, packs, status, Layout, RunSpec, RunStatus, SweepError};

pub struct LocalOptions {
    pub jobs: usize,
    /// Runs per process (`--pack`): compatible runs train as one packed model.
    pub pack: usize,
    /// libtorch threads per run when its config leaves `train.threads` at 0 (OMP_NUM_THREADS).
    pub threads_per_job: usize,
}

/// Runs every unfinished run; returns each run's final status.
pub fn run(layout: &Layout, runs: &[RunSpec], opt: &LocalOptions) -> Result<Vec<(String, RunStatus)>, SweepError> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone()).map_err(cmd_err("cannot install the signal handlers"))?;
    }
    let exe = current_exe()?;
    let mut todo: Vec<&RunSpec> = Vec::new();
    for r in runs {
        match status(layout, r) {
            RunStatus::Done => println!("{:<48} done (skipped)", r.name),
            RunStatus::Running => println!("{:<48} running in another process (skipped)", r.name),
            _ => todo.push(r),
        }
    }
    let mut queue: VecDeque<Vec<&RunSpec>> = packs(layout, &todo, opt.pack).into();
    let mut active: Vec<(Vec<&RunSpec>, Child)> = Vec::new();
    let mut forwarded = false;
    while !queue.is_empty() || !active.is_empty() {
        while active.len() < opt.jobs.max(1) && !stop.load(Ordering::SeqCst) {
            let Some(pack) = queue.pop_front() else { break };
            // A pack logs into its first run's log; the others' logs say where to look.
            let log_path = layout.log(&pack[0].name);
            let log =
                std::fs::OpenOptions::new().create(true).append(true).open(&log_path).map_err(io_err(&log_path))?;
            for r in &pack {
                let _ = std::fs::remove_file(layout.exit_file(&r.name));
                if r.name != pack[0].name {
                    let note = format!("packed with {}; its log: {}\n", pack[0].name, log_path.display());
                    let _ = std::fs::OpenOptions::new()
                        .create(true)
                        .append(true)
                        .open(layout.log(&r.name))
                        .and_then(|mut f| std::io::Write::write_all(&mut f, note.as_bytes()));
                }
            }
            let mut c = Command::new(&exe);
            c.args(pack_args(layout, &pack))
                .stdin(Stdio::null())
                .stdout(log.try_clone().map_err(io_err(&log_path))?)
                .stderr(log);
            if pack[0].config.train.threads == 0 {
                c.env("OMP_NUM_THREADS", opt.threads_per_job.max(1).to_string());
            }
            let child = c.spawn().map_err(cmd_err(format!("cannot start darl train for {}", pack[0].name)))?;
            let names: Vec<&str> = pack.iter().map(|r| r.name.as_str()).collect();
            if pack.len() == 1 {
                println!("{:<48} started (log {})", pack[0].name, log_path.display());
            } else {
                println!("{:<48} started, packed: {} (log {})", pack[0].name, names.join(" "), log_path.display());
            }
            active.push((pack, child));
        }
        if stop.load(Ordering::SeqCst) && !forwarded {
            // Once: a run takes a second signal a second later as "exit now, no checkpoint".
            for (_, ch) in &active {
                // SAFETY: kill(2) on a child's pid; it cannot touch this process's memory.
                unsafe {
                    libc::kill(ch.id() as i32, libc::SIGTERM);
                }
            }
            queue.clear();
            forwarded = true;
        }
        let mut i = 0;
        while i < active.len() {
            let waited = active[i].1.try_wait().map_err(cmd_err(format!("darl train for {}", active[i].0[0].name)))?;
            if let Some(st) = waited {
                let (pack, _) = active.remove(i);
                let code = st.code().unwrap_or(128 + 9);
                for r in pack {
                    crate::fsx::write(&layout.exit_file(&r.name), format!("{code}\n"))?;
                    let s = status(layout, r);
                    match &s {
                        RunStatus::Failed(_) | RunStatus::Pending => {
                            println!("{:<48} failed (exit {code}; log {})", r.name, layout.log(&r.name).display())
                        }
                        other => println!("{:<48} {other}", r.name),
                    }
                }
            } else {
                i += 1;
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    if stop.load(Ordering::SeqCst) {
        return Err(SweepError::Stopped);
    }
    Ok(runs.iter().map(|r| (r.name.clone(), status(layout, r))).collect())
}
