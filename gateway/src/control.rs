//! The gateway's pure core: (v, ω) commands (and v_y for an omni robot) in, limited wheel
//! speeds out each control period, the gateway-side command timeout, and odometry from
//! wheel feedback. Time is passed in (seconds on any monotonic clock), so tests drive it
//! with a fake clock.
//!
//! Lateral velocity: a differential drive ignores a command with `vy ≠ 0` (it cannot
//! follow it, and driving only its forward part would be a different motion); an omni
//! robot limits `v`, `vy` and `ω` each by its limiter, then scales the three together to
//! the per-wheel speed limit (see [`crate::config`]).
//!
//! Command timeout: no fresh `cmd` for `timing.command_timeout` → the target is zero and the
//! wheels are commanded to zero *immediately*, bypassing the acceleration and jerk limits
//! (a stop, as the firmware watchdog does; `diff_drive_controller` ramps down instead, which
//! can take arbitrarily long under tight limits). Normal commands, including an explicit
//! (0, 0), go through the limiters. A `cmd` older than the newest one seen (by `seq`, per
//! robot) is ignored.
//!
//! Holds: an engaged fleet e-stop ([`crate::estop`]) or an active motor fault
//! ([`crate::motor_faults`]) commands zero the same way, immediately and whatever the
//! commands say, for as long as it holds; the limiters then start again from zero.

use tubefleet_proto as proto;

use crate::config::Config;
use crate::estop::{EstopInput, EstopLatch, EstopOutcome};
use crate::kinematics::{Kinematics, SpeedLimiter, WheelVec};
use crate::odometry::{OdomState, Odometry};

/// What a control tick decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tick {
    /// Wheel speeds to send.
    pub wheels: WheelVec,
    /// Limited body twist (v, ω) behind them.
    pub twist: (f64, f64),
    /// Limited lateral velocity behind them (0 for a differential drive).
    pub vy: f64,
    /// Whether this tick entered or left the command timeout, or found the agent still
    /// unheard since start.
    pub event: Option<TimeoutEvent>,
    /// Whether an e-stop or a motor fault holds the wheels at zero.
    pub held: bool,
}

/// Changes of the command-timeout state, and an agent never heard (for the log).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TimeoutEvent {
    /// No fresh command for `after` seconds: commanding zero.
    Stopped {
        /// Seconds since the last command (or since start).
        after: f64,
    },
    /// Commands are fresh again.
    Resumed,
    /// No command at all in `after` seconds since start: the agent has not been heard
    /// (not running, or not in this fleet's Zenoh mesh). First after
    /// [`FIRST_CMD_WARNING`], then each time that wait has doubled.
    NeverCommanded {
        /// Seconds since start.
        after: f64,
    },
}

/// Seconds without any command since start before [`TimeoutEvent::NeverCommanded`].
pub const FIRST_CMD_WARNING: f64 = 5.0;

/// Gateway core.
#[derive(Debug, Clone)]
pub struct GatewayCore {
    robot: u32,
    kin: Kinematics,
    linear: SpeedLimiter,
    lateral: SpeedLimiter,
    angular: SpeedLimiter,
    timeout: f64,
    period: f64,
    /// (v, v_y, ω).
    target: (f64, f64, f64),
    last_cmd_time: Option<f64>,
    last_seq: Option<u32>,
    prev: [(f64, f64, f64); 2],
    last_tick: Option<f64>,
    timed_out: bool,
    start: f64,
    /// Since-start time of the next [`TimeoutEvent::NeverCommanded`].
    never_warn_at: f64,
    odom: Odometry,
    odom_seq: u32,
    estop: EstopLatch,
    /// Bit i: wheel axis i has an active motor fault.
    faulted: u8,
}

impl GatewayCore {
    /// A core for a validated configuration, starting at time `now`, timed out until the
    /// first command.
    pub fn new(cfg: &Config, now: f64) -> Self {
        let kin = Kinematics::new(&cfg.wheels);
        let mut odom = Odometry::new(kin);
        if let Some([x, y, th]) = cfg.initial_pose {
            odom.reset(x, y, th);
        }
        Self {
            robot: cfg.robot,
            kin,
            linear: SpeedLimiter::new(cfg.linear),
            lateral: SpeedLimiter::new(cfg.lateral),
            angular: SpeedLimiter::new(cfg.angular),
            timeout: cfg.timing.command_timeout,
            period: cfg.timing.control_period,
            target: (0.0, 0.0, 0.0),
            last_cmd_time: None,
            last_seq: None,
            prev: [(0.0, 0.0, 0.0); 2],
            last_tick: None,
            timed_out: true,
            start: now,
            never_warn_at: FIRST_CMD_WARNING,
            odom,
            odom_seq: 0,
            estop: EstopLatch::new(proto::fleet_tag(&cfg.fleet)),
            faulted: 0,
        }
    }

    /// Takes an input on the e-stop key (see [`crate::estop`]); the next [`Self::tick`]
    /// and every one after it command zero while it holds.
    pub fn on_estop(&mut self, input: &EstopInput) -> EstopOutcome {
        self.estop.on_input(input)
    }

    /// Whether the fleet e-stop holds.
    pub fn estopped(&self) -> bool {
        self.estop.engaged()
    }

