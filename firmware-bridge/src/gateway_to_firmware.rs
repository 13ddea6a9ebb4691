//! Messages the gateway sends to the motor-controller firmware.
//!
//! Wire order is the protocol: append fields and variants only, and bump
//! [`crate::PROTOCOL_VERSION`] when an existing encoding changes.

use serde::{Deserialize, Serialize};

/// Everything the gateway can send.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum GatewayToFirmware {
    /// Wheel velocity setpoints; the only message that feeds the firmware watchdog.
    Command(WheelCommand),
    /// Liveness of the gateway (does not feed the watchdog).
    Heartbeat(Heartbeat),
    /// Clear latched faults (the watchdog stop clears itself when commands resume).
    ClearFaults,
    /// Wheel velocity setpoints of a three-wheel robot (omnidirectional); feeds the
    /// firmware watchdog like [`GatewayToFirmware::Command`], and shares its sequence.
    /// Appended after the two-wheel messages: firmware built before it drops the frame as
    /// an unknown payload (counted), so its watchdog stops the wheels.
    Command3(WheelCommand3),
}

/// Wheel angular velocity setpoints.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WheelCommand {
    /// Sequence number, +1 per command, wrapping.
    pub seq: u16,
    /// Left wheel angular velocity [rad/s], positive drives the robot forward.
    pub left: f32,
    /// Right wheel angular velocity [rad/s], positive drives the robot forward.
    pub right: f32,
}

/// Wheel angular velocity setpoints of a three-wheel robot, wheels in the gateway's order
/// (wheel 0, 1, 2 as configured). Which turn is positive is the gateway's per-wheel
/// direction setting; the firmware drives each motor as told.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WheelCommand3 {
    /// Sequence number, +1 per command, wrapping (one sequence with [`WheelCommand`]).
    pub seq: u16,
    /// Angular velocity of wheels 0, 1 and 2 [rad/s].
    pub wheels: [f32; 3],
}

/// Liveness message, sent by either side.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Heartbeat {
    /// Milliseconds since the sender started, wrapping.
    pub uptime_ms: u32,
}
