//! PTY pairs for the emulators: the emulator keeps the master; the slave's path is what a driver
//! opens, as it would open `/dev/ttyUSB0`.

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
    let (master, slave) = SerialStream::pair().map_err(std::io::Error::other)?;
    let path = slave
        .name()
        .ok_or_else(|| std::io::Error::other("PTY slave has no name"))?;
    Ok(PtyPair {
        master,
        slave_keepalive: slave,
        path,
    })
}
