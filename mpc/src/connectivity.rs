//! Connectivity: configured pairs of robots stay within ξ of each other
//! ([`crate::Connectivity`], scenario key `connectivity`; the paper's case study 2 asks
//! ‖q_i − q_j‖ ≤ ξ for the neighbours of a chain).
//!
//! # The argument
//! Like the separation rows ([`crate::coupling`]), the constraint is split between the
//! two robots of a pair from data both hold: the two plans p̄_i, p̄_j they published at
//! the previous tick. At each step κ = 0..N of this tick, with c_κ the midpoint of p̄_i
//! and p̄_j at time k + κ, each robot keeps its nominal within ρ of c_κ (a second-order
//! cone in Stage 2 and in DMPC, κ ≥ 1 there since its x₀ is the measured state, sharing
//! the safety slack: a tick that needs it falls back).
//!
//! **Invariant.** Write D(t) for the distance at time t of the two plans a pair has
//! published at a tick (each held at its last point past its horizon). If D ≤ 2ρ at
//! every t of the previous tick's plans, it is so for this tick's:
//! - both solve: each new plan is within ρ of c, so they are within 2ρ;
//! - one solves, the other falls back: the fallback publishes its shifted previous plan
//!   p̄_i, which is ‖p̄_i − p̄_j‖/2 ≤ ρ from every c_κ, and the solved plan is within ρ
//!   of c_κ: 2ρ again;
//! - both fall back: the two previous plans, shifted.
//!
//! When the previous plans are farther apart than 2ρ (a start put them there), the
//! radius is that half-distance instead: the pair does not drift further apart, and the
//! cones stay feasible (the shifted plan meets them).
//!
//! **From plans to robots.** With ρ = ξ/2 − e − `ROLLOUT_TOL` − σ the true positions are
//! within ξ − 2σ at the samples: each is within e of its published nominal and the
//! rollout within `ROLLOUT_TOL` of the cone. For DI-DTMPC e = r_p (the tube, (18a); the
//! control law (19) holds it on a fallback too, since the shifted inputs are in Û). For
//! DMPC, which has no tube and plans from the measured state, e = ‖w̄_xy‖: after a solved
//! tick the true position at the next sample is one step of disturbance from the plan.
//! σ = ½ v_max h tan(min(ω_max h/4, π/4)) bounds how far a robot's arc in one period
//! leaves the chord between its two samples (the sagitta of an arc of at most v_max h
//! turning by at most ω_max h), and between two chords traversed at constant rate the
//! distance is at most the larger end (it is convex in time), so the pair is within ξ
//! in continuous time too.
//!
//! **What both robots must hold.** The invariant needs both robots to use the same p̄_i
//! and p̄_j. So a robot solves only when it holds its partner's plan of the previous tick
//! (the [`NeighbourRole::Cooperative`] role); a late partner (its previous plan did not
//! arrive, [`NeighbourRole::Late`]) or none makes the tick hold its course
//! (`FallbackReason::NeighbourLate`), which is one of the cases above whatever the
//! partner does. Solving against the late partner's older plan would not be: the partner
//! solves around the midpoint of the plan it really published, this robot around another
//! one, and the pair could drift apart by half of what the partner's plans moved in
//! between. Likewise a robot's own previous plan must be the one its partners hold: a
//! robot without one at a tick k > 0 has announced a stationary plan at an earlier tick
//! (the agents' and the lossy simulator's tick 0, an agent after a restart or an e-stop
//! release) from a pose it has since left by the disturbance, and holds its course once,
//! publishing where it is. At k = 0 (the lock-step simulator without loss) there is no
//! earlier plan: the previous plans are the stationary starts every robot holds.
//!
//! # What is not covered
//! - A DMPC fallback follows its shifted plan open loop (no tube): each consecutive
//!   fallback tick adds up to one more step of disturbance (and the turn of its heading
//!   error) to e. The lock-step runs of the connectivity files without loss have none.
//! - A fallback that brakes before a neighbour row (`brake_before_conflict`) stops short
//!   of the plan its partner planned against. The shifted plan keeps the rows of
//!   cooperative and late neighbours by construction, so this happens only before an
//!   obstacle-role neighbour (a silent or gone robot) or within the brake's 1 mm rounding.
//! - The obstacle guard on DI-DTMPC's applied input (`Controller::clear_arc`) slows a
//!   robot whose command's arc would cut into an obstacle's margin: it then falls behind
//!   its nominal by more than r_p. It acts only near obstacles; the connectivity files
//!   have none.
//! - A partner that is silent or gone (obstacle role): the cones use the point where it
//!   is held, assuming it stands there; a robot that lost its tracking
//!   (`Controller::tracking_lost`) publishes a plan at its measured state. Each is
//!   outside the assumptions of the argument (a live, tracking partner).

