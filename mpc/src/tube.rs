//! The tube of Stage 2: ancillary controller K (eq. 9), RPI set H (Assumption 2) and the
//! tightened sets X̂ = X ⊖ H, Û = U ⊖ ΔU (eq. 12).
//!
//! This page derives the unicycle's tube; the omnidirectional robot's, a simpler one,
//! is in [`crate::tube_omni`] and fills the same [`Tube`] (r_p, h_θ, ΔU) with its own
//! law ([`Tube::omni`]).
//!
//! # Derivation
//! Let x̄ = (p̄, θ̄) be the nominal state with nominal input ū = (v̄, ω̄) and x = (p, θ) the
//! true state. Express the error in the nominal's body frame,
//! e = (e_x, e_y, e_θ) = (R(θ̄)ᵀ(p − p̄), wrap(θ − θ̄)). The ancillary law is
//!
//! δv = −k_x e_x,   δω = −k_y v_d e_y − k_θ e_θ,   u = sat_U(ū + δu),
//!
//! with a fixed design speed v_d (the gain on the lateral error does not depend on the
//! current nominal speed). Linearising the *discrete* closed loop (the input is held over
//! dt; we use the integrator's own Jacobians A = ∂f/∂x, B = ∂f/∂u, see
//! [`crate::model::discretise`]) about a nominal at heading 0 with input (v̄, ω̄), and
//! re-expressing the next error in the next nominal's body frame (rotation by −ω̄·dt),
//! gives e⁺ = A_cl(v̄, ω̄) e + w_b with A_cl = R(ω̄dt)ᵀ(A + B K). The world-frame
//! disturbance box w̄ becomes, in any body frame, |w_b| ≤ (‖w̄_xy‖, ‖w̄_xy‖, w̄_θ).
//!
//! For one fixed A_cl with ρ(|A_cl|) < 1 the box H = (I − |A_cl|)⁻¹ w_b is invariant:
//! |A_cl h + w| ≤ |A_cl| H + w̄ = H for every h ∈ H, |w| ≤ w̄. In the body-frame
//! coordinates themselves this never works for the unicycle: with the input held over
//! dt the lateral/heading block of |A_cl| has spectral radius exactly 1 for every gain
//! (one can check (1 − |a|)(1 − |d|) = |b c| for that block). So we take the box in the
//! modal coordinates z = T e of the lateral/heading block at the design point (real,
//! distinct poles; T = V⁻¹ with V its eigenvectors, e_x left as is), where |T A_cl T⁻¹|
//! is nearly diagonal. For the family of nominal inputs the tube must cover
//! (v̄ ∈ [v_lo, v_max], |ω̄| ≤ ω_c, on a grid) we compute the smallest common box by the
//! fixed-point iteration h ← max_i |T A_cl,i T⁻¹| h + |T| w_b from h = |T| w_b; it
//! converges when the family is jointly contractive in that sense, and its limit
//! satisfies |T A_cl,i T⁻¹| h + |T| w_b ≤ h for every member: the set
//! H = {e : |T e| ≤ h} is invariant for every nominal input in the certified region.
//! [`Tube::design`] fails otherwise.
//!
//! H lives in the body frame; its bounding box there is |T⁻¹| h. Stage 2 uses the rotation-invariant set
//! that contains it: position error ‖p − p̄‖ ≤ r_p = ‖(H_x, H_y)‖ (a second-order cone in
//! (18a)) and heading error |e_θ| ≤ h_θ = H_θ. Obstacles, workspace and robots are
//! tightened by r_p, and ΔU = |K| applied to that set:
//! Δv = k_x r_p, Δω = k_y v_d r_p + k_θ h_θ.
//!
//! # Limits, and v ≥ 0
//! A unicycle at rest cannot correct a lateral error (the linearisation at v̄ = 0 is not
//! controllable), so no K makes any box invariant there; the certificate covers
//! v̄ ≥ v_lo and |ω̄| ≤ ω_c only. Likewise Û = U ⊖ ΔU would give v̂_min = Δv > 0 and the
//! nominal could never stop. We therefore keep v̂_min = v_min and tighten the other three
//! bounds, and saturate the applied input to U. This is sound for safety because Stage 2
//! re-anchors every tick: (18a) makes the new nominal x[k|k] start within the tube of the
//! *measured* state, and the nominal satisfies constraints tightened by r_p, so the true
//! state satisfies the untightened ones at every sample no matter how the previous
//! error evolved. The invariance only buys recursive feasibility (the shifted plan meets
//! (18a) again), and that is what is lost when the robot is slow or the input saturates:
//! the optimiser then picks another x[k|k] in the tube, or the tick falls back.

