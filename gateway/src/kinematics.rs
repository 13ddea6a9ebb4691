//! Wheel kinematics and speed limits.
//!
//! - Differential drive ([`DiffDrive`]), as ros2_control's `diff_drive_controller` does it:
//!   `ω_l = (v − ω·s/2)/r_l`, `ω_r = (v + ω·s/2)/r_r` with `r_l = r·left_radius_multiplier`,
//!   `r_r = r·right_radius_multiplier`, `s = separation·separation_multiplier`.
//! - Three-wheel omnidirectional ([`Omni3Drive`]): wheel *i* at angle α_i, distance L from
//!   the centre, rolling tangentially: `ω_i = d_i·(−sin α_i·v_x + cos α_i·v_y + L·ω)/r`
//!   with the per-wheel sign `d_i = ±1`; back by the inverse of that 3×3 matrix (the
//!   least-squares inverse, exact for three wheels).
//! - Limits: one [`SpeedLimiter`] per body axis (`v`, `ω`, and `v_y` for omni), applied in
//!   the controller's order — jerk, then acceleration, then velocity — against the last two
//!   limited commands. Each limit is optional; an absent limit does not clip. Omni robots
//!   then scale the whole twist so no wheel exceeds its maximum speed
//!   ([`Omni3Drive::scale_to_wheel_limit`]).

use crate::config::{AxisLimits, DiffWheels, Omni3Wheels, Wheels};

/// One value per driven wheel (2 or 3), in the configuration's wheel order: left, right for
/// a differential drive; wheel 0, 1, 2 for omni3. Reads as a slice (`w[0]`, `w.iter()`)
/// and compares with arrays (`w == [0.0, 0.0]`).
#[derive(Clone, Copy, PartialEq, Default)]
pub struct WheelVec {
    n: u8,
    /// Unused entries stay zero, so derived equality is equality of the slices.
    w: [f64; 3],
}

impl WheelVec {
    /// Two wheels (left, right).
    pub fn two(left: f64, right: f64) -> Self {
        Self {
            n: 2,
            w: [left, right, 0.0],
        }
    }

    /// Three wheels.
    pub fn three(w: [f64; 3]) -> Self {
        Self { n: 3, w }
    }

    /// `n` zeros (`n` is 2 or 3; anything else is taken as 3).
    pub fn zeros(n: usize) -> Self {
        Self {
            n: if n == 2 { 2 } else { 3 },
            w: [0.0; 3],
        }
    }

    /// From a slice of 2 or 3 values; `None` for other lengths.
    pub fn from_slice(v: &[f64]) -> Option<Self> {
        match *v {
            [a, b] => Some(Self::two(a, b)),
            [a, b, c] => Some(Self::three([a, b, c])),
            _ => None,
        }
    }

    /// The values.
    pub fn as_slice(&self) -> &[f64] {
        &self.w[..usize::from(self.n)]
    }

    /// Each value mapped by `f`.
    #[must_use]
    pub fn map(mut self, f: impl Fn(f64) -> f64) -> Self {
        for x in &mut self.w[..usize::from(self.n)] {
            *x = f(*x);
        }
        self
    }
}

impl std::ops::Deref for WheelVec {
    type Target = [f64];
    fn deref(&self) -> &[f64] {
        self.as_slice()
    }
}

impl std::fmt::Debug for WheelVec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        std::fmt::Debug::fmt(self.as_slice(), f)
    }
}

impl<const N: usize> PartialEq<[f64; N]> for WheelVec {
    fn eq(&self, other: &[f64; N]) -> bool {
        self.as_slice() == other.as_slice()
    }
}

impl From<WheelSpeeds> for WheelVec {
    fn from(w: WheelSpeeds) -> Self {
        Self::two(w.left, w.right)
    }
}

/// Wheel angular velocities [rad/s].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelSpeeds {
    /// Left wheel.
    pub left: f64,
    /// Right wheel.
    pub right: f64,
}

/// The robot's effective geometry (multipliers applied).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiffDrive {
    /// Left wheel radius [m].
    pub left_radius: f64,
    /// Right wheel radius [m].
    pub right_radius: f64,
    /// Wheel separation [m].
    pub separation: f64,
}

impl DiffDrive {
    /// Effective geometry of validated wheel settings.
    pub fn new(w: &DiffWheels) -> Self {
        Self {
            left_radius: w.radius * w.left_radius_multiplier,
            right_radius: w.radius * w.right_radius_multiplier,
            separation: w.separation * w.separation_multiplier,
        }
    }

