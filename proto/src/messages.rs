//! Messages other than plans: agent → gateway (`Cmd`, `OmniCmd`), gateway → agent (`Odom`),
//! simulator → recorder (`Truth`), operator → agent (`Goal`), agent → anyone (`Status`).

use alloc::vec::Vec;
use serde::{Deserialize, Serialize};

use crate::{DecodeError, Message};

/// A planar pose [m, m, rad].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose2 {
    /// x [m].
    pub x: f64,
    /// y [m].
    pub y: f64,
    /// Heading [rad].
    pub theta: f64,
}

/// Body velocity command, agent → gateway: the unicycle view of the `cmd` payload.
///
/// Decoding a `cmd` payload that carries a lateral velocity (see [`OmniCmd`]) as `Cmd`
/// fails with [`DecodeError::TrailingBytes`], as in builds from before that field: a
/// decoder that cannot move sideways refuses the command rather than drive without its
/// lateral part.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cmd {
    /// Robot the command is for.
    pub robot: u32,
    /// Sequence number, +1 per command.
    pub seq: u32,
    /// Sender's clock, µs since the UNIX epoch.
    pub stamp_us: u64,
    /// Linear velocity [m/s]: forward, along the body x axis.
    pub v: f64,
    /// Angular velocity [rad/s].
    pub omega: f64,
}
impl Message for Cmd {
    const KIND: u8 = 1;
}

/// Body velocity command with a lateral component, agent → gateway, for robots that can
/// move sideways (three-wheel omnidirectional): the same `cmd` payload as [`Cmd`] (same
/// key, same kind byte) plus an optional trailing `vy`.
///
/// `vy` is an optional trailing field of protocol version 2, outside postcard's derive
/// (as [`Status::estop`]): when it is non-zero the body of a [`Cmd`] is followed by `vy`
/// as a little-endian `f64` (8 bytes); when it is zero (either sign) nothing follows, so a
/// command without a lateral part has exactly the bytes of the [`Cmd`] it contains, golden
/// bytes unchanged and no version bump. A tail of 8 bytes that spells zero is refused as
/// [`DecodeError::NonCanonical`] (zero is spelled by absence), a shorter one as
/// [`DecodeError::Malformed`], a longer one as [`DecodeError::TrailingBytes`]. A
/// version-1 payload has no such field (decodes with `vy = 0`, refuses a tail).
///
/// Who reads what: a build from before the field, or any decoder of [`Cmd`], refuses a
/// command with `vy ≠ 0` as trailing bytes (a differential-drive gateway stops on its
/// command timeout rather than drive a different motion); `OmniCmd` reads every `cmd`
/// payload, a unicycle command as `vy = 0`.
///
/// ```
/// use tubefleet_proto::{decode, encode, Cmd, OmniCmd};
/// let cmd = Cmd { robot: 3, seq: 7, stamp_us: 1_000, v: 0.25, omega: -0.5 };
/// let sideways = OmniCmd { cmd, vy: 0.1 };
/// let bytes = encode(&sideways);
/// assert_eq!(bytes[..bytes.len() - 8], encode(&cmd)[..]);
/// assert_eq!(decode::<OmniCmd>(&bytes)?, sideways);
/// assert!(decode::<Cmd>(&bytes).is_err());
/// assert_eq!(decode::<OmniCmd>(&encode(&cmd))?, OmniCmd::from(cmd));
/// # Ok::<(), tubefleet_proto::DecodeError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OmniCmd {
    /// Robot, sequence, stamp, forward velocity `v` (body x) and angular velocity.
    pub cmd: Cmd,
    /// Lateral velocity [m/s], along the body y axis (left of forward positive).
    #[serde(skip)]
    pub vy: f64,
}
impl From<Cmd> for OmniCmd {
    /// A unicycle command: no lateral velocity.
    fn from(cmd: Cmd) -> Self {
        Self { cmd, vy: 0.0 }
    }
}
impl Message for OmniCmd {
    const KIND: u8 = Cmd::KIND;

    fn decode_body(version: u8, body: &[u8]) -> Result<Self, DecodeError> {
        if version == 1 {
            return crate::body::<Cmd>(body).map(Self::from);
        }
        let (cmd, rest) = crate::body_prefix::<Cmd>(body)?;
        let vy = match rest {
            [] => 0.0,
            [b0, b1, b2, b3, b4, b5, b6, b7] => {
                let vy = f64::from_le_bytes([*b0, *b1, *b2, *b3, *b4, *b5, *b6, *b7]);
                // Zero is spelled by absence only: one message, one encoding.
                if vy == 0.0 {
                    return Err(DecodeError::NonCanonical);
                }
                vy
            }
            r if r.len() < 8 => return Err(DecodeError::Malformed),
            _ => return Err(DecodeError::TrailingBytes),
        };
        Ok(Self { cmd, vy })
    }

    fn encode_body(&self, out: &mut Vec<u8>) {
        crate::append_body(&self.cmd, out);
        if self.vy != 0.0 {
            out.extend_from_slice(&self.vy.to_le_bytes());
        }
    }
}

/// Odometry, gateway → agent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Odom {
    /// Robot.
    pub robot: u32,
    /// Sequence number, +1 per report.
    pub seq: u32,
    /// Gateway clock, µs since the UNIX epoch.
    pub stamp_us: u64,
    /// Integrated pose in the odometry frame (the robot's start pose at power-up).
    pub pose: Pose2,
    /// Measured linear velocity [m/s], forward (body x). A gateway of a robot that moves
    /// sideways reports its body-x velocity here; its lateral velocity is not reported
    /// (the pose carries the motion).
    pub v: f64,
    /// Measured angular velocity [rad/s].
    pub omega: f64,
}
impl Message for Odom {
    const KIND: u8 = 2;
}

