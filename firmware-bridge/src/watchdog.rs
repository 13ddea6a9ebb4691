//! The firmware-side command watchdog.
//!
//! - Only a valid [`WheelCommand`] (or [`WheelCommand3`], three wheels; both share one
//!   sequence) feeds it; heartbeats do not, so a gateway that is alive but has stopped
//!   commanding still stops the wheels.
//! - No valid command for `timeout` → the setpoint is zero ([`FirmwareState::WatchdogStop`])
//!   until a fresh command arrives; it then resumes at once (no re-arm handshake: the gateway
//!   owns ramping).
//! - **Sequence gap** (seq jumps ahead by more than one): the command is applied — it is the
//!   freshest intent and the watchdog already bounds staleness — and the missed count grows
//!   and [`Faults::SEQUENCE_GAP`] is set, so the gateway sees a lossy link in `Status`.
//! - **Duplicate or older seq** (serial-number arithmetic, half the u16 range): rejected
//!   and does not feed the watchdog, so a replayed or stuck frame cannot keep wheels turning.
//!   Exception: while stopped (idle or watchdog stop), any valid command is accepted and
//!   resynchronises the sequence — this is how a restarted gateway (seq back at 0) takes over.
//! - Non-finite or over-limit speeds are rejected ([`Faults::BAD_COMMAND`]).
//!
//! Time is a wrapping u32 microsecond counter, as on a microcontroller; the expiry is latched,
//! so it stays expired however long the silence lasts.

use crate::firmware_to_gateway::{Faults, FirmwareState, Status};
use crate::gateway_to_firmware::{WheelCommand, WheelCommand3};

/// What the watchdog did with a command.
#[non_exhaustive]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandOutcome {
    /// Next in sequence, applied.
    Applied,
    /// Applied after `missed` commands were lost.
    AppliedAfterGap {
        /// Commands skipped.
        missed: u16,
    },
    /// Accepted while stopped; the sequence restarts here.
    Resynced,
    /// Duplicate or older sequence number; ignored.
    Stale,
    /// Non-finite or beyond `max_speed`; ignored.
    Invalid,
}

/// Wheel setpoints the motor loop should track now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoint {
    /// Left wheel [rad/s].
    pub left: f32,
    /// Right wheel [rad/s].
    pub right: f32,
}

/// Command watchdog and sequence tracking.
#[derive(Debug, Clone)]
pub struct CommandWatchdog {
    timeout_us: u32,
    max_speed: f32,
    last_valid_us: u32,
    last_seq: u16,
    state: FirmwareState,
    faults: Faults,
    missed: u16,
    /// Wheels 0, 1, 2 (left, right and zero for a two-wheel command).
    setpoint: [f32; 3],
}

impl CommandWatchdog {
    /// A watchdog expiring after `timeout_us` without a valid command, rejecting speeds above
    /// `max_speed` [rad/s]. Starts [`FirmwareState::Idle`] with zero setpoint.
    pub const fn new(timeout_us: u32, max_speed: f32) -> Self {
        Self {
            timeout_us,
            max_speed,
            last_valid_us: 0,
            last_seq: 0,
            state: FirmwareState::Idle,
            faults: Faults(0),
            missed: 0,
            setpoint: [0.0; 3],
        }
    }

    fn stopped(&self) -> bool {
        matches!(
            self.state,
            FirmwareState::Idle | FirmwareState::WatchdogStop
        )
    }

    /// Handles a received command at firmware time `now_us`.
    pub fn on_command(&mut self, now_us: u32, cmd: &WheelCommand) -> CommandOutcome {
        self.apply(now_us, cmd.seq, [cmd.left, cmd.right, 0.0])
    }

    /// Handles a received three-wheel command at firmware time `now_us`: the same rules
    /// as [`Self::on_command`], in the same sequence.
    pub fn on_command3(&mut self, now_us: u32, cmd: &WheelCommand3) -> CommandOutcome {
        self.apply(now_us, cmd.seq, cmd.wheels)
    }