use crate::config::{ConfigError, ControllerConfig, ControllerKind};
use crate::model::{
    discretise, wrap_angle, Input, InputSet, Integrator, RobotModel, State, Unicycle,
};
use crate::tube_omni::OmniLaw;

/// Ancillary controller gains and the tube they give.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tube {
    /// Along-track gain k_x [1/s].
    pub k_x: f64,
    /// Lateral gain k_y [1/m²] (δω = −k_y v_d e_y).
    pub k_y: f64,
    /// Heading gain k_θ [1/s].
    pub k_theta: f64,
    /// Design speed v_d [m/s] of the lateral gain.
    pub v_design: f64,
    /// Certified nominal speed range lower end v_lo [m/s].
    pub v_low: f64,
    /// Certified nominal turn rate |ω̄| ≤ ω_c [rad/s].
    pub omega_cert: f64,
    /// Modal transform T (z = T e) in which the invariant set is a box.
    pub modal: [[f64; 3]; 3],
    /// Half-widths of the invariant box in modal coordinates: H = {e : |T e| ≤ h_modal}.
    pub h_modal: [f64; 3],
    /// Bounding box of H in body-frame coordinates (e_x, e_y, e_θ).
    pub h_body: [f64; 3],
    /// World-frame position radius r_p = ‖(H_x, H_y)‖ [m].
    pub r_p: f64,
    /// World-frame position radius *between* samples, r_c ≥ r_p [m]: the largest
    /// ‖p(t) − p̄(t)‖ over one period for an error that starts in the set (18a) allows
    /// (see `Tube::between_samples`). It is why the applied input is checked on its own
    /// arc (`Controller::clear_arc`) rather than trusting the nominal's.
    pub r_c: f64,
    /// Heading half-width h_θ [rad].
    pub h_theta: f64,
    /// ΔU = (Δv, Δω): the largest |K e| over the tube (omni robot: Δv bounds the
    /// norm of the body-velocity correction, see [`crate::tube_omni`]).
    pub du: [f64; 2],
    /// The omnidirectional robot's ancillary law; `None`: the unicycle's (the gains
    /// above).
    pub omni: Option<OmniLaw>,
}

/// Why no tube could be built.
#[derive(Debug, Clone, PartialEq)]
pub struct TubeError(pub String);

impl std::fmt::Display for TubeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "tube design: {}", self.0)
    }
}

impl std::error::Error for TubeError {}

impl Tube {
    /// The zero tube (no disturbance, no feedback): used by the DMPC baseline.
    pub fn none() -> Self {
        Self {
            k_x: 0.0,
            k_y: 0.0,
            k_theta: 0.0,
            v_design: 0.0,
            v_low: 0.0,
            omega_cert: 0.0,
            modal: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            h_modal: [0.0; 3],
            h_body: [0.0; 3],
            r_p: 0.0,
            r_c: 0.0,
            h_theta: 0.0,
            du: [0.0; 2],
            omni: None,
        }
    }

    /// Designs the tube for disturbance bound `w_bar`, sampling period `dt` and speed
    /// limit `v_max`, with our default gains: v_d = v_lo = v_max/2, ω_c = 2 rad/s,
    /// k_x = 2.5 /s and the lateral/heading loop s² + k_θ s + k_y v_d² with poles at
    /// −2.5 and −5 /s at the design speed. (For the paper's figures this gives
    /// r_p ≈ 13 mm, h_θ ≈ 0.18 rad, ΔU ≈ (0.033 m/s, 2.0 rad/s).)
    ///
    /// # Errors
    /// [`TubeError`] when the family is not contractive (no common invariant box).
    pub fn design(
        w_bar: [f64; 3],
        dt: f64,
        v_max: f64,
        integrator: Integrator,
    ) -> Result<Self, TubeError> {
        let v_d = 0.5 * v_max;
        let (p1, p2) = (2.5, 5.0);
        Self::with_gains(
            w_bar,
            dt,
            integrator,
            [2.5, p1 * p2 / (v_d * v_d), p1 + p2],
            v_d,
            [0.5 * v_max, v_max],
            2.0,
        )
    }

