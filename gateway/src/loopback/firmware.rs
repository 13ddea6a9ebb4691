//! The simulated motor-controller firmware: the real [`firmware_bridge`] watchdog and
//! framing, byte for byte what a microcontroller would run, for two wheels or three
//! (`Command3` / `Encoders3`).

use firmware_bridge::frame::{self, Accumulator, Feed, MAX_FRAME};
use firmware_bridge::watchdog::{CommandOutcome, CommandWatchdog};
use firmware_bridge::{
    EncoderReport, EncoderReport3, FirmwareState, FirmwareToGateway, GatewayToFirmware, Status,
};

use crate::kinematics::WheelVec;

/// Firmware logic independent of the byte transport.
#[derive(Debug, Clone)]
pub struct SimFirmware {
    wheels: usize,
    watchdog: CommandWatchdog,
    acc: Accumulator<128>,
    report_seq: u16,
    commands: u64,
    last_state: FirmwareState,
}

impl SimFirmware {
    /// Two-wheel firmware with watchdog `timeout_s` and speed limit `max_speed` [rad/s].
    pub fn new(timeout_s: f64, max_speed: f64) -> Self {
        Self::with_wheels(timeout_s, max_speed, 2)
    }

    /// Firmware for `wheels` wheels (2 or 3): it reports `Encoders3` for three. It takes
    /// either command (a two-wheel command leaves wheel 2 at zero), as one watchdog.
    pub fn with_wheels(timeout_s: f64, max_speed: f64, wheels: usize) -> Self {
        Self {
            wheels: if wheels == 3 { 3 } else { 2 },
            watchdog: CommandWatchdog::new((timeout_s * 1e6) as u32, max_speed as f32),
            acc: Accumulator::new(),
            report_seq: 0,
            commands: 0,
            last_state: FirmwareState::Idle,
        }
    }

    /// Handles a decoded message at firmware time `now_us`.
    pub fn on_message(&mut self, now_us: u32, msg: GatewayToFirmware) {
        match msg {
            GatewayToFirmware::Command(c) => {
                let o = self.watchdog.on_command(now_us, &c);
                if !matches!(o, CommandOutcome::Stale | CommandOutcome::Invalid) {
                    self.commands += 1;
                }
            }
            GatewayToFirmware::Command3(c) => {
                let o = self.watchdog.on_command3(now_us, &c);
                if !matches!(o, CommandOutcome::Stale | CommandOutcome::Invalid) {
                    self.commands += 1;
                }
            }
            GatewayToFirmware::Heartbeat(_) => {}
            GatewayToFirmware::ClearFaults => self.watchdog.clear_faults(),
        }
    }

    /// Feeds serial bytes received at `now_us`.
    pub fn on_bytes(&mut self, now_us: u32, bytes: &[u8]) {
        let mut w = bytes;
        while !w.is_empty() {
            w = match self.acc.feed::<GatewayToFirmware>(w) {
                Feed::Consumed => break,
                Feed::Dropped { remaining, .. } => {
                    self.watchdog.note_rx_error();
                    remaining
                }
                Feed::Frame { msg, remaining } => {
                    self.on_message(now_us, msg);
                    remaining
                }
            };
        }
    }

    /// Wheel setpoints now [rad/s], one per wheel (zero when the watchdog has stopped
    /// the wheels).
    pub fn setpoint(&mut self, now_us: u32) -> WheelVec {
        let s = self.watchdog.poll_wheels(now_us).map(f64::from);
        if self.wheels == 3 {
            WheelVec::three(s)
        } else {
            WheelVec::two(s[0], s[1])
        }
    }

    /// The encoder report for `counts` (one per wheel; missing ones read 0), plus a status
    /// message when the state changed or every 50th report.
    pub fn reports(
        &mut self,
        now_us: u32,
        counts: &[i32],
    ) -> (FirmwareToGateway, Option<FirmwareToGateway>) {
        self.report_seq = self.report_seq.wrapping_add(1);
        let c = |i: usize| counts.get(i).copied().unwrap_or(0);
        let enc = if self.wheels == 3 {
            FirmwareToGateway::Encoders3(EncoderReport3 {
                seq: self.report_seq,
                time_us: now_us,
                counts: [c(0), c(1), c(2)],
            })
        } else {
            FirmwareToGateway::Encoders(EncoderReport {
                seq: self.report_seq,
                time_us: now_us,
                left: c(0),
                right: c(1),
            })
        };
        let state = self.watchdog.state();
        let status = (state != self.last_state || self.report_seq % 50 == 0)
            .then(|| FirmwareToGateway::Status(self.watchdog.status()));
        self.last_state = state;
        (enc, status)
    }

    /// Encodes a message as a serial frame into `out`, returning its length (0 if it
    /// cannot be encoded, which our fixed-size messages never hit).
    pub fn frame(msg: &FirmwareToGateway, out: &mut [u8; MAX_FRAME]) -> usize {
        frame::encode(msg, out).unwrap_or(0)
    }

    /// Current state.
    pub fn state(&self) -> FirmwareState {
        self.watchdog.state()
    }

    /// Current status.
    pub fn status(&self) -> Status {
        self.watchdog.status()
    }

    /// Commands accepted.
    pub fn commands(&self) -> u64 {
        self.commands
    }

    /// Serial frames received and dropped.
    pub fn rx_stats(&self) -> frame::RxStats {
        self.acc.stats()
    }
}
