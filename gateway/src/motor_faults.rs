//! ODrive axis supervision: when to arm, when to clear, and when the wheels must be held
//! at zero. Pure: heartbeats and time (seconds on any monotonic clock) are passed in;
//! [`crate::can::CanTransport`] turns its decisions into frames.
//!
//! What is guaranteed:
//! - **Zero unless every axis is known good.** The commanded wheel speeds go out only
//!   while the latest heartbeat of *every* axis (two for a differential drive, three for an
//!   omni robot) shows `CLOSED_LOOP_CONTROL` with no error and no axis has latched;
//!   otherwise every axis gets Set_Input_Vel 0 every period. A robot with one wheel down
//!   therefore stops instead of spinning on the others, and an axis coming back starts
//!   from a zero setpoint.
//! - **Never clear a latched error.** Clear_Errors is sent only for an `Axis_Error` that
//!   [`odrive::classify`] calls [`ErrorClass::Clearable`] (an expired watchdog, a missing
//!   input: the command stream lapsed, the drive is fine), at most once per
//!   [`REARM_HOLDOFF`]. Any other bit latches the axis in this supervisor for the rest of
//!   the gateway's run: no Clear_Errors, no Set_Axis_State, zero setpoints on all axes,
//!   even if the error later disappears from the heartbeat (someone cleared it with
//!   odrivetool, or the ODrive was power-cycled). To drive again an operator fixes the
//!   cause, clears the error on the ODrive itself, and restarts the gateway; a gateway that
//!   starts on an axis already reporting a latched error latches it too.
//! - **Nothing is armed blind.** An axis is armed (Set_Axis_State CLOSED_LOOP_CONTROL) only
//!   after its first heartbeat shows what state and error it is in.
//! - **Every change is reported** ([`AxisFault`]): when a fault appears, when its bits
//!   change, and when a clearable one is gone (the axis is back in closed loop).
//!
//! Assumptions: the ODrive sends heartbeats (CANSimple default every 100 ms); a fault is
//! seen at the next heartbeat, so for up to one heartbeat period the other wheel may still
//! follow its setpoint. With heartbeats disabled the gateway never arms and says so.

use firmware_bridge::odrive::{self, ErrorClass, Heartbeat};
use tubefleet_proto::FaultClass;

/// Least time between two arming attempts of one axis [s] (heartbeats lag the state
/// change, so an attempt is judged only after a few of them).
pub const REARM_HOLDOFF: f64 = 0.5;

/// A fault of one wheel axis appeared, changed or went away.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AxisFault {
    /// Wheel: 0 left, 1 right (omni3: wheel 0, 1, 2).
    pub axis: u8,
    /// ODrive node id of the axis.
    pub node: u8,
    /// `Axis_Error` bits (for a fault that went away: the bits it had).
    pub code: u32,
    /// Clearable or latched.
    pub class: FaultClass,
    /// Whether it holds the wheels at zero now.
    pub active: bool,
}

/// Something to send to an axis before this period's setpoints.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AxisAction {
    /// Clear_Errors to this node.
    ClearErrors(u8),
    /// Set_Axis_State CLOSED_LOOP_CONTROL to this node.
    Arm(u8),
}

#[derive(Debug, Clone)]
struct Axis {
    node: u8,
    heartbeat: Option<Heartbeat>,
    /// Bits that latched the axis (sticky).
    latched: Option<u32>,
    /// The clearable fault last reported as active.
    clearable: Option<u32>,
    arm_at: Option<f64>,
}

impl Axis {
    fn good(&self) -> bool {
        self.latched.is_none()
            && self.heartbeat.is_some_and(|h| {
                h.axis_error == 0 && h.axis_state == odrive::axis_state::CLOSED_LOOP_CONTROL
            })
    }
}

/// Supervision of the wheel axes (left, right; or an omni robot's wheels 0, 1, 2).
#[derive(Debug, Clone)]
pub struct OdriveAxes {
    axes: Vec<Axis>,
}

impl OdriveAxes {
    /// Axes `left` and `right` (node ids), nothing heard from them yet.
    pub fn new(left: u8, right: u8) -> Self {
        Self::with_nodes(&[left, right])
    }

    /// One axis per wheel, node ids in wheel order, nothing heard from them yet.
    pub fn with_nodes(nodes: &[u8]) -> Self {
        let axis = |&node| Axis {
            node,
            heartbeat: None,
            latched: None,
            clearable: None,
            arm_at: None,
        };
        Self {
            axes: nodes.iter().map(axis).collect(),
        }
    }