    /// The tube of a configuration: the unicycle's ([`Tube::design`]) or the omni
    /// robot's ([`Tube::design_omni`]) under DI-DTMPC, [`Tube::none`] for DMPC.
    ///
    /// # Errors
    /// [`ConfigError`] (key `disturbance`) when no tube exists for the disturbance bound
    /// at this sampling period and speed limit.
    pub fn for_config(c: &ControllerConfig) -> Result<Self, ConfigError> {
        let tube = match (c.kind, c.model) {
            (ControllerKind::Dmpc, _) => return Ok(Self::none()),
            (ControllerKind::DiDtmpc, RobotModel::Unicycle) => {
                Self::design(c.disturbance, c.dt, c.v_bounds[1], c.integrator)
            }
            (ControllerKind::DiDtmpc, RobotModel::Omni3(m)) => {
                Self::design_omni(c.disturbance, c.dt, c.integrator, &m, &c.input_set())
            }
        };
        tube.map_err(|e| ConfigError::new("disturbance", e.to_string()))
    }

    /// Designs the tube for explicit gains `[k_x, k_y, k_θ]`, design speed `v_design`,
    /// certified speed range `v_range` and turn-rate bound `omega_cert`.
    ///
    /// # Errors
    /// [`TubeError`] when the family is not contractive.
    pub fn with_gains(
        w_bar: [f64; 3],
        dt: f64,
        integrator: Integrator,
        gains: [f64; 3],
        v_design: f64,
        v_range: [f64; 2],
        omega_cert: f64,
    ) -> Result<Self, TubeError> {
        let finite = w_bar.iter().chain(gains.iter()).all(|v| v.is_finite())
            && dt.is_finite()
            && v_design.is_finite();
        if !finite || dt <= 0.0 {
            return Err(TubeError("non-finite parameters".into()));
        }
        let [k_x, k_y, k_theta] = gains;
        let k = [[-k_x, 0.0, 0.0], [0.0, -k_y * v_design, -k_theta]];
        let wxy = w_bar[0].abs().hypot(w_bar[1].abs());
        let wb = [wxy, wxy, w_bar[2].abs()];
        // Modal coordinates of the lateral/heading block at the design point.
        let m0 = closed_loop(v_design, 0.0, dt, integrator, &k);
        let (a, b, c, d) = (m0[1][1], m0[1][2], m0[2][1], m0[2][2]);
        let tr = a + d;
        let disc = tr * tr / 4.0 - (a * d - b * c);
        if disc <= 0.0 || b.abs() < 1e-12 {
            return Err(TubeError(
                "the design-point poles must be real and distinct".into(),
            ));
        }
        let (l1, l2) = (tr / 2.0 + disc.sqrt(), tr / 2.0 - disc.sqrt());
        let v = [[1.0, 0.0, 0.0], [0.0, b, b], [0.0, l1 - a, l2 - a]];
        let t = inv3(&v).ok_or_else(|| TubeError("singular modal basis".into()))?;
        // |T A_cl V| over a grid of the certified nominal inputs.
        let mut family = Vec::new();
        let nv = 6;
        let nw = 8;
        for iv in 0..=nv {
            let vv = v_range[0] + (v_range[1] - v_range[0]) * iv as f64 / nv as f64;
            for iw in 0..=nw {
                let w = -omega_cert + 2.0 * omega_cert * iw as f64 / nw as f64;
                let m = mul3(&mul3(&t, &closed_loop(vv, w, dt, integrator, &k)), &v);
                family.push(m.map(|row| row.map(f64::abs)));
            }
        }
        let wz = abs_mul(&t, &wb);
        let mut h = wz;
        let mut converged = false;
        for _ in 0..5000 {
            let mut next = [0.0f64; 3];
            for m in &family {
                let mh = abs_mul(m, &h);
                for r in 0..3 {
                    next[r] = next[r].max(mh[r] + wz[r]);
                }
            }
            let change = (0..3).map(|r| (next[r] - h[r]).abs()).fold(0.0, f64::max);
            h = next;
            if !h.iter().all(|v| v.is_finite()) || h.iter().any(|v| *v > 1e3) {
                break;
            }
            if change <= 1e-13 * (1.0 + h.iter().fold(0.0f64, |a, b| a.max(*b))) {
                converged = true;
                break;
            }
        }
        if !converged {
            return Err(TubeError(
                "the error dynamics are not contractive for these gains".into(),
            ));
        }
        // Inflate the fixed point slightly so that it is strictly invariant.
        let h_modal = h.map(|v| v * 1.01);
        let h_body = abs_mul(&v, &h_modal);
        let r_p = h_body[0].hypot(h_body[1]);
        let h_theta = h_body[2];
        let mut tube = Self {
            k_x,
            k_y,
            k_theta,
            v_design,
            v_low: v_range[0],
            omega_cert,
            modal: t,
            h_modal,
            h_body,
            r_p,
            r_c: r_p,
            h_theta,
            du: [k_x * r_p, k_y * v_design * r_p + k_theta * h_theta],
            omni: None,
        };
        tube.r_c = tube.between_samples(wxy, dt, integrator, v_range);
        Ok(tube)
    }

