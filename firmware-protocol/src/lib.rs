//! Sans-IO codecs for everything that talks to rigd over a wire.
//!
//! Nothing here does I/O, allocates (unless the `alloc` feature is on) or panics on input: each
//! decoder takes bytes and hands back typed values, and each encoder writes bytes. The drivers in
//! `rig-daemon` own the ports; the emulators in its tests speak through these same codecs.
//!
//! # Layout
//! - [`witmotion`]: the WT9011DCL-BT50 accelerometer's frames (`55 61`, `55 71`, classic `55 5x`)
//!   and the streaming decoder that finds them in any chunking; the `FF AA` commands
//!   ([`witmotion::command`]).
//! - [`balance`]: Mettler Toledo MT-SICS and A&D balance replies and commands, and a bounded
//!   CR/LF line splitter.
//! - [`hx711`]: the HX711 load-cell ADC's bit-level protocol as SPI bit streams.
//! - [`environment`]: the lab's temperature and humidity sensors: Vaisala HMP/HMT `SEND` lines
//!   ([`environment::vaisala`]) and the Sensirion SHT4x's I2C frames ([`environment::sht4x`]).
//! - [`mcu`]: the versioned rigd ↔ bench-MCU message set (motor PWM, load-cell ADC, heartbeat
//!   watchdog), framed as postcard + CRC-16 + COBS.
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

#[cfg(feature = "alloc")]
extern crate alloc;

pub mod balance;
pub mod environment;
pub mod hx711;
pub mod mcu;
pub mod witmotion;
