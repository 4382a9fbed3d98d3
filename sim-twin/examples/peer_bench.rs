//! Quick peer benchmark without the daemon: `cargo run --release -p sim-twin --example
//! peer_bench -- BED THREADS [RELAX STEPS FLOW]` (the same code path as `rigd sim bench`).

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 3 {
        eprintln!("usage: peer_bench BED THREADS [RELAX STEPS FLOW]");
        std::process::exit(2);
    }
    let num = |k: usize, d: u64| a.get(k).and_then(|s| s.parse().ok()).unwrap_or(d);
    let threads = num(2, 1) as usize;
    let run = || -> Result<sim_twin::bench::BenchFigures, sim_twin::SimError> {
        let data = sim_twin::io::read_lammps_data(std::path::Path::new(&a[1]))?;
        let mut sim = sim_twin::bench::peer_simulation(&data)?;
        let f =
            sim_twin::bench::run_peer_phases(&mut sim, num(3, 1000), num(4, 5000), num(5, 5000));
        eprintln!("{:?}", sim.counters());
        // a digest of the final state, to compare builds bit for bit
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        let p = sim.particles();
        for v in p.position.iter().chain(&p.velocity).chain(&p.omega) {
            for c in v {
                h = (h ^ c.to_bits()).wrapping_mul(0x100_0000_01b3);
            }
        }
        eprintln!("state digest {h:016x}");
        f
    };
    let pool = match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("peer_bench: {e}");
            std::process::exit(1);
        }
    };
    match pool.install(run) {
        Ok(f) => println!("{f:?}"),
        Err(e) => {
            eprintln!("peer_bench: {e}");
            std::process::exit(1);
        }
    }
}
