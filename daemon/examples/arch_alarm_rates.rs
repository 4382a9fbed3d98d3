//! The arch/stall alarm measured on the simulated rig: its false-alarm rate over clean runs,
//! how near clean runs come to it, and its detection delay over injected arches (the figures of
//! docs/campaigns.md, "Arch alarm").
//!
//! Sessions of the study's three treatments × R replicates on `--rig sim` (seed = session), one
//! bench per session as a campaign has; every other run gets an arch at a random time (uniform
//! in 0–24 s after the wheel starts) of a random length (uniform in 0.5–6 s). Each run's watch
//! is what the campaign runner builds: the Table 14 model updated with the session's valid
//! clean runs so far, at the treatment's excitation, 30 r/min, no cohesion, the standard rule.
//!
//! ```text
//! cargo run --release -p rig-daemon --example arch_alarm_rates -- [SESSIONS [REPLICATES]]
//! ```

use rig_config::campaign::ProcedureSpec;
use rig_config::rng::SplitMix64;
use rig_config::treatment::study_treatments;
use rig_daemon::clock::ClockMode;
use rig_daemon::devices::BalanceSample;
use rig_daemon::procedure::arch::{ArchRule, ArchWatch};
use rig_daemon::procedure::bench::{AutoOperator, Bench};
use rig_daemon::procedure::driver::{
    run_replicate_observed, ReplicateOutcome, ReplicateProgress, RunRecord, RunSink, SinkError,
};
use rig_daemon::procedure::machine::{Replicate, Transition};
use rig_daemon::procedure::rig_bench::RigBench;
use rig_daemon::rig::sim::ArchInjection;
use sim_twin::twin::rom::{intensity, BenchDischarge, Rom, RomInput};

/// Records nothing: the figures are in the outcome and the machine.
struct Nowhere;

impl RunSink for Nowhere {
    fn transition(&mut self, _t: &Transition) -> Result<(), SinkError> {
        Ok(())
    }
    fn balance_samples(&mut self, _s: &[BalanceSample]) -> Result<(), SinkError> {
        Ok(())
    }
    fn record(&mut self, _r: &RunRecord) -> Result<(), SinkError> {
        Ok(())
    }
}

/// `q`-quantile of sorted `x` (nearest rank).
fn quantile(x: &[f64], q: f64) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    x[((q * (x.len() - 1) as f64).round() as usize).min(x.len() - 1)]
}

fn sorted(mut x: Vec<f64>) -> Vec<f64> {
    x.sort_by(f64::total_cmp);
    x
}