use crate::config::ControllerKind;
use crate::controller::Controller;
use crate::coupling::{Neighbour, NeighbourRole};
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
        // How far the true position is from the published nominal at a sample.
        let e = match self.cfg.kind {
            ControllerKind::DiDtmpc => self.tube.r_p,
            ControllerKind::Dmpc => self.cfg.disturbance[0].hypot(self.cfg.disturbance[1]),
        };
        Some(0.5 * c.max_distance - e - ROLLOUT_TOL - sigma)
    }

    /// Fills the connectivity cones of tick `k`; returns the partners for which the tick
    /// holds its course (the module docs, "What both robots must hold"): those of which
    /// no plan of the previous tick is held, and all of them when this robot has no
    /// previous plan of its own after tick 0.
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
            _ if k > 0 => return self.conn_partners.clone(),
            _ => Plan::stationary(k, *x, n),
        };
        let slots = self.conn_partners.len();
        let mut missing = Vec::new();
        for (slot, id) in self.conn_partners.clone().into_iter().enumerate() {
            let usable = |nb: &&Neighbour<'_>| nb.id == id && nb.plan.is_finite();
            let of_id = || neighbours.iter().filter(usable);
            // A punctual partner; else one that stands still where it is held (silent
            // or gone, and not also late); a late one, or none, holds the tick.
            let partner = of_id()
                .find(|nb| nb.role == NeighbourRole::Cooperative)
                .or_else(|| {
                    let late = of_id().any(|nb| matches!(nb.role, NeighbourRole::Late { .. }));
                    of_id()
                        .find(|nb| matches!(nb.role, NeighbourRole::Obstacle { .. }))
                        .filter(|_| !late)
                });
            let Some(nb) = partner else {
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
    use crate::tick::{FallbackReason, TickStatus};
    use crate::{Controller, ControllerKind};

    fn omni() -> RobotModel {
        RobotModel::Omni3(Omni3 {
            wheel_radius: 0.03,
            base_radius: 0.15,
            wheel_speed_max: 20.0,
        })
    }

    fn pair_config(kind: ControllerKind) -> crate::ControllerConfig {
        ControllerConfig::builder()
            .kind(kind)
            .model(omni())
            .v_bounds([-0.5, 0.5])
            .workspace([[-0.5, -0.5], [3.0, 2.0]])
            .max_neighbours(1)
            .connectivity(Some(Connectivity {
                max_distance: 1.1,
                pairs: vec![[1, 2]],
            }))
            .build()
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// Robot 1 solves against a punctual partner, holds its course (publishing its
    /// shifted previous plan) when the partner's plan of the previous tick is late, and
    /// holds at its first tick after an announcement (no plan of its own, k > 0).
    #[test]
    fn a_late_partner_or_no_own_plan_holds_the_tick() {
        for kind in [ControllerKind::DiDtmpc, ControllerKind::Dmpc] {
            let cfg = pair_config(kind);
            let x: State = [0.0, 0.0, 0.0];
            let partner = Plan::stationary(0, [1.0, 0.0, 0.0], cfg.horizon());
            let nb = |role| {
                [Neighbour {
                    id: 2,
                    plan: &partner,
                    role,
                }]
            };
            let mut ctl =
                Controller::new(&cfg, 1, [2.0, 1.0, 0.0]).unwrap_or_else(|e| panic!("{e}"));
            let first = ctl.step(0, &x, &nb(NeighbourRole::Cooperative));
            assert_eq!(first.status, TickStatus::Solved, "{kind:?}");
            // Where the plan has it at tick 1 (no disturbance).
            let x1 = first.plan.state_at(1);
            let late = ctl.step(1, &x1, &nb(NeighbourRole::Late { extra_margin: 0.1 }));
            assert_eq!(
                late.status,
                TickStatus::Fallback(FallbackReason::NeighbourLate),
                "{kind:?}"
            );
            assert_eq!(late.plan, first.plan.shifted(1), "{kind:?}");

            let mut fresh =
                Controller::new(&cfg, 1, [2.0, 1.0, 0.0]).unwrap_or_else(|e| panic!("{e}"));
            let out = fresh.step(1, &x, &nb(NeighbourRole::Cooperative));
            assert_eq!(
                out.status,
                TickStatus::Fallback(FallbackReason::NeighbourLate),
                "{kind:?}"
            );
            assert_eq!(out.plan, Plan::stationary(1, x, cfg.horizon()), "{kind:?}");
        }
    }

    /// ρ leaves room for what separates the true robot from its published nominal: the
    /// tube r_p for DI-DTMPC, one step of disturbance ‖w̄_xy‖ for DMPC.
    #[test]
    fn the_radius_leaves_the_tube_or_one_step_of_disturbance() {
        let di = Controller::new(&pair_config(ControllerKind::DiDtmpc), 1, [0.0; 3])
            .unwrap_or_else(|e| panic!("{e}"));
        let dmpc = Controller::new(&pair_config(ControllerKind::Dmpc), 1, [0.0; 3])
            .unwrap_or_else(|e| panic!("{e}"));
        let (r_di, r_dmpc) = (
            di.connectivity_radius().unwrap_or(f64::NAN),
            dmpc.connectivity_radius().unwrap_or(f64::NAN),
        );
        let w = pair_config(ControllerKind::Dmpc).disturbance();
        assert!(di.tube.r_p > 0.0);
        assert!((r_dmpc - r_di - (di.tube.r_p - w[0].hypot(w[1]))).abs() < 1e-12);
    }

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
