//! Accuracy of `rig_analysis` against synthetic captures with known truth.
//!
//! Targets (issue 2): on 30 s captures at a nominal 200 Hz with noise, bias drift, tilt and
//! gravity, amplitude within 1 % and frequency within 0.2 % for 29.17 Hz / 0.2 mm, for
//! 58.33 Hz / 1.2 mm with the crest clipped at 16 g, and for oblique elliptical motion; within 2 %
//! when the motor speed wanders by about 1 % and a few notifications are lost. Plus a grid of
//! frequencies, amplitudes and rates.

use rig_analysis::accel::AccelRecord;
use rig_analysis::synth::{generate, SynthCapture, SynthPreset, SynthSpec, SynthTruth, Transport};
use rig_analysis::{analyze, AnalysisOptions, Estimator, VibrationReport};

fn run(spec: &SynthSpec) -> (SynthCapture, VibrationReport) {
    let cap = generate(spec);
    let report = match analyze(&cap.record(), &AnalysisOptions::default()) {
        Ok(r) => r,
        Err(e) => panic!("analysis failed for {spec:?}: {e}"),
    };
    (cap, report)
}

fn rel(a: f64, b: f64) -> f64 {
    (a / b - 1.0).abs()
}

fn check(name: &str, t: &SynthTruth, r: &VibrationReport, amp_tol: f64, freq_tol: f64) {
    let ea = rel(r.amplitude_mm, t.amplitude_mm);
    let ef = rel(r.frequency_hz, t.frequency_hz);
    assert!(
        ea <= amp_tol,
        "{name}: amplitude {:.5} mm vs truth {:.5} mm ({:.3} % > {:.2} %)",
        r.amplitude_mm,
        t.amplitude_mm,
        100.0 * ea,
        100.0 * amp_tol
    );
    assert!(
        ef <= freq_tol,
        "{name}: frequency {:.5} Hz vs truth {:.5} Hz ({:.4} % > {:.2} %)",
        r.frequency_hz,
        t.frequency_hz,
        100.0 * ef,
        100.0 * freq_tol
    );
    assert!(rel(r.speed_rpm, t.speed_rpm) <= freq_tol, "{name}: speed");
    assert!(
        rel(r.displacement_pp_mm, t.displacement_pp_mm) <= amp_tol,
        "{name}: p-p"
    );
    assert!(
        rel(r.displacement_rms_mm, t.displacement_rms_mm) <= amp_tol,
        "{name}: rms"
    );
    assert!(
        rel(r.peak_accel_ms2, t.peak_accel_ms2) <= amp_tol + 2.0 * freq_tol,
        "{name}: peak acceleration {} vs {}",
        r.peak_accel_ms2,
        t.peak_accel_ms2
    );
    assert!(
        rel(r.rms_velocity_mm_s, t.rms_velocity_mm_s) <= amp_tol + freq_tol,
        "{name}: rms velocity"
    );
    // Per axis: within the tolerance of the principal amplitude.
    for (got, want) in r.axes.to_array().iter().zip(t.axes.to_array()) {
        assert!(
            (got - want).abs() <= amp_tol * t.amplitude_mm,
            "{name}: axes {:?} vs {:?}",
            r.axes,
            t.axes
        );
    }
    // Direction (no sign).
    let dot: f64 = r
        .direction
        .iter()
        .zip(t.direction)
        .map(|(a, b)| a * b)
        .sum();
    assert!(
        dot.abs() > 0.999,
        "{name}: direction {:?} vs {:?}",
        r.direction,
        t.direction
    );
    assert!(
        (r.clipped_fraction - t.clipped_fraction).abs() < 1e-9,
        "{name}: clipped {} vs {}",
        r.clipped_fraction,
        t.clipped_fraction
    );
    assert_eq!(r.samples, t.samples, "{name}: samples");
}

#[test]
fn low_setting_29hz_0_2mm() {
    for seed in [1, 2] {
        let spec = SynthSpec {
            seed,
            ..SynthPreset::Low.spec()
        };
        let (cap, r) = run(&spec);
        check("low", &cap.truth, &r, 0.01, 0.002);
        assert_eq!(r.clipped_fraction, 0.0);
        assert!(rel(r.sample_rate_hz, cap.truth.sample_rate_hz) < 1e-4);
        assert!(r
            .rate_offset_percent
            .is_some_and(|o| (o + 0.7).abs() < 0.02));
        // Without clipping or loss the ω-arithmetic integration is unbiased too.
        let integ = r.estimators.integration.as_ref().expect("integration");
        assert!(rel(integ.amplitude_mm, cap.truth.amplitude_mm) < 0.01);
    }
}

