//! The clock every device, rig and acquisition task reads: real time, N times faster, or as fast
//! as possible.
//!
//! All times are *rig seconds* since the clock started ([`Clock::now_s`]). On real hardware rig
//! seconds are wall seconds. The simulated and replay rigs run on a virtual clock: with
//! [`ClockMode::Faster`] one wall second is N rig seconds; with [`ClockMode::AsFastAsPossible`] the
//! clock jumps to the next timer whenever every task is waiting on one (tokio's paused clock, so
//! the runtime must come from [`ClockMode::runtime`]: it is a single-threaded runtime started
//! paused). Real drivers must not be used with `AsFastAsPossible`: a pending serial read does not
//! hold the paused clock back, so their timeouts would fire at once.
//!
//! Simulated rigs at a speed factor run on [`ClockMode::Paced`] (see [`ClockMode::for_simulation`]):
//! the same paused virtual clock, advancing as fast as possible but never ahead of N × the wall
//! time since the runtime started. A pacer task in the runtime holds it back: while rig time is
//! due it lets the clock jump (at most to the due time), and once rig time has caught up it waits
//! on the wall clock in a blocking task, which stops tokio from advancing the paused clock while
//! the other tasks keep running. Unlike [`ClockMode::Faster`] (tokio's clock scaled N×, where
//! every sleep lasts at least the timer's 1 ms of wall time, N ms of rig time) no device falls
//! behind its own clock at high N: the run goes N times faster than real time when the machine
//! keeps up, and simply slower when it does not, with the same results either way. Every
//! simulated bench and `rigd record --rig sim|replay` use it.

use std::time::Duration;

/// How rig time relates to wall time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClockMode {
    /// Rig seconds are wall seconds.
    Real,
    /// Rig time runs this many times faster than wall time (> 0).
    Faster(f64),
    /// Rig time jumps ahead whenever everything waits on a timer (simulation and replay only).
    AsFastAsPossible,
    /// The virtual clock of `AsFastAsPossible`, held back to at most this many times the wall
    /// time since the runtime started (> 0; simulation and replay only).
    Paced(f64),
}

impl ClockMode {
    /// Parse `--speed`: `max` (as fast as possible), `1` (real time) or a factor such as `10`.
    pub fn parse(text: &str) -> Result<Self, String> {
        let t = text.trim();
        if t.eq_ignore_ascii_case("max") {
            return Ok(Self::AsFastAsPossible);
        }
        match t.parse::<f64>() {
            Ok(f) if f.is_finite() && f > 0.0 => {
                if f == 1.0 {
                    Ok(Self::Real)
                } else {
                    Ok(Self::Faster(f))
                }
            }
            _ => Err(format!(
                "speed {t:?}: expected `max` or a positive factor such as 1 or 10"
            )),
        }
    }

    /// The mode a simulated or replayed rig runs on when `self` is asked for: its devices always
    /// run on the paused virtual clock, paced to the asked factor (real time is factor 1) unless
    /// it is `AsFastAsPossible`.
    pub fn for_simulation(self) -> Self {
        match self {
            Self::AsFastAsPossible => Self::AsFastAsPossible,
            Self::Real => Self::Paced(1.0),
            Self::Faster(f) | Self::Paced(f) if f.is_finite() && f > 0.0 => Self::Paced(f),
            Self::Faster(_) | Self::Paced(_) => Self::AsFastAsPossible,
        }
    }

    /// A tokio runtime fit for this mode: paused single-threaded for `AsFastAsPossible` and
    /// `Paced` (the latter with its pacer task spawned), otherwise a multi-threaded one with two
    /// workers.
    pub fn runtime(self) -> std::io::Result<tokio::runtime::Runtime> {
        match self {
            Self::AsFastAsPossible => tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .start_paused(true)
                .build(),
            Self::Paced(factor) => {
                let rt = tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .start_paused(true)
                    .build()?;
                if factor.is_finite() && factor > 0.0 {
                    rt.spawn(pace(factor));
                }
                Ok(rt)
            }
            _ => tokio::runtime::Builder::new_multi_thread()
                .worker_threads(2)
                .enable_all()
                .build(),
        }
    }

    /// Rig seconds per tokio second.
    fn speed(self) -> f64 {
        match self {
            Self::Faster(f) if f.is_finite() && f > 0.0 => f,
            _ => 1.0,
        }
    }
}

/// Wall-clock time now, Unix seconds (0 if the system clock is before 1970): the time stamps
/// of stored records.
pub fn unix_now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// Wall time the pacer waits once rig time has caught up.
const PACE_STEP: Duration = Duration::from_millis(1);

/// The pacer of [`ClockMode::Paced`]: keeps the runtime's paused clock at or behind `factor` ×
/// the wall time since it first ran. It runs until the runtime is dropped.
async fn pace(factor: f64) {
    let tokio0 = tokio::time::Instant::now();
    let wall0 = std::time::Instant::now();
    // tokio rounds a timer up to its next 1 ms tick: aim that much early so that the jump never
    // passes the due time.
    let tick = Duration::from_millis(1);
    loop {
        let due = tokio0 + Duration::from_secs_f64(wall0.elapsed().as_secs_f64() * factor);
        if due > tokio::time::Instant::now() + tick {
            // Everything may run up to `due`; the clock jumps no further than this timer.
            tokio::time::sleep_until(due - tick).await;
        } else {
            // Caught up: wait on the wall clock. A blocking task holds the paused clock (tokio
            // does not auto-advance while one runs) and leaves the runtime to the other tasks.
            let _ = tokio::task::spawn_blocking(|| std::thread::sleep(PACE_STEP)).await;
        }
    }
}

/// A started clock; cheap to clone, all clones read the same time.
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    mode: ClockMode,
    origin: tokio::time::Instant,
    speed: f64,
}

