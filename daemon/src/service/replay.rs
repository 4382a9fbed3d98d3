//! `rigd serve --rig replay PATH`: the recorded capture played into the live view. A thread of
//! its own decodes the capture's accelerometer chunks as the drivers do and hands them, with the
//! recorded balance readings and the closed loop's tone estimate (the full analysis of the last
//! second, twice a second of capture time), to [`Live`] at the capture's own times: at `--speed
//! N` N × real time, over and over with a second between passes; at `--speed max` once, as fast
//! as it goes. Time runs on from one pass to the next (each pass later by the capture's span and
//! the pause; bench Unix seconds from the start of the first), so the pages see one stream on one
//! clock. No campaign runs on a replay: the recording cannot obey a motor.

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::live::Live;
use crate::acquisition::tacho::estimate_tone;
use crate::clock::{unix_now_s, ClockMode};
use crate::devices::witmotion::ChunkDecoder;
use crate::devices::{AccelSettings, BalanceSample};
use crate::procedure::tap::BenchTap;
use crate::rig::replay::Recording;

/// Wall time between two passes of a looped replay.
const BETWEEN_PASSES: Duration = Duration::from_secs(1);

/// Capture seconds between two tone estimates.
const TONE_EVERY_S: f64 = 0.5;

/// Capture seconds of samples a tone estimate looks at.
const TONE_WINDOW_S: f64 = 1.0;

/// The longest wall-clock sleep before the player looks whether the server is closing.
const SLEEP_STEP: Duration = Duration::from_millis(50);

/// Read the capture at `path` (a one-line error naming it when it cannot be replayed) and start
/// playing it into `live` at `speed`; the thread ends after [`Live::close`].
pub fn start(
    path: &Path,
    speed: ClockMode,
    live: Arc<Live>,
) -> Result<std::thread::JoinHandle<()>, String> {
    let shown = path.display();
    let rec = Recording::load(path).map_err(|e| format!("--rig replay {shown}: {e}"))?;
    if rec.imu.is_empty() {
        return Err(format!(
            "--rig replay {shown}: the capture holds no accelerometer data"
        ));
    }
    std::thread::Builder::new()
        .name("rigd-replay".into())
        .spawn(move || play(&rec, speed, &live))
        .map_err(|e| format!("cannot start the replay: {e}"))
}

/// Play `rec` (see the module docs).
fn play(rec: &Recording, speed: ClockMode, live: &Live) {
    let factor = match speed {
        ClockMode::Real => Some(1.0),
        ClockMode::Faster(f) | ClockMode::Paced(f) if f.is_finite() && f > 0.0 => Some(f),
        _ => None,
    };
    let t0 = rec.imu.first().map_or(0.0, |c| c.0);
    let t_end = rec.imu.last().map_or(t0, |c| c.0);
    let settings = AccelSettings {
        rate_hz: rec.rate_hz,
        bandwidth_hz: rec.bandwidth_hz,
    };
    // Pass k plays capture time t at rig time t + shift, shift growing by the capture's span and
    // the pause each pass, so that rig time (and the bench Unix time epoch + rig time) only runs
    // on: one stream, one clock offset, sample indices counting on.
    let epoch = unix_now_s() - t0;
    let pause_rig_s = BETWEEN_PASSES.as_secs_f64() * factor.unwrap_or(1.0);
    let mut shift = 0.0;
    let mut decoder = ChunkDecoder::new(rec.rate_hz);
    live.accel_stream(Some(settings));
    let mut passes = 0u64;
    while !live.is_closed() {
        passes += 1;
        tracing::info!(
            pass = passes,
            capture_s = t_end - t0,
            "replay: playing the capture"
        );
        decoder.new_link();
        let mut recent: Vec<(f64, [i16; 3])> = Vec::new();
        let mut next_tone_s = t0 + TONE_WINDOW_S;
        let mut balance = rec.balance.iter().peekable();
        let wall0 = Instant::now();
        for (t, bytes) in &rec.imu {
            if let Some(f) = factor {
                let due = wall0 + Duration::from_secs_f64(((t - t0) / f).max(0.0));
                if !sleep_until(due, live) {
                    return;
                }
            } else if live.is_closed() {
                return;
            }
            let rig_s = t + shift;
            live.clock(rig_s, epoch + rig_s);
            let chunk = decoder.decode(rig_s, bytes.clone(), |_| {});
            live.accel(&chunk.samples);
            recent.extend(chunk.samples.iter().map(|s| (s.t_est_s, s.acc_raw)));
            while let Some(b) = balance.next_if(|b| b.t_rig_s <= *t) {
                live.balance(&BalanceSample {
                    t_unix_s: epoch + b.t_rig_s + shift,
                    mass_g: b.mass_g,
                    stable: b.stable,
                });
            }
            if *t >= next_tone_s {
                next_tone_s = t + TONE_EVERY_S;
                recent.retain(|(ts, _)| *ts >= rig_s - TONE_WINDOW_S);
                let window: Vec<[i16; 3]> = recent.iter().map(|(_, a)| *a).collect();
                if let Some(tone) = estimate_tone(&window, rec.rate_hz, 5.0, 95.0) {
                    live.speed(rig_s, tone.frequency_hz * 60.0, Some(&tone));
                }
            }
        }
        shift += t_end - t0 + pause_rig_s;
        if factor.is_none() {
            tracing::info!("replay: played once (--speed max)");
            return;
        }
        if !sleep_until(Instant::now() + BETWEEN_PASSES, live) {
            return;
        }
    }
}

/// Sleep until `due` in short steps; `false` when the server is closing.
fn sleep_until(due: Instant, live: &Live) -> bool {
    loop {
        if live.is_closed() {
            return false;
        }
        let now = Instant::now();
        if now >= due {
            return true;
        }
        std::thread::sleep((due - now).min(SLEEP_STEP));
    }
}
