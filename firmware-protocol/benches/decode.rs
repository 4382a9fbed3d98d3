//! Decoder throughput: a large buffer of `55 61` frames through `StreamDecoder`.
//!
//! Run with `cargo bench -p firmware-protocol`. Target: at least 1 GB/s on one core.

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use firmware_protocol::mcu::{encode, FrameDecoder, McuToHost};
use firmware_protocol::witmotion::{Frame, StreamDecoder, StreamFrame};

const FRAMES: usize = 50_000; // 1 MB of frames

fn stream_bytes() -> Vec<u8> {
    let mut out = Vec::with_capacity(FRAMES * 20);
    for k in 0..FRAMES {
        let t = k as f64 / 200.0;
        let z = 1.0 + 0.5 * (2.0 * core::f64::consts::PI * 58.33 * t).sin();
        let f = StreamFrame::from_physical([0.01, -0.02, z], [0.0; 3], [0.0, 0.0, 70.0]);
        out.extend_from_slice(&f.encode());
    }
    out
}

fn decode(dec: &mut StreamDecoder, chunk: &[u8], acc: &mut i64) {
    dec.push(chunk, |f| {
        if let Frame::Stream(s) = f {
            *acc += i64::from(s.acc_raw[2]);
        }
    });
}

fn bench_witmotion(c: &mut Criterion) {
    let bytes = stream_bytes();
    let mut g = c.benchmark_group("witmotion_decode");
    g.throughput(Throughput::Bytes(bytes.len() as u64));
    g.bench_function("one_buffer", |b| {
        b.iter(|| {
            let mut dec = StreamDecoder::new();
            let mut acc = 0i64;
            decode(&mut dec, black_box(&bytes), &mut acc);
            black_box(acc)
        })
    });
    g.bench_function("ble_notifications_80B", |b| {
        b.iter(|| {
            let mut dec = StreamDecoder::new();
            let mut acc = 0i64;
            for chunk in black_box(&bytes).chunks(80) {
                decode(&mut dec, chunk, &mut acc);
            }
            black_box(acc)
        })
    });
    g.bench_function("serial_reads_split_at_37B", |b| {
        b.iter(|| {
            let mut dec = StreamDecoder::new();
            let mut acc = 0i64;
            for chunk in black_box(&bytes).chunks(37) {
                decode(&mut dec, chunk, &mut acc);
            }
            black_box(acc)
        })
    });
    g.finish();
}

fn bench_mcu(c: &mut Criterion) {
    let mut bytes = Vec::new();
    for k in 0..20_000u32 {
        let m = McuToHost::LoadCellSample {
            seq: k,
            raw_counts: -123_456 + k as i32,
            t_us: u64::from(k) * 12_500,
        };
        if let Ok(f) = encode(&m) {
            bytes.extend_from_slice(f.as_bytes());
        }
    }
    let mut g = c.benchmark_group("mcu_decode");
    g.throughput(Throughput::Bytes(bytes.len() as u64));
    g.bench_function("load_cell_samples", |b| {
        b.iter(|| {
            let mut dec = FrameDecoder::<McuToHost>::new();
            let mut n = 0u32;
            dec.push(black_box(&bytes), |r| n += u32::from(r.is_ok()));
            black_box(n)
        })
    });
    g.finish();
}

criterion_group!(benches, bench_witmotion, bench_mcu);
criterion_main!(benches);
