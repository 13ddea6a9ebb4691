//! Connectivity: configured pairs of robots stay within ξ of each other
//! ([`crate::Connectivity`], scenario key `connectivity`; the paper's case study 2 asks
//! ‖q_i − q_j‖ ≤ ξ for the neighbours of a chain).
//!
//! # The argument
//! Like the separation rows ([`crate::coupling`]), the constraint is split between the
//! two robots of a pair from data both hold: the two previously exchanged plans p̄_i,
//! p̄_j. At each step κ = 0..N of this tick, with c_κ the midpoint of p̄_i and p̄_j at
//! time k + κ, each robot keeps its nominal within ρ of c_κ (a second-order cone in
//! Stage 2, sharing the safety slack: a tick that needs it falls back), so the new nominal
//! plans are at most 2ρ apart wherever both solve at once. With
//! ρ = ξ/2 − r_p − `ROLLOUT_TOL` − σ the true positions (each within r_p of its nominal,
//! (18a), and the rollout within `ROLLOUT_TOL` of the cone) are within ξ − 2σ at the
//! samples; σ = ½ v_max h tan(min(ω_max h/4, π/4)) bounds how far a robot's arc in one
//! period leaves the chord between its two samples (the sagitta of an arc of at most
//! v_max h turning by at most ω_max h), and between two chords traversed at constant rate
//! the distance is at most the larger end (it is convex in time), so the pair is within
//! ξ in continuous time too.
//!
//! Recursive feasibility: the shifted previous plan is at distance ‖p̄_i − p̄_j‖/2 ≤ ρ
//! from every c_κ of the next tick, so it meets the cones (and the fallback keeps them).
//! When the previous plans are farther apart than 2ρ (a start or a fallback put them
//! there), the radius is that half-distance instead: the pair does not drift further
//! apart, and the cones stay feasible.
//!
//! # What is not covered
//! A partner of which this robot holds no plan makes the tick hold its course
//! (`FallbackReason::NeighbourLate`), as a coupled neighbour with no plan does. A
//! fallback that brakes before a neighbour row (`brake_before_conflict`) does not look at
//! the cones: it stops short of what its partner planned against. A late partner plan in
//! a lossy exchange gets no special rows (unlike the separation rows): the cones use the
//! older plan as if it were the previous one.

use crate::controller::Controller;
use crate::coupling::Neighbour;
use crate::model::State;
use crate::ocp::{ConnRow, ROLLOUT_TOL};
use crate::plan::Plan;

impl Controller {
    /// The partners of robot `id` in the configured pairs, in order, each once.
    pub(crate) fn partners_of(cfg: &crate::ControllerConfig, id: u32) -> Vec<u32> {
        let mut out = Vec::new();
        if let Some(c) = &cfg.connectivity {
            for p in &c.pairs {
                let other = match (p[0] == id, p[1] == id) {
                    (true, false) => p[1],
                    (false, true) => p[0],
                    _ => continue,
                };
                if !out.contains(&other) {
                    out.push(other);
                }
            }
        }
        out
    }

    /// ρ of the module docs \[m\] (negative when ξ is too small for the tube and margins).
    pub fn connectivity_radius(&self) -> Option<f64> {
        let c = self.cfg.connectivity.as_ref()?;
        let h = self.cfg.dt;
        let w = self.cfg.omega_bounds[0]
            .abs()
            .max(self.cfg.omega_bounds[1].abs());
        let sigma = 0.5 * self.v_max * h * (0.25 * w * h).min(std::f64::consts::FRAC_PI_4).tan();
        Some(0.5 * c.max_distance - self.tube.r_p - ROLLOUT_TOL - sigma)
    }

