//! The WT9011DCL-BT50 over BLE, through btleplug (BlueZ over D-Bus on Linux).
//!
//! This module is only the byte transport ([`BleTransport`]); the sensor's conversation
//! (configure, register reads, stale timeout) is the shared [`WitMotionSession`] of
//! [`super::witmotion`].
//!
//! Open: the first adapter, which must be powered (listed again at every open, through the
//! btleplug manager of the first open: each manager holds a D-Bus connection); scan until a
//! peripheral matches the configured address and/or a local name starting with the prefix
//! (default `WT`), for at most the scan timeout ([`SCAN_TIMEOUT_S`] unless set); connect, discover services, then find the notify
//! characteristic (0xFFE4) and the write characteristic (0xFFE9) of service 0xFFE5 by their
//! 16-bit part only (some units use the base `…9a34fb`, not the Bluetooth `…9b34fb`), and
//! subscribe. Every BLE call runs under a wall-clock limit ([`BLE_CALL_TIMEOUT_S`] unless set,
//! twice that for connect and service discovery): bluez-async's own are 30 s.
//!
//! One notification carries 1–4 `55 61` frames; register replies (`55 71`) arrive on the same
//! characteristic. The link counts as lost ([`ErrorKind::Disconnected`]) when BlueZ reports the
//! device disconnected, when the notification stream ends, or when, after a silence of
//! [`super::witmotion::STALE_AFTER_S`], the device says it is not connected or is gone from
//! BlueZ altogether.

use super::witmotion::{ByteTransport, Received, WitMotionSession};
use super::{DeviceError, DeviceResult, ErrorKind};
use crate::clock::Clock;
use async_trait::async_trait;
use btleplug::api::{
    Central, CentralEvent, CentralState, Characteristic, Manager as _, Peripheral as _, ScanFilter,
    ValueNotification, WriteType,
};
use btleplug::platform::{Adapter, Manager, Peripheral};
use futures_util::stream::{Stream, StreamExt};
use std::pin::Pin;
use std::time::Duration;

/// Limit on any single BLE call, seconds (wall).
pub const BLE_CALL_TIMEOUT_S: f64 = 5.0;
/// Default limit on scanning for the sensor, seconds (wall).
pub const SCAN_TIMEOUT_S: f64 = 15.0;
/// Service of the sensor (16-bit part).
pub const SERVICE_16: u16 = 0xFFE5;
/// Notify characteristic (16-bit part).
pub const NOTIFY_16: u16 = 0xFFE4;
/// Write characteristic (16-bit part).
pub const WRITE_16: u16 = 0xFFE9;

/// The 16-bit part of a 128-bit UUID (`0000XXXX-…`), given as its `u128`.
pub fn short_uuid(uuid: u128) -> u16 {
    ((uuid >> 96) & 0xFFFF) as u16
}

fn wall(limit_s: f64) -> Duration {
    Duration::from_secs_f64(limit_s.max(0.0))
}