    /// Node ids, in wheel order.
    pub fn nodes(&self) -> impl Iterator<Item = u8> + '_ {
        self.axes.iter().map(|a| a.node)
    }

    /// Takes a heartbeat of wheel `axis` (0 left, 1 right, or omni wheel 0–2; others
    /// ignored); returns the fault change it shows, if any.
    pub fn on_heartbeat(&mut self, axis: usize, h: Heartbeat) -> Option<AxisFault> {
        let a = self.axes.get_mut(axis)?;
        a.heartbeat = Some(h);
        let event = |code, class, active| AxisFault {
            axis: axis as u8,
            node: a.node,
            code,
            class,
            active,
        };
        if let Some(bits) = a.latched {
            // Latched for good; report only bits that add to it.
            let more = h.axis_error & !bits;
            if more == 0 {
                return None;
            }
            a.latched = Some(bits | more);
            return Some(event(bits | more, FaultClass::Latched, true));
        }
        match odrive::classify(h.axis_error) {
            ErrorClass::Latched => {
                a.latched = Some(h.axis_error);
                a.clearable = None;
                Some(event(h.axis_error, FaultClass::Latched, true))
            }
            ErrorClass::Clearable => {
                if a.clearable == Some(h.axis_error) {
                    return None;
                }
                a.clearable = Some(h.axis_error);
                Some(event(h.axis_error, FaultClass::Clearable, true))
            }
            // `ErrorClass` is non-exhaustive: anything else is no error.
            _ => {
                let code = a.clearable?;
                if h.axis_state != odrive::axis_state::CLOSED_LOOP_CONTROL {
                    return None; // cleared, not back yet: still held
                }
                a.clearable = None;
                Some(event(code, FaultClass::Clearable, false))
            }
        }
    }

    /// What to send to the axes at `now` before the setpoints: Clear_Errors only for a
    /// clearable error, arming only for an axis whose heartbeat shows it out of closed loop,
    /// each axis at most once per [`REARM_HOLDOFF`].
    pub fn actions(&mut self, now: f64) -> impl Iterator<Item = AxisAction> {
        let mut out = vec![None; 2 * self.axes.len()];
        for (i, a) in self.axes.iter_mut().enumerate() {
            let Some(h) = a.heartbeat else { continue };
            if a.latched.is_some() || a.good() {
                continue;
            }
            if a.arm_at.is_some_and(|t| now - t < REARM_HOLDOFF) {
                continue;
            }
            if h.axis_error != 0 {
                out[2 * i] = Some(AxisAction::ClearErrors(a.node));
            }
            out[2 * i + 1] = Some(AxisAction::Arm(a.node));
            a.arm_at = Some(now);
        }
        out.into_iter().flatten()
    }

    /// Whether the commanded speeds may go out: every axis in closed loop, no error, not
    /// latched. Otherwise every setpoint must be zero.
    pub fn drive_ok(&self) -> bool {
        self.axes.iter().all(Axis::good)
    }

    /// Whether an axis has latched (the robot stays stopped until the gateway restarts).
    pub fn latched(&self) -> bool {
        self.axes.iter().any(|a| a.latched.is_some())
    }

    /// Node ids of axes not heard from yet.
    pub fn silent(&self) -> impl Iterator<Item = u8> + '_ {
        self.axes
            .iter()
            .filter(|a| a.heartbeat.is_none())
            .map(|a| a.node)
    }
}

#[cfg(test)]
#[allow(clippy::expect_used)] // tests may panic on their own data
mod tests {
    use super::*;
    use firmware_bridge::odrive::{axis_state, error};

    fn hb(err: u32, state: u8) -> Heartbeat {
        Heartbeat {
            axis_error: err,
            axis_state: state,
            procedure_result: 0,
            trajectory_done: false,
        }
    }

    const IDLE: u8 = axis_state::IDLE;
    const RUN: u8 = axis_state::CLOSED_LOOP_CONTROL;

    fn acts(s: &mut OdriveAxes, now: f64) -> Vec<AxisAction> {
        s.actions(now).collect()
    }

    #[test]
    fn arms_only_after_a_heartbeat_and_drives_only_when_both_run() {
        let mut s = OdriveAxes::new(3, 4);
        assert!(acts(&mut s, 0.0).is_empty(), "nothing armed blind");
        assert!(!s.drive_ok());
        assert_eq!(s.on_heartbeat(0, hb(0, IDLE)), None);
        assert_eq!(acts(&mut s, 0.1), [AxisAction::Arm(3)]);
        assert_eq!(s.on_heartbeat(1, hb(0, IDLE)), None);
        assert_eq!(acts(&mut s, 0.15), [AxisAction::Arm(4)]);
        s.on_heartbeat(0, hb(0, RUN));
        assert!(!s.drive_ok(), "one axis up is not enough");
        s.on_heartbeat(1, hb(0, RUN));
        assert!(s.drive_ok());
        assert!(acts(&mut s, 2.0).is_empty());
    }

