//! The tube of the three-wheel omnidirectional robot ([`crate::model::Omni3`]): its
//! ancillary law K (eq. 9), the invariant set H (Assumption 2) and the tightening
//! Û = U ⊖ ΔU (eq. 12). The unicycle's is in [`crate::tube`]; both fill a [`Tube`].
//!
//! # The discrete model
//! With the body velocities v = (v_x, v_y) and ω held over the period h, the position
//! moves by Δp = R(θ) M(ω) v, where M(ω) = m(ω) R(φ(ω)) is a scalar times a rotation
//! that depends on ω and the integrator only:
//! - exact: m = 2 sin(ωh/2)/ω, φ = ωh/2;
//! - RK4 (every RK4 stage sees the same v; stages 2 and 3 the same heading): Simpson's
//!   rule on the exact integral, m = h(2 + cos(ωh/2))/3, φ = ωh/2;
//! - Euler: m = h, φ = 0;
//!
//! and θ⁺ = θ + hω in all three. m(ω) ≥ h/3 > 0, so M(ω) is invertible.
//!
//! # The law
//! The robot is fully actuated, so the error can be cancelled exactly for the discrete
//! model the plant and the prediction share. With the nominal x̄ = (p̄, θ̄), nominal input
//! ū = (v̄, ω̄) and true state x = (p, θ), e_p = p − p̄ (world frame),
//! e_θ = wrap(θ − θ̄):
//!
//! ω = ω̄ − k_θ e_θ,   v = M(ω)⁻¹ R(θ)ᵀ [R(θ̄) M(ω̄) v̄ − k_p h e_p],
//!
//! the body-frame rotation R(θ)ᵀ R(θ̄) taking the nominal's displacement into the true
//! robot's frame. Then, for any additive disturbance w (the simulator's plant),
//!
//! e_p⁺ = (1 − k_p h) e_p + w_p,   e_θ⁺ = (1 − k_θ h) e_θ + w_θ
//!
//! exactly (not a linearisation), for every nominal input, as long as u is not saturated.
//!
//! # H
//! With λ_p = 1 − k_p h and λ_θ = 1 − k_θ h in [0, 1), the disc ‖e_p‖ ≤ r_p and the
//! interval |e_θ| ≤ h_θ with r_p = ‖w̄_xy‖/(k_p h), h_θ = w̄_θ/(k_θ h) are invariant:
//! λ r + w̄ = r. (They are the minimal ones for these gains; k h = 1 would make H the
//! disturbance set itself.) Default gains k_p = k_θ = 0.5/h (λ = ½: half the error is
//! removed per period): r_p = 2‖w̄_xy‖, h_θ = 2w̄_θ (2.8 mm and 1 mrad for the paper's
//! w̄, against the unicycle's 13 mm and 0.18 rad). A deadbeat law would halve them but
//! hands a measured state's whole noise to the wheels each period.
//! Stage 2 uses H as it is: the disc in (18a) and the heading interval, obstacles,
//! workspace and robots tightened by r_p.
//!
//! # ΔU and Û
//! u − ū = (δv, δω): |δω| ≤ k_θ h_θ = Δω, and
//! δv = ρ R(β) v̄ − v̄ − k_p h M(ω)⁻¹ R(θ)ᵀ e_p with ρ = m(ω̄)/m(ω) and
//! β = φ(ω̄) − φ(ω) − e_θ, so
//! ‖δv‖ ≤ (|ρ − 1| + |β|) v_max + ‖w̄_xy‖/m_min = Δv,
//! where v_max is the largest speed in U, m_min = min m(ω) over U's turn rates,
//! |ρ − 1| ≤ (h²/6) Δω / m_min (RK4; 0 for Euler: |dm/dω| ≤ h²/6) and |β| ≤ h_θ |1 − k_θ h/2|
//! (RK4: φ(ω̄) − φ(ω) = k_θ h e_θ/2; Euler: |β| ≤ h_θ). A wheel row |aᵀu| ≤ r ω_max has
//! a = (−sin α, L, cos α), so |aᵀ(u − ū)| ≤ Δv + L Δω: Û is U with the box sides of v_x
//! and v_y moved in by Δv, those of ω by Δω, and the wheel rows by Δv + L Δω
//! (`Controller::new`). For ū ∈ Û and x − x̄ ∈ H the applied input is in U, the law is
//! exact, and the error stays in H: the tube holds for every nominal input, with no
//! certified region (unlike the unicycle's, which excludes slow nominals).
//!
//! As for the unicycle, Stage 2 re-anchors at the measured state every tick (18a), so
//! safety never rests on the invariance; it buys recursive feasibility. The applied
//! input is still saturated into U ([`crate::model::InputSet::saturate`], scaling
//! towards 0) for states outside H.

