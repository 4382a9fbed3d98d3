//! The balance on the rig MCU's load cell: the `LoadCellSample` stream of
//! `firmware_protocol::mcu` (raw 24-bit counts, the MCU's sample counter and clock), turned into
//! grams, tare and stability by [`super::load_cell::LoadCellBalance`].
//!
//! [`McuBalance::on_link`] opens it on an [`McuLink`] (this module uses `mcu`, never the other
//! way). It shares the link with the MCU motor (`[devices.balance] backend = "mcu"` beside
//! `[devices.motor] backend = "mcu"`). Each [`Balance::read`](super::Balance::read) takes every
//! sample that arrived since the previous one into the stability window and returns the newest
//! (waiting for one if none came yet); a reading's time is the sample's arrival on the rig
//! clock, and its `raw` text keeps the MCU's counter and clock
//! (`mcu load cell #42 123456 counts t_us=4200000`). A gap in the counter counts as lost samples
//! and restarts the stability window.
//!
//! Errors: no sample for [`SAMPLE_TIMEOUT_S`] → [`ErrorKind::Timeout`]; the MCU's
//! `Fault { LoadCellTimeout }` → [`ErrorKind::Timeout`]; an MCU lost or closed →
//! [`ErrorKind::Lost`]; a saturated ADC → [`ErrorKind::Overload`] / [`ErrorKind::Underload`].

use super::load_cell::{Calibration, CountsSample, CountsSource, LoadCellBalance, Stability};
use super::mcu::McuLink;
use super::{Device, DeviceError, DeviceResult, ErrorKind};
use async_trait::async_trait;

/// How long a read waits for the next load-cell sample, rig seconds.
pub const SAMPLE_TIMEOUT_S: f64 = 1.0;

/// The balance on the MCU's load cell.
pub type McuBalance = LoadCellBalance<McuLoadCell>;

impl McuBalance {
    /// The balance on `link`'s samples from now on.
    pub fn on_link(link: McuLink, calibration: Calibration, stability: Stability) -> Self {
        let clock = link.clock();
        let (next, _) = link.samples_since(u64::MAX, &mut Vec::new());
        LoadCellBalance::new(McuLoadCell { link, next }, calibration, stability, clock)
    }
}

/// The MCU's load-cell sample stream as a [`CountsSource`].
#[derive(Debug)]
pub struct McuLoadCell {
    link: McuLink,
    next: u64,
}

impl McuLoadCell {
    fn err(&self, kind: ErrorKind, detail: impl Into<String>) -> DeviceError {
        DeviceError::new(self.name(), kind, detail)
    }
}

impl Device for McuLoadCell {
    fn name(&self) -> String {
        format!("balance backend {}", self.link.name())
    }
}

#[async_trait]
impl CountsSource for McuLoadCell {
    async fn next_samples(&mut self, out: &mut Vec<CountsSample>) -> DeviceResult<()> {
        let clock = self.link.clock();
        let deadline = clock.now_s() + SAMPLE_TIMEOUT_S;
        let news = self.link.notifier();
        loop {
            // Registered before looking, so that nothing arriving in between is missed.
            let notified = news.notified();
            if let Err(e) = self.link.health() {
                if e.kind() == ErrorKind::Lost {
                    return Err(DeviceError::new(self.name(), e.kind, e.detail));
                }
            }
            let before = out.len();
            let (next, adc_fault) = self.link.samples_since(self.next, out);
            self.next = next;
            if out.len() > before {
                return Ok(());
            }
            if adc_fault {
                return Err(self.err(
                    ErrorKind::Timeout,
                    "the MCU reports its load-cell ADC not ready (LoadCellTimeout): check the \
                     load cell's wiring and supply",
                ));
            }
            let left = deadline - clock.now_s();
            if left <= 0.0 || clock.timeout(left, notified).await.is_none() {
                return Err(self.err(
                    ErrorKind::Timeout,
                    format!(
                        "no load-cell sample from the MCU for {SAMPLE_TIMEOUT_S} s: does its \
                         firmware stream LoadCellSample?"
                    ),
                ));
            }
        }
    }

    fn raw_text(&self, s: &CountsSample) -> String {
        let mut t = String::from("mcu load cell");
        if let Some(q) = s.seq {
            t.push_str(&format!(" #{q}"));
        }
        t.push_str(&format!(" {} counts", s.counts));
        if let Some(us) = s.device_t_us {
            t.push_str(&format!(" t_us={us}"));
        }
        t
    }
}
