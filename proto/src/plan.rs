//! The plan a robot publishes every tick: its nominal states x*[k..k+N | k], quantised.
//!
//! Positions are quantised to a 2 mm grid ([`PLAN_POSITION_STEP`]) and headings to
//! 2π/1024 ([`PLAN_HEADING_STEP`]); the first point is absolute and the others are
//! differences of grid indices, so decoding accumulates no rounding: every decoded
//! position is within 1 mm (half a step) of the sender's, far below the tube widths
//! and the g_min margins. Differences are zig-zag varints (postcard), one byte while a
//! step moves less than 12.8 cm, so a 31-point plan at the paper's speeds is about
//! 100 bytes and at most ~140.

use alloc::vec::Vec;
use serde::{Deserialize, Serialize};

use crate::Message;

/// Position quantum [m].
pub const PLAN_POSITION_STEP: f64 = 0.002;
/// Heading quantum [rad].
pub const PLAN_HEADING_STEP: f64 = core::f64::consts::TAU / 1024.0;

/// A quantised plan.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlanMsg {
    /// [`crate::fleet_tag`] of the sender's fleet.
    pub fleet: u32,
    /// Sender robot id.
    pub robot: u32,
    /// Tick at which the plan was made (its first point is the nominal at tick `k`).
    pub k: u64,
    /// Sender's clock when the plan was published, µs since the UNIX epoch (latency,
    /// staleness).
    pub stamp_us: u64,
    /// Flags: bit 0 = this plan is a fallback (shifted previous plan); bit 1 = the plan
    /// is parked at the sender's goal (the controller's `Plan::parked`).
    pub flags: u8,
    /// First point, grid units.
    pub origin: [i32; 3],
    /// Differences between successive points, grid units.
    pub deltas: Vec<[i32; 3]>,
}
impl Message for PlanMsg {
    const KIND: u8 = 6;
}

/// Why a plan could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum PlanError {
    /// No states.
    Empty,
    /// A coordinate is NaN, infinite or beyond ±4000 km.
    OutOfRange,
}

impl core::fmt::Display for PlanError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Empty => write!(f, "plan has no states"),
            Self::OutOfRange => write!(f, "plan has a non-finite or out-of-range coordinate"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for PlanError {}

fn grid(v: f64, step: f64) -> Result<i32, PlanError> {
    let g = v / step;
    // Round half away from zero without `f64::round` (not in `core`).
    if g.is_finite() && g.abs() < f64::from(i32::MAX) - 1.0 {
        Ok(if g >= 0.0 {
            (g + 0.5) as i32
        } else {
            (g - 0.5) as i32
        })
    } else {
        Err(PlanError::OutOfRange)
    }
}

impl PlanMsg {
    /// Quantises `states` (`[x, y, theta]`, at least one).
    ///
    /// # Errors
    /// [`PlanError`] on an empty plan or a non-finite coordinate.
    pub fn new(
        fleet: u32,
        robot: u32,
        k: u64,
        stamp_us: u64,
        flags: u8,
        states: &[[f64; 3]],
    ) -> Result<Self, PlanError> {
        let first = states.first().ok_or(PlanError::Empty)?;
        let q = |s: &[f64; 3], prev_theta: Option<f64>| -> Result<[i32; 3], PlanError> {
            // Unwrap the heading next to the previous one so differences stay small.
            let theta = match prev_theta {
                Some(p) => p + wrap(s[2] - p),
                None => s[2],
            };
            Ok([
                grid(s[0], PLAN_POSITION_STEP)?,
                grid(s[1], PLAN_POSITION_STEP)?,
                grid(theta, PLAN_HEADING_STEP)?,
            ])
        };
        let origin = q(first, None)?;
        let mut deltas = Vec::with_capacity(states.len() - 1);
        let mut prev = origin;
        for s in &states[1..] {
            let g = q(s, Some(f64::from(prev[2]) * PLAN_HEADING_STEP))?;
            deltas.push([
                g[0].wrapping_sub(prev[0]),
                g[1].wrapping_sub(prev[1]),
                g[2].wrapping_sub(prev[2]),
            ]);
            prev = g;
        }
        Ok(Self {
            fleet,
            robot,
            k,
            stamp_us,
            flags,
            origin,
            deltas,
        })
    }

    /// The decoded states, headings wrapped to (−π, π].
    pub fn states(&self) -> Vec<[f64; 3]> {
        let mut out = Vec::with_capacity(self.deltas.len() + 1);
        let mut g = self.origin;
        let point = |g: [i32; 3]| {
            [
                f64::from(g[0]) * PLAN_POSITION_STEP,
                f64::from(g[1]) * PLAN_POSITION_STEP,
                wrap(f64::from(g[2]) * PLAN_HEADING_STEP),
            ]
        };
        out.push(point(g));
        for d in &self.deltas {
            g = [
                g[0].wrapping_add(d[0]),
                g[1].wrapping_add(d[1]),
                g[2].wrapping_add(d[2]),
            ];
            out.push(point(g));
        }
        out
    }

    /// Whether the sender marked this plan as a fallback.
    pub fn is_fallback(&self) -> bool {
        self.flags & 1 != 0
    }

    /// Whether the sender marked this plan as parked at its goal.
    pub fn is_parked(&self) -> bool {
        self.flags & 2 != 0
    }
}

fn wrap(a: f64) -> f64 {
    let tau = core::f64::consts::TAU;
    let pi = core::f64::consts::PI;
    // `%` on f64 is available in core.
    let mut r = a % tau;
    if r <= -pi {
        r += tau;
    } else if r > pi {
        r -= tau;
    }
    r
}