    /// The unicycle's position error between two samples, r_c: the largest
    /// ‖p(t) − p̄(t)‖ + (t/dt)‖w̄_xy‖ over t ∈ (0, dt) for a period that starts with the
    /// error Stage 2 allows, (18a): ‖e_p‖ ≤ r_p, |e_θ| ≤ h_θ (the boundary of that set,
    /// 32 directions × e_θ ∈ {−h_θ, 0, h_θ}), nominal inputs on a grid of
    /// v̄ ∈ [0, v_max], |ω̄| ≤ ω_c, true and nominal robots driven by the nonlinear model
    /// under the held inputs (the true one by ū + K e); at least r_p. The disturbance of
    /// a period enters linearly in t, as the fleet tools' continuous check spreads it.
    ///
    /// Why it exceeds r_p: Stage 2 re-anchors into the disc-and-interval set that
    /// bounds H, not into H itself; from that set's heading extremes the true robot drifts sideways at v̄ sin e_θ
    /// for part of the period before K turns it back, so mid-period the error grows
    /// past r_p (17.5 mm against r_p = 13.3 mm for the paper's figures) and is back
    /// within r_p at the next sample.
    fn between_samples(&self, wxy: f64, dt: f64, integrator: Integrator, v_range: [f64; 2]) -> f64 {
        let (na, nv, nw, nt) = (32, 6, 8, 20);
        let mut worst = self.r_p;
        for ia in 0..na {
            let a = std::f64::consts::TAU * ia as f64 / na as f64;
            for sign in [-1.0, 0.0, 1.0] {
                // Nominal at the origin heading 0: body and world frames agree.
                let x = [self.r_p * a.cos(), self.r_p * a.sin(), sign * self.h_theta];
                let du = self.feedback(&x, &[0.0; 3]);
                for iv in 0..=nv {
                    let v = v_range[1] * iv as f64 / nv as f64;
                    for iw in 0..=nw {
                        let w = -self.omega_cert + 2.0 * self.omega_cert * iw as f64 / nw as f64;
                        let u = [v + du[0], w + du[1]];
                        for it in 1..nt {
                            let h = dt * it as f64 / nt as f64;
                            let p = crate::model::step(&x, &u, h, integrator);
                            let q = crate::model::step(&[0.0; 3], &[v, w], h, integrator);
                            let d = (p[0] - q[0]).hypot(p[1] - q[1]) + wxy * it as f64 / nt as f64;
                            worst = worst.max(d);
                        }
                    }
                }
            }
        }
        worst
    }

    /// The body-frame error e of true state `x` relative to nominal `nominal`.
    pub fn error(x: &State, nominal: &State) -> State {
        let (s, c) = nominal[2].sin_cos();
        let (dx, dy) = (x[0] - nominal[0], x[1] - nominal[1]);
        [
            c * dx + s * dy,
            -s * dx + c * dy,
            wrap_angle(x[2] - nominal[2]),
        ]
    }

    /// The unicycle's ancillary correction K(x, x̄) of eq. (9) (not saturated; v_y = 0).
    pub fn feedback(&self, x: &State, nominal: &State) -> Input {
        let e = Self::error(x, nominal);
        [
            -self.k_x * e[0],
            -self.k_y * self.v_design * e[1] - self.k_theta * e[2],
            0.0,
        ]
    }

