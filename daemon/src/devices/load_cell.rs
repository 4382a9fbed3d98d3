//! What the load-cell balances share (the HX711 on the Pi in [`super::hx711`], the rig MCU's
//! ADC in [`super::mcu_balance`]): raw ADC counts to grams ([`Calibration`]), tare, the
//! stability criterion over a window of samples ([`Stability`]), and [`LoadCellBalance`], the
//! [`Balance`] over any [`CountsSource`].
//!
//! # Stability criterion
//! A reading is **stable** when the samples that arrived in the last `window_s` seconds (rig
//! clock, the newest included) are at least `min_samples` in number, none was lost between
//! them (a gap in the MCU's sample counter empties the window), and their masses span no more
//! than `band_g` (max − min). Defaults: 1 s, 5 samples, 0.1 g: at the HX711's 10 samples/s a
//! reading is called stable after one second within 0.1 g. A tare empties the window.
//!
//! # Range
//! The HX711 saturates at `0x7FFFFF` / `0x800000` outside its input range: such a sample is an
//! [`ErrorKind::Overload`] (or [`ErrorKind::Underload`] on the side of negative mass), never a
//! mass.

use super::{Balance, BalanceReading, Device, DeviceError, DeviceResult, ErrorKind};
use crate::clock::Clock;
use async_trait::async_trait;
use std::collections::VecDeque;

/// Largest 24-bit ADC reading (positive saturation).
pub const COUNTS_MAX: i32 = 0x7F_FFFF;
/// Smallest 24-bit ADC reading (negative saturation).
pub const COUNTS_MIN: i32 = -0x80_0000;

/// How long [`Balance::tare`] and [`Balance::read_stable`] wait for a stable window by
/// default, rig s ([`LoadCellBalance::set_stable_timeout_s`] changes it).
pub const STABLE_TIMEOUT_S: f64 = 10.0;

/// Raw counts to grams: `mass_g = (counts - tare_counts) * g_per_count`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    /// Grams per ADC count (finite, non-zero; negative if the cell is mounted the other way).
    pub g_per_count: f64,
    /// ADC counts at zero load.
    pub tare_counts: f64,
}

impl Calibration {
    /// The mass for `counts`, g.
    pub fn mass_g(&self, counts: i32) -> f64 {
        (f64::from(counts) - self.tare_counts) * self.g_per_count
    }
}

/// The stability criterion (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stability {
    /// Length of the window, rig s.
    pub window_s: f64,
    /// Largest spread (max − min) of the window's masses, g.
    pub band_g: f64,
    /// Fewest samples the window must hold.
    pub min_samples: usize,
}

impl Default for Stability {
    fn default() -> Self {
        Self {
            window_s: 1.0,
            band_g: 0.1,
            min_samples: 5,
        }
    }
}

/// One ADC conversion as a source delivers it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CountsSample {
    /// When it arrived, rig s.
    pub t_rig_s: f64,
    /// Signed 24-bit reading.
    pub counts: i32,
    /// The source's sample counter, if it has one (the MCU's `seq`).
    pub seq: Option<u32>,
    /// The device's own timestamp, µs, if it has one (the MCU's `t_us`).
    pub device_t_us: Option<u64>,
    /// Samples lost just before this one (a gap in `seq`, an overrun).
    pub lost_before: u32,
}

/// The recent samples, for the stability criterion and the tare.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleWindow {
    stability: Stability,
    samples: VecDeque<(f64, i32)>,
}

impl SampleWindow {
    /// An empty window with `stability`'s criterion.
    pub fn new(stability: Stability) -> Self {
        Self {
            stability,
            samples: VecDeque::new(),
        }
    }

    /// Add a sample; a sample after lost ones starts the window afresh. Samples older than the
    /// window are dropped.
    pub fn push(&mut self, s: &CountsSample) {
        if s.lost_before > 0 {
            self.samples.clear();
        }
        self.samples.push_back((s.t_rig_s, s.counts));
        let from = s.t_rig_s - self.stability.window_s;
        while self.samples.front().is_some_and(|&(t, _)| t <= from) {
            self.samples.pop_front();
        }
    }

