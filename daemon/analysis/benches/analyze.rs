//! `rigd analyze` end to end on a 30 s, 200 Hz capture: decoding the received chunks into an
//! `AccelRecord`, then the whole analysis. Target (issue 2): under 50 ms in release.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use rig_analysis::accel::ByteStreamRecorder;
use rig_analysis::synth::{generate, SynthPreset};
use rig_analysis::{analyze, analyze_window, AnalysisOptions};

fn bench_analyze(c: &mut Criterion) {
    let mut group = c.benchmark_group("analyze");
    for preset in [SynthPreset::High, SynthPreset::Wander] {
        let cap = generate(&preset.spec());
        let options = AnalysisOptions::default();
        group.bench_function(format!("decode+analyze 30 s 200 Hz ({preset})"), |b| {
            b.iter(|| {
                let mut rec = ByteStreamRecorder::new(Some(cap.spec.nominal_rate_hz));
                for chunk in &cap.chunks {
                    rec.push_chunk(Some(chunk.t_host_s), black_box(&chunk.bytes));
                }
                let record = rec.finish();
                analyze(&record, &options).map(|r| r.amplitude_mm)
            })
        });
    }
    let cap = generate(&SynthPreset::High.spec());
    let record = cap.record();
    let options = AnalysisOptions::default();
    group.bench_function("analyze_window last 2 s (live tachometer)", |b| {
        b.iter(|| analyze_window(black_box(&record), 2.0, &options).map(|r| r.speed_rpm))
    });
    group.finish();
}

criterion_group!(benches, bench_analyze);
criterion_main!(benches);
