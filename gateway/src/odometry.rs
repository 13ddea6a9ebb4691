//! Odometry from wheel encoders.
//!
//! - Differential drive: exact arc integration of wheel rotation (as
//!   `diff_drive_controller`'s `integrateExact`): over each encoder interval the robot moves
//!   on a circular arc of the measured length and turn; a straight segment (|Δθ| < 1e-9)
//!   uses the midpoint heading.
//! - Three-wheel omni: the wheel angle increments give the body displacement
//!   `(Δx_b, Δy_b, Δθ)` through the inverse kinematics ([`crate::kinematics::Omni3Drive`]),
//!   integrated in the odometry frame as a constant body twist over the interval (the
//!   same exact integration, which for `Δy_b = 0` is the arc above):
//!   `Δp = R(θ)·[sin Δθ, cos Δθ − 1; 1 − cos Δθ, sin Δθ]·(Δx_b, Δy_b)/Δθ`, the midpoint
//!   heading when |Δθ| < 1e-9.

use crate::kinematics::Kinematics;

/// Pose [m, m, rad] (heading wrapped to (−π, π]) and body twist.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OdomState {
    /// x [m].
    pub x: f64,
    /// y [m].
    pub y: f64,
    /// Heading [rad], (−π, π].
    pub theta: f64,
    /// Linear (forward, body x) velocity over the last interval [m/s].
    pub v: f64,
    /// Lateral (body y) velocity over the last interval [m/s]; 0 for a differential drive.
    pub vy: f64,
    /// Angular velocity over the last interval [rad/s].
    pub omega: f64,
}

/// Wraps an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let mut r = a % TAU;
    if r <= -PI {
        r += TAU;
    } else if r > PI {
        r -= TAU;
    }
    r
}

/// Moves `pose` [x, y, θ] by the body displacement (`dx`, `dy`) [m] in the body frame
/// with heading change `dth` [rad], as a constant body twist over the step (see the
/// module docs). Heading wrapped to (−π, π].
pub fn integrate_body(pose: [f64; 3], dx: f64, dy: f64, dth: f64) -> [f64; 3] {
    let th = pose[2];
    let (bx, by) = if dth.abs() < 1e-9 {
        let (s, c) = (dth / 2.0).sin_cos();
        (c * dx - s * dy, s * dx + c * dy)
    } else {
        let (s, c) = dth.sin_cos();
        (
            (s * dx + (c - 1.0) * dy) / dth,
            ((1.0 - c) * dx + s * dy) / dth,
        )
    };
    let (s, c) = th.sin_cos();
    [
        pose[0] + c * bx - s * by,
        pose[1] + s * bx + c * by,
        wrap_angle(th + dth),
    ]
}

/// Integrates wheel angles into a pose.
#[derive(Debug, Clone)]
pub struct Odometry {
    kin: Kinematics,
    last: Option<([f64; 3], f64)>,
    state: OdomState,
}

impl Odometry {
    /// Odometry at the origin.
    pub fn new(kin: impl Into<Kinematics>) -> Self {
        Self {
            kin: kin.into(),
            last: None,
            state: OdomState::default(),
        }
    }

    /// Starts from `pose` (keeps the wheel reference).
    pub fn reset(&mut self, x: f64, y: f64, theta: f64) {
        self.state = OdomState {
            x,
            y,
            theta: wrap_angle(theta),
            ..OdomState::default()
        };
    }

    /// Current estimate.
    pub fn state(&self) -> OdomState {
        self.state
    }

    /// Feeds the absolute angles [rad] of a differential drive's wheels sampled at `time`
    /// [s] ([`Self::update_wheels`] with two wheels).
    pub fn update(&mut self, left: f64, right: f64, time: f64) -> OdomState {
        self.update_wheels(&[left, right], time)
    }

    /// Feeds absolute wheel angles [rad] (one per wheel, in wheel order, as the motor
    /// controller reports them) sampled at `time` [s]; the first call only sets the
    /// reference. A sample with the wrong number of wheels is ignored.
    pub fn update_wheels(&mut self, angles: &[f64], time: f64) -> OdomState {
        if angles.len() != self.kin.count() {
            return self.state;
        }
        let mut now = [0.0; 3];
        now[..angles.len()].copy_from_slice(angles);
        let Some((a0, t0)) = self.last.replace((now, time)) else {
            return self.state;
        };
        let d = [0, 1, 2].map(|i| now[i] - a0[i]);
        let dt = time - t0;
        match self.kin {
            Kinematics::Diff(k) => {
                let dl = d[0] * k.left_radius;
                let dr = d[1] * k.right_radius;
                let ds = (dl + dr) / 2.0;
                let dth = (dr - dl) / k.separation;
                self.integrate(ds, dth);
                if dt > 0.0 {
                    self.state.v = ds / dt;
                    self.state.omega = dth / dt;
                }
            }
            Kinematics::Omni3(k) => {
                let (dx, dy, dth) = k.twist(d);
                let s = &mut self.state;
                [s.x, s.y, s.theta] = integrate_body([s.x, s.y, s.theta], dx, dy, dth);
                if dt > 0.0 {
                    s.v = dx / dt;
                    s.vy = dy / dt;
                    s.omega = dth / dt;
                }
            }
        }
        self.state
    }

    /// Exact arc step: distance `ds` along the path, heading change `dth`.
    pub fn integrate(&mut self, ds: f64, dth: f64) {
        let s = &mut self.state;
        if dth.abs() < 1e-9 {
            let mid = s.theta + dth / 2.0;
            s.x += ds * mid.cos();
            s.y += ds * mid.sin();
        } else {
            let r = ds / dth;
            let th1 = s.theta + dth;
            s.x += r * (th1.sin() - s.theta.sin());
            s.y -= r * (th1.cos() - s.theta.cos());
        }
        s.theta = wrap_angle(s.theta + dth);
    }
}