/// Ground-truth pose from the loopback simulator, for evaluation only.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// Robot.
    pub robot: u32,
    /// Simulator clock, µs since the UNIX epoch.
    pub stamp_us: u64,
    /// True pose.
    pub pose: Pose2,
}
impl Message for Truth {
    const KIND: u8 = 3;
}

/// A new goal for a robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Goal {
    /// [`fleet_tag`] of the fleet this goal is meant for.
    pub fleet: u32,
    /// Robot the goal is for.
    pub robot: u32,
    /// Sequence number chosen by the sender; a goal is taken once.
    pub seq: u32,
    /// Goal pose.
    pub pose: Pose2,
}
impl Message for Goal {
    const KIND: u8 = 4;
}

/// What an agent dropped or worked around, counted since it started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Counters {
    /// Payloads on fleet keys that failed to decode (malformed, truncated, wrong kind).
    pub malformed: u32,
    /// Payloads of another protocol version.
    pub wrong_version: u32,
    /// Payloads carrying another fleet's tag.
    pub foreign_fleet: u32,
    /// Payloads claiming a robot id other than the key's.
    pub spoofed: u32,
    /// Neighbour plans that arrived too late for the tick and were extrapolated.
    pub late_plans: u32,
    /// Neighbours whose liveliness token went away (kept as obstacles).
    pub lost_neighbours: u32,
    /// Ticks that fell back to the previous plan.
    pub fallback_ticks: u32,
    /// Goals taken at run time.
    pub goals_taken: u32,
    /// Odometry reports missing at a tick (the agent predicted instead).
    pub missing_odom: u32,
}

/// An agent's status, published every tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// [`fleet_tag`] of the sender's fleet.
    pub fleet: u32,
    /// Robot.
    pub robot: u32,
    /// Tick index.
    pub k: u64,
    /// State estimate used at this tick.
    pub pose: Pose2,
    /// Distance to the goal position [m].
    pub dist_to_goal: f32,
    /// Stage-1 solve time [ms].
    pub stage1_ms: f32,
    /// Stage-2 solve time [ms].
    pub stage2_ms: f32,
    /// Neighbours coupled in this tick.
    pub neighbours: u8,
    /// Whether the robot is within goal tolerance.
    pub reached: bool,
    /// What was dropped or worked around.
    pub counters: Counters,
    /// Input sent to the gateway for [t, t + dt): linear velocity [m/s].
    pub v: f64,
    /// Input sent to the gateway for [t, t + dt): angular velocity [rad/s].
    pub omega: f64,
    /// Whether this tick fell back to the previous plan.
    pub fallback: bool,
    /// Why it fell back (0 when it did not; the agent's `FallbackReason` codes, see
    /// `tubefleet_mpc::FallbackReason::code`). Since protocol version 2; a version-1
    /// status decodes with 0, or [`Status::FALLBACK_UNREPORTED`] if it fell back.
    pub fallback_reason: u8,
    /// Latency of the neighbours' plans received by this agent, from the sender's stamp to
    /// their arrival here [µs]: median, p99 and max over the last 1000 (0 when none yet).
    /// Since protocol version 2; a version-1 status decodes with `[0; 3]`.
    pub plan_latency_us: [u32; 3],
    /// Whether the fleet e-stop holds this agent (latched as the gateways latch it, see
    /// [`crate::EstopLatch`]): it commands zero and publishes plans that stand still.
    ///
    /// An optional trailing field of protocol version 2, not in postcard's derive: the
    /// body ends with one byte `01` when it is set and has nothing more when it is not, so
    /// a status that is not e-stopped has the very bytes it had before the field existed
    /// (golden bytes unchanged, no version bump). Builds from before the field refuse an
    /// e-stopped status as trailing bytes: they cannot show the stop, and they do not show
    /// a robot that moves either. A version-1 status decodes with `false`.
    #[serde(skip)]
    pub estop: bool,
}
impl Status {
    /// `fallback_reason` of a tick that fell back for a reason the sender did not report:
    /// what a version-1 `Status` with `fallback` set decodes to (version 1 had no reason
    /// field). `tubefleet_mpc::FallbackReason::Unreported` has the same code.
    pub const FALLBACK_UNREPORTED: u8 = 255;
}
impl Message for Status {
    const KIND: u8 = 5;

    fn decode_body(version: u8, body: &[u8]) -> Result<Self, DecodeError> {
        if version == 1 {
            return crate::body::<crate::v1::StatusV1>(body).map(Self::from);
        }
        let (msg, rest) = crate::body_prefix::<Self>(body)?;
        let estop = match rest {
            [] => false,
            [1] => true,
            // `false` is spelled by absence only: one message, one encoding.
            [0] => return Err(DecodeError::NonCanonical),
            [_] => return Err(DecodeError::Malformed),
            _ => return Err(DecodeError::TrailingBytes),
        };
        Ok(Self { estop, ..msg })
    }

    fn encode_body(&self, out: &mut Vec<u8>) {
        crate::append_body(self, out);
        if self.estop {
            out.push(1);
        }
    }
}

/// A compact tag of a fleet name (32-bit FNV-1a), carried in plans, goals and status so
/// that another fleet's payloads are recognised even on a misconfigured key.
pub fn fleet_tag(name: &str) -> u32 {
    let mut h: u32 = 0x811c_9dc5;
    for b in name.bytes() {
        h ^= u32::from(b);
        h = h.wrapping_mul(0x0100_0193);
    }
    h
}