    /// Body twist (v [m/s], ω [rad/s]) → wheel speeds.
    pub fn wheel_speeds(&self, v: f64, omega: f64) -> WheelSpeeds {
        let half = omega * self.separation / 2.0;
        WheelSpeeds {
            left: (v - half) / self.left_radius,
            right: (v + half) / self.right_radius,
        }
    }

    /// Wheel speeds → body twist (v, ω).
    pub fn twist(&self, w: WheelSpeeds) -> (f64, f64) {
        let l = w.left * self.left_radius;
        let r = w.right * self.right_radius;
        ((l + r) / 2.0, (r - l) / self.separation)
    }
}

/// Whether wheels at `angles` [rad] (omni3 convention) can produce every body twist: the
/// wheel-speed matrix is invertible, judged with the base radius and wheel radius taken as
/// 1 (both only scale columns and the whole matrix).
pub fn omni3_invertible(angles: [f64; 3]) -> bool {
    let m = omni3_matrix(angles, 1.0, 1.0);
    det3(&m).abs() > 1e-6
}

fn omni3_matrix(angles: [f64; 3], radius: f64, base_radius: f64) -> [[f64; 3]; 3] {
    angles.map(|a| [-a.sin() / radius, a.cos() / radius, base_radius / radius])
}

fn det3(m: &[[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// The inverse by the adjugate; `None` when singular.
fn inverse3(m: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let d = det3(m);
    if d == 0.0 || !d.is_finite() {
        return None;
    }
    let c = |r0: usize, r1: usize, c0: usize, c1: usize| {
        (m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0]) / d
    };
    Some([
        [c(1, 2, 1, 2), -c(0, 2, 1, 2), c(0, 1, 1, 2)],
        [-c(1, 2, 0, 2), c(0, 2, 0, 2), -c(0, 1, 0, 2)],
        [c(1, 2, 0, 1), -c(0, 2, 0, 1), c(0, 1, 0, 1)],
    ])
}

fn mul3(m: &[[f64; 3]; 3], x: [f64; 3]) -> [f64; 3] {
    m.map(|row| row[0] * x[0] + row[1] * x[1] + row[2] * x[2])
}

/// Three-wheel omnidirectional kinematics (convention in [`crate::config`]): body twist
/// (v_x, v_y, ω) ↔ motor-side wheel speeds `d_i·ω_i`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Omni3Drive {
    /// Wheel radius r [m].
    pub radius: f64,
    /// Centre to wheel contact L [m].
    pub base_radius: f64,
    /// Mounting angles α_i [rad].
    pub angles: [f64; 3],
    /// Per-wheel signs d_i (±1).
    pub directions: [f64; 3],
    /// Fastest commanded wheel speed [rad/s], if limited.
    pub max_wheel_speed: Option<f64>,
    /// Row i: `(−sin α_i, cos α_i, L)/r`.
    forward: [[f64; 3]; 3],
    /// Its inverse.
    inverse: [[f64; 3]; 3],
}

impl Omni3Drive {
    /// Geometry of validated wheel settings (the configuration refuses singular layouts).
    pub fn new(w: &Omni3Wheels) -> Self {
        let forward = omni3_matrix(w.angles, w.radius, w.base_radius);
        // A validated configuration is invertible; a hand-built singular one gets a zero
        // inverse (odometry then stands still) rather than a panic.
        let inverse = inverse3(&forward).unwrap_or([[0.0; 3]; 3]);
        Self {
            radius: w.radius,
            base_radius: w.base_radius,
            angles: w.angles,
            directions: w.directions.map(f64::from),
            max_wheel_speed: w.max_wheel_speed,
            forward,
            inverse,
        }
    }

    /// Body twist → motor-side wheel speeds [rad/s]: `d_i·(−sin α_i·v_x + cos α_i·v_y + L·ω)/r`.
    pub fn wheel_speeds(&self, vx: f64, vy: f64, omega: f64) -> [f64; 3] {
        let w = mul3(&self.forward, [vx, vy, omega]);
        [0, 1, 2].map(|i| w[i] * self.directions[i])
    }

    /// Motor-side wheel speeds (or angle increments) → body twist (v_x, v_y, ω) (or body
    /// displacement): the exact inverse of [`Self::wheel_speeds`].
    pub fn twist(&self, wheels: [f64; 3]) -> (f64, f64, f64) {
        let w = [0, 1, 2].map(|i| wheels[i] * self.directions[i]);
        let [vx, vy, omega] = mul3(&self.inverse, w);
        (vx, vy, omega)
    }

    /// Scales the twist by one factor `s ∈ (0, 1]` so that no wheel turns faster than
    /// `max_wheel_speed`; returns the scaled twist and its wheel speeds. Direction of
    /// motion and the ratio of translation to rotation are kept. Without a limit, or within
    /// it, the twist is returned as it is.
    pub fn scale_to_wheel_limit(&self, twist: (f64, f64, f64)) -> ((f64, f64, f64), [f64; 3]) {
        let wheels = self.wheel_speeds(twist.0, twist.1, twist.2);
        let fastest = wheels.iter().fold(0.0f64, |m, w| m.max(w.abs()));
        match self.max_wheel_speed {
            Some(max) if fastest > max => {
                let s = max / fastest;
                (
                    (twist.0 * s, twist.1 * s, twist.2 * s),
                    wheels.map(|w| w * s),
                )
            }
            _ => (twist, wheels),
        }
    }
}

/// The kinematics of a configured robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kinematics {
    /// Differential drive (no lateral motion).
    Diff(DiffDrive),
    /// Three-wheel omnidirectional.
    Omni3(Omni3Drive),
}

