use sim_twin::twin::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let k: f64 = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(3.0);
    let settle: f64 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(0.5);
    let meter: f64 = args.get(3).map(|s| s.parse().unwrap()).unwrap_or(0.3);
    let mut case = TwinCase::for_treatment_name("58.33Hz/1.2mm").unwrap();
    case.scale.coarse_graining = k;
    let mut m = Model::new(&case).unwrap();
    let dt = m.sim.dt_s();
    let n = m.sim.particles().len();
    println!("N {n} dt {dt:.3e}");
    let cpu = || {
        let s = std::fs::read_to_string("/proc/self/stat").unwrap();
        let f: Vec<&str> = s.rsplit(')').next().unwrap().split_whitespace().collect();
        (f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap()) / 100.0
    };
    let (c0, t0) = (cpu(), std::time::Instant::now());
    let steps = (settle / dt) as u64;
    m.sim.run_steps(steps).unwrap();
    let c = m.sim.counters();
    println!("settle {} steps: wall {:.1} cpu {:.1} -> {:.3e} pts/cpu-s; force {:.2} rebuild {:.2} step {:.2} rebuilds {} inner {}; v {:.4}", steps, t0.elapsed().as_secs_f64(), cpu()-c0, n as f64*steps as f64/(cpu()-c0), c.force_s, c.rebuild_s, c.step_s, c.rebuilds, c.inner_rebuilds, m.mean_speed_m_per_s());
    m.start_metering().unwrap();
    let (c1, t1) = (cpu(), std::time::Instant::now());
    let steps2 = (meter / dt) as u64;
    let chunk = (0.25 / dt) as u64;
    let mut done = 0;
    while done < steps2 {
        let n = chunk.min(steps2 - done);
        m.sim.run_steps(n).unwrap();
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
}
