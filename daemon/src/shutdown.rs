//! The one shutdown path of every process that drives the rig (`rigd campaign`, `rigd record`,
//! `rigd serve`): what SIGINT (Ctrl-C) and SIGTERM do.
//!
//! [`Shutdown::listen`] starts a listener for both signals on a thread of its own (with its own
//! small tokio runtime, so that it answers whatever the process's other runtimes are doing,
//! paused virtual clocks included). On the first signal it
//! 1. stops every motor at once: it fires the stopper of every armed
//!    [`MotorGuard`](crate::devices::MotorGuard) from the listener thread and halts the process's
//!    motors for good ([`crate::devices::guard::halt_all`]: from then on no motor of this
//!    process takes a non-zero duty, so a ramp or a trim in flight cannot start it again);
//! 2. publishes which signal it was: runners poll [`Shutdown::requested`] (synchronous code) or
//!    await [`Shutdown::wait`] / watch [`Shutdown::subscribe`] (async code), stop their drives
//!    through their ordinary path (the stop they can confirm), store the current run as
//!    `interrupted` with reason [`Signal::reason`] (`signal: SIGINT`), set its campaign `paused`
//!    and return; the command-line tools then exit with [`Signal::exit_code`] (130, 143).
//!
//! A second signal within [`FORCE_WINDOW`] of the first exits the process at once with the
//! same exit code, after firing the guards' stoppers again (the motor is stopped by the guard
//! even then; what was being stored is left to `rigd campaign resume`, as after a crash). A
//! second signal later than that only reminds the operator, and opens a new window.

use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// A second signal within this time of the first exits at once.
pub const FORCE_WINDOW: Duration = Duration::from_secs(2);

/// The signal that asked the process to shut down.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Signal {
    /// SIGINT: Ctrl-C at the terminal.
    Interrupt,
    /// SIGTERM: a service manager or `kill`.
    Terminate,
}

impl Signal {
    /// The signal's name: `SIGINT`, `SIGTERM`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Interrupt => "SIGINT",
            Self::Terminate => "SIGTERM",
        }
    }

    /// How a person calls it: `Ctrl-C`, `SIGTERM`.
    pub fn spoken(self) -> &'static str {
        match self {
            Self::Interrupt => "Ctrl-C",
            Self::Terminate => "SIGTERM",
        }
    }

    /// The reason stored with a run it interrupts: `signal: SIGINT`.
    pub fn reason(self) -> String {
        format!("signal: {}", self.name())
    }

    /// The exit status a command-line tool ends with after this signal, as shells expect
    /// (128 + the signal number): 130 for SIGINT, 143 for SIGTERM.
    pub fn exit_code(self) -> u8 {
        match self {
            Self::Interrupt => 130,
            Self::Terminate => 143,
        }
    }
}