use crate::model::{nearest_angle, wrap_angle, Input, InputSet, Integrator, Omni3, State};
use crate::tube::{Tube, TubeError};

/// Default k·h of both loops of the omni law: λ = 1 − k h = ½.
pub const OMNI_GAIN_DT: f64 = 0.5;

/// The omnidirectional robot's ancillary law (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OmniLaw {
    /// Position gain k_p \[1/s\].
    pub k_p: f64,
    /// Heading gain k_θ \[1/s\].
    pub k_theta: f64,
    /// Sampling period h \[s\].
    pub dt: f64,
    /// The discretisation the plant and the prediction share.
    pub integrator: Integrator,
    /// How far the wheel rows are tightened: Δv + L Δω \[m/s\].
    pub wheel_margin: f64,
}

impl OmniLaw {
    /// m(ω) and φ(ω) of Δp = R(θ) m R(φ) v for this integrator.
    fn displacement(&self, w: f64) -> (f64, f64) {
        let h = self.dt;
        match self.integrator {
            Integrator::Rk4 => (h * (2.0 + (0.5 * w * h).cos()) / 3.0, 0.5 * w * h),
            Integrator::Euler => (h, 0.0),
        }
    }

    /// The unsaturated input of the law for true state `x`, nominal state `nominal` and
    /// nominal input `u_nominal` (`[v_x, ω, v_y]`).
    pub fn control(&self, x: &State, nominal: &State, u_nominal: &Input) -> Input {
        let e_th = wrap_angle(x[2] - nominal[2]);
        let w = u_nominal[1] - self.k_theta * e_th;
        // World displacement of the nominal, less the position correction.
        let (mb, pb) = self.displacement(u_nominal[1]);
        let (s, c) = (nominal[2] + pb).sin_cos();
        let (vx, vy) = (u_nominal[0], u_nominal[2]);
        let g = self.k_p * self.dt;
        let d = [
            mb * (c * vx - s * vy) - g * (x[0] - nominal[0]),
            mb * (s * vx + c * vy) - g * (x[1] - nominal[1]),
        ];
        // v = M(ω)⁻¹ R(θ)ᵀ d = R(−(θ + φ)) d / m.
        let (m, p) = self.displacement(w);
        let th = nearest_angle(x[2], nominal[2]);
        let (s, c) = (th + p).sin_cos();
        [(c * d[0] + s * d[1]) / m, w, (-s * d[0] + c * d[1]) / m]
    }
}

impl Tube {
    /// The omni robot's tube for disturbance bound `w_bar`, sampling period `dt`, the
    /// robot `model` and its input set `u_set` (U), with the default gains
    /// k_p = k_θ = [`OMNI_GAIN_DT`]/h.
    ///
    /// # Errors
    /// [`TubeError`] for non-finite or non-positive parameters.
    pub fn design_omni(
        w_bar: [f64; 3],
        dt: f64,
        integrator: Integrator,
        model: &Omni3,
        u_set: &InputSet,
    ) -> Result<Self, TubeError> {
        Self::omni_with_gains(
            w_bar,
            dt,
            integrator,
            model,
            u_set,
            [OMNI_GAIN_DT / dt, OMNI_GAIN_DT / dt],
        )
    }

