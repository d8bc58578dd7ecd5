//! Interrupting a long call: a process-wide flag that every long loop of the engine polls,
//! and a hook that the thread which started the call runs at most every [`PERIOD`] to ask
//! whether the call should stop (the Python layer's hook asks the interpreter whether
//! Ctrl-C was pressed, so a call of minutes stops within [`PERIOD`] of SIGINT).
//!
//! [`poll`] costs a thread-local counter per call; it reads the clock only every
//! [`WORK_PER_CLOCK`] units of work, so a loop passes the work it did (agents × lanes, pairs)
//! and a fast loop calls it freely. Without a hook (the Rust API alone) nothing ever
//! interrupts a call.

use crate::error::{Error, Result};
use std::cell::Cell;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Longest time between two runs of the hook during a call of the thread that owns it.
pub const PERIOD: Duration = Duration::from_millis(50);
/// Units of work between two readings of the clock.
pub const WORK_PER_CLOCK: u64 = 1 << 14;

/// Set when a hook asked to stop; every thread's [`poll`] then fails until the owning call
/// returns.
static STOP: AtomicBool = AtomicBool::new(false);
/// The hook: true if the call must stop.
static HOOK: OnceLock<fn() -> bool> = OnceLock::new();

thread_local! {
    /// Whether this thread runs a call started by [`owned`] (and so runs the hook).
    static OWNER: Cell<bool> = const { Cell::new(false) };
    /// Work since the clock was last read.
    static WORK: Cell<u64> = const { Cell::new(0) };
    /// When the hook last ran on this thread.
    static LAST: Cell<Option<Instant>> = const { Cell::new(None) };
}

/// Install the hook (once per process; later calls keep the first).
pub fn set_hook(hook: fn() -> bool) {
    let _ = HOOK.set(hook);
}

/// Run `f` as a call of this thread that [`poll`] may interrupt: the stop flag is cleared
/// before and after, and this thread runs the hook while `f` runs.
pub fn owned<T>(f: impl FnOnce() -> T) -> T {
    struct Reset(bool);
    impl Drop for Reset {
        fn drop(&mut self) {
            OWNER.with(|o| o.set(self.0));
            if !self.0 {
                STOP.store(false, Ordering::Relaxed);
            }
        }
    }
    let was = OWNER.with(|o| o.replace(true));
    if !was {
        STOP.store(false, Ordering::Relaxed);
        LAST.with(|l| l.set(Some(Instant::now())));
    }
    let _reset = Reset(was);
    f()
}

/// Run the hook now if this thread owns a call (whatever the time since the last run).
pub fn check_now() -> Result<()> {
    if STOP.load(Ordering::Relaxed) {
        return Err(Error::Interrupted);
    }
    if OWNER.with(Cell::get)
        && let Some(h) = HOOK.get()
    {
        LAST.with(|l| l.set(Some(Instant::now())));
        if h() {
            STOP.store(true, Ordering::Relaxed);
            return Err(Error::Interrupted);
        }
    }
    Ok(())
}

/// Count `work` units; an error if the call must stop. Cheap: the clock is read every
/// [`WORK_PER_CLOCK`] units, the hook run every [`PERIOD`] on the owning thread.
#[inline]
pub fn poll(work: u64) -> Result<()> {
    let w = WORK.with(|c| {
        let w = c.get().saturating_add(work);
        c.set(w);
        w
    });
    if w < WORK_PER_CLOCK {
        return Ok(());
    }
    poll_slow()
}

#[cold]
#[inline(never)]
fn poll_slow() -> Result<()> {
    WORK.with(|c| c.set(0));
    if STOP.load(Ordering::Relaxed) {
        return Err(Error::Interrupted);
    }
    if !OWNER.with(Cell::get) || HOOK.get().is_none() {
        return Ok(());
    }
    let due = LAST.with(|l| l.get().is_none_or(|t| t.elapsed() >= PERIOD));
    if due { check_now() } else { Ok(()) }
}

/// Wait for `done` while running the hook every [`PERIOD`] on this (the owning) thread;
/// `f` runs on `pool` and sets `done` when it returns. Used where this thread would
/// otherwise block in the pool for the whole call.
pub fn run_on_pool<T: Send>(pool: &rayon::ThreadPool, f: impl FnOnce() -> T + Send) -> T {
    if !OWNER.with(Cell::get) || HOOK.get().is_none() {
        return pool.install(f);
    }
    let done = AtomicBool::new(false);
    let me = std::thread::current();
    let mut out = None;
    pool.in_place_scope(|s| {
        let (done, me, out) = (&done, &me, &mut out);
        s.spawn(move |_| {
            *out = Some(f());
            done.store(true, Ordering::Release);
            me.unpark();
        });
        while !done.load(Ordering::Acquire) {
            std::thread::park_timeout(PERIOD);
            if !done.load(Ordering::Acquire) {
                // the result does not matter here: a stop is seen by the workers' polls
                let _ = check_now();
            }
        }
    });
    out.expect("the pool ran the call")
}
