//! Messages the motor-controller firmware sends to the gateway.
//!
//! Wire order is the protocol: append fields and variants only.

use serde::{Deserialize, Serialize};

pub use crate::gateway_to_firmware::Heartbeat;

/// Everything the firmware can send.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FirmwareToGateway {
    /// Encoder counts, sent every firmware control period.
    Encoders(EncoderReport),
    /// State and faults, sent on change and periodically.
    Status(Status),
    /// Liveness.
    Heartbeat(Heartbeat),
    /// Encoder counts of a three-wheel robot, sent instead of [`FirmwareToGateway::Encoders`]
    /// every firmware control period. Appended after the two-wheel messages.
    Encoders3(EncoderReport3),
}

/// Accumulated encoder counts of both wheels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct EncoderReport {
    /// Sequence number, +1 per report, wrapping.
    pub seq: u16,
    /// Firmware time of the sample [µs], wrapping (every ~71.6 min).
    pub time_us: u32,
    /// Left wheel count, wrapping; forward is positive.
    pub left: i32,
    /// Right wheel count, wrapping; forward is positive.
    pub right: i32,
}

/// Accumulated encoder counts of three wheels (wheel 0, 1, 2 in the gateway's order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct EncoderReport3 {
    /// Sequence number, +1 per report, wrapping.
    pub seq: u16,
    /// Firmware time of the sample [µs], wrapping (every ~71.6 min).
    pub time_us: u32,
    /// Counts of wheels 0, 1 and 2, wrapping, in the direction each motor turns.
    pub counts: [i32; 3],
}

/// What the firmware is doing.
#[non_exhaustive]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FirmwareState {
    /// No command received since start: wheels held at zero.
    Idle,
    /// Following commands.
    Running,
    /// The command watchdog expired: wheels held at zero until a fresh command arrives.
    WatchdogStop,
    /// A latched fault holds the wheels at zero until `ClearFaults`.
    Fault,
}

impl FirmwareState {
    /// Wire code (also used in the CAN mapping).
    pub const fn code(self) -> u8 {
        match self {
            Self::Idle => 0,
            Self::Running => 1,
            Self::WatchdogStop => 2,
            Self::Fault => 3,
        }
    }

    /// From a wire code.
    pub const fn from_code(c: u8) -> Option<Self> {
        match c {
            0 => Some(Self::Idle),
            1 => Some(Self::Running),
            2 => Some(Self::WatchdogStop),
            3 => Some(Self::Fault),
            _ => None,
        }
    }
}

/// Fault bits (a bit set, so several can be reported at once).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Faults(pub u16);

impl Faults {
    /// The command watchdog has expired at least once since the last `ClearFaults`.
    pub const WATCHDOG_EXPIRED: u16 = 1 << 0;
    /// Frames were dropped (bad CRC, framing, version) since the last `ClearFaults`.
    pub const RX_ERRORS: u16 = 1 << 1;
    /// A command with a non-finite or out-of-range speed was rejected.
    pub const BAD_COMMAND: u16 = 1 << 2;
    /// A sequence gap (lost commands) was seen.
    pub const SEQUENCE_GAP: u16 = 1 << 3;
    /// Motor driver fault (over-current, over-temperature, ...); latches `Fault`.
    pub const DRIVER: u16 = 1 << 4;

    /// Whether `bit` is set.
    pub const fn has(self, bit: u16) -> bool {
        self.0 & bit != 0
    }
}

/// State, faults and command bookkeeping.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Status {
    /// Current state.
    pub state: FirmwareState,
    /// Fault bits, see [`Faults`].
    pub faults: Faults,
    /// Sequence number of the last accepted command.
    pub last_command_seq: u16,
    /// Commands lost in sequence gaps since start (saturating).
    pub missed_commands: u16,
}
