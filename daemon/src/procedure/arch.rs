//! The arch/stall alarm, sans IO: during a collection, the mass the balance gained over the
//! last few seconds against what the reduced-order model ([`sim_twin::twin::rom`]) expects over
//! the same seconds. When the bench falls well behind (an arch over the outlet, a jammed wheel,
//! an empty hopper) the run gets one alarm: stored as an event of the run (a `collect → collect`
//! transition whose reason is the alarm) and as a flag (the run is kept out of the statistics
//! and repeated, as any flagged run), shown by `rigd campaign` and published for the live page
//! as an `alarm`.
//!
//! # Rule ([`ArchRule::STANDARD`])
//! At every balance reading from [`ArchRule::from_s`] (5 s) into the collection, the mass gained
//! over the last [`ArchRule::window_s`] (3 s) is compared with the ROM's mass over that window;
//! below [`ArchRule::threshold`] (50 %) of it, the alarm is raised. A discharge that stops at
//! `t_a` is seen once the window holds less than half the model's mass, `3 − 1.5 / r` s later
//! for a run at `r` times the model's rate (1.5 s at `r = 1`), at the next reading (0.1 s
//! apart); a partial arch that leaves a fraction `ρ < 0.5` of the flow after `1.5 s / (1 − ρ)`.
//! The stated delay: an arch that begins 3.5 s or more into the collection and lasts 2 s or
//! more raises the alarm within 2 s (before the balance's own lag). Why these figures: the
//! between-replicate scatter of the study's masses is 4 % (SD over mean, Table 14), and the
//! ROM's level is the bench's own after a few runs, so a healthy run stays within ~15 % of the
//! model; half is far outside that, yet a stopped flow crosses it in 1.5 s. The 5 s start leaves
//! the first grains time to reach the pan and the balance's filter time to follow. The
//! false-alarm rate and detection delay measured on the simulated rig are in docs/campaigns.md
//! ("The discharge model and the arch/stall alarm").

use std::collections::VecDeque;

use serde::Serialize;
use sim_twin::twin::rom::{Rom, RomInput};

/// When the alarm is raised (module docs, "Rule").
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ArchRule {
    /// The window the balance's gain is taken over, s.
    pub window_s: f64,
    /// The alarm is raised below this fraction of the ROM's mass over the window.
    pub threshold: f64,
    /// Judged from this far into the collection, s.
    pub from_s: f64,
}

impl ArchRule {
    /// 3 s, 50 %, from 5 s.
    pub const STANDARD: Self = Self {
        window_s: 3.0,
        threshold: 0.5,
        from_s: 5.0,
    };
}

impl Default for ArchRule {
    fn default() -> Self {
        Self::STANDARD
    }
}

/// An arch/stall alarm of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ArchAlarm {
    /// When, s on the driver's clock (Unix s on a bench).
    pub t_s: f64,
    /// How far into the collection, s.
    pub collect_t_s: f64,
    /// The window, s.
    pub window_s: f64,
    /// What the balance gained over it, g.
    pub observed_g: f64,
    /// What the ROM expects over it, g.
    pub expected_g: f64,
    /// The rule's threshold (fraction of `expected_g`).
    pub threshold: f64,
}

impl ArchAlarm {
    /// The alarm in one line.
    pub fn message(&self) -> String {
        format!(
            "arch/stall alarm {:.1} s into the collection: the balance gained {:.1} g in the last {:.1} s, {:.0} % of the {:.1} g the discharge model expects (alarm below {:.0} %)",
            self.collect_t_s,
            self.observed_g,
            self.window_s,
            100.0 * self.observed_g / self.expected_g,
            self.expected_g,
            100.0 * self.threshold
        )
    }

    /// The run's flag reason.
    pub fn flag_reason(&self) -> String {
        format!(
            "arch/stall alarm {:.1} s into the collection ({:.1} g in {:.1} s, {:.1} g expected)",
            self.collect_t_s, self.observed_g, self.window_s, self.expected_g
        )
    }

    /// The alarm as the live page's `alarm` event: a warning from the `hopper`.
    pub fn live(&self) -> rig_web::live::Alarm {
        rig_web::live::Alarm {
            t_s: self.t_s,
            severity: rig_web::live::AlarmSeverity::Warning,
            source: "hopper".into(),
            message: self.message(),
        }
    }
}

