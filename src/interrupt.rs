//! Interrupting a long call: a stop flag that every long loop of the engine polls (one per
//! calling thread, and one per thread pool for its workers, so a stop ends that call only),
//! and a hook that the thread which started the call runs at most every [`PERIOD`] to ask
//! whether the call should stop (the Python layer's hook asks the interpreter whether
//! Ctrl-C was pressed, so a call of minutes stops within [`PERIOD`] of SIGINT).
//!
//! [`poll`] costs a thread-local counter per call; it reads the clock only every
//! [`WORK_PER_CLOCK`] units of work, so a loop passes the work it did (agents × lanes, pairs)
//! and a fast loop calls it freely. Without a hook (the Rust API alone) nothing ever
//! interrupts a call.

use crate::error::{Error, Result};
use std::cell::{Cell, RefCell};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

/// Longest time between two runs of the hook during a call of the thread that owns it.
pub const PERIOD: Duration = Duration::from_millis(50);
/// Units of work between two readings of the clock.
pub const WORK_PER_CLOCK: u64 = 1 << 14;

/// The hook: true if the call must stop.
static HOOK: OnceLock<fn() -> bool> = OnceLock::new();

/// A stop flag: one per owning thread, and one per thread pool (its workers poll it).
pub type Stop = Arc<AtomicBool>;

thread_local! {
    /// Whether this thread runs a call started by [`owned`] (and so runs the hook).
    static OWNER: Cell<bool> = const { Cell::new(false) };
    /// The flag this thread's polls read: its own (an owner), its pool's (a worker).
    static FLAG: RefCell<Option<Stop>> = const { RefCell::new(None) };
    /// Work since the clock was last read.
    static WORK: Cell<u64> = const { Cell::new(0) };
    /// When the hook last ran on this thread.
    static LAST: Cell<Option<Instant>> = const { Cell::new(None) };
}

fn flag() -> Option<Stop> {
    FLAG.with(|f| f.borrow().clone())
}

fn stopped() -> bool {
    FLAG.with(|f| {
        f.borrow()
            .as_ref()
            .is_some_and(|s| s.load(Ordering::Relaxed))
    })
}

/// Install the hook (once per process; later calls keep the first).
#[cfg_attr(not(any(feature = "python", test)), allow(dead_code))]
pub fn set_hook(hook: fn() -> bool) {
    let _ = HOOK.set(hook);
}

/// A thread pool whose workers poll `stop` (set by [`run_on_pool`] when the owning call
/// must stop); calls on other pools and threads go on.
pub fn pool(threads: usize, stop: &Stop) -> std::result::Result<rayon::ThreadPool, String> {
    let s = stop.clone();
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .start_handler(move |_| FLAG.with(|f| *f.borrow_mut() = Some(s.clone())))
        .build()
        .map_err(|e| e.to_string())
}

/// Run `f` as a call of this thread that [`poll`] may interrupt: this thread runs the hook
/// while `f` runs, and its stop flag is cleared before and after.
#[cfg_attr(not(any(feature = "python", test)), allow(dead_code))]
pub fn owned<T>(f: impl FnOnce() -> T) -> T {
    struct Reset(bool, Option<Stop>);
    impl Drop for Reset {
        fn drop(&mut self) {
            OWNER.with(|o| o.set(self.0));
            if !self.0 {
                let old = self.1.take();
                FLAG.with(|f| *f.borrow_mut() = old);
            }
        }
    }
    let was = OWNER.with(|o| o.replace(true));
    let mut old = None;
    if !was {
        old = FLAG.with(|f| f.borrow_mut().replace(Arc::new(AtomicBool::new(false))));
        LAST.with(|l| l.set(Some(Instant::now())));
    }
    let _reset = Reset(was, old);
    f()
}

/// Run the hook now if this thread owns a call; an error if the call must stop.
pub fn check_now() -> Result<()> {
    if stopped() {
        return Err(Error::Interrupted);
    }
    if OWNER.with(Cell::get)
        && let Some(h) = HOOK.get()
    {
        LAST.with(|l| l.set(Some(Instant::now())));
        if h() {
            if let Some(s) = flag() {
                s.store(true, Ordering::Relaxed);
            }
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
    if stopped() {
        return Err(Error::Interrupted);
    }
    if !OWNER.with(Cell::get) || HOOK.get().is_none() {
        return Ok(());
    }
    let due = LAST.with(|l| l.get().is_none_or(|t| t.elapsed() >= PERIOD));
    if due { check_now() } else { Ok(()) }
}

/// `pool.install(f)` for the owning thread of a call: `f` runs on `pool` (made by
/// [`pool`] with `stop`) while this thread runs the hook every [`PERIOD`], and sets `stop`
/// for the workers when the call must stop. Elsewhere (no owner, no hook), `install`.
pub fn run_on_pool<T: Send>(
    pool: &rayon::ThreadPool,
    stop: &Stop,
    f: impl FnOnce() -> T + Send,
) -> T {
    if !OWNER.with(Cell::get) || HOOK.get().is_none() {
        return pool.install(f);
    }
    stop.store(false, Ordering::Relaxed);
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
            if !done.load(Ordering::Acquire) && check_now().is_err() {
                stop.store(true, Ordering::Relaxed);
            }
        }
    });
    stop.store(false, Ordering::Relaxed);
    out.expect("the pool ran the call")
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    static CALLS: AtomicUsize = AtomicUsize::new(0);

    /// Asks to stop from its third run on.
    fn hook() -> bool {
        CALLS.fetch_add(1, Ordering::Relaxed) >= 2
    }

    #[test]
    fn a_hook_stops_the_owning_call_and_its_pool_within_a_period() {
        set_hook(hook);
        // outside an owned call nothing stops
        for _ in 0..1000 {
            assert!(poll(WORK_PER_CLOCK).is_ok());
        }
        let t = Instant::now();
        let r = owned(|| -> Result<()> {
            loop {
                poll(64)?;
            }
        });
        assert_eq!(r, Err::<(), _>(Error::Interrupted));
        assert!(t.elapsed() < 20 * PERIOD, "{:?}", t.elapsed());
        // the flag is cleared when the call returns
        assert!(poll(WORK_PER_CLOCK).is_ok());
        // a call on a pool: its workers see the stop the owner's hook asked for
        let stop = Stop::default();
        let pool = pool(2, &stop).unwrap();
        CALLS.store(0, Ordering::Relaxed);
        let t = Instant::now();
        let r = owned(|| {
            run_on_pool(&pool, &stop, || {
                use rayon::prelude::*;
                (0..4).into_par_iter().try_for_each(|_| -> Result<()> {
                    loop {
                        poll(64)?;
                    }
                })
            })
        });
        assert_eq!(r, Err(Error::Interrupted));
        assert!(t.elapsed() < 20 * PERIOD, "{:?}", t.elapsed());
    }
}
