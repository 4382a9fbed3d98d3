//! rig-daemon's integration tests, one binary: the library's campaign runner and acquisition,
//! its capture readers on the layouts of WitMotion's tools, the real device drivers against the emulators of rig-emulators (on PTYs, embedded-hal buses,
//! a fake BlueZ), and rigd processes on the emulated hardware rig. Each module opens with what
//! it proves; `support` (`../support/`, shared with the workspace's end-to-end tests) holds the
//! builders they share.

#[path = "../support/mod.rs"]
mod support;

mod analysis_holes;
mod analysis_holes_serial;
mod campaign_cli;
mod campaign_confirm_load;
mod campaign_fault_latch;
mod campaign_hardware;
mod campaign_lab_instruments;
mod campaign_runner;
mod campaign_twin_refit;
mod capture_layouts;
mod hw_ble;
mod hw_hx711;
mod hw_mcu;
mod hw_mcu_balance;
mod hw_serial;
mod hw_sim;
mod motor_stop_paths;
mod signal_stop_hardware;
