//! The reduced-order discharge model's evaluation, as the arch alarm calls it at every balance
//! reading (twice: the mass at both ends of its window), and its update with a campaign's 60
//! bench runs. Target (issue 15): microseconds per evaluation.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use sim_twin::twin::rom::{BenchDischarge, Rom, RomInput};

fn bench_rom(c: &mut Criterion) {
    let mut group = c.benchmark_group("rom");
    let rom = Rom::table_14();
    // Between cohesion knots, so the interpolation runs too.
    let x = RomInput::new(30.0, 58.33, 1.2, 0.1);
    group.bench_function("mass_g (one evaluation)", |b| {
        b.iter(|| rom.mass_g(black_box(&x), black_box(12.5)))
    });
    group.bench_function("window expectation (two evaluations)", |b| {
        b.iter(|| rom.mass_g(black_box(&x), black_box(12.5)) - rom.mass_g(&x, 9.5))
    });
    let runs: Vec<BenchDischarge> = (0..60)
        .map(|i| BenchDischarge {
            input: RomInput::new(
                30.0,
                [0.0, 29.17, 58.33][i % 3],
                [0.0, 0.2, 1.2][i % 3],
                0.0,
            ),
            collect_s: 30.0,
            mass_g: 500.0 + f64::from(i as u32),
        })
        .collect();
    group.bench_function("updated with 60 bench runs", |b| {
        b.iter(|| rom.updated(black_box(&runs)).bench_factor)
    });
    group.finish();
}

criterion_group!(benches, bench_rom);
criterion_main!(benches);