impl Kinematics {
    /// The kinematics of validated wheel settings.
    pub fn new(w: &Wheels) -> Self {
        match w {
            Wheels::Diff(d) => Self::Diff(DiffDrive::new(d)),
            Wheels::Omni3(o) => Self::Omni3(Omni3Drive::new(o)),
        }
    }

    /// Number of wheels.
    pub fn count(&self) -> usize {
        match self {
            Self::Diff(_) => 2,
            Self::Omni3(_) => 3,
        }
    }

    /// Whether the robot can move sideways (take a lateral velocity).
    pub fn holonomic(&self) -> bool {
        matches!(self, Self::Omni3(_))
    }

    /// Wheel speeds → body twist (v or v_x, v_y, ω); `v_y` is 0 for a differential drive.
    /// `None` if `wheels` has the wrong number of entries.
    pub fn twist(&self, wheels: &[f64]) -> Option<(f64, f64, f64)> {
        match (self, wheels) {
            (Self::Diff(k), &[left, right]) => {
                let (v, w) = k.twist(WheelSpeeds { left, right });
                Some((v, 0.0, w))
            }
            (Self::Omni3(k), &[a, b, c]) => Some(k.twist([a, b, c])),
            _ => None,
        }
    }
}

impl From<DiffDrive> for Kinematics {
    fn from(k: DiffDrive) -> Self {
        Self::Diff(k)
    }
}

impl From<Omni3Drive> for Kinematics {
    fn from(k: Omni3Drive) -> Self {
        Self::Omni3(k)
    }
}

/// Velocity, acceleration and jerk limits on one axis (linear or angular), like
/// `diff_drive_controller`'s `SpeedLimiter`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SpeedLimiter {
    limits: AxisLimits,
}

impl SpeedLimiter {
    /// A limiter with validated limits.
    pub fn new(limits: AxisLimits) -> Self {
        Self { limits }
    }

    /// Limits `v` given the previous command `v0`, the one before `v1`, and the period `dt`.
    /// With acceleration or jerk limits a period of zero (or a clock that went back) allows
    /// no change: the result is `v0`, within the velocity bounds.
    pub fn limit(&self, v: f64, v0: f64, v1: f64, dt: f64) -> f64 {
        let mut v = v;
        let l = &self.limits;
        let rate_limited = l.min_acceleration.is_some() || l.min_jerk.is_some();
        if (dt.is_nan() || dt <= 0.0) && rate_limited {
            v = v0;
        } else if dt > 0.0 {
            if let (Some(lo), Some(hi)) = (l.min_jerk, l.max_jerk) {
                let dv = v - v0;
                let dv0 = v0 - v1;
                let dt2 = 2.0 * dt * dt;
                let da = (dv - dv0).clamp(lo * dt2, hi * dt2);
                v = v0 + dv0 + da;
            }
            if let (Some(lo), Some(hi)) = (l.min_acceleration, l.max_acceleration) {
                v = v0 + (v - v0).clamp(lo * dt, hi * dt);
            }
        }
        if let (Some(lo), Some(hi)) = (l.min_velocity, l.max_velocity) {
            v = v.clamp(lo, hi);
        }
        v
    }
}
