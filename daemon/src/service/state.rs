//! What the server owns and knows: the one job slot (one campaign at a time: [`Job`]), the
//! STOP flag and motor handles of the job, and the [`Snapshot`] of the rig that the bench's
//! tap and the job keep up to date and `GET /api/status` reads without asking the rig.

use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use tokio::sync::watch;

use crate::devices::{AccelSettings, MotorHold, MotorStopper};

/// A device heard within this long is `connected`; one not heard for longer, `stale`.
pub const HEARD_WITHIN: Duration = Duration::from_secs(2);

/// Lock through poisoning: a panic elsewhere must not take the status or the STOP down with it.
pub fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The operator's STOP for one job: the first reason given is kept. Clones share it.
#[derive(Debug, Clone, Default)]
pub struct StopFlag(Arc<Mutex<Option<String>>>);

impl StopFlag {
    /// Stop, with `reason` (kept only if no stop came before).
    pub fn set(&self, reason: &str) {
        let mut s = lock(&self.0);
        if s.is_none() {
            *s = Some(reason.to_string());
        }
    }

    /// The stop's reason, once stopped.
    pub fn get(&self) -> Option<String> {
        lock(&self.0).clone()
    }
}

/// Stop the job's motor from any thread: its stopper (at once) and its hold (so that nothing
/// in flight starts it again).
#[derive(Debug, Clone)]
pub struct MotorHandles {
    /// The driver's synchronous stop.
    pub stopper: MotorStopper,
    /// The latch that keeps it stopped.
    pub hold: MotorHold,
}

impl MotorHandles {
    /// Stop the motor now and keep it stopped.
    pub fn stop_and_hold(&self) {
        self.hold.engage();
        self.stopper.stop();
    }
}

/// How a job ended.
#[derive(Debug, Clone, PartialEq)]
pub struct JobEnd {
    /// Its campaign (`None`: it failed before one was stored).
    pub campaign_id: Option<i64>,
    /// What happened, in words.
    pub outcome: String,
    /// Whether the campaign was left paused.
    pub paused: bool,
    /// The run a STOP aborted, if one did.
    pub stopped_run: Option<i64>,
}

/// The job in the slot: a campaign being started, run or resumed on its own thread.
#[derive(Debug)]
pub struct Job {
    /// Its campaign, once known (a new campaign's id comes when it is stored).
    pub campaign_id: Option<i64>,
    /// The STOP flag the runner polls.
    pub stop: StopFlag,
    /// The bench's motor, once the bench is built.
    pub motor: Option<MotorHandles>,
    /// Becomes `Some` when the job has ended.
    pub ended: watch::Receiver<Option<JobEnd>>,
    /// Set when its runner has returned (the campaign's status is stored) and the job only
    /// stops the bench and leaves the slot.
    pub finishing: Arc<AtomicBool>,
    /// When it was started.
    pub started: Instant,
}

/// What runs now, as the status shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct RunningNow {
    /// The campaign; `None` while a new one is being set up.
    pub campaign_id: Option<i64>,
    /// The run; `None` between runs.
    pub run_id: Option<i64>,
    /// The run's treatment.
    pub treatment: Option<String>,
    /// The replicate procedure's state (`starting` while being set up, `between-runs`).
    pub state: String,
    /// When the state ends on the bench clock, Unix s, for timed states.
    pub deadline_unix_s: Option<f64>,
    /// Is a load prompt open?
    pub prompt_open: bool,
    /// Estimated time to finish the campaign, wall s.
    pub eta_s: Option<f64>,
}

/// The motor as last commanded and measured.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorNow {
    /// Set point, r/min.
    pub target_rpm: f64,
    /// Duty commanded, 0–1.
    pub duty: f64,
    /// Measured speed, r/min, while the closed loop measures it.
    pub achieved_rpm: Option<f64>,
}

/// The accelerometer as last heard.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AccelNow {
    /// The settings it streams with; `None` while it does not stream.
    pub settings: Option<AccelSettings>,
    /// When a sample last arrived.
    pub heard: Option<Instant>,
    /// Its measured sample rate, Hz.
    pub rate_hz: Option<f64>,
    /// Its battery, V, as last reported (kept when the stream stops).
    pub battery_v: Option<f64>,
}

/// The balance as last heard.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BalanceNow {
    /// When it was last read.
    pub heard: Option<Instant>,
    /// Readings a second, on the bench clock.
    pub rate_hz: Option<f64>,
}

/// Everything `GET /api/status` shows that changes.
#[derive(Debug, Clone, Default)]
pub struct Snapshot {
    /// What runs.
    pub running: Option<RunningNow>,
    /// The motor.
    pub motor: MotorNow,
    /// The accelerometer.
    pub accel: AccelNow,
    /// The balance.
    pub balance: BalanceNow,
    /// The bench clock's latest reading, Unix s.
    pub bench_unix_s: Option<f64>,
}

impl Snapshot {
    /// The bench clock now (its latest reading, else the wall clock).
    pub fn bench_now_s(&self) -> f64 {
        self.bench_unix_s.unwrap_or_else(crate::clock::unix_now_s)
    }
}

/// `connected` when heard within [`HEARD_WITHIN`], `stale` when held but silent,
/// `disconnected` when not held.
pub fn device_state(held: bool, heard: Option<Instant>) -> rig_web::DeviceState {
    match (held, heard) {
        (false, _) => rig_web::DeviceState::Disconnected,
        (true, Some(t)) if t.elapsed() <= HEARD_WITHIN => rig_web::DeviceState::Connected,
        (true, _) => rig_web::DeviceState::Stale,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_stop_reason_is_kept_and_every_clone_sees_it() {
        let a = StopFlag::default();
        let b = a.clone();
        assert_eq!(a.get(), None);
        b.set("operator stop");
        a.set("something later");
        assert_eq!(a.get().as_deref(), Some("operator stop"));
    }

    #[test]
    fn devices_are_connected_only_while_held_and_heard() {
        use rig_web::DeviceState::*;
        let now = Instant::now();
        assert_eq!(device_state(false, Some(now)), Disconnected);
        assert_eq!(device_state(true, Some(now)), Connected);
        assert_eq!(device_state(true, None), Stale);
        let long_ago = now.checked_sub(HEARD_WITHIN * 2).unwrap_or(now);
        if long_ago < now {
            assert_eq!(device_state(true, Some(long_ago)), Stale);
        }
    }
}
