//! Where a twin run's time goes: the rig's case (58.33 Hz / 1.2 mm, 1 kg) at coarse graining K,
//! settled for SETTLE s and metered for METER s, with the engine's force, rebuild and step
//! timers and the CPU seconds per phase.
//!
//!     cargo run --release -p sim-twin --example twin_prof -- [K [SETTLE [METER]]]
use sim_twin::twin::*;

fn arg(args: &[String], i: usize, default: f64) -> f64 {
    match args.get(i).map(|s| s.parse::<f64>()) {
        None => default,
        Some(Ok(v)) => v,
        Some(Err(e)) => {
            eprintln!("twin_prof: argument {i} {:?}: {e}", args[i]);
            std::process::exit(2);
        }
    }
}

fn main() {
    if let Err(e) = run() {
        eprintln!("twin_prof: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let k = arg(&args, 1, 3.0);
    let settle = arg(&args, 2, 0.5);
    let meter = arg(&args, 3, 0.3);
    let mut case = TwinCase::for_treatment_name("58.33Hz/1.2mm")?;
    case.scale.coarse_graining = k;
    let mut m = Model::new(&case)?;
    let dt = m.sim.dt_s();
    let n = m.sim.particles().len();
    println!("N {n} dt {dt:.3e}");
    // utime + stime of the process, USER_HZ ticks (100 a second on Linux); NaN if unreadable
    let cpu = || -> f64 {
        let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
        let f: Vec<&str> = s
            .rsplit(')')
            .next()
            .unwrap_or("")
            .split_whitespace()
            .collect();
        let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok());
        match (tick(11), tick(12)) {
            (Some(u), Some(s)) => (u + s) / 100.0,
            _ => f64::NAN,
        }
    };
    let (c0, t0) = (cpu(), std::time::Instant::now());
    let steps = (settle / dt) as u64;
    m.sim.run_steps(steps)?;
    let c = m.sim.counters();
    println!("settle {} steps: wall {:.1} cpu {:.1} -> {:.3e} pts/cpu-s; force {:.2} rebuild {:.2} step {:.2} rebuilds {} inner {}; v {:.4}", steps, t0.elapsed().as_secs_f64(), cpu()-c0, n as f64*steps as f64/(cpu()-c0), c.force_s, c.rebuild_s, c.step_s, c.rebuilds, c.inner_rebuilds, m.mean_speed_m_per_s());
    m.start_metering()?;
    let (c1, t1) = (cpu(), std::time::Instant::now());
    let steps2 = (meter / dt) as u64;
    let chunk = (0.25 / dt) as u64;
    let mut done = 0;
    while done < steps2 {
        let n = chunk.min(steps2 - done);
        m.sim.run_steps(n)?;
        done += n;
        let c = m.sim.counters();
        eprintln!(
            "  t {:.2} removed {} ({:.1} g) rebuilds {} inner {} cpu {:.1}",
            done as f64 * dt,
            c.removed,
            c.removed_mass_kg * 1e3,
            c.rebuilds,
            c.inner_rebuilds,
            cpu() - c1
        );
    }
    let d = m.sim.counters();
    println!("meter {} steps: wall {:.1} cpu {:.1} -> {:.3e} pts/cpu-s; force {:.2} rebuild {:.2} step {:.2} rebuilds {} inner {}; removed {} v {:.4}", steps2, t1.elapsed().as_secs_f64(), cpu()-c1, n as f64*steps2 as f64/(cpu()-c1), d.force_s-c.force_s, d.rebuild_s-c.rebuild_s, d.step_s-c.step_s, d.rebuilds-c.rebuilds, d.inner_rebuilds-c.inner_rebuilds, d.removed, m.mean_speed_m_per_s());
    Ok(())
}
