//! The WT9011DCL-BT50 over BLE, through btleplug (BlueZ over D-Bus on Linux).
//!
//! Connect: first adapter, scan until a peripheral matches the configured address and/or a
//! local name starting with the prefix (default `WT`), connect, discover services, then find the
//! notify characteristic (0xFFE4) and the write characteristic (0xFFE9) of service 0xFFE5 by
//! their 16-bit part only (some units use the base `…9a34fb`, not the Bluetooth `…9b34fb`).
//! Every BLE call runs under a timeout ([`BLE_CALL_TIMEOUT_S`], scan [`SCAN_TIMEOUT_S`]):
//! bluez-async's own are 30 s. One notification carries 1–4 `55 61` frames; register replies
//! (`55 71`) arrive on the same characteristic. The notification stream ending is
//! [`ErrorKind::Disconnected`]; no notification for 2 s is [`ErrorKind::Stale`].

use super::witmotion_serial::{
    accel_info, bandwidth_for_hz, rate_for_hz, settings_from_readback, STALE_AFTER_S,
};
use super::{
    AccelChunk, AccelInfo, AccelSample, AccelSettings, Accelerometer, DeviceError, DeviceResult,
    ErrorKind,
};
use crate::clock::Clock;
use async_trait::async_trait;
use btleplug::api::{
    Central, Characteristic, Manager as _, Peripheral as _, ScanFilter, ValueNotification,
    WriteType,
};
use btleplug::platform::{Manager, Peripheral};
use firmware_protocol::witmotion::{reg, Command};
use firmware_protocol::witmotion::{Frame, RegisterReply, StreamDecoder};
use futures_util::stream::{Stream, StreamExt};
use std::pin::Pin;

/// Limit on any single BLE call, seconds (wall).
pub const BLE_CALL_TIMEOUT_S: f64 = 5.0;
/// Limit on scanning for the sensor, seconds.
pub const SCAN_TIMEOUT_S: f64 = 15.0;

/// The 16-bit part of a 128-bit UUID (`0000XXXX-…`), given as its `u128`.
pub fn short_uuid(uuid: u128) -> u16 {
    ((uuid >> 96) & 0xFFFF) as u16
}

/// Run a BLE call under a wall-clock limit; errors name `device` and the call.
async fn call<T, E: std::fmt::Display>(
    device: String,
    what: &str,
    limit_s: f64,
    fut: impl std::future::Future<Output = Result<T, E>>,
) -> DeviceResult<T> {
    match tokio::time::timeout(std::time::Duration::from_secs_f64(limit_s), fut).await {
        Err(_) => Err(DeviceError::new(
            device,
            ErrorKind::Timeout,
            format!("{what}: no answer within {limit_s} s"),
        )),
        Ok(Err(e)) => Err(DeviceError::new(
            device,
            ErrorKind::Io,
            format!("{what}: {e}"),
        )),
        Ok(Ok(v)) => Ok(v),
    }
}

type Notifications = Pin<Box<dyn Stream<Item = ValueNotification> + Send>>;

/// WT9011DCL-BT50 over BLE.
pub struct Wt9011Ble {
    name_prefix: String,
    address: Option<String>,
    clock: Clock,
    peripheral: Option<Peripheral>,
    notify: Option<Characteristic>,
    write: Option<Characteristic>,
    stream: Option<Notifications>,
    decoder: StreamDecoder,
    replies: Vec<RegisterReply>,
    /// Chunks with samples that arrived while waiting for a register reply.
    held: std::collections::VecDeque<AccelChunk>,
    nominal_rate_hz: f64,
    next_index: u64,
}

impl Wt9011Ble {
    /// A driver for the first sensor whose name starts with `name_prefix` (and whose address is
    /// `address`, if given).
    pub fn new(name_prefix: &str, address: Option<&str>, clock: Clock) -> Self {
        Self {
            name_prefix: name_prefix.to_string(),
            address: address.map(str::to_ascii_uppercase),
            clock,
            peripheral: None,
            notify: None,
            write: None,
            stream: None,
            decoder: StreamDecoder::new(),
            replies: Vec::new(),
            held: std::collections::VecDeque::new(),
            nominal_rate_hz: 200.0,
            next_index: 0,
        }
    }

    fn err(&self, kind: ErrorKind, detail: impl Into<String>) -> DeviceError {
        DeviceError::new(Accelerometer::name(self), kind, detail)
    }

    async fn send(&mut self, bytes: &[u8]) -> DeviceResult<()> {
        let (Some(p), Some(c)) = (self.peripheral.clone(), self.write.clone()) else {
            return Err(self.err(ErrorKind::Disconnected, "not connected"));
        };
        call(
            Accelerometer::name(self),
            "write 0xFFE9",
            BLE_CALL_TIMEOUT_S,
            p.write(&c, bytes, WriteType::WithoutResponse),
        )
        .await
    }

