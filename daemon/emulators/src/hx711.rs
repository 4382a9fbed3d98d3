//! An emulated HX711 chip as the embedded-hal [`SpiBus`] its driver clocks it on (MOSI on
//! PD_SCK, MISO on DOUT): it follows PD_SCK bit by bit (one bit per microsecond, as the SPI bus
//! clocks it) and drives DOUT as the datasheet says, so the tests run the real driver's
//! patterns and decoding (`firmware_protocol::hx711`) against it.
//!
//! Modelled: free-running conversions at `rate_sps` (DOUT low when one is ready), 24 data bits
//! MSB first on the rising edges, the 25th–27th pulse choosing the next conversion's channel and
//! gain (A/128, B/32, A/64; the input is scaled by the gain and saturates at the 24-bit limits),
//! DOUT high after the read until the next conversion, power-down after PD_SCK high for over
//! 60 µs and the reset (channel A, gain 128, first conversion after `settling_s`) when it goes
//! low again, PD_SCK low between transfers. Faults to inject: DOUT stuck low or high.

use crate::SplitMix64;
use embedded_hal::spi::{ErrorKind, ErrorType, SpiBus};
use firmware_protocol::hx711::Gain;
use std::sync::{Arc, Mutex};

/// The chip's state; change the inputs while a driver reads it.
#[derive(Debug, Clone)]
pub struct ChipState {
    /// Channel A input, in counts at gain 128 (so gain 64 reads half of it).
    pub input_a_counts: f64,
    /// Channel B input, in counts at gain 32.
    pub input_b_counts: f64,
    /// Standard deviation of the noise added to each conversion, counts.
    pub noise_counts: f64,
    /// Conversions per second (10 or 80 on the RATE pin).
    pub rate_sps: f64,
    /// First conversion after power-up, s after it.
    pub settling_s: f64,
    /// DOUT stuck low (a short) — overrides everything.
    pub stuck_low: bool,
    /// DOUT stuck high (no chip, no power).
    pub stuck_high: bool,
    /// Reads completed (25–27 pulses).
    pub reads: u64,
    /// Times the chip was powered down.
    pub power_downs: u64,
    /// Reads with more than 27 pulses (a driver bug).
    pub overclocked_reads: u64,
    /// Gain of the conversion being read (the previous read's choice).
    pub gain: Gain,
    /// Pulses of each completed read, latest last (at most 64 kept).
    pub read_pulses: Vec<u32>,
}

/// The wire and the conversion cycle (the chip's inside).
#[derive(Debug, Clone)]
struct Wire {
    sck_high: bool,
    high_us: u32,
    powered: bool,
    next_ready_s: f64,
    latched: Option<i32>,
    pulses: u32,
    dout: bool,
    rng: SplitMix64,
}

impl Default for ChipState {
    fn default() -> Self {
        Self {
            input_a_counts: 0.0,
            input_b_counts: 0.0,
            noise_counts: 0.0,
            rate_sps: 80.0,
            settling_s: 0.05,
            stuck_low: false,
            stuck_high: false,
            reads: 0,
            power_downs: 0,
            overclocked_reads: 0,
            gain: Gain::A128,
            read_pulses: Vec::new(),
        }
    }
}

impl Default for Wire {
    fn default() -> Self {
        Self {
            sck_high: false,
            high_us: 0,
            powered: true,
            next_ready_s: 0.0,
            latched: None,
            pulses: 0,
            dout: true,
            rng: SplitMix64::new(711),
        }
    }
}

impl Wire {
    fn conversion(&mut self, s: &ChipState) -> i32 {
        let base = match s.gain {
            Gain::A128 => s.input_a_counts,
            Gain::A64 => s.input_a_counts * 0.5,
            Gain::B32 => s.input_b_counts,
        };
        let v = base + s.noise_counts * self.rng.normal();
        if v.is_nan() {
            0
        } else {
            v.round().clamp(-8_388_608.0, 8_388_607.0) as i32
        }
    }

    /// Bring the conversion cycle up to `now_s`: latch a conversion when one is due.
    fn advance(&mut self, s: &ChipState, now_s: f64) {
        if !self.powered || self.pulses > 0 {
            return;
        }
        if now_s >= self.next_ready_s {
            self.latched = Some(self.conversion(s));
            self.dout = false;
            // Free-running: the next conversion is a period after this one was due.
            let period = 1.0 / s.rate_sps.max(1.0);
            while self.next_ready_s <= now_s {
                self.next_ready_s += period;
            }
        }
    }

    fn finish_read(&mut self, s: &mut ChipState) {
        if self.pulses == 0 {
            return;
        }
        if self.pulses >= 25 {
            s.reads += 1;
            s.gain = match Gain::from_pulses(self.pulses) {
                Some(g) => g,
                None => {
                    s.overclocked_reads += 1;
                    s.gain
                }
            };
            s.read_pulses.push(self.pulses);
            if s.read_pulses.len() > 64 {
                s.read_pulses.remove(0);
            }
            self.latched = None;
        }
        self.pulses = 0;
    }