    /// Fills the connectivity cones of tick `k`; returns the partners of which no plan is
    /// held (the tick holds its course for them).
    pub(crate) fn connectivity_rows(
        &mut self,
        k: u64,
        x: &State,
        neighbours: &[Neighbour<'_>],
    ) -> Vec<u32> {
        self.conn_rows.iter_mut().for_each(|r| *r = None);
        let Some(rho) = self.connectivity_radius() else {
            return Vec::new();
        };
        let n = self.cfg.horizon;
        let own = match self.prev.as_ref() {
            Some(p) if p.is_finite() => p.clone(),
            _ => Plan::stationary(k, *x, n),
        };
        let slots = self.conn_partners.len();
        let mut missing = Vec::new();
        for (slot, id) in self.conn_partners.clone().into_iter().enumerate() {
            let Some(nb) = neighbours
                .iter()
                .find(|nb| nb.id == id && nb.plan.is_finite())
            else {
                missing.push(id);
                continue;
            };
            for kk in 0..=n {
                let t = k + kk as u64;
                let (pi, pj) = (own.state_at(t), nb.plan.state_at(t));
                let half = 0.5 * (pi[0] - pj[0]).hypot(pi[1] - pj[1]);
                self.conn_rows[kk * slots + slot] = Some(ConnRow {
                    centre: [0.5 * (pi[0] + pj[0]), 0.5 * (pi[1] + pj[1])],
                    radius: rho.max(half),
                });
            }
        }
        missing
    }
}

#[cfg(test)]
mod tests {
    use crate::config::{Connectivity, ControllerConfig};
    use crate::coupling::{Neighbour, NeighbourRole};
    use crate::model::{Omni3, RobotModel, State};
    use crate::plan::Plan;
    use crate::Controller;

    /// Two omni robots in lock step, robot 2 ahead on a short trip and robot 1 behind on
    /// a long one: without the pair robot 1 falls 1.19 m behind robot 2 (straight lines at
    /// equal speed); with ξ = 1.1 every sample keeps the pair within ξ − 2σ and both still
    /// arrive.
    #[test]
    fn a_pair_that_would_come_apart_stays_within_xi_and_arrives() {
        let xi = 1.1;
        let omni = RobotModel::Omni3(Omni3 {
            wheel_radius: 0.03,
            base_radius: 0.15,
            wheel_speed_max: 20.0,
        });
        let run = |pairs: Option<Connectivity>| {
            let cfg = ControllerConfig::builder()
                .model(omni)
                .v_bounds([-0.5, 0.5])
                .workspace([[-0.5, -0.5], [3.0, 2.0]])
                .max_neighbours(1)
                .connectivity(pairs)
                .build()
                .unwrap_or_else(|e| panic!("{e}"));
            let starts: [State; 2] = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
            let goals: [State; 2] = [[2.0, 1.0, 0.0], [2.0, 0.0, 0.0]];
            let mut ctl: Vec<Controller> = (0..2)
                .map(|i| {
                    Controller::new(&cfg, i as u32 + 1, goals[i]).unwrap_or_else(|e| panic!("{e}"))
                })
                .collect();
            let mut x = starts;
            let mut plans: Vec<Plan> = starts
                .iter()
                .map(|s| Plan::stationary(0, *s, cfg.horizon()))
                .collect();
            let mut worst: f64 = 0.0;
            for k in 0..50u64 {
                let mut outs = Vec::new();
                for i in 0..2 {
                    let nb = [Neighbour {
                        id: 2 - i as u32,
                        plan: &plans[1 - i],
                        role: NeighbourRole::Cooperative,
                    }];
                    outs.push(ctl[i].step(k, &x[i], &nb));
                }
                for (i, o) in outs.into_iter().enumerate() {
                    x[i] = omni.step(&x[i], &o.u, cfg.dt(), cfg.integrator());
                    plans[i] = o.plan;
                }
                worst = worst.max((x[0][0] - x[1][0]).hypot(x[0][1] - x[1][1]));
            }
            let arrived =
                (0..2).all(|i| (x[i][0] - goals[i][0]).hypot(x[i][1] - goals[i][1]) < 0.05);
            (worst, arrived)
        };
        let (free, arrived) = run(None);
        assert!(
            arrived && free > 1.15,
            "unconstrained: {free} m, arrived {arrived}"
        );
        let (held, arrived) = run(Some(Connectivity {
            max_distance: xi,
            pairs: vec![[1, 2]],
        }));
        assert!(arrived, "the connected pair did not arrive");
        assert!(held <= xi, "the pair came {held} m apart");
    }
}
