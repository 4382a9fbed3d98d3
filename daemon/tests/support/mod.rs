//! What rig-daemon's two test binaries share (`tests/integration/` and the workspace's
//! `tests/e2e/`, both this package's): the built `rigd` and scratch folders ([`rigd`]), the
//! emulated hardware bench — PTY emulators and the RIG.toml naming their ports ([`bench`]) —, the
//! rig-MCU emulator on a PTY and the driver's link to it ([`mcu`]), the serial opener of the
//! accelerometer drivers ([`serial`]), and the simulated rig around a real accelerometer driver
//! with readers of what it wrote ([`accel_rig`]), and a real `rigd serve` on port 0 with an HTTP
//! client for its API ([`serve`]). The fake BlueZ of the BLE tests (python3-dbusmock)
//! is `fake_bluez.py` and `wt9011_gatt.py` beside this file.

// Each binary uses its part.
#![allow(dead_code)]

pub mod accel_rig;
pub mod bench;
pub mod mcu;
pub mod rigd;
pub mod serial;
pub mod serve;
