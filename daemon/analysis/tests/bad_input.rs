//! Bad input to `rig_analysis`: errors with clear messages, never a panic, never NaN.

use proptest::prelude::*;
use rig_analysis::accel::AccelRecord;
use rig_analysis::synth::{generate, SynthPreset, SynthSpec};
use rig_analysis::{analyze, analyze_window, AnalysisError, AnalysisOptions};

fn opts() -> AnalysisOptions {
    AnalysisOptions::default()
}

#[test]
fn empty_record() {
    let err = analyze(&AccelRecord::new(Some(200.0)), &opts()).unwrap_err();
    assert_eq!(err, AnalysisError::NoSamples);
    assert_eq!(err.to_string(), "no accelerometer samples");
}

#[test]
fn too_few_samples() {
    let mut r = AccelRecord::new(Some(200.0));
    for _ in 0..10 {
        r.push_g([0.0, 0.0, 1.0], [false; 3]);
    }
    let err = analyze(&r, &opts()).unwrap_err();
    assert!(
        matches!(err, AnalysisError::TooFewSamples { samples: 10, .. }),
        "{err}"
    );
}

#[test]
fn no_vibration_is_no_tone() {
    let cap = generate(&SynthPreset::Still.spec());
    let err = analyze(&cap.record(), &opts()).unwrap_err();
    assert!(matches!(err, AnalysisError::NoTone { .. }), "{err}");
    assert!(err.to_string().contains("no clear vibration tone"));
}

#[test]
fn tone_at_nyquist_cannot_be_resolved() {
    // 99.2 Hz at a true 198.6 Hz: 2.0 samples a cycle.
    let cap = generate(&SynthSpec {
        frequency_hz: 99.2,
        amplitude_mm: 0.05,
        ..SynthSpec::default()
    });
    let err = analyze(&cap.record(), &opts()).unwrap_err();
    assert!(
        matches!(err, AnalysisError::ToneNearNyquist { .. }),
        "{err}"
    );
    assert!(err.to_string().contains("Nyquist"));
}

#[test]
fn every_sample_clipped() {
    let mut r = AccelRecord::new(Some(200.0));
    for k in 0..500 {
        let v = if k % 2 == 0 { i16::MAX } else { i16::MIN };
        r.push_raw([v, v, v]);
    }
    assert_eq!(analyze(&r, &opts()).unwrap_err(), AnalysisError::AllClipped);
}

#[test]
fn clipped_beyond_fitting_is_an_error() {
    // 5 mm at 58.33 Hz is 68 g: 85 % of samples clipped, too few left per window.
    let cap = generate(&SynthSpec {
        frequency_hz: 58.33,
        amplitude_mm: 5.0,
        ..SynthSpec::default()
    });
    let err = analyze(&cap.record(), &opts()).unwrap_err();
    assert!(
        matches!(err, AnalysisError::TooMuchClipping { .. }),
        "{err}"
    );
    assert!(err.to_string().contains("clipped"));
    // 3 mm (41 g, 74 % clipped) is still measured by the sine fit.
    let cap = generate(&SynthSpec {
        frequency_hz: 58.33,
        amplitude_mm: 3.0,
        ..SynthSpec::default()
    });
    let r = analyze(&cap.record(), &opts()).expect("3 mm");
    assert!(
        (r.amplitude_mm / 3.0 - 1.0).abs() < 0.01,
        "{}",
        r.amplitude_mm
    );
}

#[test]
fn nan_sample_is_named() {
    let mut r = generate(&SynthSpec {
        duration_s: 2.0,
        ..SynthSpec::default()
    })
    .record();
    r.acc_g[17][1] = f64::NAN;
    let err = analyze(&r, &opts()).unwrap_err();
    assert_eq!(err, AnalysisError::NonFiniteSample { index: 17 });
    assert_eq!(err.to_string(), "sample 17 is not a finite number");
}