    fn apply(&mut self, now_us: u32, seq: u16, wheels: [f32; 3]) -> CommandOutcome {
        self.poll_wheels(now_us);
        let ok = |x: &f32| x.is_finite() && x.abs() <= self.max_speed;
        if !wheels.iter().all(ok) {
            self.faults.0 |= Faults::BAD_COMMAND;
            return CommandOutcome::Invalid;
        }
        if self.state == FirmwareState::Fault {
            return CommandOutcome::Invalid;
        }
        let outcome = if self.stopped() {
            CommandOutcome::Resynced
        } else {
            let delta = seq.wrapping_sub(self.last_seq);
            if delta == 0 || delta >= 0x8000 {
                return CommandOutcome::Stale;
            }
            if delta == 1 {
                CommandOutcome::Applied
            } else {
                let missed = delta - 1;
                self.missed = self.missed.saturating_add(missed);
                self.faults.0 |= Faults::SEQUENCE_GAP;
                CommandOutcome::AppliedAfterGap { missed }
            }
        };
        self.last_seq = seq;
        self.last_valid_us = now_us;
        self.state = FirmwareState::Running;
        self.setpoint = wheels;
        outcome
    }

    /// Advances to `now_us` and returns the setpoint of the two wheels to track (zero
    /// unless running).
    pub fn poll(&mut self, now_us: u32) -> Setpoint {
        let [left, right, _] = self.poll_wheels(now_us);
        Setpoint { left, right }
    }

    /// Advances to `now_us` and returns the setpoints of wheels 0, 1, 2 (zero unless
    /// running; wheel 2 is zero after a two-wheel command).
    pub fn poll_wheels(&mut self, now_us: u32) -> [f32; 3] {
        if self.state == FirmwareState::Running
            && now_us.wrapping_sub(self.last_valid_us) >= self.timeout_us
        {
            self.state = FirmwareState::WatchdogStop;
            self.faults.0 |= Faults::WATCHDOG_EXPIRED;
        }
        if self.state == FirmwareState::Running {
            self.setpoint
        } else {
            [0.0; 3]
        }
    }

    /// Latches a driver fault: zero setpoint until [`Self::clear_faults`].
    pub fn fault(&mut self, bits: u16) {
        self.faults.0 |= bits | Faults::DRIVER;
        self.state = FirmwareState::Fault;
    }

    /// Clears fault bits; a latched fault returns to idle.
    pub fn clear_faults(&mut self) {
        self.faults = Faults(0);
        if self.state == FirmwareState::Fault {
            self.state = FirmwareState::Idle;
        }
    }

    /// Sets [`Faults::RX_ERRORS`] (call when the frame accumulator dropped something).
    pub fn note_rx_error(&mut self) {
        self.faults.0 |= Faults::RX_ERRORS;
    }

    /// Current state.
    pub const fn state(&self) -> FirmwareState {
        self.state
    }