impl std::fmt::Display for Signal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What the listener does with a signal ([`Escalation::on_signal`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SignalAction {
    /// The first signal (or the first after the window closed): stop the motors, ask for the
    /// orderly shutdown.
    Begin,
    /// A second signal within [`FORCE_WINDOW`] of the one before: exit at once.
    Force,
}

/// The listener's memory of signals: a second one within the window forces the exit.
#[derive(Debug, Clone, Copy, Default)]
pub struct Escalation {
    last: Option<Instant>,
}

impl Escalation {
    /// A signal arrived at `now`.
    pub fn on_signal(&mut self, now: Instant) -> SignalAction {
        let force = self
            .last
            .is_some_and(|t| now.saturating_duration_since(t) <= FORCE_WINDOW);
        self.last = Some(now);
        if force {
            SignalAction::Force
        } else {
            SignalAction::Begin
        }
    }
}

/// The process's shutdown request: which signal asked for it, if one did. Cheap to clone; every
/// clone sees the same request.
#[derive(Debug, Clone)]
pub struct Shutdown {
    tx: Arc<watch::Sender<Option<Signal>>>,
    rx: watch::Receiver<Option<Signal>>,
}

impl Default for Shutdown {
    fn default() -> Self {
        Self::manual()
    }
}

impl Shutdown {
    /// A shutdown request no signal sets (library users and tests set it with
    /// [`Shutdown::trigger`]).
    pub fn manual() -> Self {
        let (tx, rx) = watch::channel(None);
        Self {
            tx: Arc::new(tx),
            rx,
        }
    }

    /// Listen for SIGINT and SIGTERM in this process (see the module docs). Returns once both
    /// handlers are installed; call it once per process, before the motor can move.
    pub fn listen() -> std::io::Result<Self> {
        let shutdown = Self::manual();
        let tx = Arc::clone(&shutdown.tx);
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        std::thread::Builder::new()
            .name("rigd-signals".into())
            .spawn(move || listener(tx, ready_tx))?;
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(shutdown),
            Ok(Err(e)) => Err(e),
            Err(_) => Err(std::io::Error::other("the signal listener did not start")),
        }
    }

    /// Ask for the shutdown as `signal` would (the first request is kept).
    pub fn trigger(&self, signal: Signal) {
        self.tx.send_if_modified(|s| {
            if s.is_none() {
                *s = Some(signal);
                true
            } else {
                false
            }
        });
    }

    /// The signal that asked for the shutdown, if one did (for synchronous code to poll).
    pub fn requested(&self) -> Option<Signal> {
        *self.rx.borrow()
    }

    /// A receiver that changes once, when the shutdown is asked for (for `select!`).
    pub fn subscribe(&self) -> watch::Receiver<Option<Signal>> {
        self.rx.clone()
    }

    /// Resolves with the signal once the shutdown is asked for.
    pub async fn wait(&self) -> Signal {
        let mut rx = self.rx.clone();
        loop {
            if let Some(s) = *rx.borrow_and_update() {
                return s;
            }
            if rx.changed().await.is_err() {
                // The sender lives as long as any clone of `self`: not reached while we hold one.
                std::future::pending::<()>().await;
            }
        }
    }

    /// A receiver of `true` once the shutdown is asked for (the stop signal of
    /// [`crate::acquisition::record`]); must be called inside a tokio runtime.
    pub fn stop_flag(&self) -> watch::Receiver<bool> {
        let (tx, rx) = watch::channel(self.requested().is_some());
        let me = self.clone();
        tokio::spawn(async move {
            me.wait().await;
            let _ = tx.send(true);
        });
        rx
    }
}

/// The listener thread: install both handlers, report, then act on each signal.
fn listener(
    tx: Arc<watch::Sender<Option<Signal>>>,
    ready: std::sync::mpsc::Sender<std::io::Result<()>>,
) {
    use tokio::signal::unix::{signal, SignalKind};
    let rt = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            let _ = ready.send(Err(e));
            return;
        }
    };
    rt.block_on(async move {
        let handlers = signal(SignalKind::interrupt())
            .and_then(|int| Ok((int, signal(SignalKind::terminate())?)));
        let (mut int, mut term) = match handlers {
            Ok(h) => {
                let _ = ready.send(Ok(()));
                h
            }
            Err(e) => {
                let _ = ready.send(Err(e));
                return;
            }
        };
        let mut escalation = Escalation::default();
        loop {
            let sig = tokio::select! {
                Some(()) = int.recv() => Signal::Interrupt,
                Some(()) = term.recv() => Signal::Terminate,
                else => return,
            };
            match escalation.on_signal(Instant::now()) {
                SignalAction::Begin => {
                    // Motor first, from this thread, whatever the runner is doing.
                    crate::devices::guard::halt_all();
                    let first = tx.borrow().is_none();
                    tx.send_if_modified(|s| {
                        if s.is_none() {
                            *s = Some(sig);
                            true
                        } else {
                            false
                        }
                    });
                    if first {
                        eprintln!(
                            "rigd: {}: stopping the motor and storing the run ({} again within {} s exits at once)",
                            sig.spoken(),
                            sig.spoken(),
                            FORCE_WINDOW.as_secs()
                        );
                    } else {
                        eprintln!(
                            "rigd: {}: still shutting down ({} again within {} s exits at once)",
                            sig.spoken(),
                            sig.spoken(),
                            FORCE_WINDOW.as_secs()
                        );
                    }
                }
                SignalAction::Force => {
                    crate::devices::guard::halt_all();
                    let code = tx.borrow().unwrap_or(sig).exit_code();
                    eprintln!(
                        "rigd: {} again: exiting at once (motor stopped by its guard; `rigd campaign resume` repeats the run)",
                        sig.spoken()
                    );
                    std::process::exit(i32::from(code));
                }
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signals_name_their_reason_and_exit_status() {
        // 128 + the signal number (SIGINT 2, SIGTERM 15), what shells report.
        assert_eq!(Signal::Interrupt.exit_code(), 128 + 2);
        assert_eq!(Signal::Terminate.exit_code(), 128 + 15);
        assert_eq!(Signal::Interrupt.reason(), "signal: SIGINT");
        assert_eq!(Signal::Terminate.reason(), "signal: SIGTERM");
        assert_eq!(Signal::Interrupt.spoken(), "Ctrl-C");
    }

    #[test]
    fn a_second_signal_forces_only_within_the_window() {
        let t0 = Instant::now();
        let mut e = Escalation::default();
        assert_eq!(e.on_signal(t0), SignalAction::Begin);
        assert_eq!(
            e.on_signal(t0 + Duration::from_millis(1500)),
            SignalAction::Force
        );
        let mut e = Escalation::default();
        assert_eq!(e.on_signal(t0), SignalAction::Begin);
        // 2.5 s later: a reminder, and a new window from there.
        let late = t0 + Duration::from_millis(2500);
        assert_eq!(e.on_signal(late), SignalAction::Begin);
        assert_eq!(
            e.on_signal(late + Duration::from_millis(1999)),
            SignalAction::Force
        );
    }

    #[test]
    fn the_first_request_is_kept_and_every_clone_sees_it() {
        let s = Shutdown::manual();
        let other = s.clone();
        assert_eq!(s.requested(), None);
        other.trigger(Signal::Terminate);
        s.trigger(Signal::Interrupt);
        assert_eq!(s.requested(), Some(Signal::Terminate));
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        assert_eq!(rt.block_on(s.wait()), Signal::Terminate);
        let flag = rt.block_on(async { s.stop_flag() });
        assert!(*flag.borrow());
    }

    #[test]
    fn wait_wakes_when_the_request_comes() {
        let s = Shutdown::manual();
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let got = rt.block_on(async {
            let waiter = tokio::spawn({
                let s = s.clone();
                async move { s.wait().await }
            });
            let mut flag = s.stop_flag();
            tokio::task::yield_now().await;
            assert!(!*flag.borrow());
            s.trigger(Signal::Interrupt);
            flag.changed().await.unwrap();
            assert!(*flag.borrow());
            waiter.await.unwrap()
        });
        assert_eq!(got, Signal::Interrupt);
    }
}
