//! Stopping the motor on every way out: [`MotorStopper`] (a synchronous "stop now" handle) and
//! [`MotorGuard`] (calls it when dropped, and at once when the code holding it panics).
//!
//! # Why a panic hook
//! A guard dropped by unwinding runs only *after* the panic hook. The standard hook may take a
//! second or more (with `RUST_BACKTRACE=1` it resolves the backtrace from debug info), and while
//! it runs the panicking thread is blocked: on tokio, a blocked worker can hold up the I/O and
//! timer driver for the whole runtime, so not even the rig MCU's heartbeats go out and its
//! watchdog stops the motor half a second later instead of rigd. So the first [`MotorGuard`]
//! installs (once per process) a panic hook that first fires the stoppers of the guards armed by
//! the panicking task — or by the panicking thread, for guards made outside a tokio task — and
//! then hands over to the previous hook. The guard's drop fires the stopper again as the panic
//! unwinds (stopping twice is harmless). A guard moved to another task keeps its first owner:
//! the hook may miss it, its drop still stops the motor. A panic that is caught inside the task
//! still stops the motor of its guards: the safe side.
//!
//! # Halting the process's motors
//! [`halt_all`] (the shutdown path of [`crate::shutdown`] calls it on SIGINT and SIGTERM) fires
//! the stopper of every armed guard, from whatever thread, and halts the process's motors for
//! good: from then on [`halted`] is true and [`super::MotorControl`] refuses any non-zero duty,
//! so a ramp or a closed-loop trim still in flight cannot start the motor again.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, Once, TryLockError};

/// Where a stopper is called from, so that it knows whether it may wait for a lock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum StopContext {
    /// From ordinary code or a drop: locks may be waited for.
    Normal,
    /// From the panic hook, before the panic unwinds: the panicking code may still hold any
    /// lock, so take locks with `try_lock` only and never block (the guard's drop comes after).
    PanicHook,
}

impl StopContext {
    /// Lock `m` as this context allows, through poisoning (a panic elsewhere must not keep the
    /// motor running): waits when [`StopContext::Normal`]; from the panic hook only tries, and
    /// gives `None` while the lock is held.
    pub fn lock<T>(self, m: &Mutex<T>) -> Option<MutexGuard<'_, T>> {
        match self {
            Self::PanicHook => match m.try_lock() {
                Ok(g) => Some(g),
                Err(TryLockError::Poisoned(p)) => Some(p.into_inner()),
                Err(TryLockError::WouldBlock) => None,
            },
            Self::Normal => Some(m.lock().unwrap_or_else(|e| e.into_inner())),
        }
    }
}

/// A synchronous, thread-safe "stop the motor now" handle; calling it twice is harmless.
#[derive(Clone)]
pub struct MotorStopper(Arc<dyn Fn(StopContext) + Send + Sync>);

impl MotorStopper {
    /// A stopper that runs `f`; `f` must honour [`StopContext::PanicHook`] and never panic.
    pub fn new(f: impl Fn(StopContext) + Send + Sync + 'static) -> Self {
        Self(Arc::new(f))
    }

    /// Stop the motor (best effort, never panics by contract of the drivers).
    pub fn stop(&self) {
        (self.0)(StopContext::Normal)
    }

    fn stop_in_panic_hook(&self) {
        (self.0)(StopContext::PanicHook)
    }
}

impl std::fmt::Debug for MotorStopper {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("MotorStopper")
    }
}

/// Who armed a guard: the tokio task it was made in, else the thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Owner {
    Task(tokio::task::Id),
    Thread(std::thread::ThreadId),
}

impl Owner {
    fn current() -> Self {
        match tokio::task::try_id() {
            Some(id) => Self::Task(id),
            None => Self::Thread(std::thread::current().id()),
        }
    }
}

struct Armed {
    guard_id: u64,
    owner: Owner,
    stopper: MotorStopper,
}

static ARMED: Mutex<Vec<Armed>> = Mutex::new(Vec::new());
static NEXT_GUARD_ID: AtomicU64 = AtomicU64::new(1);
static HOOK: Once = Once::new();
static HALTED: AtomicBool = AtomicBool::new(false);

/// Stop every motor of this process now and keep it stopped (see the module docs): fires the
/// stopper of every armed guard, whichever task or thread armed it, and makes [`halted`] true
/// for the rest of the process's life. Safe to call from any thread, any number of times.
pub fn halt_all() {
    HALTED.store(true, Ordering::SeqCst);
    let stoppers: Vec<MotorStopper> = armed().iter().map(|a| a.stopper.clone()).collect();
    for s in stoppers {
        s.stop();
    }
}

/// Has [`halt_all`] halted this process's motors?
pub fn halted() -> bool {
    HALTED.load(Ordering::SeqCst)
}

fn armed() -> MutexGuard<'static, Vec<Armed>> {
    ARMED.lock().unwrap_or_else(|e| e.into_inner())
}

fn install_panic_hook() {
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            stop_guards_of_the_panicking_owner();
            previous(info);
        }));
    });
}