#[test]
fn high_setting_58hz_1_2mm_crest_clipped() {
    for seed in [1, 2] {
        let spec = SynthSpec {
            seed,
            ..SynthPreset::High.spec()
        };
        let (cap, r) = run(&spec);
        assert!(cap.truth.clipped_fraction > 0.05, "preset must clip");
        check("high", &cap.truth, &r, 0.01, 0.002);
        assert_eq!(r.headline, Estimator::SineFit);
        assert!(r.warnings.iter().any(|w| w.contains("clipped")));
        // The clipped crest drags the band energy down: why the sine fit is the headline.
        let integ = r.estimators.integration.as_ref().expect("integration");
        assert!(integ.amplitude_mm < cap.truth.amplitude_mm * 0.995);
    }
}

#[test]
fn high_setting_over_serial_link() {
    let spec = SynthSpec {
        link: Transport::Serial,
        seed: 5,
        ..SynthPreset::High.spec()
    };
    let (cap, r) = run(&spec);
    check("high/serial", &cap.truth, &r, 0.01, 0.002);
    assert!(rel(r.sample_rate_hz, cap.truth.sample_rate_hz) < 1e-4);
}

#[test]
fn oblique_elliptical_motion() {
    for seed in [1, 3] {
        let spec = SynthSpec {
            seed,
            ..SynthPreset::Oblique.spec()
        };
        let (cap, r) = run(&spec);
        check("oblique", &cap.truth, &r, 0.01, 0.002);
        assert!(
            (r.minor_amplitude_mm - cap.truth.minor_amplitude_mm).abs()
                < 0.01 * cap.truth.amplitude_mm
        );
    }
}

#[test]
fn speed_wander_and_lost_notifications() {
    for seed in [1, 2, 3] {
        let spec = SynthSpec {
            seed,
            ..SynthPreset::Wander.spec()
        };
        let (cap, r) = run(&spec);
        // Issue 2 asks for 2 %; the frequency is held to 0.2 %, what a tachometer needs.
        check("wander", &cap.truth, &r, 0.02, 0.002);
        assert!(cap.truth.lost_samples > 0);
        assert_eq!(r.lost_samples, cap.truth.lost_samples, "lost samples");
        assert_eq!(r.gaps, cap.truth.lost_notifications);
        assert!(r.speed_wander_percent.is_some_and(|w| w > 0.5 && w < 1.5));
        assert!(r.warnings.iter().any(|w| w.contains("lost")));
    }
}

/// 15–88 Hz, 0.05–1.5 mm, 100 and 200 Hz nominal, true rates 0.5–1 % slow, varied tilt and
/// direction; cases whose peak acceleration exceeds 20 g, or whose tone is above 90 % of
/// Nyquist, are left out.
#[test]
fn grid_of_frequencies_amplitudes_and_rates() {
    let freqs = [15.0, 22.0, 29.17, 37.0, 45.0, 58.33, 72.0, 88.0];
    let amps = [0.05, 0.2, 0.6, 1.5];
    let mut cases = 0;
    let mut seed = 100;
    for &nominal in &[100.0, 200.0] {
        for &f in &freqs {
            for &a in &amps {
                seed += 1;
                let true_rate = nominal * (1.0 - 0.005 - 0.005 * ((seed % 7) as f64 / 6.0));
                let peak_g = (std::f64::consts::TAU * f).powi(2) * a * 1e-3 / 9.80665;
                if f > 0.9 * true_rate / 2.0 || peak_g > 20.0 {
                    continue;
                }
                let tilt = (seed % 5) as f64 * 0.05;
                let spec = SynthSpec {
                    frequency_hz: f,
                    amplitude_mm: a,
                    nominal_rate_hz: nominal,
                    true_rate_hz: true_rate,
                    direction: [0.1 + tilt, 0.3 - tilt, 0.95],
                    gravity_g: [tilt, -0.1, (1.0 - tilt * tilt - 0.01).sqrt()],
                    seed,
                    ..SynthSpec::default()
                };
                let (cap, r) = run(&spec);
                let name = format!("grid f={f} A={a} nominal={nominal}");
                check(&name, &cap.truth, &r, 0.01, 0.002);
                cases += 1;
            }
        }
    }
    assert!(cases >= 30, "only {cases} grid cases");
}