#[test]
fn no_arrivals_and_no_nominal_rate() {
    let mut r = generate(&SynthSpec::default()).record();
    r.arrivals.clear();
    r.nominal_rate_hz = None;
    assert_eq!(analyze(&r, &opts()).unwrap_err(), AnalysisError::NoRate);
    // With the nominal rate it works, and says the rate was assumed.
    r.nominal_rate_hz = Some(200.0);
    let rep = analyze(&r, &opts()).expect("nominal rate");
    assert!(rep.warnings.iter().any(|w| w.contains("nominal")));
    // The nominal-rate bias: frequency reads high by the rate error.
    assert!(rep.frequency_hz > 29.17 * 1.005);
}

#[test]
fn arrival_times_in_the_wrong_unit_fall_back_to_nominal() {
    let mut r = generate(&SynthPreset::Low.spec()).record();
    for a in &mut r.arrivals {
        a.t_host_s *= 1000.0; // milliseconds taken for seconds
    }
    let rep = analyze(&r, &opts()).expect("nominal fallback");
    assert!(
        rep.warnings.iter().any(|w| w.contains("not used")),
        "{:?}",
        rep.warnings
    );
    assert_eq!(rep.sample_rate_hz, 200.0);
    r.nominal_rate_hz = None;
    let err = analyze(&r, &opts()).unwrap_err();
    assert!(matches!(err, AnalysisError::RateTooLow { .. }), "{err}");
}

#[test]
fn too_short_for_the_tone() {
    // 0.2 s of a 15 Hz tone: three cycles.
    let cap = generate(&SynthSpec {
        frequency_hz: 15.0,
        amplitude_mm: 1.0,
        duration_s: 0.2,
        ..SynthSpec::default()
    });
    let err = analyze(
        &cap.record(),
        &AnalysisOptions {
            sample_rate_hz: Some(198.6),
            ..opts()
        },
    )
    .unwrap_err();
    assert!(
        matches!(
            err,
            AnalysisError::TooFewCycles { .. } | AnalysisError::NoTone { .. }
        ),
        "{err}"
    );
}

#[test]
fn invalid_options() {
    let r = generate(&SynthSpec::default()).record();
    for o in [
        AnalysisOptions {
            sample_rate_hz: Some(-1.0),
            ..opts()
        },
        AnalysisOptions {
            window_cycles: f64::NAN,
            ..opts()
        },
        AnalysisOptions {
            max_frequency_hz: Some(1.0),
            ..opts()
        },
    ] {
        let err = analyze(&r, &o).unwrap_err();
        assert!(matches!(err, AnalysisError::InvalidOption { .. }), "{err}");
    }
    assert!(analyze_window(&r, -2.0, &opts()).is_err());
    assert!("nonsense".parse::<rig_analysis::Estimator>().is_err());
}

#[test]
fn report_json_has_the_documented_keys_and_no_nulls_in_them() {
    let r = analyze(&generate(&SynthPreset::Oblique.spec()).record(), &opts()).expect("ok");
    let v = serde_json::to_value(&r).expect("json");
    for key in [
        "sample_rate_hz",
        "frequency_hz",
        "speed_rpm",
        "amplitude_mm",
        "displacement_pp_mm",
        "displacement_rms_mm",
        "peak_accel_ms2",
        "clipped_fraction",
        "samples",
        "rms_velocity_mm_s",
        "headline",
        "duration_s",
        "lost_samples",
        "direction",
    ] {
        assert!(v.get(key).is_some_and(|x| !x.is_null()), "{key}");
    }
    for axis in ["x", "y", "z"] {
        assert!(v["axes"][axis].is_number());
    }
    assert!(v["estimators"]["integration"]["amplitude_mm"].is_number());
    assert!(v["estimators"]["sine_fit"]["amplitude_mm"].is_number());
    assert!(v["warnings"].is_array());
    assert!(v["aliasing"]["risk"].is_string());
    assert!(no_unexpected_null(&v, ""));
    let text = r.to_string();
    assert!(text.contains("r/min") && text.contains("mm peak"), "{text}");
}

