//! The rig-MCU emulator: `firmware_protocol::mcu::McuModel` on a byte link, on its own wall
//! clock, ticking every 5 ms — so it enforces the 500 ms heartbeat watchdog as firmware would —
//! and streaming a load-cell sample every 100 ms.

use firmware_protocol::mcu::{
    encode, FirmwareVersion, FrameDecoder, HostToMcu, McuModel, McuToHost,
};
use std::sync::{Arc, Mutex};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::time::{Duration, Instant};

/// What the emulator did, for the tests.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct McuLog {
    /// Every duty change: (when, permille).
    pub duty_changes: Vec<(std::time::Instant, u16)>,
    /// Host messages received.
    pub received: Vec<HostToMcu>,
    /// Times the watchdog stopped the motor.
    pub watchdog_trips: u32,
}

/// Run until the link closes (or forever, if the host end stays open and silent).
pub async fn run<L: AsyncRead + AsyncWrite + Unpin>(link: L, log: Arc<Mutex<McuLog>>) {
    let (mut rx, mut tx) = tokio::io::split(link);
    let start = Instant::now();
    let mut model = McuModel::new(FirmwareVersion {
        major: 0,
        minor: 1,
        patch: 0,
    });
    let mut decoder: FrameDecoder<HostToMcu> = FrameDecoder::new();
    let mut tick = tokio::time::interval(Duration::from_millis(5));
    let mut buf = [0u8; 256];
    let mut last_duty = 0u16;
    let mut sample_seq = 0u32;
    let mut next_sample = 0.1;
    loop {
        let mut out: Vec<McuToHost> = Vec::new();
        tokio::select! {
            r = rx.read(&mut buf) => {
                let n = match r { Ok(n) if n > 0 => n, _ => 0 };
                if n == 0 {
                    // Host end closed: the MCU keeps running its watchdog; poll again shortly.
                    tokio::time::sleep(Duration::from_millis(5)).await;
                }
                let now_us = start.elapsed().as_micros() as u64;
                let mut msgs = Vec::new();
                decoder.push(&buf[..n], |m| if let Ok(m) = m { msgs.push(m) });
                for m in msgs {
                    if let Ok(mut l) = log.lock() { l.received.push(m); }
                    model.handle(&m, now_us, |r| out.push(r));
                }
            }
            _ = tick.tick() => {
                let now_us = start.elapsed().as_micros() as u64;
                model.tick(now_us, |r| out.push(r));
                let t = start.elapsed().as_secs_f64();
                if t >= next_sample {
                    next_sample += 0.1;
                    sample_seq += 1;
                    out.push(McuToHost::LoadCellSample { seq: sample_seq, raw_counts: 1000, t_us: now_us });
                }
            }
        }
        let duty = model.duty_permille();
        if duty != last_duty {
            last_duty = duty;
            if let Ok(mut l) = log.lock() {
                l.duty_changes.push((std::time::Instant::now(), duty));
                if duty == 0 && model.watchdog_tripped() {
                    l.watchdog_trips += 1;
                }
            }
        }
        for m in out {
            if let Ok(f) = encode(&m) {
                let _ = tx.write_all(f.as_bytes()).await;
            }
        }
    }
}