/// Trapezoid-rule double integration, with a high-pass after each step (subtracting a centred
/// one-second moving average, transparent at 58 Hz) as the drift filter: the time-domain baseline
/// the ω-arithmetic replaces. Amplitude from the RMS over the middle of the record.
fn trapezoid_amplitude_mm(record: &AccelRecord, rate_hz: f64, axis: usize) -> f64 {
    let dt = 1.0 / rate_hz;
    let half = rate_hz.round() as usize / 2;
    let high_pass = |x: &[f64]| {
        let mut prefix = vec![0.0; x.len() + 1];
        for (i, v) in x.iter().enumerate() {
            prefix[i + 1] = prefix[i] + v;
        }
        (0..x.len())
            .map(|i| {
                let lo = i.saturating_sub(half);
                let hi = (i + half + 1).min(x.len());
                x[i] - (prefix[hi] - prefix[lo]) / (hi - lo) as f64
            })
            .collect::<Vec<f64>>()
    };
    let integrate = |x: &[f64]| {
        let mut out = vec![0.0; x.len()];
        for i in 1..x.len() {
            out[i] = out[i - 1] + 0.5 * dt * (x[i] + x[i - 1]);
        }
        out
    };
    let acc: Vec<f64> = record.acc_g.iter().map(|s| s[axis] * 9.80665).collect();
    let vel = high_pass(&integrate(&high_pass(&acc)));
    let disp = high_pass(&integrate(&vel));
    let middle = &disp[4 * half..disp.len() - 4 * half];
    let rms = (middle.iter().map(|d| d * d).sum::<f64>() / middle.len() as f64).sqrt();
    rms * 2f64.sqrt() * 1e3
}

/// Why ω-arithmetic: at 3.4 samples a cycle the trapezoid rule's gain is (x·cot x)² ≈ 0.5 per
/// double integration (x = ωT/2), so it reads half the truth, while the frequency-domain
/// integration reads it to 1 %. Along a clean axis (no clipping, no drift, no loss, little noise,
/// whose random walk the trapezoid would otherwise add).
#[test]
fn trapezoid_baseline_reads_about_half_at_3_4_samples_a_cycle() {
    let spec = SynthSpec {
        frequency_hz: 58.33,
        amplitude_mm: 0.8,
        direction: [0.0, 0.0, 1.0],
        gravity_g: [0.0, 0.0, 1.0],
        bias_drift_g: 0.0,
        noise_g: 0.001,
        ..SynthSpec::default()
    };
    let (cap, r) = run(&spec);
    let rate = cap.truth.sample_rate_hz;
    let trap = trapezoid_amplitude_mm(&cap.record(), rate, 2);
    let x = std::f64::consts::PI * spec.frequency_hz / rate;
    let gain = (x / x.tan()).powi(2);
    assert!(gain < 0.55, "theory {gain}");
    assert!(
        rel(trap, gain * spec.amplitude_mm) < 0.03,
        "trapezoid {trap} mm vs predicted {} mm",
        gain * spec.amplitude_mm
    );
    assert!(trap < 0.6 * spec.amplitude_mm);
    let integ = r.estimators.integration.as_ref().expect("integration");
    assert!(
        rel(integ.amplitude_mm, spec.amplitude_mm) < 0.01,
        "{}",
        integ.amplitude_mm
    );
}

#[test]
fn live_window_tracks_the_speed() {
    let cap = generate(&SynthPreset::High.spec());
    let record = cap.record();
    let full = analyze(&record, &AnalysisOptions::default()).expect("full");
    // Rate estimated inside the window itself.
    let w =
        rig_analysis::analyze_window(&record, 2.0, &AnalysisOptions::default()).expect("window");
    assert!(w.samples < 450 && w.samples > 350, "{}", w.samples);
    assert!(
        rel(w.frequency_hz, cap.truth.frequency_hz) < 0.002,
        "{}",
        w.frequency_hz
    );
    assert!(
        rel(w.amplitude_mm, cap.truth.amplitude_mm) < 0.02,
        "{}",
        w.amplitude_mm
    );
    // With the long-run rate given, a 1 s window.
    let opts = AnalysisOptions {
        sample_rate_hz: Some(full.sample_rate_hz),
        ..AnalysisOptions::default()
    };
    let w1 = rig_analysis::analyze_window(&record, 1.0, &opts).expect("1 s window");
    assert!(
        rel(w1.frequency_hz, cap.truth.frequency_hz) < 0.001,
        "{}",
        w1.frequency_hz
    );
    assert!(
        rel(w1.amplitude_mm, cap.truth.amplitude_mm) < 0.01,
        "{}",
        w1.amplitude_mm
    );
}

/// Lost notifications are counted exactly and cost no accuracy, over seeds and both links.
#[test]
fn lost_samples_counted_over_seeds_and_links() {
    for link in [Transport::Ble, Transport::Serial] {
        for seed in 20..24 {
            let spec = SynthSpec {
                seed,
                link,
                lost_notifications: 8,
                ..SynthPreset::Wander.spec()
            };
            let (cap, r) = run(&spec);
            assert_eq!(
                r.lost_samples, cap.truth.lost_samples,
                "{link:?} seed {seed}"
            );
            assert!(rel(r.sample_rate_hz, cap.truth.sample_rate_hz) < 5e-5);
            check("wander, 8 lost", &cap.truth, &r, 0.02, 0.002);
        }
    }
}
