//! The path a robot drives between two samples, and how near it comes to a point.
//!
//! Over one period the input is held (zero-order hold), so both models move on a circular
//! arc: the world velocity is the body velocity b = (u₀, u₂) (a unicycle's u₂ is 0)
//! rotated by θ(t) = θ₀ + ω t, ω = u₁, which turns at the constant rate ω. The arc has
//! centre o = p₀ + (|b|/ω) R(θ₀ + β) (0, 1), β the angle of b, and radius |b|/|ω|
//! (a straight segment when ω h is negligible, a point when |b| = 0).
//!
//! [`closest`] gives the exact minimum distance from a point (an obstacle centre) to that
//! arc over the period, and where on it. The samples alone are not enough: a robot that
//! drives past an obstacle comes nearest between two samples, by up to the chord's depth
//! (L²/8D for a chord of length L past a disc of radius D: 7 mm for the 0.1 m a robot
//! drives in 0.2 s at 0.5 m/s past paper-sim's smallest tightened obstacle), and a robot
//! turning away from it bulges towards it by up to the arc's sagitta.

use crate::model::State;

/// Sweep angles |ω h| below this are straight segments [rad] (the circle's centre would
/// be too far away to compute accurately).
const STRAIGHT: f64 = 1e-6;

/// The point of one period's arc nearest a given point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closest {
    /// Distance from the point [m].
    pub distance: f64,
    /// Where on the arc: the fraction of the period, in [0, 1].
    pub fraction: f64,
    /// The arc's point there.
    pub at: [f64; 2],
}

/// The arc driven from `x` under the held input `u` for `h` seconds: its point nearest
/// `c` (exact, from the arc's geometry; the end point agrees with the model's
/// integration to the integrator's error).
pub fn closest(x: &State, u: &[f64; 3], h: f64, c: [f64; 2]) -> Closest {
    let speed = u[0].hypot(u[2]);
    let sweep = u[1] * h;
    let p0 = [x[0], x[1]];
    if speed * h < 1e-12 {
        return Closest {
            distance: (p0[0] - c[0]).hypot(p0[1] - c[1]),
            fraction: 0.0,
            at: p0,
        };
    }
    // Direction of travel at the start.
    let dir0 = x[2] + u[2].atan2(u[0]);
    if sweep.abs() < STRAIGHT {
        let d = [speed * h * dir0.cos(), speed * h * dir0.sin()];
        let len2 = d[0] * d[0] + d[1] * d[1];
        let t = (((c[0] - p0[0]) * d[0] + (c[1] - p0[1]) * d[1]) / len2).clamp(0.0, 1.0);
        return at_fraction(p0, d, t, c);
    }
    let w = u[1];
    let rho = speed / w; // signed radius
    let o = [p0[0] - rho * dir0.sin(), p0[1] + rho * dir0.cos()];
    let point = |psi: f64| [o[0] + rho * psi.sin(), o[1] - rho * psi.cos()];
    // The arc is ψ ∈ [dir0, dir0 + sweep]; the circle's point nearest c has the radial
    // direction of c − o, that is ψ* with (sin ψ*, −cos ψ*) ∥ sign(ρ) (c − o).
    let (cx, cy) = (c[0] - o[0], c[1] - o[1]);
    let s = rho.signum();
    let psi_star = (s * cx).atan2(-s * cy);
    // Fraction of the sweep at which ψ* is reached (mod 2π), if within the period.
    let turn = std::f64::consts::TAU;
    let mut delta = (psi_star - dir0) * sweep.signum();
    delta = delta.rem_euclid(turn);
    let mut best = Closest {
        distance: f64::INFINITY,
        fraction: 0.0,
        at: p0,
    };
    let mut consider = |f: f64| {
        let q = point(dir0 + f * sweep);
        let dist = (q[0] - c[0]).hypot(q[1] - c[1]);
        if dist < best.distance {
            best = Closest {
                distance: dist,
                fraction: f,
                at: q,
            };
        }
    };
    consider(0.0);
    consider(1.0);
    if delta <= sweep.abs() {
        consider(delta / sweep.abs());
    }
    best
}

fn at_fraction(p0: [f64; 2], d: [f64; 2], t: f64, c: [f64; 2]) -> Closest {
    let q = [p0[0] + t * d[0], p0[1] + t * d[1]];
    Closest {
        distance: (q[0] - c[0]).hypot(q[1] - c[1]),
        fraction: t,
        at: q,
    }
}

/// A lower bound on the arc's distance from `c` given only its end points' distances
/// `da`, `db` and its length `len`: a point at path length t from the start is at least
/// da − t and db − (len − t) from c.
pub fn lower_bound(da: f64, db: f64, len: f64) -> f64 {
    0.5 * (da + db - len)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Integrator;

    /// The brute-force minimum over 20 000 points of the integrated arc.
    fn brute(x: &State, u: &[f64; 3], h: f64, c: [f64; 2]) -> f64 {
        let m = 4_000;
        let mut best = f64::INFINITY;
        for i in 0..=m {
            let t = h * i as f64 / m as f64;
            // Small RK4 steps of the model with the lateral input (a unicycle's is 0).
            let mut p = *x;
            let k = 50;
            for _ in 0..k {
                p = crate::model::step_model(
                    &crate::model::Omni3 {
                        wheel_radius: 0.03,
                        base_radius: 0.1,
                        wheel_speed_max: 1e3,
                    },
                    &p,
                    u,
                    t / k as f64,
                    Integrator::Rk4,
                );
            }
            best = best.min((p[0] - c[0]).hypot(p[1] - c[1]));
        }
        best
    }

    #[test]
    fn the_exact_minimum_matches_a_dense_sampling_of_the_integrated_arc() {
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for i in 0..400 {
            let x = [rnd() - 0.5, rnd() - 0.5, 6.0 * rnd() - 3.0];
            let lateral = if i % 2 == 0 { 0.0 } else { rnd() - 0.5 };
            let u = [rnd(), 12.0 * rnd() - 6.0, lateral];
            let c = [0.4 * rnd() - 0.2, 0.4 * rnd() - 0.2];
            let got = closest(&x, &u, 0.2, c);
            let want = brute(&x, &u, 0.2, c);
            assert!(
                (got.distance - want).abs() < 1e-5,
                "case {i}: {} vs {want}",
                got.distance
            );
            assert!((0.0..=1.0).contains(&got.fraction));
        }
    }

    #[test]
    fn a_robot_driving_past_a_point_comes_nearest_between_the_samples() {
        // Straight past the origin at 0.5 m/s: the samples are 5 cm either side.
        let x = [-0.05, 0.2, 0.0];
        let got = closest(&x, &[0.5, 0.0, 0.0], 0.2, [0.0, 0.0]);
        assert!((got.distance - 0.2).abs() < 1e-12);
        assert!((got.fraction - 0.5).abs() < 1e-9);
        let ends = (0.05f64).hypot(0.2);
        assert!(ends - got.distance > 6e-3);
        // Turning in place: the arc is a point.
        let spin = closest(&x, &[0.0, 3.0, 0.0], 0.2, [0.0, 0.0]);
        assert_eq!(spin.distance, ends);
        assert!(lower_bound(ends, ends, 0.1) <= got.distance);
    }
}