    fn power_up(&mut self, s: &mut ChipState, now_s: f64) {
        self.powered = true;
        s.gain = Gain::A128;
        self.pulses = 0;
        self.latched = None;
        self.dout = true;
        self.next_ready_s = now_s + s.settling_s;
    }

    /// One bit-time with PD_SCK at `high`; returns DOUT sampled in its middle.
    fn bit(&mut self, s: &mut ChipState, high: bool, now_s: f64) -> bool {
        let rising = high && !self.sck_high;
        self.sck_high = high;
        if high {
            self.high_us += 1;
            if self.high_us > 60 && self.powered {
                self.powered = false;
                s.power_downs += 1;
                self.pulses = 0;
                self.dout = true;
            }
        } else {
            if !self.powered {
                self.power_up(s, now_s);
            }
            self.high_us = 0;
        }
        if rising && self.powered {
            // Pulses shift a ready conversion out; without one they do nothing.
            if let Some(v) = self.latched {
                self.pulses += 1;
                self.dout = if self.pulses <= 24 {
                    ((v as u32) >> (24 - self.pulses)) & 1 == 1
                } else {
                    true
                };
            }
        }
        if s.stuck_low {
            false
        } else if s.stuck_high {
            true
        } else {
            self.dout
        }
    }
}

/// The time source of the chip's conversion cycle, s (the test's rig clock).
pub type Now = Box<dyn Fn() -> f64 + Send>;

/// The emulated chip: give it to the driver as its bus, keep [`Hx711Chip::state`] to program it.
pub struct Hx711Chip {
    state: Arc<Mutex<ChipState>>,
    wire: Wire,
    now_s: Now,
}

impl std::fmt::Debug for Hx711Chip {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Hx711Chip")
            .field("wire", &self.wire)
            .finish_non_exhaustive()
    }
}

/// The chip's state lock was poisoned by a panic in the test.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Poisoned;

impl embedded_hal::spi::Error for Poisoned {
    fn kind(&self) -> ErrorKind {
        ErrorKind::Other
    }
}

impl Hx711Chip {
    /// A chip powered up at `now_s()`, with `state`'s inputs and timing; `now_s` is its clock.
    pub fn new(state: ChipState, now_s: impl Fn() -> f64 + Send + 'static) -> Self {
        let mut state = state;
        let mut wire = Wire::default();
        wire.power_up(&mut state, now_s());
        Self {
            state: Arc::new(Mutex::new(state)),
            wire,
            now_s: Box::new(now_s),
        }
    }

    /// The shared state (inputs to change, counters to read).
    pub fn state(&self) -> Arc<Mutex<ChipState>> {
        Arc::clone(&self.state)
    }

    /// Clock `len` bytes: PD_SCK from `pd_sck` (low past its end), DOUT into `dout` (as far
    /// as it goes), as one SPI transfer.
    fn clock_bytes(
        &mut self,
        len: usize,
        pd_sck: &[u8],
        mut dout: Option<&mut [u8]>,
    ) -> Result<(), Poisoned> {
        let now_s = (self.now_s)();
        let mut s = self.state.lock().map_err(|_| Poisoned)?;
        let w = &mut self.wire;
        w.advance(&s, now_s);
        for i in 0..len {
            let byte = pd_sck.get(i).copied().unwrap_or(0);
            let mut o = 0u8;
            for k in (0..8).rev() {
                let high = (byte >> k) & 1 == 1;
                if w.bit(&mut s, high, now_s) {
                    o |= 1 << k;
                }
            }
            if let Some(slot) = dout.as_deref_mut().and_then(|d| d.get_mut(i)) {
                *slot = o;
            }
        }
        // Between transfers PD_SCK is low: a power-down ends, a read is complete.
        if w.sck_high {
            w.bit(&mut s, false, now_s);
        }
        w.finish_read(&mut s);
        Ok(())
    }
}

impl ErrorType for Hx711Chip {
    type Error = Poisoned;
}

impl SpiBus<u8> for Hx711Chip {
    fn read(&mut self, words: &mut [u8]) -> Result<(), Poisoned> {
        self.clock_bytes(words.len(), &[], Some(words))
    }

    fn write(&mut self, words: &[u8]) -> Result<(), Poisoned> {
        self.clock_bytes(words.len(), words, None)
    }

    fn transfer(&mut self, read: &mut [u8], write: &[u8]) -> Result<(), Poisoned> {
        self.clock_bytes(read.len().max(write.len()), write, Some(read))
    }

    fn transfer_in_place(&mut self, words: &mut [u8]) -> Result<(), Poisoned> {
        let out = words.to_vec();
        self.clock_bytes(out.len(), &out, Some(words))
    }

    fn flush(&mut self) -> Result<(), Poisoned> {
        Ok(())
    }
}