/// Watches one collection (see the module docs).
#[derive(Debug, Clone)]
pub struct ArchWatch {
    rule: ArchRule,
    rom: Rom,
    input: RomInput,
    /// Collection start and tare, once started.
    start: Option<(f64, f64)>,
    /// (s into the collection, g over the tare), the last window's and one before it.
    readings: VecDeque<(f64, f64)>,
    fired: bool,
    /// The lowest window gain over the model's seen in this collection.
    lowest: Option<f64>,
}

impl ArchWatch {
    /// A watch of a run the ROM `rom` expects `input` of, under `rule`.
    pub fn new(rom: Rom, input: RomInput, rule: ArchRule) -> Self {
        Self {
            rule,
            rom,
            input,
            start: None,
            readings: VecDeque::new(),
            fired: false,
            lowest: None,
        }
    }

    /// The lowest ratio of the balance's gain over the window to the model's seen in this
    /// collection so far (how near a run came to the alarm); `None` before the first judged
    /// reading.
    pub fn lowest_ratio(&self) -> Option<f64> {
        self.lowest
    }

    /// The rule.
    pub fn rule(&self) -> ArchRule {
        self.rule
    }

    /// The ROM's mass `t_s` into the collection, g.
    pub fn expected_g(&self, t_s: f64) -> f64 {
        self.rom.mass_g(&self.input, t_s)
    }

    /// The collection (and the metering wheel) started at `t_s` with the balance tared at
    /// `tare_g`.
    pub fn start(&mut self, t_s: f64, tare_g: f64) {
        self.start = Some((t_s, if tare_g.is_finite() { tare_g } else { 0.0 }));
        self.readings.clear();
        self.readings.push_back((0.0, 0.0));
        self.fired = false;
        self.lowest = None;
    }

    /// A balance reading `mass_g` at `t_s`: the alarm, the first time the rule is met.
    pub fn observe(&mut self, t_s: f64, mass_g: f64) -> Option<ArchAlarm> {
        let (t0, tare) = self.start?;
        let t = t_s - t0;
        if self.fired || !t.is_finite() || !mass_g.is_finite() {
            return None;
        }
        if self.readings.back().is_some_and(|&(last, _)| t <= last) {
            return None;
        }
        self.readings.push_back((t, mass_g - tare));
        let w = self.rule.window_s;
        // Keep one reading at or before the window's start.
        while self.readings.len() > 2 && self.readings[1].0 <= t - w {
            self.readings.pop_front();
        }
        if t < self.rule.from_s || t - w < 0.0 {
            return None;
        }
        let before = mass_at(&self.readings, t - w)?;
        let observed = mass_g - tare - before;
        let expected = self.expected_g(t) - self.expected_g(t - w);
        if expected > 0.0 {
            let ratio = observed / expected;
            self.lowest = Some(self.lowest.map_or(ratio, |l: f64| l.min(ratio)));
        }
        if expected > 0.0 && observed < self.rule.threshold * expected {
            self.fired = true;
            return Some(ArchAlarm {
                t_s,
                collect_t_s: t,
                window_s: w,
                observed_g: observed,
                expected_g: expected,
                threshold: self.rule.threshold,
            });
        }
        None
    }
}

