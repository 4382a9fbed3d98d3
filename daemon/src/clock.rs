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

    /// A tokio runtime fit for this mode: paused single-threaded for `AsFastAsPossible`, otherwise
    /// a multi-threaded one with two workers.
    pub fn runtime(self) -> std::io::Result<tokio::runtime::Runtime> {
        match self {
            Self::AsFastAsPossible => tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .start_paused(true)
                .build(),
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

/// A started clock; cheap to clone, all clones read the same time.
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    mode: ClockMode,
    origin: tokio::time::Instant,
    speed: f64,
}

impl Clock {
    /// Start a clock now (call inside the runtime from [`ClockMode::runtime`] for
    /// `AsFastAsPossible`).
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
}