/// Run a BLE call under a wall-clock limit; errors name `device` and the call.
async fn call<T, E: std::fmt::Display>(
    device: &str,
    what: &str,
    limit_s: f64,
    fut: impl std::future::Future<Output = Result<T, E>>,
) -> DeviceResult<T> {
    match tokio::time::timeout(wall(limit_s), fut).await {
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

/// Run a BLE call whose outcome does not matter (cleanup) under the limit.
async fn quietly<T, E>(limit_s: f64, fut: impl std::future::Future<Output = Result<T, E>>) {
    let _ = tokio::time::timeout(wall(limit_s), fut).await;
}

type Notifications = Pin<Box<dyn Stream<Item = ValueNotification> + Send>>;
type CentralEvents = Pin<Box<dyn Stream<Item = CentralEvent> + Send>>;

/// An open link: the peripheral, its write characteristic, and the two event streams.
struct Link {
    peripheral: Peripheral,
    write: Characteristic,
    notifications: Notifications,
    events: CentralEvents,
}

/// The BLE link to a WT9011DCL-BT50 as a [`ByteTransport`].
pub struct BleTransport {
    name_prefix: String,
    address: Option<String>,
    clock: Clock,
    scan_timeout_s: f64,
    call_timeout_s: f64,
    manager: Option<Manager>,
    link: Option<Link>,
}

impl BleTransport {
    /// A transport to the first sensor whose name starts with `name_prefix` (and whose address
    /// is `address`, if given).
    pub fn new(name_prefix: &str, address: Option<&str>, clock: Clock) -> Self {
        Self {
            name_prefix: name_prefix.to_string(),
            address: address.map(str::to_ascii_uppercase),
            clock,
            scan_timeout_s: SCAN_TIMEOUT_S,
            call_timeout_s: BLE_CALL_TIMEOUT_S,
            manager: None,
            link: None,
        }
    }

    fn err(&self, kind: ErrorKind, detail: impl Into<String>) -> DeviceError {
        DeviceError::new(self.name(), kind, detail)
    }

    /// What the scan looks for, in words.
    fn wanted(&self) -> String {
        match (&self.address, self.name_prefix.is_empty()) {
            (Some(a), true) => format!("no device at {a}"),
            (Some(a), false) => format!("no device named \"{}*\" at {a}", self.name_prefix),
            (None, _) => format!("no device named \"{}*\"", self.name_prefix),
        }
    }

    /// The first adapter BlueZ has now (which must be powered), listed afresh at every open (an
    /// adapter re-plugged may come back under another name) through the manager kept from the
    /// first open (each manager holds a D-Bus connection; a new one is made only after a
    /// failure on the old).
    async fn central(&mut self) -> DeviceResult<Adapter> {
        let name = self.name();
        let bluez_absent = |e: DeviceError| DeviceError {
            kind: ErrorKind::NotPresent,
            detail: format!(
                "{}; is bluetoothd running and the system D-Bus reachable?",
                e.detail
            ),
            ..e
        };
        let manager = match &self.manager {
            Some(m) => m.clone(),
            None => {
                let m = call(&name, "BLE manager", self.call_timeout_s, Manager::new())
                    .await
                    .map_err(bluez_absent)?;
                self.manager = Some(m.clone());
                m
            }
        };
        let adapters = match call(
            &name,
            "list adapters",
            self.call_timeout_s,
            manager.adapters(),
        )
        .await
        {
            Ok(a) => a,
            Err(e) => {
                self.manager = None;
                return Err(bluez_absent(e));
            }
        };
        let Some(central) = adapters.into_iter().next() else {
            return Err(self.err(
                ErrorKind::NotPresent,
                "no Bluetooth adapter: is one plugged in (`bluetoothctl list`)?",
            ));
        };
        let state = call(
            &name,
            "adapter state",
            self.call_timeout_s,
            central.adapter_state(),
        )
        .await?;
        if state == CentralState::PoweredOff {
            return Err(self.err(
                ErrorKind::NotPresent,
                "the Bluetooth adapter is powered off: `bluetoothctl power on` (rfkill?)",
            ));
        }
        Ok(central)
    }

    /// Scan until the wanted peripheral shows up, within the scan timeout.
    async fn find(&mut self, central: &Adapter) -> DeviceResult<Peripheral> {
        let name = self.name();
        // A failed start (already scanning, say) is not the end: BlueZ still lists the devices
        // it knows. It is told if the device is not found.
        let scan = call(
            &name,
            "start scan",
            self.call_timeout_s,
            central.start_scan(ScanFilter::default()),
        )
        .await
        .err()
        .map(|e| format!(" ({})", e.detail))
        .unwrap_or_default();
        let started = std::time::Instant::now();
        loop {
            let peripherals = call(
                &name,
                "list peripherals",
                self.call_timeout_s,
                central.peripherals(),
            )
            .await?;
            for p in peripherals {
                // A peripheral that vanishes between the listing and this read is skipped.
                let Ok(props) = call(
                    &name,
                    "read properties",
                    self.call_timeout_s,
                    p.properties(),
                )
                .await
                else {
                    continue;
                };
                let local = props.and_then(|pr| pr.local_name).unwrap_or_default();
                let addr = p.address().to_string().to_ascii_uppercase();
                let addr_ok = self.address.as_ref().is_none_or(|a| *a == addr);
                let name_ok = (self.address.is_some() && self.name_prefix.is_empty())
                    || local.starts_with(&self.name_prefix);
                if addr_ok && name_ok {
                    quietly(self.call_timeout_s, central.stop_scan()).await;
                    return Ok(p);
                }
            }
            if started.elapsed().as_secs_f64() > self.scan_timeout_s {
                quietly(self.call_timeout_s, central.stop_scan()).await;
                return Err(self.err(
                    ErrorKind::NotPresent,
                    format!(
                        "{} found in {} s of scanning{scan}: is it on, charged, in range and \
                         not connected to another central?",
                        self.wanted(),
                        self.scan_timeout_s
                    ),
                ));
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    }

    /// Connect to `found`, find the sensor's characteristics and subscribe. (A free function
    /// of what it needs: `&self` is not `Send`, the open link's streams not being `Sync`.)
    async fn attach(
        name: String,
        call_timeout_s: f64,
        found: Peripheral,
        events: CentralEvents,
    ) -> DeviceResult<Link> {
        call(&name, "connect", call_timeout_s * 2.0, found.connect()).await?;
        let attached = async {
            call(
                &name,
                "discover services",
                call_timeout_s * 2.0,
                found.discover_services(),
            )
            .await?;
            let chars = found.characteristics();
            let pick = |want: u16| {
                chars
                    .iter()
                    .find(|c| {
                        short_uuid(c.uuid.as_u128()) == want
                            && short_uuid(c.service_uuid.as_u128()) == SERVICE_16
                    })
                    .cloned()
            };
            let (Some(notify), Some(write)) = (pick(NOTIFY_16), pick(WRITE_16)) else {
                return Err(DeviceError::new(
                    name.clone(),
                    ErrorKind::Protocol,
                    "service 0xFFE5 with characteristics 0xFFE4 (notify) and 0xFFE9 (write) \
                     not found: is it a WT9011DCL-BT50?",
                ));
            };
            // The stream first, so that no notification after the subscription is missed.
            let notifications = call(
                &name,
                "notifications",
                call_timeout_s,
                found.notifications(),
            )
            .await?;
            call(
                &name,
                "subscribe 0xFFE4",
                call_timeout_s,
                found.subscribe(&notify),
            )
            .await?;
            Ok((notifications, write))
        }
        .await;
        match attached {
            Ok((notifications, write)) => Ok(Link {
                peripheral: found,
                write,
                notifications,
                events,
            }),
            Err(e) => {
                quietly(call_timeout_s, found.disconnect()).await;
                Err(e)
            }
        }
    }

    fn lost(&mut self, detail: &str) -> DeviceError {
        self.link = None;
        self.err(ErrorKind::Disconnected, detail)
    }
}

#[async_trait]
impl ByteTransport for BleTransport {
    fn name(&self) -> String {
        match &self.address {
            Some(a) => format!("accelerometer wt9011-ble {a}"),
            None => format!("accelerometer wt9011-ble \"{}*\"", self.name_prefix),
        }
    }

    async fn open(&mut self) -> DeviceResult<()> {
        self.close().await;
        let central = self.central().await?;
        let name = self.name();
        // Adapter events (for the disconnect of this device) before connecting, so none is
        // missed.
        let events = call(
            &name,
            "adapter events",
            self.call_timeout_s,
            central.events(),
        )
        .await?;
        let found = self.find(&central).await?;
        self.link = Some(Self::attach(name, self.call_timeout_s, found, events).await?);
        Ok(())
    }

    async fn write(&mut self, bytes: &[u8]) -> DeviceResult<()> {
        let Some(link) = &self.link else {
            return Err(self.err(ErrorKind::Disconnected, "not connected"));
        };
        let (peripheral, characteristic) = (link.peripheral.clone(), link.write.clone());
        call(
            &self.name(),
            "write 0xFFE9",
            self.call_timeout_s,
            peripheral.write(&characteristic, bytes, WriteType::WithoutResponse),
        )
        .await
    }

    async fn receive(&mut self, limit_s: f64) -> DeviceResult<Option<Received>> {
        let clock = self.clock;
        let Some(link) = self.link.as_mut() else {
            return Err(self.err(ErrorKind::Disconnected, "not connected"));
        };
        let id = link.peripheral.id();
        let next = async {
            loop {
                tokio::select! {
                    biased;
                    n = link.notifications.next() => match n {
                        None => return Err("the notification stream ended"),
                        Some(n) if short_uuid(n.uuid.as_u128()) == NOTIFY_16 => return Ok(n.value),
                        Some(_) => continue,
                    },
                    e = link.events.next() => match e {
                        None => return Err("the adapter's event stream ended"),
                        Some(CentralEvent::DeviceDisconnected(d)) if d == id => {
                            return Err("BlueZ reports the device disconnected")
                        }
                        Some(_) => continue,
                    },
                }
            }
        };
        match clock.timeout(limit_s, next).await {
            None => Ok(None),
            Some(Ok(bytes)) => Ok(Some(Received {
                t_host_s: clock.now_s(),
                bytes,
            })),
            Some(Err(why)) => Err(self.lost(why)),
        }
    }

    async fn check_link(&mut self) -> DeviceResult<()> {
        let Some(link) = &self.link else {
            return Err(self.err(ErrorKind::Disconnected, "not connected"));
        };
        let peripheral = link.peripheral.clone();
        let up = tokio::time::timeout(wall(self.call_timeout_s), peripheral.is_connected()).await;
        match up {
            Ok(Ok(true)) => Ok(()),
            Ok(Ok(false)) => Err(self.lost("silent, and the device reports not connected")),
            Ok(Err(_)) => Err(self.lost("silent, and the device is gone from BlueZ")),
            Err(_) => {
                let limit_s = self.call_timeout_s;
                Err(self.lost(&format!(
                    "silent, and BlueZ did not answer within {limit_s} s"
                )))
            }
        }
    }

    async fn close(&mut self) {
        if let Some(link) = self.link.take() {
            quietly(self.call_timeout_s, link.peripheral.disconnect()).await;
        }
    }
}

/// WT9011DCL-BT50 over BLE: the shared session over [`BleTransport`].
pub type Wt9011Ble = WitMotionSession<BleTransport>;

impl WitMotionSession<BleTransport> {
    /// A driver for the first sensor whose name starts with `name_prefix` (and whose address is
    /// `address`, if given).
    pub fn new(name_prefix: &str, address: Option<&str>, clock: Clock) -> Self {
        WitMotionSession::over(BleTransport::new(name_prefix, address, clock), clock)
    }

    /// Scan for at most `seconds` (wall) before giving up with [`ErrorKind::NotPresent`].
    pub fn with_scan_timeout_s(mut self, seconds: f64) -> Self {
        self.transport_mut().scan_timeout_s = seconds.max(0.0);
        self
    }

    /// Limit each BLE call to `seconds` (wall; connect and service discovery twice that).
    pub fn with_call_timeout_s(mut self, seconds: f64) -> Self {
        self.transport_mut().call_timeout_s = seconds.max(0.01);
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_uuid_ignores_the_base() {
        assert_eq!(short_uuid(0x0000ffe5_0000_1000_8000_00805f9a34fb), 0xFFE5);
        assert_eq!(short_uuid(0x0000ffe4_0000_1000_8000_00805f9b34fb), 0xFFE4);
    }

    #[test]
    fn names_say_what_is_looked_for() {
        let clock = crate::clock::Clock::real();
        let t = BleTransport::new("WT", None, clock);
        assert_eq!(t.name(), "accelerometer wt9011-ble \"WT*\"");
        assert_eq!(t.wanted(), "no device named \"WT*\"");
        let t = BleTransport::new("", Some("f0:0d:ca:fe:00:67"), clock);
        assert_eq!(t.name(), "accelerometer wt9011-ble F0:0D:CA:FE:00:67");
        assert_eq!(t.wanted(), "no device at F0:0D:CA:FE:00:67");
    }
}