/// The mass at `t`, linearly between the readings around it; `None` before the first.
fn mass_at(r: &VecDeque<(f64, f64)>, t: f64) -> Option<f64> {
    let k = r.iter().position(|&(x, _)| x > t)?;
    if k == 0 {
        return None;
    }
    let ((a, ma), (b, mb)) = (r[k - 1], r[k]);
    Some(ma + (mb - ma) * (t - a) / (b - a))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The study's no-vibration rate: 464.305 g in 30 s.
    const RATE: f64 = 464.305 / 30.0;

    fn watch() -> ArchWatch {
        let mut w = ArchWatch::new(
            Rom::table_14(),
            RomInput::new(30.0, 0.0, 0.0, 0.0),
            ArchRule::STANDARD,
        );
        w.start(100.0, 2.0);
        w
    }

    /// Readings every 0.1 s of a discharge at `rate(t)` g/s (integrated in 0.01 s steps) over a
    /// 2 g tare; the first alarm.
    fn run(rate: impl Fn(f64) -> f64) -> Option<ArchAlarm> {
        let mut w = watch();
        let mut m = 2.0;
        for i in 1..=300 {
            let t = f64::from(i) * 0.1;
            m += (0..10)
                .map(|j| rate(t - 0.1 + (f64::from(j) + 0.5) * 0.01) * 0.01)
                .sum::<f64>();
            if let Some(a) = w.observe(100.0 + t, m) {
                return Some(a);
            }
        }
        None
    }

    #[test]
    fn a_steady_flow_at_half_the_model_and_more_raises_nothing() {
        assert_eq!(run(|_| RATE), None);
        let mut w = watch();
        for i in 1..=300 {
            let t = f64::from(i) * 0.1;
            let rate = if t > 20.0 { 0.8 * RATE } else { RATE };
            let m = 2.0 + RATE * t.min(20.0) + rate * (t - 20.0).max(0.0);
            assert_eq!(w.observe(100.0 + t, m), None);
        }
        let lowest = w.lowest_ratio().unwrap();
        assert!((lowest - 0.8).abs() < 1e-6, "{lowest}");
        assert_eq!(run(|_| 0.51 * RATE), None);
        // A flow that pulses ±30 % at 3 Hz (the flutes) stays well clear.
        assert_eq!(
            run(|t| RATE * (1.0 + 0.3 * (std::f64::consts::TAU * 3.0 * t).sin())),
            None
        );
    }

    #[test]
    fn a_stop_is_seen_once_half_the_window_is_missing() {
        // Stopped at 12.03 s: the window [t − 3, t] holds (12.03 − (t − 3)) × rate, below half
        // of 3 × rate once t > 13.53 s: the reading at 13.6 s, with 1.43 s of flow in it.
        let a = run(|t| {
            if (12.03..20.0).contains(&t) {
                0.0
            } else {
                RATE
            }
        })
        .unwrap();
        assert!((a.collect_t_s - 13.6).abs() < 1e-6, "{a:?}");
        assert!((a.t_s - 113.6).abs() < 1e-9);
        assert!((a.expected_g - 3.0 * RATE).abs() < 1e-9);
        assert!((a.observed_g - 1.43 * RATE).abs() < 1e-6, "{a:?}");
        assert!(
            a.message().contains("13.6 s into the collection"),
            "{}",
            a.message()
        );
        // A flow that never starts: judged from 5 s.
        let a = run(|_| 0.0).unwrap();
        assert!((a.collect_t_s - 5.0).abs() < 1e-6, "{a:?}");
        // A partial arch leaving 20 % from 10 s: 11 − 0.8 t < 1.5 once t > 11.875 s.
        let a = run(|t| if t >= 10.0 { 0.2 * RATE } else { RATE }).unwrap();
        assert!((a.collect_t_s - 11.9).abs() < 1e-6, "{a:?}");
    }

    #[test]
    fn one_alarm_per_collection_and_nothing_before_it_starts() {
        let mut w = ArchWatch::new(
            Rom::table_14(),
            RomInput::new(30.0, 0.0, 0.0, 0.0),
            ArchRule::STANDARD,
        );
        assert_eq!(w.observe(10.0, 0.0), None, "not started");
        w.start(0.0, 0.0);
        let mut alarms = 0;
        for i in 1..=300 {
            if w.observe(f64::from(i) * 0.1, 0.0).is_some() {
                alarms += 1;
            }
        }
        assert_eq!(alarms, 1);
        // Nonsense readings are ignored, never an alarm or a panic.
        w.start(0.0, f64::NAN);
        assert_eq!(w.observe(f64::NAN, 1.0), None);
        assert_eq!(w.observe(6.0, f64::INFINITY), None);
        // Without a wheel the model expects nothing: no alarm.
        let mut idle = ArchWatch::new(
            Rom::table_14(),
            RomInput::new(0.0, 0.0, 0.0, 0.0),
            ArchRule::STANDARD,
        );
        idle.start(0.0, 0.0);
        assert!((1..=300).all(|i| idle.observe(f64::from(i) * 0.1, 0.0).is_none()));
    }

    #[test]
    fn the_live_alarm_is_a_hopper_warning_with_the_message() {
        let a = run(|_| 0.0).unwrap();
        let live = a.live();
        assert_eq!(live.source, "hopper");
        assert_eq!(live.severity, rig_web::live::AlarmSeverity::Warning);
        assert_eq!(live.message, a.message());
        assert_eq!(live.t_s, a.t_s);
    }
}