    async fn receive(&mut self, limit_s: f64) -> DeviceResult<Option<AccelChunk>> {
        let clock = self.clock;
        let Some(stream) = self.stream.as_mut() else {
            return Err(self.err(ErrorKind::Disconnected, "not connected"));
        };
        let n = match clock.timeout(limit_s, stream.next()).await {
            None => return Ok(None),
            Some(None) => {
                self.stream = None;
                return Err(self.err(ErrorKind::Disconnected, "notifications ended: link lost"));
            }
            Some(Some(n)) => n,
        };
        if short_uuid(n.uuid.as_u128()) != 0xFFE4 {
            return Ok(Some(AccelChunk {
                t_host_s: clock.now_s(),
                bytes: Vec::new(),
                samples: Vec::new(),
            }));
        }
        let t_host_s = clock.now_s();
        let mut raws = Vec::new();
        let replies = &mut self.replies;
        self.decoder.push(&n.value, |f| match f {
            Frame::Stream(s) => raws.push(s.acc_raw),
            Frame::Classic(c) => {
                if let Some(r) = c.acc_raw() {
                    raws.push(r)
                }
            }
            Frame::Register(r) => replies.push(r),
        });
        let count = raws.len();
        let period = 1.0 / self.nominal_rate_hz.max(1e-3);
        let first = self.next_index;
        self.next_index += count as u64;
        let samples = raws
            .into_iter()
            .enumerate()
            .map(|(k, acc_raw)| AccelSample {
                index: first + k as u64,
                t_est_s: t_host_s - (count - 1 - k) as f64 * period,
                acc_raw,
            })
            .collect();
        Ok(Some(AccelChunk {
            t_host_s,
            bytes: n.value,
            samples,
        }))
    }

    async fn read_register(&mut self, reg: u8) -> DeviceResult<RegisterReply> {
        self.replies.clear();
        self.send(&Command::ReadRegister(reg).encode()).await?;
        let deadline = self.clock.now_s() + 1.0;
        loop {
            if let Some(p) = self
                .replies
                .iter()
                .position(|r| r.start_register == u16::from(reg))
            {
                return Ok(self.replies.swap_remove(p));
            }
            let left = deadline - self.clock.now_s();
            if left <= 0.0 {
                return Err(self.err(
                    ErrorKind::Timeout,
                    format!("no reply to read of register 0x{reg:02X} within 1 s"),
                ));
            }
            if let Some(c) = self.receive(left).await? {
                if !c.samples.is_empty() {
                    self.held.push_back(c);
                }
            }
        }
    }
}

#[async_trait]
impl Accelerometer for Wt9011Ble {
    fn name(&self) -> String {
        match &self.address {
            Some(a) => format!("accelerometer wt9011-ble {a}"),
            None => format!("accelerometer wt9011-ble \"{}*\"", self.name_prefix),
        }
    }