    #[test]
    fn a_clearable_error_is_cleared_at_most_once_per_holdoff_and_reported_twice() {
        let mut s = OdriveAxes::new(0, 1);
        s.on_heartbeat(0, hb(0, RUN));
        s.on_heartbeat(1, hb(0, RUN));
        let wd = error::WATCHDOG_TIMER_EXPIRED;
        let ev = s.on_heartbeat(1, hb(wd, IDLE)).expect("reported");
        assert_eq!(
            (ev.axis, ev.node, ev.code, ev.class, ev.active),
            (1, 1, wd, FaultClass::Clearable, true)
        );
        assert!(!s.drive_ok());
        assert_eq!(
            acts(&mut s, 1.0),
            [AxisAction::ClearErrors(1), AxisAction::Arm(1)]
        );
        assert_eq!(s.on_heartbeat(1, hb(wd, IDLE)), None, "reported once");
        assert!(acts(&mut s, 1.0 + REARM_HOLDOFF / 2.0).is_empty());
        assert_eq!(
            acts(&mut s, 1.0 + REARM_HOLDOFF),
            [AxisAction::ClearErrors(1), AxisAction::Arm(1)]
        );
        // Cleared but still idle: held, nothing reported yet.
        assert_eq!(s.on_heartbeat(1, hb(0, IDLE)), None);
        assert!(!s.drive_ok());
        let ev = s.on_heartbeat(1, hb(0, RUN)).expect("reported gone");
        assert_eq!((ev.code, ev.active), (wd, false));
        assert!(s.drive_ok());
    }

    #[test]
    fn a_latched_error_is_never_cleared_nor_armed_even_after_it_disappears() {
        for bits in [
            error::DRV_FAULT,
            error::MOTOR_OVER_TEMP,
            error::DC_BUS_UNDER_VOLTAGE,
            error::ESTOP_REQUESTED,
            error::WATCHDOG_TIMER_EXPIRED | error::SPINOUT_DETECTED,
            0x0080_0000, // unknown
        ] {
            let mut s = OdriveAxes::new(0, 1);
            s.on_heartbeat(0, hb(0, RUN));
            s.on_heartbeat(1, hb(0, RUN));
            let ev = s.on_heartbeat(0, hb(bits, IDLE)).expect("reported");
            assert_eq!(
                (ev.code, ev.class, ev.active),
                (bits, FaultClass::Latched, true)
            );
            for k in 0..20 {
                let now = 1.0 + f64::from(k) * REARM_HOLDOFF;
                assert!(acts(&mut s, now).is_empty(), "{bits:#x} at {now}");
                assert!(!s.drive_ok());
            }
            // Someone cleared it on the ODrive: still latched here, nothing new reported.
            assert_eq!(s.on_heartbeat(0, hb(0, IDLE)), None);
            assert_eq!(s.on_heartbeat(0, hb(0, RUN)), None);
            assert!(!s.drive_ok() && s.latched());
            assert!(acts(&mut s, 100.0).is_empty());
        }
    }

    #[test]
    fn three_axes_drive_only_when_all_three_run() {
        let mut s = OdriveAxes::with_nodes(&[4, 5, 6]);
        assert_eq!(s.nodes().collect::<Vec<_>>(), [4, 5, 6]);
        for i in 0..3 {
            s.on_heartbeat(i, hb(0, IDLE));
        }
        assert_eq!(
            acts(&mut s, 0.0),
            [AxisAction::Arm(4), AxisAction::Arm(5), AxisAction::Arm(6)]
        );
        s.on_heartbeat(0, hb(0, RUN));
        s.on_heartbeat(1, hb(0, RUN));
        assert!(!s.drive_ok(), "wheel 2 not up yet");
        s.on_heartbeat(2, hb(0, RUN));
        assert!(s.drive_ok());
        let ev = s
            .on_heartbeat(2, hb(error::DRV_FAULT, IDLE))
            .expect("reported");
        assert_eq!((ev.axis, ev.node, ev.class), (2, 6, FaultClass::Latched));
        assert!(!s.drive_ok() && s.latched());
        assert_eq!(s.on_heartbeat(3, hb(0, RUN)), None, "no such axis");
    }

    #[test]
    fn a_clearable_error_that_turns_latched_latches() {
        let mut s = OdriveAxes::new(0, 1);
        let wd = error::WATCHDOG_TIMER_EXPIRED;
        s.on_heartbeat(0, hb(wd, IDLE));
        let ev = s
            .on_heartbeat(0, hb(wd | error::INVERTER_OVER_TEMP, IDLE))
            .expect("reported");
        assert_eq!(ev.class, FaultClass::Latched);
        assert!(acts(&mut s, 5.0).is_empty());
        assert_eq!(s.on_heartbeat(7, hb(0, RUN)), None, "no such axis");
    }
}
