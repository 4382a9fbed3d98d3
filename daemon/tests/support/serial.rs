//! The serial accelerometer drivers' [`Opener`] on a PTY.

use rig_daemon::devices::serial::{Link, Opener};
use rig_daemon::devices::{DeviceError, ErrorKind};
use std::sync::{Arc, Mutex};

/// An opener that opens whatever PTY path the harness offers now, through tokio-serial (so a
/// test can pull the link and offer a new one).
pub fn opener(path: Arc<Mutex<String>>) -> Opener {
    Box::new(move || {
        let p = path.lock().map(|p| p.clone()).unwrap_or_default();
        let port =
            tokio_serial::SerialStream::open(&tokio_serial::new(&p, 115_200)).map_err(|e| {
                DeviceError::new("test accelerometer", ErrorKind::NotPresent, e.to_string())
            })?;
        Ok(Box::new(port) as Box<dyn Link>)
    })
}