/// One arched run's result.
struct Arched {
    arch: ArchInjection,
    /// When the alarm came, s into the collection.
    alarm_s: Option<f64>,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let sessions: u64 = args.first().map_or(Ok(5), |a| a.parse())?;
    let replicates: u32 = args.get(1).map_or(Ok(20), |a| a.parse())?;
    let treatments = study_treatments();
    let procedure = ProcedureSpec {
        settle_s: 5.0,
        ..ProcedureSpec::default()
    };
    let rule = ArchRule::STANDARD;
    let mut rng = SplitMix64::new(2026);
    let (mut clean_runs, mut clean_alarms) = (0u32, 0u32);
    let mut lowest = Vec::new();
    let mut arched = Vec::new();
    let mut factors = Vec::new();
    let wall = std::time::Instant::now();
    for session in 1..=sessions {
        let mut bench = RigBench::sim(session, ClockMode::AsFastAsPossible)?;
        let mut valid: Vec<BenchDischarge> = Vec::new();
        let mut key = 0u64;
        for _ in 0..replicates {
            for t in &treatments {
                key += 1;
                let arch = key.is_multiple_of(2).then(|| ArchInjection {
                    run: key as i64,
                    at_s: rng.range(0.0, 24.0),
                    duration_s: rng.range(0.5, 6.0),
                });
                bench.inject_arches(arch.as_slice())?;
                bench.prepare(t, key);
                let rom = Rom::table_14().updated(&valid);
                let input = RomInput::new(
                    procedure.metering_speed_rpm,
                    t.frequency_hz,
                    t.amplitude_mm,
                    0.0,
                );
                let watch = ArchWatch::new(rom, input, rule);
                let mut machine = Replicate::new(t.clone(), procedure).with_arch_watch(watch);
                let out = run_replicate_observed(
                    &mut machine,
                    &mut bench,
                    &mut AutoOperator,
                    &mut Nowhere,
                    &mut || None,
                    &mut |_: ReplicateProgress| {},
                )?;
                let ReplicateOutcome::Recorded(rec) = out else {
                    return Err(format!("session {session} run {key}: {out:?}").into());
                };
                let alarm_s = machine.alarms().first().map(|a| a.collect_t_s);
                match arch {
                    Some(arch) => arched.push(Arched { arch, alarm_s }),
                    None => {
                        clean_runs += 1;
                        clean_alarms += u32::from(alarm_s.is_some());
                        if let Some(l) = machine.arch_watch().and_then(ArchWatch::lowest_ratio) {
                            lowest.push(l);
                        }
                        if !rec.flagged() {
                            if let Some(mass_g) = rec.mass_g {
                                let x = &rec.excitation;
                                let gamma = match (x.frequency_hz, x.amplitude_mm) {
                                    (Some(f), Some(a)) => intensity(f, a),
                                    _ => input.intensity,
                                };
                                valid.push(BenchDischarge {
                                    input: RomInput {
                                        metering_rpm: rec
                                            .metering_speed_rpm
                                            .unwrap_or(procedure.metering_speed_rpm),
                                        intensity: gamma,
                                        surface_energy_j_per_m2: 0.0,
                                    },
                                    collect_s: procedure.collect_s,
                                    mass_g,
                                });
                            }
                        }
                    }
                }
            }
        }
        factors.push(Rom::table_14().updated(&valid).bench_factor);
        eprintln!(
            "session {session} done, {:.0} s",
            wall.elapsed().as_secs_f64()
        );
    }
    let lowest = sorted(lowest);
    println!(
        "rule: window {} s, threshold {} %, from {} s; {sessions} sessions × 3 treatments × {replicates} replicates",
        rule.window_s,
        100.0 * rule.threshold,
        rule.from_s
    );
    println!("clean runs: {clean_runs}, false alarms: {clean_alarms}");
    println!(
        "lowest window gain / model per clean run: min {:.3}, 5 % {:.3}, median {:.3}",
        quantile(&lowest, 0.0),
        quantile(&lowest, 0.05),
        quantile(&lowest, 0.5)
    );
    let f = sorted(factors);
    println!(
        "bench factor λ at the end of a session: {:.4} to {:.4}",
        quantile(&f, 0.0),
        quantile(&f, 1.0)
    );
    let early: Vec<&Arched> = arched
        .iter()
        .filter(|a| a.alarm_s.is_some_and(|s| s < a.arch.at_s))
        .collect();
    println!(
        "arched runs: {}, alarms before the arch began: {}",
        arched.len(),
        early.len()
    );
    for (lo, hi) in [(0.5, 1.5), (1.5, 1.6), (1.6, 3.0), (3.0, 6.0)] {
        for (what, late) in [("from ≥ 3.5 s", true), ("before 3.5 s", false)] {
            let bin: Vec<&Arched> = arched
                .iter()
                .filter(|a| a.arch.duration_s >= lo && a.arch.duration_s < hi)
                .filter(|a| (a.arch.at_s >= 3.5) == late)
                .collect();
            if bin.is_empty() {
                continue;
            }
            let seen: Vec<f64> = sorted(
                bin.iter()
                    .filter_map(|a| a.alarm_s.map(|s| s - a.arch.at_s))
                    .collect(),
            );
            println!(
                "arches {lo}–{hi} s long starting {what}: {} of {} raised; delay min {:.2} s, median {:.2} s, max {:.2} s",
                seen.len(),
                bin.len(),
                quantile(&seen, 0.0),
                quantile(&seen, 0.5),
                quantile(&seen, 1.0)
            );
        }
    }
    println!("wall {:.0} s", wall.elapsed().as_secs_f64());
    Ok(())
}