    /// Forget every sample.
    pub fn clear(&mut self) {
        self.samples.clear();
    }

    /// Samples in the window.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Is the window empty?
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Does the window meet the criterion, with `g_per_count` grams per count?
    pub fn is_stable(&self, g_per_count: f64) -> bool {
        if self.samples.len() < self.stability.min_samples.max(1) {
            return false;
        }
        let (lo, hi) = self
            .samples
            .iter()
            .fold((i32::MAX, i32::MIN), |(lo, hi), &(_, c)| {
                (lo.min(c), hi.max(c))
            });
        (f64::from(hi) - f64::from(lo)) * g_per_count.abs() <= self.stability.band_g
    }

    /// Mean counts of the window (`None` when empty).
    pub fn mean_counts(&self) -> Option<f64> {
        if self.samples.is_empty() {
            return None;
        }
        let sum: f64 = self.samples.iter().map(|&(_, c)| f64::from(c)).sum();
        Some(sum / self.samples.len() as f64)
    }
}

/// Where a load-cell balance gets its conversions.
#[async_trait]
pub trait CountsSource: Device + Send {
    /// Append the conversions that arrived since the last call to `out`, at least one: waits
    /// for the next if there is none yet (within the source's own timeout).
    async fn next_samples(&mut self, out: &mut Vec<CountsSample>) -> DeviceResult<()>;

    /// The raw text recorded with a reading (e.g. `hx711 123456`).
    fn raw_text(&self, s: &CountsSample) -> String;
}

/// A [`Balance`] over a [`CountsSource`]: calibration, tare and the stability criterion.
pub struct LoadCellBalance<S> {
    source: S,
    calibration: Calibration,
    window: SampleWindow,
    clock: Clock,
    buf: Vec<CountsSample>,
    stable_timeout_s: f64,
}

impl<S: CountsSource> LoadCellBalance<S> {
    /// A balance over `source`.
    pub fn new(source: S, calibration: Calibration, stability: Stability, clock: Clock) -> Self {
        Self {
            source,
            calibration,
            window: SampleWindow::new(stability),
            clock,
            buf: Vec::new(),
            stable_timeout_s: STABLE_TIMEOUT_S,
        }
    }

    /// How long tare and read-stable wait for a stable window, rig s (non-finite or negative
    /// values are ignored).
    pub fn set_stable_timeout_s(&mut self, rig_s: f64) {
        if rig_s.is_finite() && rig_s >= 0.0 {
            self.stable_timeout_s = rig_s;
        }
    }

    /// The calibration in use (the tare changes it).
    pub fn calibration(&self) -> Calibration {
        self.calibration
    }

    /// The source.
    pub fn source(&self) -> &S {
        &self.source
    }

    /// The source, mutably (e.g. to reset an HX711).
    pub fn source_mut(&mut self) -> &mut S {
        &mut self.source
    }

    fn err(&self, kind: ErrorKind, detail: impl Into<String>) -> DeviceError {
        DeviceError::new(self.source.name(), kind, detail)
    }

    /// Take the next samples into the window; the newest one.
    async fn pull(&mut self) -> DeviceResult<CountsSample> {
        self.buf.clear();
        let mut buf = std::mem::take(&mut self.buf);
        let r = self.source.next_samples(&mut buf).await;
        for s in &buf {
            self.window.push(s);
        }
        let last = buf.last().copied();
        self.buf = buf;
        r?;
        last.ok_or_else(|| self.err(ErrorKind::Protocol, "the ADC source returned no sample"))
    }

    fn reading(&self, s: &CountsSample) -> DeviceResult<BalanceReading> {
        if s.counts >= COUNTS_MAX || s.counts <= COUNTS_MIN {
            let positive = (s.counts > 0) == (self.calibration.g_per_count > 0.0);
            let (kind, side) = if positive {
                (ErrorKind::Overload, "over")
            } else {
                (ErrorKind::Underload, "under")
            };
            return Err(self.err(
                kind,
                format!(
                    "load-cell ADC saturated at {} counts: the load is {side} the cell's range \
                     (check the load, the wiring and the excitation)",
                    s.counts
                ),
            ));
        }
        let mass_g = self.calibration.mass_g(s.counts);
        if !mass_g.is_finite() {
            return Err(self.err(
                ErrorKind::InvalidArgument,
                format!(
                    "calibration {} g/count, tare {} counts: not finite numbers",
                    self.calibration.g_per_count, self.calibration.tare_counts
                ),
            ));
        }
        Ok(BalanceReading {
            t_rig_s: s.t_rig_s,
            mass_g,
            stable: self.window.is_stable(self.calibration.g_per_count),
            raw: self.source.raw_text(s),
        })
    }