    async fn connect(&mut self) -> DeviceResult<()> {
        let manager = call(
            Accelerometer::name(self),
            "BLE manager",
            BLE_CALL_TIMEOUT_S,
            Manager::new(),
        )
        .await
        .map_err(|e| DeviceError {
            kind: ErrorKind::NotPresent,
            detail: format!("{}; is bluetoothd running (system D-Bus)?", e.detail),
            ..e
        })?;
        let adapters = call(
            Accelerometer::name(self),
            "list adapters",
            BLE_CALL_TIMEOUT_S,
            manager.adapters(),
        )
        .await?;
        let Some(central) = adapters.into_iter().next() else {
            return Err(self.err(
                ErrorKind::NotPresent,
                "no Bluetooth adapter: is one plugged in and powered?",
            ));
        };
        call(
            Accelerometer::name(self),
            "start scan",
            BLE_CALL_TIMEOUT_S,
            central.start_scan(ScanFilter::default()),
        )
        .await?;
        let wall = std::time::Instant::now();
        let found = loop {
            let peripherals = call(
                Accelerometer::name(self),
                "list peripherals",
                BLE_CALL_TIMEOUT_S,
                central.peripherals(),
            )
            .await?;
            let mut hit = None;
            for p in peripherals {
                let props = call(
                    Accelerometer::name(self),
                    "read properties",
                    BLE_CALL_TIMEOUT_S,
                    p.properties(),
                )
                .await?;
                let name = props
                    .as_ref()
                    .and_then(|pr| pr.local_name.clone())
                    .unwrap_or_default();
                let addr = p.address().to_string().to_ascii_uppercase();
                let addr_ok = self.address.as_ref().is_none_or(|a| *a == addr);
                let name_ok = self.address.is_some() && self.name_prefix.is_empty()
                    || name.starts_with(&self.name_prefix);
                if addr_ok && name_ok {
                    hit = Some(p);
                    break;
                }
            }
            if let Some(p) = hit {
                break p;
            }
            if wall.elapsed().as_secs_f64() > SCAN_TIMEOUT_S {
                let _ = central.stop_scan().await;
                return Err(self.err(ErrorKind::NotPresent, format!("no sensor found in {SCAN_TIMEOUT_S} s of scanning: is it on, charged and not connected to another central?")));
            }
            tokio::time::sleep(std::time::Duration::from_millis(200)).await;
        };
        let _ = tokio::time::timeout(std::time::Duration::from_secs(2), central.stop_scan()).await;
        call(
            Accelerometer::name(self),
            "connect",
            BLE_CALL_TIMEOUT_S * 2.0,
            found.connect(),
        )
        .await?;
        call(
            Accelerometer::name(self),
            "discover services",
            BLE_CALL_TIMEOUT_S * 2.0,
            found.discover_services(),
        )
        .await?;
        let chars = found.characteristics();
        let pick = |want: u16| {
            chars
                .iter()
                .find(|c| {
                    short_uuid(c.uuid.as_u128()) == want
                        && short_uuid(c.service_uuid.as_u128()) == 0xFFE5
                })
                .cloned()
        };
        let (Some(notify), Some(write)) = (pick(0xFFE4), pick(0xFFE9)) else {
            let _ = found.disconnect().await;
            return Err(self.err(ErrorKind::Protocol, "service 0xFFE5 with characteristics 0xFFE4 (notify) and 0xFFE9 (write) not found: is it a WT9011DCL-BT50?"));
        };
        call(
            Accelerometer::name(self),
            "subscribe 0xFFE4",
            BLE_CALL_TIMEOUT_S,
            found.subscribe(&notify),
        )
        .await?;
        let stream = call(
            Accelerometer::name(self),
            "notifications",
            BLE_CALL_TIMEOUT_S,
            found.notifications(),
        )
        .await?;
        self.stream = Some(stream);
        self.notify = Some(notify);
        self.write = Some(write);
        self.peripheral = Some(found);
        self.decoder.reset();
        self.held.clear();
        Ok(())
    }

    async fn configure(&mut self, wanted: AccelSettings) -> DeviceResult<AccelSettings> {
        let rate = rate_for_hz(wanted.rate_hz).ok_or_else(|| {
            self.err(
                ErrorKind::InvalidArgument,
                format!("rate {} Hz: use 10, 50, 100 or 200", wanted.rate_hz),
            )
        })?;
        let bw = bandwidth_for_hz(wanted.bandwidth_hz).ok_or_else(|| {
            self.err(
                ErrorKind::InvalidArgument,
                format!("bandwidth {} Hz not settable", wanted.bandwidth_hz),
            )
        })?;
        self.send(&Command::Unlock.encode()).await?;
        self.send(&Command::SetRate(rate).encode()).await?;
        self.send(&Command::SetBandwidth(bw).encode()).await?;
        let r = self.read_register(reg::RATE).await?.values[0];
        let b = self.read_register(reg::BANDWIDTH).await?.values[0];
        let got = settings_from_readback(r, b).map_err(|why| self.err(ErrorKind::Protocol, why))?;
        self.nominal_rate_hz = got.rate_hz;
        Ok(got)
    }

    async fn next_chunk(&mut self) -> DeviceResult<AccelChunk> {
        if let Some(c) = self.held.pop_front() {
            return Ok(c);
        }
        let deadline = self.clock.now_s() + STALE_AFTER_S;
        loop {
            let left = deadline - self.clock.now_s();
            if left <= 0.0 {
                break;
            }
            match self.receive(left).await? {
                Some(c) if !c.samples.is_empty() => return Ok(c),
                Some(_) => continue,
                None => break,
            }
        }
        Err(self.err(
            ErrorKind::Stale,
            format!("no samples for {STALE_AFTER_S} s"),
        ))
    }

    async fn info(&mut self) -> DeviceResult<AccelInfo> {
        let t = self.read_register(reg::TEMPERATURE).await?;
        let b = self.read_register(reg::BATTERY).await?;
        let v = self.read_register(reg::FIRMWARE_0).await?;
        Ok(accel_info(&t, &b, &v))
    }

    async fn disconnect(&mut self) -> DeviceResult<()> {
        self.stream = None;
        if let Some(p) = self.peripheral.take() {
            let _ = tokio::time::timeout(
                std::time::Duration::from_secs_f64(BLE_CALL_TIMEOUT_S),
                p.disconnect(),
            )
            .await;
        }
        Ok(())
    }
}