    /// The unicycle's control law (19): sat_U(ū + K(x, x̄)), with
    /// U = `v_bounds` × `omega_bounds`.
    pub fn control(
        &self,
        x: &State,
        nominal: &State,
        u_nominal: &Input,
        v_bounds: [f64; 2],
        omega_bounds: [f64; 2],
    ) -> Input {
        let du = self.feedback(x, nominal);
        saturate(
            [u_nominal[0] + du[0], u_nominal[1] + du[1], 0.0],
            v_bounds,
            omega_bounds,
        )
    }

    /// Control law (19) of either model, saturated into `u_set`: the unicycle's
    /// [`Tube::control`] (its box), or the omni robot's [`OmniLaw::control`].
    pub fn control_in(
        &self,
        x: &State,
        nominal: &State,
        u_nominal: &Input,
        u_set: &InputSet,
    ) -> Input {
        match &self.omni {
            None => self.control(x, nominal, u_nominal, u_set.boxes[0], u_set.boxes[1]),
            Some(law) => u_set.saturate(law.control(x, nominal, u_nominal)),
        }
    }
}

/// Clamps a unicycle's input into U; non-finite components become 0 clamped into U; v_y
/// is 0.
pub fn saturate(u: Input, v_bounds: [f64; 2], omega_bounds: [f64; 2]) -> Input {
    let c = |v: f64, b: [f64; 2]| {
        let v = if v.is_finite() { v } else { 0.0 };
        v.max(b[0]).min(b[1])
    };
    [c(u[0], v_bounds), c(u[1], omega_bounds), 0.0]
}

fn closed_loop(v: f64, w: f64, dt: f64, integ: Integrator, k: &[[f64; 3]; 2]) -> [[f64; 3]; 3] {
    let (_, a, b) = discretise(&Unicycle, &[0.0, 0.0, 0.0], &[v, w], dt, integ);
    let mut m = a;
    for r in 0..3 {
        for c in 0..3 {
            m[r][c] += b[r][0] * k[0][c] + b[r][1] * k[1][c];
        }
    }
    // The next body frame is rotated by ω̄·dt.
    let (s, c) = (w * dt).sin_cos();
    let mut out = m;
    for col in 0..3 {
        out[0][col] = c * m[0][col] + s * m[1][col];
        out[1][col] = -s * m[0][col] + c * m[1][col];
    }
    out
}

fn mul3(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for r in 0..3 {
        for c in 0..3 {
            m[r][c] = (0..3).map(|i| a[r][i] * b[i][c]).sum();
        }
    }
    m
}

/// |M|·h for h ≥ 0.
fn abs_mul(m: &[[f64; 3]; 3], h: &[f64; 3]) -> [f64; 3] {
    let mut o = [0.0; 3];
    for r in 0..3 {
        o[r] = (0..3).map(|c| m[r][c].abs() * h[c]).sum();
    }
    o
}