/// The hook's part: fire the stoppers armed by the task (or thread) now panicking.
fn stop_guards_of_the_panicking_owner() {
    let owner = Owner::current();
    // The registry is locked only for a push or a removal, never around foreign code; while
    // it is held (by this thread panicking inside one, out of memory, or by another thread for
    // that instant), skip: the drops still stop.
    let stoppers = match StopContext::PanicHook.lock(&ARMED) {
        Some(list) => matching(&list, owner),
        None => return,
    };
    for s in stoppers {
        s.stop_in_panic_hook();
    }
}

fn matching(list: &[Armed], owner: Owner) -> Vec<MotorStopper> {
    list.iter()
        .filter(|a| a.owner == owner)
        .map(|a| a.stopper.clone())
        .collect()
}

/// Stops the motor when dropped, and as soon as the task (or thread) that made it panics:
/// hold one for the whole time the motor may run.
#[derive(Debug)]
pub struct MotorGuard {
    stopper: MotorStopper,
    guard_id: u64,
}

impl MotorGuard {
    /// A guard for the motor behind `stopper`, armed for the current task (or thread).
    pub fn new(stopper: MotorStopper) -> Self {
        install_panic_hook();
        let guard_id = NEXT_GUARD_ID.fetch_add(1, Ordering::Relaxed);
        armed().push(Armed {
            guard_id,
            owner: Owner::current(),
            stopper: stopper.clone(),
        });
        Self { stopper, guard_id }
    }
}

impl Drop for MotorGuard {
    fn drop(&mut self) {
        armed().retain(|a| a.guard_id != self.guard_id);
        self.stopper.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicU32;

    fn counting() -> (MotorStopper, Arc<AtomicU32>, Arc<AtomicU32>) {
        let normal = Arc::new(AtomicU32::new(0));
        let hook = Arc::new(AtomicU32::new(0));
        let (n, h) = (Arc::clone(&normal), Arc::clone(&hook));
        let stopper = MotorStopper::new(move |cx| match cx {
            StopContext::Normal => {
                n.fetch_add(1, Ordering::SeqCst);
            }
            StopContext::PanicHook => {
                h.fetch_add(1, Ordering::SeqCst);
            }
        });
        (stopper, normal, hook)
    }

    #[test]
    fn the_hook_stops_only_the_panicking_threads_guards_before_unwinding() {
        let (mine, mine_normal, mine_hook) = counting();
        let (other, other_normal, other_hook) = counting();
        let _other_guard = MotorGuard::new(other);
        let seen_in_hook = Arc::new(AtomicU32::new(u32::MAX));
        let seen = Arc::clone(&seen_in_hook);
        let mine_hook_2 = Arc::clone(&mine_hook);
        let joined = std::thread::spawn(move || {
            let _guard = MotorGuard::new(mine);
            // Record what the hook had done by the time the unwinding reaches this drop.
            struct Probe(Arc<AtomicU32>, Arc<AtomicU32>);
            impl Drop for Probe {
                fn drop(&mut self) {
                    self.0
                        .store(self.1.load(Ordering::SeqCst), Ordering::SeqCst);
                }
            }
            let _probe = Probe(seen, mine_hook_2);
            panic!("bug with the motor running");
        })
        .join();
        assert!(joined.is_err());
        assert_eq!(
            seen_in_hook.load(Ordering::SeqCst),
            1,
            "stopped by the hook before the unwinding"
        );
        assert_eq!(mine_hook.load(Ordering::SeqCst), 1);
        assert_eq!(mine_normal.load(Ordering::SeqCst), 1, "and by the drop");
        assert_eq!(
            other_hook.load(Ordering::SeqCst),
            0,
            "another thread's guard"
        );
        assert_eq!(other_normal.load(Ordering::SeqCst), 0);
    }

    #[test]
    fn a_dropped_guard_is_disarmed() {
        let (stopper, normal, hook) = counting();
        drop(MotorGuard::new(stopper));
        assert_eq!(normal.load(Ordering::SeqCst), 1);
        let joined = std::thread::spawn(|| panic!("later bug")).join();
        assert!(joined.is_err());
        assert_eq!(hook.load(Ordering::SeqCst), 0);
        assert!(armed().iter().all(|a| a.owner != Owner::current()));
    }

    #[test]
    fn guards_in_tokio_tasks_belong_to_their_task() {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .expect("runtime");
        let (quiet, _, quiet_hook) = counting();
        let (loud, _, loud_hook) = counting();
        rt.block_on(async {
            // Two tasks on the same worker thread: only the panicking one's guard fires.
            let bystander = tokio::spawn(async move {
                let _g = MotorGuard::new(quiet);
                tokio::time::sleep(std::time::Duration::from_millis(200)).await;
            });
            let failing = tokio::spawn(async move {
                let _g = MotorGuard::new(loud);
                tokio::task::yield_now().await;
                panic!("bug in a task");
            });
            assert!(failing.await.is_err());
            assert_eq!(loud_hook.load(Ordering::SeqCst), 1);
            assert_eq!(quiet_hook.load(Ordering::SeqCst), 0);
            bystander.abort();
        });
    }
}