    /// [`Tube::design_omni`] with explicit gains `[k_p, k_θ]` (each k·h in (0, 1]).
    ///
    /// # Errors
    /// [`TubeError`] for non-finite parameters or a gain outside (0, 1/h].
    pub fn omni_with_gains(
        w_bar: [f64; 3],
        dt: f64,
        integrator: Integrator,
        model: &Omni3,
        u_set: &InputSet,
        gains: [f64; 2],
    ) -> Result<Self, TubeError> {
        let [k_p, k_theta] = gains;
        let finite = w_bar.iter().chain(gains.iter()).all(|v| v.is_finite())
            && dt.is_finite()
            && model.base_radius.is_finite();
        if !finite || dt <= 0.0 {
            return Err(TubeError("non-finite parameters".into()));
        }
        if !(k_p * dt > 0.0 && k_p * dt <= 1.0 && k_theta * dt > 0.0 && k_theta * dt <= 1.0) {
            return Err(TubeError("the omni gains need 0 < k·h ≤ 1".into()));
        }
        let wxy = w_bar[0].abs().hypot(w_bar[1].abs());
        let r_p = wxy / (k_p * dt);
        let h_theta = w_bar[2].abs() / (k_theta * dt);
        let dw = k_theta * h_theta;
        let w_abs = u_set.boxes[1][0].abs().max(u_set.boxes[1][1].abs());
        let (m_min, rho, beta) = match integrator {
            Integrator::Rk4 => {
                let m_min = dt * (2.0 + (0.5 * w_abs * dt).min(std::f64::consts::PI).cos()) / 3.0;
                (
                    m_min,
                    dt * dt / 6.0 * dw / m_min,
                    h_theta * (1.0 - 0.5 * k_theta * dt).abs(),
                )
            }
            Integrator::Euler => (dt, 0.0, h_theta),
        };
        let v_max = u_set.max_speed();
        let dv = (rho + beta) * v_max + wxy / m_min;
        let law = OmniLaw {
            k_p,
            k_theta,
            dt,
            integrator,
            wheel_margin: dv + model.base_radius.abs() * dw,
        };
        Ok(Self {
            k_x: k_p,
            k_y: 0.0,
            k_theta,
            v_design: 0.0,
            v_low: 0.0,
            omega_cert: w_abs,
            modal: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            h_modal: [r_p, r_p, h_theta],
            h_body: [r_p, r_p, h_theta],
            r_p,
            // The omni robot's world-frame error is (1 − k_p t) e_k + t w over the
            // period: within r_p throughout (module docs).
            r_c: r_p,
            h_theta,
            du: [dv, dw],
            omni: Some(law),
        })
    }

