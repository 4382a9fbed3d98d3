//! The byte link every serial driver speaks over ([`Link`]): a serial port through
//! tokio-serial on the rig, one end of a PTY pair (or an in-memory duplex) in the tests. The
//! WitMotion, balance, Vaisala and rig-MCU drivers all take a `Box<dyn Link>`, so that each can
//! be run against its emulator on a PTY exactly as it runs on the port.
//!
//! [`open_port`] opens a port the way they do, with the one-line [`ErrorKind::NotPresent`]
//! error that names the device; [`Opener`] reopens a link at each (re)connect.

use super::{DeviceError, DeviceResult, ErrorKind};
use tokio::io::{AsyncRead, AsyncWrite};

/// A byte link a driver can speak over: a serial port, or one end of a PTY pair in tests.
pub trait Link: AsyncRead + AsyncWrite + Send + Unpin {}
impl<T: AsyncRead + AsyncWrite + Send + Unpin> Link for T {}

/// Opens the link; called at every (re)connect.
pub type Opener = Box<dyn Fn() -> DeviceResult<Box<dyn Link>> + Send + Sync>;

/// Open the serial port of `builder` for the device `name` (needs a tokio runtime); a port
/// that cannot be opened is [`ErrorKind::NotPresent`], saying what to check.
pub fn open_port(
    name: &str,
    builder: &tokio_serial::SerialPortBuilder,
) -> DeviceResult<tokio_serial::SerialStream> {
    tokio_serial::SerialStream::open(builder).map_err(|e| {
        DeviceError::new(
            name,
            ErrorKind::NotPresent,
            format!(
                "cannot open serial port: {e}; check the port path and permissions (dialout group)"
            ),
        )
    })
}
