//! Serial transport (tokio-serial) with our framing: `Command` for two wheels, `Command3`
//! for three (the wheel count is the length of what is sent). A port that disappears (USB unplugged,
//! the loopback simulator restarted) is reopened with exponential backoff, 50 ms doubling to
//! 2 s; a bad frame is dropped and counted, never fatal.

use std::time::Duration;

use firmware_bridge::frame::{self, Accumulator, Feed, MAX_FRAME};
use firmware_bridge::{FirmwareToGateway, GatewayToFirmware, WheelCommand, WheelCommand3};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::time::Instant;
use tokio_serial::SerialPortBuilderExt;

use crate::kinematics::WheelVec;
use crate::transport::{Feedback, FeedbackDecoder, Transport};

const BACKOFF_MIN: Duration = Duration::from_millis(50);
const BACKOFF_MAX: Duration = Duration::from_secs(2);

/// Serial errors.
#[derive(Debug, thiserror::Error)]
pub enum SerialError {
    /// The port is closed; it is being reopened.
    #[error("serial port {0} is not open")]
    NotOpen(String),
    /// Reading or writing failed; the port was closed and will be reopened.
    #[error("serial port {path}: {source}")]
    Io {
        /// Device.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
}

/// Our protocol over a serial port.
pub struct SerialTransport {
    path: String,
    baud: u32,
    port: Option<tokio_serial::SerialStream>,
    acc: Accumulator<128>,
    buf: [u8; 256],
    pos: usize,
    len: usize,
    decoder: FeedbackDecoder,
    backoff: Duration,
    next_attempt: Instant,
    seq: u16,
    opens: u32,
}

impl SerialTransport {
    /// A transport for `path`; the port is opened on first use and reopened when lost.
    pub fn new(path: impl Into<String>, baud: u32, counts_per_rev: u32) -> Self {
        Self {
            path: path.into(),
            baud,
            port: None,
            acc: Accumulator::new(),
            buf: [0; 256],
            pos: 0,
            len: 0,
            decoder: FeedbackDecoder::new(counts_per_rev),
            backoff: BACKOFF_MIN,
            next_attempt: Instant::now(),
            seq: 0,
            opens: 0,
        }
    }

    /// How many times the port was opened successfully.
    pub fn opens(&self) -> u32 {
        self.opens
    }

    /// Frame statistics.
    pub fn stats(&self) -> frame::RxStats {
        self.acc.stats()
    }

    fn lost(&mut self, why: &dyn std::fmt::Display) {
        if self.port.take().is_some() {
            tracing::warn!(path = %self.path, "serial port lost: {why}; reopening");
        }
        self.next_attempt = Instant::now() + self.backoff;
        self.pos = 0;
        self.len = 0;
    }

    async fn ensure_open(&mut self) {
        while self.port.is_none() {
            tokio::time::sleep_until(self.next_attempt).await;
            match tokio_serial::new(&self.path, self.baud).open_native_async() {
                Ok(p) => {
                    tracing::info!(path = %self.path, baud = self.baud, "serial port open");
                    self.port = Some(p);
                    self.backoff = BACKOFF_MIN;
                    self.acc.reset();
                    self.decoder.rebase();
                    self.opens += 1;
                }
                Err(e) => {
                    if self.backoff == BACKOFF_MIN {
                        tracing::warn!(path = %self.path, "cannot open serial port: {e}; retrying with backoff");
                    } else {
                        tracing::debug!(path = %self.path, "cannot open serial port: {e}; retry in {:?}", self.backoff);
                    }
                    self.next_attempt = Instant::now() + self.backoff;
                    self.backoff = (self.backoff * 2).min(BACKOFF_MAX);
                }
            }
        }
    }
}

impl Transport for SerialTransport {
    type Error = SerialError;

    async fn send(&mut self, wheels: WheelVec) -> Result<(), SerialError> {
        self.seq = self.seq.wrapping_add(1);
        let msg = match *wheels {
            [a, b, c] => GatewayToFirmware::Command3(WheelCommand3 {
                seq: self.seq,
                wheels: [a as f32, b as f32, c as f32],
            }),
            _ => GatewayToFirmware::Command(WheelCommand {
                seq: self.seq,
                left: wheels.first().copied().unwrap_or(0.0) as f32,
                right: wheels.get(1).copied().unwrap_or(0.0) as f32,
            }),
        };
        let mut out = [0u8; MAX_FRAME];
        // Our own fixed-size message always fits MAX_FRAME; treat the impossible as a no-op.
        let Ok(n) = frame::encode(&msg, &mut out) else {
            return Ok(());
        };
        let Some(port) = self.port.as_mut() else {
            return Err(SerialError::NotOpen(self.path.clone()));
        };
        if let Err(source) = port.write_all(&out[..n]).await {
            self.lost(&source);
            return Err(SerialError::Io {
                path: self.path.clone(),
                source,
            });
        }
        Ok(())
    }

    async fn recv(&mut self) -> Result<Feedback, SerialError> {
        loop {
            while self.pos < self.len {
                let input = &self.buf[self.pos..self.len];
                let consumed_to = |rest: &[u8]| self.len - rest.len();
                match self.acc.feed::<FirmwareToGateway>(input) {
                    Feed::Consumed => self.pos = self.len,
                    Feed::Dropped { error, remaining } => {
                        self.pos = consumed_to(remaining);
                        tracing::debug!(path = %self.path, ?error, "dropped a frame");
                    }
                    Feed::Frame { msg, remaining } => {
                        self.pos = consumed_to(remaining);
                        return Ok(self.decoder.feed(msg));
                    }
                }
            }
            self.ensure_open().await;
            let Some(port) = self.port.as_mut() else {
                continue;
            };
            match port.read(&mut self.buf).await {
                Ok(0) => self.lost(&"end of file"),
                Ok(n) => {
                    self.pos = 0;
                    self.len = n;
                }
                Err(e) => self.lost(&e),
            }
        }
    }

    fn dropped(&self) -> u64 {
        u64::from(self.acc.stats().dropped())
    }
}