    /// Û = U ⊖ ΔU for this tube (the omni robot's rule of the module docs; a unicycle
    /// keeps v̂_min = v_min, see [`crate::tube`]). Every side keeps u = 0 inside.
    pub fn tightened(&self, u_set: &InputSet) -> InputSet {
        let [dv, dw] = self.du;
        let side = |b: [f64; 2], d: f64| [(b[0] + d).min(0.0), (b[1] - d).max(0.0)];
        match &self.omni {
            None => InputSet {
                boxes: [
                    [
                        u_set.boxes[0][0],
                        (u_set.boxes[0][1] - dv).max(u_set.boxes[0][0]),
                    ],
                    side(u_set.boxes[1], dw),
                    u_set.boxes[2],
                ],
                rows: u_set.rows.clone(),
            },
            Some(law) => InputSet {
                boxes: [
                    side(u_set.boxes[0], dv),
                    side(u_set.boxes[1], dw),
                    side(u_set.boxes[2], dv),
                ],
                rows: u_set
                    .rows
                    .iter()
                    .map(|(a, b)| (*a, (b - law.wheel_margin).max(0.0)))
                    .collect(),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::RobotModel;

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

    fn omni() -> Omni3 {
        Omni3 {
            wheel_radius: 0.03,
            base_radius: 0.15,
            wheel_speed_max: 20.0,
        }
    }

    /// The paper's disturbance and bounds: H is a few millimetres, ΔU a few mm/s.
    #[test]
    fn paper_omni_tube_is_small() {
        let m = RobotModel::Omni3(omni());
        let u = m.input_set([-0.5, 0.5], [-std::f64::consts::TAU, std::f64::consts::TAU]);
        let t = Tube::design_omni([1e-3, 1e-3, 5e-4], 0.2, Integrator::Rk4, &omni(), &u)
            .unwrap_or_else(|e| panic!("{e}"));
        assert!((t.r_p - 2.0 * 2f64.sqrt() * 1e-3).abs() < 1e-12, "{t:?}");
        assert!((t.h_theta - 1e-3).abs() < 1e-12, "{t:?}");
        assert!(t.du[0] < 0.01 && t.du[1] < 0.01, "{t:?}");
        assert!(
            Tube::omni_with_gains([0.0; 3], 0.2, Integrator::Rk4, &omni(), &u, [6.0, 1.0]).is_err()
        );
    }

    /// For sampled errors in H (boundary and interior), nominal inputs in Û (vertices of
    /// the wheel polytope included), headings and disturbances: the applied input is in
    /// U without saturation and the next error is in H, for the nonlinear RK4 and Euler
    /// models.
    #[test]
    fn h_is_invariant_and_u_stays_in_u() {
        let m = RobotModel::Omni3(omni());
        let w_bar = [1e-3, 1e-3, 5e-4];
        let u_set = m.input_set([-0.5, 0.5], [-std::f64::consts::TAU, std::f64::consts::TAU]);
        let mut rng = Lcg(7);
        for integ in [Integrator::Rk4, Integrator::Euler] {
            let t = Tube::design_omni(w_bar, 0.2, integ, &omni(), &u_set)
                .unwrap_or_else(|e| panic!("{e}"));
            let law = t.omni.unwrap_or_else(|| panic!("no omni law"));
            let u_hat = t.tightened(&u_set);
            let mut worst: f64 = 0.0;
            for trial in 0..50_000 {
                // A nominal input in Û: random, scaled into it (often onto its boundary).
                let mut ub = [0.5 * rng.unit(), 6.3 * rng.unit(), 0.5 * rng.unit()];
                if trial % 2 == 0 {
                    ub = ub.map(|v| v * 3.0);
                }
                let ub = u_hat.saturate(ub);
                assert!(u_hat.violation(&ub) <= 1e-12);
                let nominal = [rng.unit(), rng.unit(), 3.0 * rng.unit()];
                let (r, a) = (
                    t.r_p
                        * if trial % 3 == 0 {
                            1.0
                        } else {
                            rng.unit().abs()
                        },
                    std::f64::consts::PI * rng.unit(),
                );
                let e_th = t.h_theta * if trial % 5 == 0 { 1.0 } else { rng.unit() };
                let x = [
                    nominal[0] + r * a.cos(),
                    nominal[1] + r * a.sin(),
                    wrap_angle(nominal[2] + e_th),
                ];
                let u = law.control(&x, &nominal, &ub);
                assert!(u_set.violation(&u) <= 1e-12, "u left U: {u:?} from {ub:?}");
                let d = [
                    w_bar[0] * rng.unit(),
                    w_bar[1] * rng.unit(),
                    w_bar[2] * rng.unit(),
                ];
                let xt = m.step(&x, &u, 0.2, integ);
                let xt = [xt[0] + d[0], xt[1] + d[1], xt[2] + d[2]];
                let xn = m.step(&nominal, &ub, 0.2, integ);
                let ep = (xt[0] - xn[0]).hypot(xt[1] - xn[1]);
                let eth = wrap_angle(xt[2] - xn[2]).abs();
                worst = worst.max(ep / t.r_p).max(eth / t.h_theta);
            }
            assert!(worst <= 1.0 + 1e-9, "{integ:?}: error left H: {worst}");
        }
    }

    /// Without disturbance and from a zero error the law is the nominal input.
    #[test]
    fn zero_error_gives_the_nominal_input() {
        let m = RobotModel::Omni3(omni());
        let u_set = m.input_set([-0.5, 0.5], [-6.0, 6.0]);
        let t = Tube::design_omni([1e-3; 3], 0.2, Integrator::Rk4, &omni(), &u_set)
            .unwrap_or_else(|e| panic!("{e}"));
        let law = t.omni.unwrap_or_else(|| panic!("no omni law"));
        let x = [0.3, 0.2, 2.0];
        let ub = [0.2, -1.5, 0.1];
        let u = law.control(&x, &x, &ub);
        for c in 0..3 {
            assert!((u[c] - ub[c]).abs() < 1e-12, "{u:?}");
        }
    }
}
