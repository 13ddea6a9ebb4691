//! The simulated robot: first-order wheel dynamics, encoder quantisation, and the body
//! (a unicycle for a differential drive, or a three-wheel omni robot) with the scenario's
//! bounded additive disturbance.
//!
//! - Wheels (two or three): `dω/dt = (ω_set − ω)/τ`, integrated exactly over each step
//!   (speed and angle). A wheel commanded to zero whose speed falls below 1 mrad/s is held
//!   at zero (the motor controller's velocity loop holds a standstill).
//! - Encoders: `floor(angle · counts_per_rev / 2π)`, reported as wrapping i32.
//! - Body: per step, from the true wheel travel, the exact arc (differential drive) or the
//!   exact constant-body-twist motion through the inverse kinematics (omni,
//!   [`crate::odometry::integrate_body`]); then, every period `h` of simulated time,
//!   `x += d` with each component of `d` uniform in [−w̄, w̄] (SplitMix64 seeded by
//!   `(seed, robot)`, the same generator as the agent's simulator).
//!
//! Wheel speeds and angles are motor-side (what the motor controller sees, after the
//! omni wheels' `directions`), so the body takes the setpoints the firmware tracks.

use crate::kinematics::{Kinematics, WheelVec};
use crate::odometry::{integrate_body, wrap_angle};

/// Bounded uniform disturbance, SplitMix64 from `(seed, robot)`.
#[derive(Debug, Clone)]
pub struct Disturbance {
    state: u64,
    bound: [f64; 3],
}

impl Disturbance {
    /// Source for robot `robot` under `seed`, bounded by `bound`.
    pub fn new(seed: u64, robot: u32, bound: [f64; 3]) -> Self {
        let mut d = Self {
            state: seed ^ u64::from(robot).wrapping_mul(0xA24B_AED4_963E_E407),
            bound,
        };
        for _ in 0..4 {
            d.next_u64();
        }
        d
    }

    fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn unit(&mut self) -> f64 {
        let u = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        2.0 * u - 1.0
    }

    /// Next sample, each |d_j| ≤ w̄_j.
    pub fn sample(&mut self) -> [f64; 3] {
        let b = self.bound;
        [b[0] * self.unit(), b[1] * self.unit(), b[2] * self.unit()]
    }
}

/// Simulated robot body and wheels.
#[derive(Debug, Clone)]
pub struct Body {
    kin: Kinematics,
    tau: f64,
    counts_per_rev: f64,
    speed: WheelVec,
    angle: WheelVec,
    pose: [f64; 3],
    disturbance: Disturbance,
    h: f64,
    since: f64,
    time: f64,
}

impl Body {
    /// A body at `start`, wheel time constant `tau` [s], disturbance every `h` [s].
    pub fn new(
        kin: impl Into<Kinematics>,
        tau: f64,
        counts_per_rev: u32,
        start: [f64; 3],
        disturbance: Disturbance,
        h: f64,
    ) -> Self {
        let kin = kin.into();
        Self {
            kin,
            tau,
            counts_per_rev: f64::from(counts_per_rev),
            speed: WheelVec::zeros(kin.count()),
            angle: WheelVec::zeros(kin.count()),
            pose: start,
            disturbance,
            h,
            since: 0.0,
            time: 0.0,
        }
    }

    /// Advances by `dt` [s] tracking wheel setpoints [rad/s] (one per wheel; missing
    /// entries are zero).
    pub fn step(&mut self, dt: f64, setpoint: &[f64]) {
        if dt <= 0.0 {
            return;
        }
        let a = (-dt / self.tau).exp();
        let n = self.kin.count();
        let mut travel = [0.0; 3];
        let mut speed = [0.0; 3];
        let mut angle = [0.0; 3];
        for i in 0..n {
            let (w0, ws) = (self.speed[i], setpoint.get(i).copied().unwrap_or(0.0));
            let dphi = ws * dt + (w0 - ws) * self.tau * (1.0 - a);
            angle[i] = self.angle[i] + dphi;
            travel[i] = dphi;
            let mut w = ws + (w0 - ws) * a;
            if ws == 0.0 && w.abs() < 1e-3 {
                w = 0.0;
            }
            speed[i] = w;
        }
        let pack = |v: [f64; 3]| WheelVec::from_slice(&v[..n]).unwrap_or(WheelVec::zeros(n));
        self.angle = pack(angle);
        self.speed = pack(speed);
        match self.kin {
            Kinematics::Diff(k) => {
                let dl = travel[0] * k.left_radius;
                let dr = travel[1] * k.right_radius;
                let ds = (dl + dr) / 2.0;
                let dth = (dr - dl) / k.separation;
                let th = self.pose[2];
                if dth.abs() < 1e-9 {
                    self.pose[0] += ds * (th + dth / 2.0).cos();
                    self.pose[1] += ds * (th + dth / 2.0).sin();
                } else {
                    let r = ds / dth;
                    self.pose[0] += r * ((th + dth).sin() - th.sin());
                    self.pose[1] -= r * ((th + dth).cos() - th.cos());
                }
                self.pose[2] = wrap_angle(th + dth);
            }
            Kinematics::Omni3(k) => {
                let (dx, dy, dth) = k.twist(travel);
                self.pose = integrate_body(self.pose, dx, dy, dth);
            }
        }
        self.time += dt;
        self.since += dt;
        while self.since >= self.h {
            self.since -= self.h;
            let d = self.disturbance.sample();
            self.pose[0] += d[0];
            self.pose[1] += d[1];
            self.pose[2] = wrap_angle(self.pose[2] + d[2]);
        }
    }

    /// True pose [m, m, rad].
    pub fn pose(&self) -> [f64; 3] {
        self.pose
    }

    /// True wheel speeds [rad/s].
    pub fn wheel_speeds(&self) -> WheelVec {
        self.speed
    }

    /// True wheel angles [rad].
    pub fn wheel_angles(&self) -> WheelVec {
        self.angle
    }

    /// Kinematics of the body.
    pub fn kinematics(&self) -> Kinematics {
        self.kin
    }

    /// Simulated time [s].
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Quantised encoder counts (wrapping), one per wheel.
    pub fn encoder_counts(&self) -> Vec<i32> {
        let q = |a: &f64| ((a / std::f64::consts::TAU * self.counts_per_rev).floor() as i64) as i32;
        self.angle.iter().map(q).collect()
    }
}
