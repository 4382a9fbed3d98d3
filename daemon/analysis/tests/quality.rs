//! Data-quality reporting of `rig_analysis`: bandwidth, aliasing, garbled frames,
//! headline choice.

use rig_analysis::accel::ByteStreamRecorder;
use rig_analysis::synth::{generate, SynthPreset, SynthSpec};
use rig_analysis::{analyze, AnalysisOptions, Estimator, Risk};

#[test]
fn bandwidth_warnings() {
    let cap = generate(&SynthPreset::High.spec());
    let mut record = cap.record();
    record.bandwidth_hz = Some(20.0);
    let r = analyze(&record, &AnalysisOptions::default()).expect("ok");
    assert!(
        r.warnings
            .iter()
            .any(|w| w.contains("20 Hz") && w.contains("attenuates")),
        "{:?}",
        r.warnings
    );
    record.bandwidth_hz = Some(98.0);
    let r = analyze(&record, &AnalysisOptions::default()).expect("ok");
    assert!(
        r.warnings.iter().any(|w| w.contains("a few %")),
        "{:?}",
        r.warnings
    );
    record.bandwidth_hz = Some(256.0);
    let r = analyze(&record, &AnalysisOptions::default()).expect("ok");
    assert!(
        !r.warnings.iter().any(|w| w.contains("bandwidth")),
        "{:?}",
        r.warnings
    );
    assert!(r
        .aliasing
        .reasons
        .iter()
        .any(|w| w.contains("above Nyquist")));
    assert_eq!(r.bandwidth_hz, Some(256.0));
    record.bandwidth_hz = None;
    let r = analyze(&record, &AnalysisOptions::default()).expect("ok");
    assert!(r.warnings.iter().any(|w| w.contains("bandwidth unknown")));
}

#[test]
fn aliasing_risk_grows_as_samples_per_cycle_fall() {
    let risk = |f: f64| {
        let cap = generate(&SynthSpec {
            frequency_hz: f,
            amplitude_mm: 0.05,
            duration_s: 10.0,
            ..SynthSpec::default()
        });
        let r = analyze(&cap.record(), &AnalysisOptions::default()).expect("ok");
        assert!((r.frequency_hz / cap.truth.frequency_hz - 1.0).abs() < 0.002);
        (r.aliasing.risk, r.aliasing.samples_per_cycle)
    };
    assert_eq!(risk(20.0).0, Risk::Low);
    assert_eq!(risk(58.33).0, Risk::Moderate);
    let (high, spc) = risk(88.0);
    assert_eq!(high, Risk::High);
    assert!(spc < 2.5);
}

#[test]
fn garbled_bytes_are_counted_and_do_not_hurt() {
    let cap = generate(&SynthPreset::Low.spec());
    let mut rec = ByteStreamRecorder::new(Some(200.0));
    for (i, c) in cap.chunks.iter().enumerate() {
        let mut bytes = c.bytes.clone();
        if i % 500 == 250 {
            // Line noise between notifications (no 0x55 in it).
            bytes.splice(0..0, [0x13, 0x37, 0x00, 0xAB, 0xCD]);
        }
        rec.push_chunk(Some(c.t_host_s), &bytes);
    }
    let record = rec.finish();
    let r = analyze(&record, &AnalysisOptions::default()).expect("ok");
    assert!(r.garbled_frames > 0);
    assert!(r.warnings.iter().any(|w| w.contains("discarded")));
    assert!((r.amplitude_mm / cap.truth.amplitude_mm - 1.0).abs() < 0.01);
}

#[test]
fn headline_follows_data_quality_or_the_option() {
    // Clean: sine fit, and the estimators agree.
    let clean = analyze(
        &generate(&SynthPreset::Oblique.spec()).record(),
        &AnalysisOptions::default(),
    )
    .expect("ok");
    assert_eq!(clean.headline, Estimator::SineFit);
    let (i, s) = (
        clean
            .estimators
            .integration
            .as_ref()
            .expect("i")
            .amplitude_mm,
        clean.estimators.sine_fit.as_ref().expect("s").amplitude_mm,
    );
    assert!((i / s - 1.0).abs() < 0.005);
    // Forced.
    let forced = analyze(
        &generate(&SynthPreset::Oblique.spec()).record(),
        &AnalysisOptions {
            headline: Some(Estimator::Integration),
            ..AnalysisOptions::default()
        },
    )
    .expect("ok");
    assert_eq!(forced.headline, Estimator::Integration);
    assert_eq!(forced.amplitude_mm, i);
    // Two tones of equal size are not a steady sine: the integration measures the band energy.
    let a = generate(&SynthSpec {
        frequency_hz: 40.0,
        amplitude_mm: 0.3,
        ..SynthSpec::default()
    });
    let b = generate(&SynthSpec {
        frequency_hz: 41.5,
        amplitude_mm: 0.3,
        noise_g: 0.0,
        bias_drift_g: 0.0,
        gravity_g: [0.0; 3],
        ..SynthSpec::default()
    });
    let mut record = a.record();
    let other = b.record();
    let n = record.len().min(other.len());
    record.acc_g.truncate(n);
    record.clipped.truncate(n);
    record.arrivals.retain(|x| x.first_sample + x.samples <= n);
    for k in 0..n {
        for axis in 0..3 {
            record.acc_g[k][axis] += other.acc_g[k][axis];
        }
    }
    let beat = analyze(&record, &AnalysisOptions::default()).expect("ok");
    assert_eq!(beat.headline, Estimator::Integration, "{beat}");
}
