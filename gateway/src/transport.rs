//! Transports behind one trait: serial ([`crate::serial`]) and CAN ([`crate::can`]), with
//! our protocol or ODrive CANSimple. A transport speaks wheel speeds out and wheel angles in;
//! everything protocol-specific stays inside it.

use std::future::Future;

use firmware_bridge::{FirmwareToGateway, Status};

use crate::kinematics::WheelVec;

/// What comes back from the motor controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Feedback {
    /// Absolute wheel angles [rad] (unwrapped; a differential drive's left and right,
    /// forward positive; an omni robot's wheels 0, 1, 2 as the motors turn) at `time` [s]
    /// — the firmware's clock when it reports one, else the host's.
    Wheels {
        /// Wheel angles, in wheel order.
        angles: WheelVec,
        /// Sample time.
        time: f64,
    },
    /// Our firmware's status.
    Status(Status),
    /// An ODrive axis heartbeat.
    Odrive {
        /// Node id.
        node: u8,
        /// Heartbeat contents.
        heartbeat: firmware_bridge::odrive::Heartbeat,
    },
    /// A motor axis fault appeared, changed or went away (ODrive, from its heartbeats).
    MotorFault(crate::motor_faults::AxisFault),
    /// A liveness message with nothing else in it.
    Heartbeat,
}

/// A link to the motor controller.
///
/// `recv` must be cancel-safe (the gateway loop races it against its control timer), and
/// neither method may fail on a single bad frame: those are dropped and counted inside.
pub trait Transport: Send {
    /// Transport errors (I/O, a link that is down).
    type Error: std::error::Error + Send + Sync + 'static;

    /// Sends wheel speed setpoints [rad/s], one per wheel (two or three).
    fn send(&mut self, wheels: WheelVec) -> impl Future<Output = Result<(), Self::Error>> + Send;

    /// Waits for the next feedback.
    fn recv(&mut self) -> impl Future<Output = Result<Feedback, Self::Error>> + Send;

    /// Frames dropped so far (bad CRC, framing, orphaned, ...).
    fn dropped(&self) -> u64;
}

/// Turns our firmware's messages into [`Feedback`]: unwraps the wrapping encoder counts
/// (two wheels or three) and firmware clock, and converts counts to radians.
#[derive(Debug, Clone)]
pub struct FeedbackDecoder {
    rad_per_count: f64,
    /// Counts (wheel count, counts), firmware time of the last report.
    last: Option<(usize, [i32; 3], u32)>,
    acc: ([i64; 3], u64),
}

impl FeedbackDecoder {
    /// A decoder for `counts_per_rev` encoder counts per wheel revolution.
    pub fn new(counts_per_rev: u32) -> Self {
        Self {
            rad_per_count: std::f64::consts::TAU / f64::from(counts_per_rev.max(1)),
            last: None,
            acc: ([0; 3], 0),
        }
    }

    /// Forgets the reference (after a reconnect the firmware may have restarted): the next
    /// report continues from the accumulated angle instead of jumping.
    pub fn rebase(&mut self) {
        self.last = None;
    }

    /// Converts one message.
    pub fn feed(&mut self, msg: FirmwareToGateway) -> Feedback {
        match msg {
            FirmwareToGateway::Encoders(e) => self.encoders(2, [e.left, e.right, 0], e.time_us),
            FirmwareToGateway::Encoders3(e) => self.encoders(3, e.counts, e.time_us),
            FirmwareToGateway::Status(s) => Feedback::Status(s),
            FirmwareToGateway::Heartbeat(_) => Feedback::Heartbeat,
        }
    }

    fn encoders(&mut self, n: usize, counts: [i32; 3], time_us: u32) -> Feedback {
        // A report with another number of wheels than the last one (firmware swapped)
        // starts over from the accumulated angles, as after a reconnect.
        if let Some((_, c0, t0)) = self.last.filter(|l| l.0 == n) {
            for (a, (c, c0)) in self.acc.0.iter_mut().zip(counts.iter().zip(c0)) {
                *a += i64::from(c.wrapping_sub(c0));
            }
            self.acc.1 += u64::from(time_us.wrapping_sub(t0));
        }
        self.last = Some((n, counts, time_us));
        let angles = self.acc.0.map(|a| a as f64 * self.rad_per_count);
        Feedback::Wheels {
            angles: WheelVec::from_slice(&angles[..n]).unwrap_or(WheelVec::zeros(n)),
            time: self.acc.1 as f64 * 1e-6,
        }
    }
}
