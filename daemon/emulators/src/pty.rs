//! PTY pairs for the emulators: the emulator keeps the master; the slave's path is what a driver
//! opens, as it would open `/dev/ttyUSB0`.
//!
//! Both ends are close-on-exec. `openpty` makes descriptors that every process spawned meanwhile
//! inherits — a rigd that a test running in parallel starts — and an inherited master keeps the
//! PTY up after the emulator drops it, so a pulled link would read as a silent one for as long
//! as that process lives.

use tokio_serial::{SerialPort, SerialStream};

/// A PTY pair: `master` for the emulator, `path` of the slave for the driver.
pub struct PtyPair {
    /// The emulator's end.
    pub master: SerialStream,
    /// Held open so the master does not see end-of-file before the driver opens the path.
    pub slave_keepalive: SerialStream,
    /// Path of the slave end, e.g. `/dev/pts/7`.
    pub path: String,
}

impl std::fmt::Debug for PtyPair {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PtyPair")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

/// Open a new PTY pair (needs a tokio runtime).
pub fn open() -> std::io::Result<PtyPair> {
    let (master, slave) = serialport::TTYPort::pair().map_err(std::io::Error::other)?;
    // Close-on-exec duplicates (F_DUPFD_CLOEXEC); the originals close as they drop here.
    let stream = |end: serialport::TTYPort| {
        end.try_clone_native()
            .and_then(SerialStream::try_from)
            .map_err(std::io::Error::other)
    };
    let (master, slave) = (stream(master)?, stream(slave)?);
    let path = slave
        .name()
        .ok_or_else(|| std::io::Error::other("PTY slave has no name"))?;
    Ok(PtyPair {
        master,
        slave_keepalive: slave,
        path,
    })
}