    /// Pull samples until the window is stable (within [`STABLE_TIMEOUT_S`]).
    async fn until_stable(&mut self, what: &str) -> DeviceResult<CountsSample> {
        let deadline = self.clock.now_s() + self.stable_timeout_s;
        loop {
            let s = self.pull().await?;
            self.reading(&s)?;
            if self.window.is_stable(self.calibration.g_per_count) {
                return Ok(s);
            }
            if self.clock.now_s() > deadline {
                return Err(self.err(
                    ErrorKind::Unstable,
                    format!(
                        "{what}: no stable reading within {} s (is the pan still moving, or the \
                         stability band too tight?)",
                        self.stable_timeout_s
                    ),
                ));
            }
        }
    }
}

impl<S: CountsSource> Device for LoadCellBalance<S> {
    fn name(&self) -> String {
        self.source.name()
    }
}

#[async_trait]
impl<S: CountsSource> Balance for LoadCellBalance<S> {
    /// Waits for a stable window and takes its mean counts as the new zero.
    async fn tare(&mut self) -> DeviceResult<()> {
        self.until_stable("tare").await?;
        if let Some(mean) = self.window.mean_counts() {
            self.calibration.tare_counts = mean;
        }
        self.window.clear();
        Ok(())
    }

    async fn read_stable(&mut self) -> DeviceResult<BalanceReading> {
        let s = self.until_stable("read stable").await?;
        self.reading(&s)
    }

    async fn read(&mut self) -> DeviceResult<BalanceReading> {
        let s = self.pull().await?;
        self.reading(&s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t_rig_s: f64, counts: i32, lost_before: u32) -> CountsSample {
        CountsSample {
            t_rig_s,
            counts,
            seq: None,
            device_t_us: None,
            lost_before,
        }
    }

    #[test]
    fn stable_needs_enough_samples_within_the_band() {
        let mut w = SampleWindow::new(Stability::default());
        for (k, c) in [100, 104, 98, 102].into_iter().enumerate() {
            w.push(&sample(k as f64 * 0.1, c, 0));
        }
        assert!(!w.is_stable(0.01), "4 samples < 5");
        w.push(&sample(0.4, 101, 0));
        assert!(w.is_stable(0.01), "spread 6 counts = 0.06 g");
        assert!(!w.is_stable(0.02), "0.12 g > 0.1 g");
        assert!(
            w.is_stable(-0.01),
            "the sign of the calibration does not matter"
        );
        w.push(&sample(0.5, 130, 0));
        assert!(!w.is_stable(0.01));
        assert!((w.mean_counts().unwrap_or(0.0) - 635.0 / 6.0).abs() < 1e-9);
    }

    #[test]
    fn old_samples_leave_and_a_gap_restarts_the_window() {
        let mut w = SampleWindow::new(Stability::default());
        w.push(&sample(0.0, 5000, 0));
        for k in 1..=5 {
            w.push(&sample(1.0 + k as f64 * 0.1, 100, 0));
        }
        assert_eq!(w.len(), 5, "the sample at 0 s is older than 1 s");
        assert!(w.is_stable(0.01));
        w.push(&sample(1.6, 100, 2));
        assert_eq!(w.len(), 1);
        assert!(!w.is_stable(0.01));
    }

    #[test]
    fn calibration_maps_counts_to_grams() {
        let c = Calibration {
            g_per_count: 0.002,
            tare_counts: 1000.0,
        };
        assert!((c.mass_g(51_000) - 100.0).abs() < 1e-9);
        assert!((c.mass_g(1000)).abs() < 1e-12);
    }
}