/// serde_json writes NaN as null: nulls are allowed only where a value is optional.
fn no_unexpected_null(v: &serde_json::Value, key: &str) -> bool {
    const OPTIONAL: [&str; 6] = [
        "nominal_rate_hz",
        "rate_offset_percent",
        "speed_wander_percent",
        "bandwidth_hz",
        "integration",
        "sine_fit",
    ];
    match v {
        serde_json::Value::Null => OPTIONAL.contains(&key),
        serde_json::Value::Number(n) => n.as_f64().is_some_and(f64::is_finite),
        serde_json::Value::Array(a) => a.iter().all(|x| no_unexpected_null(x, key)),
        serde_json::Value::Object(o) => o.iter().all(|(k, x)| no_unexpected_null(x, k)),
        _ => true,
    }
}

fn arb_record() -> impl Strategy<Value = AccelRecord> {
    (
        prop::collection::vec((any::<[i16; 3]>(), 0u8..4), 0..400),
        prop::option::of(1.0f64..500.0),
        any::<bool>(),
        0.0f64..0.1,
    )
        .prop_map(|(samples, nominal, with_times, jitter)| {
            let mut r = AccelRecord::new(nominal);
            let mut t = 0.0;
            for (k, (raw, chunk_end)) in samples.iter().enumerate() {
                r.push_raw(*raw);
                if with_times && *chunk_end == 0 {
                    t += jitter * (1 + k % 3) as f64;
                    r.mark_arrival(t);
                }
            }
            r
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    /// Arbitrary samples and arrivals: an error or a report whose every number is finite.
    #[test]
    fn never_panics_never_nan(record in arb_record()) {
        if let Ok(rep) = analyze(&record, &AnalysisOptions::default()) {
            let json = serde_json::to_value(&rep).expect("json");
            prop_assert!(no_unexpected_null(&json, ""), "{json}");
            prop_assert!(rep.amplitude_mm.is_finite() && rep.frequency_hz.is_finite());
        }
    }

    /// A real capture with arbitrary, inconsistent arrival records (hand-built, not from a
    /// recorder): never a panic, never NaN.
    #[test]
    fn arbitrary_arrivals_never_panic(
        arrivals in prop::collection::vec((0usize..7000, 0usize..10, -1.0f64..40.0), 0..300),
        cut in 0usize..6000,
    ) {
        let mut record = generate(&SynthSpec::default()).record();
        record.arrivals = arrivals
            .iter()
            .map(|&(first_sample, samples, t_host_s)| rig_analysis::accel::Arrival {
                first_sample,
                samples,
                t_host_s,
            })
            .collect();
        let whole = analyze(&record, &AnalysisOptions::default());
        let window = analyze_window(&record, 2.0, &AnalysisOptions::default());
        for rep in [whole, window].into_iter().flatten() {
            let json = serde_json::to_value(&rep).expect("json");
            prop_assert!(no_unexpected_null(&json, ""));
        }
        let sliced = rig_analysis::slice_record(&record, cut..cut + 500);
        let _ = analyze(&sliced, &AnalysisOptions::default());
    }

    /// Arbitrary tones with sane parameters: finite figures whenever it succeeds.
    #[test]
    fn tones_give_finite_reports(f in 0.5f64..120.0, a in 0.0f64..3.0, d in 0.3f64..4.0, seed in 0u64..1000) {
        let cap = generate(&SynthSpec { frequency_hz: f, amplitude_mm: a, duration_s: d, seed, ..SynthSpec::default() });
        match analyze(&cap.record(), &AnalysisOptions::default()) {
            Ok(rep) => prop_assert!(rep.amplitude_mm.is_finite() && rep.amplitude_mm >= 0.0),
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }
}
