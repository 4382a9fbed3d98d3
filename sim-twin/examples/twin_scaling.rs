//! The scaling's effect on the discharge rate (docs/dem.md, "Twin"): the CI slice of the hopper
//! (30 mm, 40 g, 58.33 Hz / 1.2 mm, wheel at 60 r/min) metered for 2 s at several coarse-graining
//! factors k and shear-modulus factors G, a few seeds each; the rate is the slope of the
//! discharged mass between 0.5 s and 2 s of metering.
//!
//!     cargo run --release -p sim-twin --example twin_scaling -- SEEDS K:G [K:G ...]
//!
//! prints one line per run and one summary line per configuration (mean ± SD over the seeds).

use rig_config::treatment::study_treatments;
use sim_twin::twin::{predict, RunControl, Scale, TwinCase};

fn cpu_s() -> f64 {
    // utime + stime of the process, USER_HZ ticks (100 a second on Linux)
    std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            let f: Vec<String> = s
                .rsplit_once(')')?
                .1
                .split_whitespace()
                .map(String::from)
                .collect();
            Some((f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?) / 100.0)
        })
        .unwrap_or(f64::NAN)
}

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let seeds: u64 = a.first().and_then(|s| s.parse().ok()).unwrap_or(3);
    for spec in a.iter().skip(1) {
        let Some((k, g)) = spec
            .split_once(':')
            .and_then(|(k, g)| Some((k.parse::<f64>().ok()?, g.parse::<f64>().ok()?)))
        else {
            eprintln!("bad K:G {spec}");
            std::process::exit(2);
        };
        let mut rates = Vec::new();
        let (mut wall, mut cpu, mut n) = (0.0, 0.0, 0);
        for seed in 1..=seeds {
            let case = TwinCase {
                scale: Scale {
                    coarse_graining: k,
                    shear_modulus_factor: g,
                },
                duration_s: 2.0,
                seed,
                ..TwinCase::ci(&study_treatments()[0])
            };
            let c0 = cpu_s();
            let p = match predict(
                &case,
                RunControl {
                    threads: 2,
                    ..RunControl::default()
                },
            ) {
                Ok(p) => p,
                Err(e) => {
                    eprintln!("k {k} G {g} seed {seed}: {e}");
                    std::process::exit(1);
                }
            };
            let at = |t: f64| {
                let i = p
                    .mass_curve
                    .partition_point(|m| m.t_s < t)
                    .min(p.mass_curve.len() - 1);
                p.mass_curve[i].discharged_g
            };
            let rate = (at(2.0) - at(0.5)) / 1.5;
            let dc = cpu_s() - c0;
            println!(
                "run k={k} G={g} seed={seed} particles={} rate_g_per_s={rate:.3} mass_2s_g={:.2} wall_s={:.1} cpu_s={dc:.1} steps={}",
                p.particles, p.predicted_mass_g, p.wall_s, p.steps
            );
            rates.push(rate);
            wall += p.wall_s;
            cpu += dc;
            n = p.particles;
        }
        let m = rates.iter().sum::<f64>() / rates.len() as f64;
        let sd = (rates.iter().map(|r| (r - m).powi(2)).sum::<f64>()
            / (rates.len().max(2) - 1) as f64)
            .sqrt();
        println!(
            "summary k={k} G={g} particles={n} rate_g_per_s={m:.3} sd={sd:.3} seeds={seeds} mean_wall_s={:.1} mean_cpu_s={:.1}",
            wall / seeds as f64,
            cpu / seeds as f64
        );
    }
}
