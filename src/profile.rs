//! Stage timers for `darl bench --case profile`: wall time per named stage of an update,
//! measured, not estimated. Off by default, when a stage costs one relaxed atomic load; on, it
//! adds two clock reads. CPU only: libtorch's CPU ops return when their work is done, so a
//! stage's wall time is its own (a CUDA stage would need a device sync to mean anything).
use std::cell::RefCell;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

static ON: AtomicBool = AtomicBool::new(false);

thread_local! {
    /// (stage, total time, calls), in first-seen order.
    static ACC: RefCell<Vec<(&'static str, Duration, u64)>> = const { RefCell::new(Vec::new()) };
}

/// Turns the timers on or off (and clears what they hold).
pub fn enable(on: bool) {
    ON.store(on, Ordering::Relaxed);
    ACC.with(|a| a.borrow_mut().clear());
}

/// Runs `f`, adding its wall time to `name` when profiling is on.
#[inline]
pub fn stage<T>(name: &'static str, f: impl FnOnce() -> T) -> T {
    if !ON.load(Ordering::Relaxed) {
        return f();
    }
    let t = Instant::now();
    let out = f();
    let dt = t.elapsed();
    ACC.with(|a| {
        let mut a = a.borrow_mut();
        match a.iter_mut().find(|(n, _, _)| *n == name) {
            Some(e) => {
                e.1 += dt;
                e.2 += 1;
            }
            None => a.push((name, dt, 1)),
        }
    });
    out
}

/// The stages so far on this thread: (name, seconds, calls), in first-seen order; clears them.
pub fn take() -> Vec<(&'static str, f64, u64)> {
    ACC.with(|a| a.borrow_mut().drain(..).map(|(n, d, c)| (n, d.as_secs_f64(), c)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stages_add_up_only_when_on() {
        enable(false);
        stage("a", || std::thread::sleep(Duration::from_millis(1)));
        assert!(take().is_empty(), "off: nothing is kept");
        enable(true);
        for _ in 0..3 {
            stage("a", || std::thread::sleep(Duration::from_millis(2)));
        }
        let x = stage("b", || 7);
        assert_eq!(x, 7);
        let t = take();
        enable(false);
        assert_eq!(t.iter().map(|(n, _, c)| (*n, *c)).collect::<Vec<_>>(), vec![("a", 3), ("b", 1)]);
        assert!(t[0].1 >= 0.006, "{t:?}");
    }
}