fn inv3(m: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let [[a, b, c], [d, e, f], [g, h, i]] = *m;
    let det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g);
    if !det.is_finite() || det.abs() < 1e-300 {
        return None;
    }
    Some([
        [
            (e * i - f * h) / det,
            -(b * i - c * h) / det,
            (b * f - c * e) / det,
        ],
        [
            -(d * i - f * g) / det,
            (a * i - c * g) / det,
            -(a * f - c * d) / det,
        ],
        [
            (d * h - e * g) / det,
            -(a * h - b * g) / det,
            (a * e - b * d) / det,
        ],
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::step;

    struct Lcg(u64);
    impl Lcg {
        fn unit(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        }
    }

    fn paper_tube() -> Tube {
        Tube::design([1e-3, 1e-3, 5e-4], 0.2, 0.5, Integrator::Rk4)
            .unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn the_radius_between_samples_covers_the_true_arc() {
        let t = paper_tube();
        assert!(t.r_c >= t.r_p && t.r_c < 1.5 * t.r_p, "{} {}", t.r_c, t.r_p);
        // Random errors in the set (18a) allows, nominal inputs in the certified
        // region: the true robot's arc (held input ū + K e, RK4) stays within r_c of the
        // nominal's at every point of the period, and r_p alone is not enough.
        let mut rng = Lcg(3);
        let mut beyond_rp = 0.0f64;
        for _ in 0..4000 {
            let (a, r) = (
                std::f64::consts::PI * rng.unit(),
                t.r_p * rng.unit().abs().sqrt(),
            );
            let e = [r * a.cos(), r * a.sin(), t.h_theta * rng.unit()];
            let v = 0.5 * (0.5 + 0.5 * rng.unit());
            let w = t.omega_cert * rng.unit();
            let du = t.feedback(&e, &[0.0; 3]);
            for i in 1..40 {
                let h = 0.2 * i as f64 / 40.0;
                let p = step(&e, &[v + du[0], w + du[1]], h, Integrator::Rk4);
                let q = step(&[0.0; 3], &[v, w], h, Integrator::Rk4);
                let d = (p[0] - q[0]).hypot(p[1] - q[1]);
                assert!(d <= t.r_c + 1e-9, "{d} > r_c {}", t.r_c);
                beyond_rp = beyond_rp.max(d - t.r_p);
            }
        }
        assert!(beyond_rp > 0.0, "no arc left r_p: r_c would not be needed");
    }

    #[test]
    fn paper_tube_is_small_and_consistent() {
        let t = paper_tube();
        assert!(t.r_p > 0.0 && t.r_p < 0.02, "{t:?}");
        assert!(t.h_theta > 0.0 && t.h_theta < 0.3, "{t:?}");
        assert!(t.du[0] < 0.1 && t.du[1] < 3.0, "{t:?}");
    }

    /// The body-frame box is invariant for the true (nonlinear, RK4) closed loop with the
    /// saturated law, for sampled errors in the box (vertices and interior), sampled
    /// nominal inputs in the certified region and sampled disturbances.
    #[test]
    fn box_is_invariant_on_the_nonlinear_closed_loop() {
        let t = paper_tube();
        let mut rng = Lcg(42);
        let wb = [1e-3, 1e-3, 5e-4];
        let mut worst = 0.0f64;
        for trial in 0..20_000 {
            let th = std::f64::consts::PI * rng.unit();
            let nominal = [rng.unit(), rng.unit(), th];
            let v_hi = 0.5 - t.du[0];
            let v = t.v_low + (v_hi - t.v_low) * (0.5 + 0.5 * rng.unit());
            let w = t.omega_cert * rng.unit();
            // Error in the box: vertices for the first trials, then interior points.
            let e: [f64; 3] = if trial < 8 {
                [
                    if trial & 1 == 0 { 1.0 } else { -1.0 },
                    if trial & 2 == 0 { 1.0 } else { -1.0 },
                    if trial & 4 == 0 { 1.0 } else { -1.0 },
                ]
            } else {
                [rng.unit(), rng.unit(), rng.unit()]
            };
            let z = [
                e[0] * t.h_modal[0],
                e[1] * t.h_modal[1],
                e[2] * t.h_modal[2],
            ];
            let vinv = inv3(&t.modal).unwrap_or_else(|| panic!("singular"));
            let e: [f64; 3] = std::array::from_fn(|r| (0..3).map(|c| vinv[r][c] * z[c]).sum());
            let (s, c) = th.sin_cos();
            let x = [
                nominal[0] + c * e[0] - s * e[1],
                nominal[1] + s * e[0] + c * e[1],
                th + e[2],
            ];
            let u = t.control(&x, &nominal, &[v, w, 0.0], [0.0, 0.5], [-6.3, 6.3]);
            let d = [wb[0] * rng.unit(), wb[1] * rng.unit(), wb[2] * rng.unit()];
            let xt = step(&x, &u, 0.2, Integrator::Rk4);
            let xt = [xt[0] + d[0], xt[1] + d[1], xt[2] + d[2]];
            let xn = step(&nominal, &[v, w], 0.2, Integrator::Rk4);
            let e1 = Tube::error(&xt, &xn);
            let z1: [f64; 3] = std::array::from_fn(|r| (0..3).map(|c| t.modal[r][c] * e1[c]).sum());
            for r in 0..3 {
                worst = worst.max(z1[r].abs() / t.h_modal[r]);
            }
            // The world-frame position error stays within the radius used in (18a).
            assert!(e1[0].hypot(e1[1]) <= t.r_p);
        }
        assert!(worst <= 1.0, "error left the box: {worst}");
    }

    #[test]
    fn saturation_keeps_inputs_in_u() {
        let u = saturate([0.7, f64::NAN, 0.0], [0.0, 0.5], [-1.0, 1.0]);
        assert_eq!(u, [0.5, 0.0, 0.0]);
        let u = saturate([-0.1, -3.0, 0.0], [0.0, 0.5], [-1.0, 1.0]);
        assert_eq!(u, [0.0, -1.0, 0.0]);
    }
}
