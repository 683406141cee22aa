//! What a training process does about its surroundings: SIGINT/SIGTERM become a graceful stop,
//! and a busy CPU is pointed out when the run would use every core.
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::Arc;

/// SIGINT/SIGTERM set the returned flag: the run finishes its step, checkpoints and exits.
/// A second signal a second or more after the first exits at once (130, no checkpoint); one
/// that comes sooner is the same request delivered twice (a terminal's Ctrl-C reaches
/// `darl sweep` and its runs, and the sweep passes it on), so it is ignored.
pub fn stop_on_signals() -> std::io::Result<Arc<AtomicBool>> {
    fn monotonic_ms() -> i64 {
        let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: clock_gettime writes the struct we own; it is async-signal-safe.
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        ts.tv_sec * 1000 + ts.tv_nsec / 1_000_000 + 1 // ≥ 1: 0 means "no signal yet"
    }
    let stop = Arc::new(AtomicBool::new(false));
    let first_ms = Arc::new(AtomicI64::new(0));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let (stop, first_ms) = (stop.clone(), first_ms.clone());
        // SAFETY: the handler only touches atomics and calls clock_gettime and _exit, all
        // async-signal-safe.
        unsafe {
            signal_hook::low_level::register(sig, move || {
                let now = monotonic_ms();
                match first_ms.compare_exchange(0, now, Ordering::SeqCst, Ordering::SeqCst) {
                    Ok(_) => stop.store(true, Ordering::SeqCst),
                    Err(t0) if now - t0 >= 1000 => libc::_exit(130),
                    Err(_) => {}
                }
            })?;
        }
    }
    Ok(stop)
}

/// `train.threads: 0` (libtorch's default: every core) on a CPU where other work is already
/// runnable: the note that one thread is faster there (2-core EPYC, DARL update beside one other
/// 1-thread training: 22.9 steps/s at 1 thread, 16.4–22.5 at 2; with both cores busy a 0-thread
/// run has been seen at a tenth of a 1-thread one). The thread count is part of what a run
/// computes (a threaded GEMM splits sums differently), so it is not changed behind the user's
/// back. Only for a person at a terminal: logs of sweeps and scripts (which set their threads)
/// stay clean.
pub fn busy_threads_note(cfg: &crate::config::Config, device: tch::Device) -> Option<String> {
    if cfg.train.threads != 0 || device != tch::Device::Cpu || !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        return None;
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    // /proc/loadavg's 4th field: runnable / total scheduling entities (this process included).
    let runnable = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| {
            s.split_whitespace().nth(3).and_then(|f| f.split('/').next()).and_then(|r| r.parse::<usize>().ok())
        })
        .unwrap_or(1);
    let others = runnable.saturating_sub(1);
    (cores > 1 && others >= 1).then(|| {
        format!(
            "{others} other runnable process(es) on {cores} cores; train.threads: 0 uses all {cores} cores, which beside other work runs slower than --set train.threads=1 (and a run's numbers depend on its thread count: keep one count per campaign)"
        )
    })
}