impl Clock {
    /// Start a clock now (call inside the runtime from [`ClockMode::runtime`] for
    /// `AsFastAsPossible` and `Paced`).
    pub fn start(mode: ClockMode) -> Self {
        Self {
            mode,
            origin: tokio::time::Instant::now(),
            speed: mode.speed(),
        }
    }

    /// A real-time clock started now.
    pub fn real() -> Self {
        Self::start(ClockMode::Real)
    }

    /// The mode it runs in.
    pub fn mode(&self) -> ClockMode {
        self.mode
    }

    /// Rig seconds since start.
    pub fn now_s(&self) -> f64 {
        self.origin.elapsed().as_secs_f64() * self.speed
    }

    /// The tokio duration that `rig_s` rig seconds take.
    pub fn to_tokio(&self, rig_s: f64) -> Duration {
        if rig_s.is_finite() && rig_s > 0.0 {
            Duration::from_secs_f64(rig_s / self.speed)
        } else {
            Duration::ZERO
        }
    }

    /// Sleep for `rig_s` rig seconds.
    pub async fn sleep_s(&self, rig_s: f64) {
        tokio::time::sleep(self.to_tokio(rig_s)).await;
    }

    /// Sleep until the clock reads `t_s` (returns at once if it already does).
    pub async fn sleep_until_s(&self, t_s: f64) {
        let deadline = self.origin + self.to_tokio(t_s);
        tokio::time::sleep_until(deadline).await;
    }

    /// Run `fut` with a limit of `rig_s` rig seconds; `None` when it ran out.
    pub async fn timeout<F: std::future::Future>(&self, rig_s: f64, fut: F) -> Option<F::Output> {
        tokio::time::timeout(self.to_tokio(rig_s), fut).await.ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speed_parses() {
        assert_eq!(ClockMode::parse("max"), Ok(ClockMode::AsFastAsPossible));
        assert_eq!(ClockMode::parse("1"), Ok(ClockMode::Real));
        assert_eq!(ClockMode::parse("10"), Ok(ClockMode::Faster(10.0)));
        assert!(ClockMode::parse("-3").is_err());
        assert!(ClockMode::parse("fast").is_err());
    }

    #[test]
    fn as_fast_as_possible_skips_sleeps() {
        let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
        let wall = std::time::Instant::now();
        let rig_s = rt.block_on(async {
            let clock = Clock::start(ClockMode::AsFastAsPossible);
            clock.sleep_s(3600.0).await;
            clock.sleep_until_s(7200.0).await;
            clock.now_s()
        });
        assert!((rig_s - 7200.0).abs() < 1e-3, "{rig_s}");
        assert!(wall.elapsed() < Duration::from_secs(5));
    }

    #[test]
    fn faster_clock_scales() {
        let rt = ClockMode::Faster(100.0).runtime().unwrap();
        let wall = std::time::Instant::now();
        let rig_s = rt.block_on(async {
            let clock = Clock::start(ClockMode::Faster(100.0));
            clock.sleep_s(10.0).await;
            clock.now_s()
        });
        let wall_s = wall.elapsed().as_secs_f64();
        assert!(rig_s >= 10.0, "{rig_s}");
        assert!((0.099..2.0).contains(&wall_s), "{wall_s}");
    }

    #[test]
    fn paced_clock_keeps_every_tick_and_never_runs_ahead_of_wall_time() {
        let factor = 200.0;
        let mode = ClockMode::Paced(factor);
        let rt = mode.runtime().unwrap();
        // Taken before the pacer starts: wall × factor from here bounds the pacer's allowance.
        let wall = std::time::Instant::now();
        let (ticks, ahead_s, rig_s) = rt.block_on(async move {
            let clock = Clock::start(mode);
            let ticker = tokio::spawn(async move {
                let mut ticks = 0u32;
                let mut ahead_s = f64::NEG_INFINITY;
                while clock.now_s() < 2.0 {
                    clock.sleep_s(0.01).await;
                    ticks += 1;
                    ahead_s = ahead_s.max(clock.now_s() - wall.elapsed().as_secs_f64() * factor);
                }
                (ticks, ahead_s)
            });
            clock.sleep_s(2.0).await;
            let (ticks, ahead_s) = ticker.await.unwrap();
            (ticks, ahead_s, clock.now_s())
        });
        let wall_s = wall.elapsed().as_secs_f64();
        // Every 10 ms tick of 2 s happened (a clock scaled 200× would have managed about 10).
        assert!((198..=202).contains(&ticks), "{ticks} ticks");
        assert!(
            ahead_s <= 1e-6,
            "rig time ran {ahead_s} s ahead of wall × {factor}"
        );
        assert!(rig_s >= 2.0, "{rig_s}");
        assert!((0.0099..3.0).contains(&wall_s), "{wall_s}");
    }

    #[test]
    fn paced_at_one_is_real_time_and_simulation_modes_map() {
        let mode = ClockMode::Real.for_simulation();
        assert_eq!(mode, ClockMode::Paced(1.0));
        assert_eq!(
            ClockMode::Faster(500.0).for_simulation(),
            ClockMode::Paced(500.0)
        );
        assert_eq!(
            ClockMode::AsFastAsPossible.for_simulation(),
            ClockMode::AsFastAsPossible
        );
        let rt = mode.runtime().unwrap();
        let wall = std::time::Instant::now();
        let rig_s = rt.block_on(async move {
            let clock = Clock::start(mode);
            clock.sleep_s(0.2).await;
            clock.now_s()
        });
        let wall_s = wall.elapsed().as_secs_f64();
        assert!(rig_s >= 0.2, "{rig_s}");
        assert!((0.195..2.0).contains(&wall_s), "{wall_s}");
    }
}