    /// The status message to report.
    pub const fn status(&self) -> Status {
        Status {
            state: self.state,
            faults: self.faults,
            last_command_seq: self.last_seq,
            missed_commands: self.missed,
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn cmd(seq: u16, v: f32) -> WheelCommand {
        WheelCommand {
            seq,
            left: v,
            right: -v,
        }
    }

    #[test]
    fn stops_after_timeout_and_resumes() {
        let mut w = CommandWatchdog::new(100_000, 50.0);
        assert_eq!(w.poll(0).left, 0.0);
        assert_eq!(w.on_command(0, &cmd(5, 2.0)), CommandOutcome::Resynced);
        assert_eq!(w.poll(99_999).left, 2.0);
        assert_eq!(w.poll(100_000).left, 0.0);
        assert_eq!(w.state(), FirmwareState::WatchdogStop);
        assert!(w.status().faults.has(Faults::WATCHDOG_EXPIRED));
        // A restarted gateway with seq 0 takes over.
        assert_eq!(
            w.on_command(200_000, &cmd(0, 3.0)),
            CommandOutcome::Resynced
        );
        assert_eq!(w.poll(200_001).right, -3.0);
    }

    #[test]
    fn gaps_apply_and_count_stale_is_ignored() {
        let mut w = CommandWatchdog::new(100_000, 50.0);
        w.on_command(0, &cmd(10, 1.0));
        assert_eq!(w.on_command(10, &cmd(11, 1.0)), CommandOutcome::Applied);
        assert_eq!(
            w.on_command(20, &cmd(15, 2.0)),
            CommandOutcome::AppliedAfterGap { missed: 3 }
        );
        assert_eq!(w.status().missed_commands, 3);
        assert_eq!(w.on_command(30, &cmd(15, 9.0)), CommandOutcome::Stale);
        assert_eq!(w.on_command(40, &cmd(12, 9.0)), CommandOutcome::Stale);
        assert_eq!(w.poll(50).left, 2.0);
        // Stale frames do not feed the watchdog.
        assert_eq!(w.on_command(99_000, &cmd(15, 9.0)), CommandOutcome::Stale);
        assert_eq!(w.poll(100_020).left, 0.0);
    }

    #[test]
    fn wrapping_sequence_and_clock() {
        let mut w = CommandWatchdog::new(100_000, 50.0);
        let t0 = u32::MAX - 10;
        w.on_command(t0, &cmd(u16::MAX, 1.0));
        assert_eq!(
            w.on_command(t0.wrapping_add(20), &cmd(0, 1.5)),
            CommandOutcome::Applied
        );
        assert_eq!(w.poll(t0.wrapping_add(50_000)).left, 1.5);
        assert_eq!(w.poll(t0.wrapping_add(120_000)).left, 0.0);
        // Latched: a full clock wrap later it is still stopped.
        assert_eq!(w.poll(t0.wrapping_add(30)).left, 0.0);
    }

    #[test]
    fn three_wheel_commands_share_the_rules_and_the_sequence() {
        let mut w = CommandWatchdog::new(100_000, 50.0);
        let c3 = |seq, wheels| WheelCommand3 { seq, wheels };
        assert_eq!(
            w.on_command3(0, &c3(7, [1.0, -2.0, 3.0])),
            CommandOutcome::Resynced
        );
        assert_eq!(w.poll_wheels(10), [1.0, -2.0, 3.0]);
        assert_eq!(w.poll(10).right, -2.0);
        assert_eq!(
            w.on_command3(20, &c3(7, [9.0; 3])),
            CommandOutcome::Stale,
            "same seq"
        );
        assert_eq!(w.on_command(30, &cmd(8, 1.5)), CommandOutcome::Applied);
        assert_eq!(w.poll_wheels(40), [1.5, -1.5, 0.0]);
        assert_eq!(
            w.on_command3(50, &c3(9, [0.0, 0.0, 51.0])),
            CommandOutcome::Invalid,
            "third wheel over the limit"
        );
        assert_eq!(
            w.on_command3(60, &c3(9, [0.0, f32::NAN, 0.0])),
            CommandOutcome::Invalid
        );
        assert_eq!(w.poll_wheels(70), [1.5, -1.5, 0.0]);
        assert_eq!(
            w.poll_wheels(100_030),
            [0.0; 3],
            "the watchdog stops all three"
        );
    }

    #[test]
    fn bad_speeds_are_rejected() {
        let mut w = CommandWatchdog::new(100_000, 50.0);
        assert_eq!(w.on_command(0, &cmd(1, f32::NAN)), CommandOutcome::Invalid);
        assert_eq!(w.on_command(0, &cmd(1, 51.0)), CommandOutcome::Invalid);
        assert_eq!(w.poll(1).left, 0.0);
        assert!(w.status().faults.has(Faults::BAD_COMMAND));
    }
}