    /// Marks wheel axis `axis` (0 left, 1 right; omni3: wheel 0, 1, 2) faulted or not.
    pub fn on_motor_fault(&mut self, axis: u8, active: bool) {
        let bit = 1u8.checked_shl(u32::from(axis)).unwrap_or(0);
        if active {
            self.faulted |= bit;
        } else {
            self.faulted &= !bit;
        }
    }

    /// Whether an e-stop or a motor fault holds the wheels at zero.
    pub fn held(&self) -> bool {
        self.estop.engaged() || self.faulted != 0
    }

    /// Kinematics in use.
    pub fn kinematics(&self) -> Kinematics {
        self.kin
    }

    /// Accepts a unicycle command received at `now` ([`Self::on_omni_cmd`] with `vy = 0`).
    pub fn on_cmd(&mut self, now: f64, cmd: &proto::Cmd) -> bool {
        self.on_omni_cmd(now, &proto::OmniCmd::from(*cmd))
    }

    /// Accepts a command received at `now`; returns false if it was ignored (other robot,
    /// non-finite, older than the newest, or a lateral velocity for a robot that cannot
    /// move sideways). After a command timeout any sequence number starts a new sequence:
    /// a restarted agent counts from scratch, and its commands must not be dropped as old
    /// until they catch up with its predecessor's.
    pub fn on_omni_cmd(&mut self, now: f64, omni: &proto::OmniCmd) -> bool {
        let cmd = &omni.cmd;
        if cmd.robot != self.robot
            || !cmd.v.is_finite()
            || !cmd.omega.is_finite()
            || !omni.vy.is_finite()
            || (omni.vy != 0.0 && !self.kin.holonomic())
        {
            return false;
        }
        let timed_out = self.last_cmd_time.is_none_or(|t| now - t >= self.timeout);
        if let (Some(last), false) = (self.last_seq, timed_out) {
            let d = cmd.seq.wrapping_sub(last);
            if d == 0 || d >= 0x8000_0000 {
                return false;
            }
        }
        self.last_seq = Some(cmd.seq);
        self.last_cmd_time = Some(now);
        self.target = (cmd.v, omni.vy, cmd.omega);
        true
    }

    /// One control period at `now`.
    pub fn tick(&mut self, now: f64) -> Tick {
        // The first tick has no measured period: use the nominal one, so limits hold from the start.
        let dt = self.last_tick.map_or(self.period, |t| (now - t).max(0.0));
        self.last_tick = Some(now);
        let since = now - self.last_cmd_time.unwrap_or(self.start);
        let fresh = self.last_cmd_time.is_some() && since < self.timeout;
        let mut event = None;
        if self.last_cmd_time.is_none() && since >= self.never_warn_at {
            event = Some(TimeoutEvent::NeverCommanded { after: since });
            self.never_warn_at *= 2.0;
        }
        let twist = if fresh {
            if self.timed_out {
                self.timed_out = false;
                event = Some(TimeoutEvent::Resumed);
            }
            let (v, vy, w) = self.target;
            let [p0, p1] = self.prev;
            let v = self.linear.limit(v, p0.0, p1.0, dt);
            let vy = self.lateral.limit(vy, p0.1, p1.1, dt);
            let w = self.angular.limit(w, p0.2, p1.2, dt);
            (v, vy, w)
        } else {
            if !self.timed_out {
                self.timed_out = true;
                event = Some(TimeoutEvent::Stopped { after: since });
            }
            (0.0, 0.0, 0.0)
        };
        let held = self.held();
        let twist = if held { (0.0, 0.0, 0.0) } else { twist };
        let (twist, wheels) = match self.kin {
            Kinematics::Diff(k) => (twist, k.wheel_speeds(twist.0, twist.2).into()),
            Kinematics::Omni3(k) => {
                // A differential drive never gets here with vy ≠ 0 (refused in on_omni_cmd).
                let (t, w) = k.scale_to_wheel_limit(twist);
                (t, WheelVec::three(w))
            }
        };
        self.prev = [twist, self.prev[0]];
        Tick {
            wheels,
            twist: (twist.0, twist.2),
            vy: twist.1,
            event,
            held,
        }
    }

    /// Whether the command timeout holds the wheels at zero.
    pub fn timed_out(&self) -> bool {
        self.timed_out
    }

    /// Feeds absolute wheel angles [rad] (one per wheel, as the transport reports them)
    /// sampled at `time` [s]; returns the odometry message stamped `stamp_us`.
    pub fn on_wheels(&mut self, angles: &[f64], time: f64, stamp_us: u64) -> proto::Odom {
        let s = self.odom.update_wheels(angles, time);
        self.odom_seq = self.odom_seq.wrapping_add(1);
        to_odom(self.robot, self.odom_seq, stamp_us, s)
    }

    /// Current odometry.
    pub fn odometry(&self) -> OdomState {
        self.odom.state()
    }

    /// Restarts odometry at a pose.
    pub fn reset_odometry(&mut self, x: f64, y: f64, theta: f64) {
        self.odom.reset(x, y, theta);
    }
}

fn to_odom(robot: u32, seq: u32, stamp_us: u64, s: OdomState) -> proto::Odom {
    proto::Odom {
        robot,
        seq,
        stamp_us,
        pose: proto::Pose2 {
            x: s.x,
            y: s.y,
            theta: s.theta,
        },
        v: s.v,
        omega: s.omega,
    }
}
