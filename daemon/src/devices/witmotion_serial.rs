//! The WT9011DCL accelerometer over a serial port (115200 baud), through tokio-serial.
//!
//! This module is only the byte transport ([`SerialTransport`]); the sensor's conversation
//! (configure, register reads, stale timeout) is the shared [`WitMotionSession`] of
//! [`super::witmotion`]. A read that times out is no data; end of file or an I/O error is
//! [`ErrorKind::Disconnected`], after which [`Accelerometer::connect`](super::Accelerometer)
//! reopens the port (through the [`Opener`], so a test can hand over a new PTY).

use super::serial::{open_port, Link, Opener};
use super::witmotion::{ByteTransport, Received, WitMotionSession};
use super::{DeviceError, DeviceResult, ErrorKind};
use crate::clock::Clock;
use async_trait::async_trait;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// The serial port as a [`ByteTransport`].
pub struct SerialTransport {
    name: String,
    open: Opener,
    link: Option<Box<dyn Link>>,
    clock: Clock,
}

impl SerialTransport {
    /// A transport that opens links with `open`; `name` names the device in errors.
    pub fn new(name: String, open: Opener, clock: Clock) -> Self {
        Self {
            name,
            open,
            link: None,
            clock,
        }
    }

    fn lost(&mut self, detail: String) -> DeviceError {
        self.link = None;
        DeviceError::new(self.name.clone(), ErrorKind::Disconnected, detail)
    }
}

#[async_trait]
impl ByteTransport for SerialTransport {
    fn name(&self) -> String {
        self.name.clone()
    }

    async fn open(&mut self) -> DeviceResult<()> {
        self.link = Some((self.open)()?);
        Ok(())
    }

    async fn write(&mut self, bytes: &[u8]) -> DeviceResult<()> {
        let Some(link) = self.link.as_mut() else {
            return Err(DeviceError::new(
                self.name.clone(),
                ErrorKind::Disconnected,
                "not connected",
            ));
        };
        let written = async {
            link.write_all(bytes).await?;
            link.flush().await
        };
        match self
            .clock
            .timeout(super::witmotion::REPLY_TIMEOUT_S, written)
            .await
        {
            Some(Ok(())) => Ok(()),
            Some(Err(e)) => Err(self.lost(format!("write: {e}"))),
            None => Err(DeviceError::new(
                self.name.clone(),
                ErrorKind::Timeout,
                "write did not complete within 1 s (flow control?)",
            )),
        }
    }

    async fn receive(&mut self, limit_s: f64) -> DeviceResult<Option<Received>> {
        let Some(link) = self.link.as_mut() else {
            return Err(DeviceError::new(
                self.name.clone(),
                ErrorKind::Disconnected,
                "not connected",
            ));
        };
        let mut buf = [0u8; 1024];
        match self.clock.timeout(limit_s, link.read(&mut buf)).await {
            None => Ok(None),
            Some(Ok(0)) => Err(self.lost("link closed (end of file)".into())),
            Some(Ok(n)) => Ok(Some(Received {
                t_host_s: self.clock.now_s(),
                bytes: buf[..n].to_vec(),
            })),
            Some(Err(e)) => Err(self.lost(format!("read: {e}"))),
        }
    }

    async fn close(&mut self) {
        self.link = None;
    }
}

/// WT9011DCL on a serial port: the shared session over [`SerialTransport`].
pub type Wt9011Serial = WitMotionSession<SerialTransport>;

impl WitMotionSession<SerialTransport> {
    /// A driver for the port at `path` (opened at connect).
    pub fn new(path: &str, baud: u32, clock: Clock) -> Self {
        let p = path.to_string();
        let name = format!("accelerometer wt9011-serial {path}");
        let n2 = name.clone();
        let open: Opener = Box::new(move || {
            let port = open_port(&n2, &tokio_serial::new(&p, baud))?;
            Ok(Box::new(port) as Box<dyn Link>)
        });
        Self::with_opener(name, open, clock)
    }

    /// A driver over any link (tests: a PTY pair end).
    pub fn with_opener(name: String, open: Opener, clock: Clock) -> Self {
        WitMotionSession::over(SerialTransport::new(name, open, clock), clock)
    }
}
