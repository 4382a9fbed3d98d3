//! The uncertainties `rig_analysis` reports with its figures (`frequency_hz_u`, `speed_rpm_u`,
//! `amplitude_mm_u`) mean what they say: over synthetic captures of known truth with many seeds,
//! the expanded interval (k = 2) covers the truth about 95 % of the time and the standard one
//! (k = 1) about 68 %, for rates from arrival times and from the sensor clock, clipped crests
//! included (up to 75 % of samples clipped). The CI test uses 30 s captures and 60 seeds per
//! case; `full_coverage` (ignored, `cargo test -p rig-analysis --release --test main --
//! --ignored full_coverage --nocapture`) runs 500 seeds per case and prints the figures
//! docs/analysis.md quotes.

use rig_analysis::accel::AccelRecord;
use rig_analysis::synth::{generate, SynthPreset, SynthSpec, Transport};
use rig_analysis::{analyze, AnalysisOptions};

/// How a case's record is timed.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Clock {
    /// Host arrival times only.
    Arrivals,
    /// Plus a sensor clock that reads the true sample times to the millisecond.
    SensorMs,
}

fn record(spec: &SynthSpec, clock: Clock) -> (AccelRecord, rig_analysis::synth::SynthTruth) {
    let cap = generate(spec);
    let mut rec = cap.record();
    if clock == Clock::SensorMs {
        rec.sensor_time_s = cap
            .sample_times_s
            .iter()
            .map(|t| (t * 1000.0).floor() / 1000.0)
            .collect();
    }
    (rec, cap.truth)
}

/// Hits per figure: (within k = 1, within k = 2) for frequency, speed, amplitude; and the cases.
#[derive(Debug, Default)]
struct Tally {
    n: usize,
    hits: [[usize; 2]; 3],
    worst: [f64; 3],
}

impl Tally {
    fn add(&mut self, spec: &SynthSpec, clock: Clock) {
        let (rec, truth) = record(spec, clock);
        let r = match analyze(&rec, &AnalysisOptions::default()) {
            Ok(r) => r,
            Err(e) => panic!("seed {} {clock:?}: {e}", spec.seed),
        };
        let figures = [
            (r.frequency_hz, r.frequency_hz_u, truth.frequency_hz),
            (r.speed_rpm, r.speed_rpm_u, truth.speed_rpm),
            (r.amplitude_mm, r.amplitude_mm_u, truth.amplitude_mm),
        ];
        for (i, (value, u, want)) in figures.into_iter().enumerate() {
            assert!(u.is_finite() && u > 0.0, "seed {}: u = {u}", spec.seed);
            let z = (value - want).abs() / u;
            self.worst[i] = self.worst[i].max(z);
            if z <= 1.0 {
                self.hits[i][0] += 1;
            }
            if z <= 2.0 {
                self.hits[i][1] += 1;
            }
        }
        self.n += 1;
    }

    fn share(&self, figure: usize, k: usize) -> f64 {
        self.hits[figure][k] as f64 / self.n as f64
    }

    fn line(&self, name: &str) -> String {
        let names = ["frequency", "speed", "amplitude"];
        let mut s = format!("{name}: {} captures", self.n);
        for (i, n) in names.iter().enumerate() {
            s.push_str(&format!(
                "; {n} k=1 {:.0} %, k=2 {:.0} % (worst {:.1} u)",
                100.0 * self.share(i, 0),
                100.0 * self.share(i, 1),
                self.worst[i]
            ));
        }
        s
    }
}

fn cases() -> Vec<(&'static str, SynthSpec, Clock)> {
    let low = SynthPreset::Low.spec();
    let high = SynthPreset::High.spec();
    let oblique = SynthPreset::Oblique.spec();
    let crushed = SynthSpec {
        amplitude_mm: 3.0,
        ..high.clone()
    };
    vec![
        ("low, BLE, arrival times", low.clone(), Clock::Arrivals),
        (
            "low, serial, arrival times",
            SynthSpec {
                link: Transport::Serial,
                ..low.clone()
            },
            Clock::Arrivals,
        ),
        (
            "high (clipped), BLE, arrival times",
            high.clone(),
            Clock::Arrivals,
        ),
        ("oblique, BLE, arrival times", oblique, Clock::Arrivals),
        (
            "3 mm (75 % clipped), BLE, arrival times",
            crushed,
            Clock::Arrivals,
        ),
        ("low, sensor clock (1 ms)", low, Clock::SensorMs),
        ("high (clipped), sensor clock (1 ms)", high, Clock::SensorMs),
    ]
}

fn run(seconds: f64, seeds: u64) -> Vec<(String, Tally)> {
    cases()
        .into_iter()
        .map(|(name, spec, clock)| {
            let mut t = Tally::default();
            for seed in 0..seeds {
                let s = SynthSpec {
                    seed: 1000 + seed,
                    duration_s: seconds,
                    ..spec.clone()
                };
                t.add(&s, clock);
            }
            (name.to_string(), t)
        })
        .collect()
}

#[test]
fn intervals_cover_the_truth_about_as_often_as_they_claim() {
    let seeds = 60;
    let mut all = Tally::default();
    for (name, t) in run(30.0, seeds) {
        println!("{}", t.line(&name));
        for i in 0..3 {
            // Each case: at most 10 of 60 outside k = 2 (expected 3; 11 or more has a chance
            // of 0.2 % at a true 95 %).
            assert!(t.share(i, 1) >= 50.0 / 60.0, "{}", t.line(&name));
            all.hits[i][0] += t.hits[i][0];
            all.hits[i][1] += t.hits[i][1];
            all.worst[i] = all.worst[i].max(t.worst[i]);
        }
        all.n += t.n;
    }
    println!("{}", all.line("all"));
    for i in 0..3 {
        // 420 captures: k = 2 about 95 % (at least 91 %, 3.7 standard deviations under), k = 1
        // about 68 % and clearly not all-covering (an inflated uncertainty fails here).
        assert!(all.share(i, 1) >= 0.91, "{}", all.line("all"));
        let k1 = all.share(i, 0);
        assert!((0.55..=0.90).contains(&k1), "{}", all.line("all"));
    }
}

#[test]
#[ignore = "the full coverage figure for docs/analysis.md: 3500 captures of 30 s"]
fn full_coverage() {
    let mut all = Tally::default();
    for (name, t) in run(30.0, 500) {
        println!("{}", t.line(&name));
        for i in 0..3 {
            all.hits[i][0] += t.hits[i][0];
            all.hits[i][1] += t.hits[i][1];
            all.worst[i] = all.worst[i].max(t.worst[i]);
        }
        all.n += t.n;
    }
    println!("{}", all.line("all"));
}
