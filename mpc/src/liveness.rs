//! Liveness: how a robot keeps making progress towards its goal.
//!
//! **Arrival (the stall trap)**: the shrinking terminal ball is what makes robots
//! arrive: with v ≥ 0 and these weights the bare stage cost has a local optimum a few
//! centimetres short of the goal (turning costs more than the remaining position
//! error), but p_N must reach the ball, whose radius shrinks to γ_min, at a linear
//! penalty far above that cost.
//! **Deadlocks**: symmetric encounters (antipodal swaps, the four-way crossing at the
//! central obstacle of paper-sim) stall BVC-like schemes. The symmetry breaker is
//! inside the safety argument: each cooperative pair's separating plane is rotated
//! counter-clockwise by the same angle φ(d) ≤ 0.7 rad on both sides (see
//! `Controller::tilt` for why the pairwise sum still gives the separation and why the
//! shifted plans stay feasible), so a blocked pair slides past keeping right. A robot
//! *wedged* for 1 s (no progress, a neighbour at the coupled separation, and every
//! Stage 2 needing a slack: pressed between a neighbour and an obstacle) backs off
//! for 3 ticks towards a subgoal 120° right of its goal direction
//! (`Controller::deadlock_goal`). A linear right-hand cost term is kept but off
//! (weight 0).
//! A plan that has stalled short of the goal is re-seeded with a go-to-goal rollout
//! that passes neighbours on their right-hand side; when that seed's way round an
//! obstacle is closed (the Stage 2 needs a slack), the seed that passes obstacles on
//! the other side is tried.

use crate::config::ControllerConfig;
use crate::controller::Controller;
use crate::model::{self, Input, InputSet, RobotModel, State};
use crate::ocp::{Ocp, OcpData, SqpOut};
use crate::plan::Plan;

/// Escape direction: this angle to the right of the goal direction [rad] (120°: back
/// off and turn, a wedged robot cannot move sideways).
const ESCAPE_ANGLE: f64 = 2.0 * std::f64::consts::FRAC_PI_3;
/// Ticks a deadlock escape lasts. The tilted separating planes break the symmetric
/// jams; an escape on every stall repeatedly carried a robot away from its goal once
/// the planes already did, so it is only for a robot that is *wedged* (below).
const ESCAPE_TICKS: u64 = 3;
/// Solving ticks in a row a robot must be wedged before it escapes (see
/// `Controller::deadlock_goal`): 1 s at 5 Hz. With 2 ticks, and with the escape on
/// every stall rather than only on wedged ones, ordinary paper-sim runs escaped too
/// and got slower (seed 1: mean travel 5.5 → 5.8 s).
const WEDGED_TICKS: u32 = 5;
/// Solving ticks in a row a robot may make no progress beside a neighbour, its plans
/// solved but standing, before it escapes all the same: 2 s at 5 Hz. A robot west of
/// paper-sim's robot 4 parked on its goal stood so for good (a lossy netns run; in
/// lock step from that state 3 of 10 seeds arrived in 40 s at 36 % plan loss, 10 of 10
/// with this). In seeds 1–80 of paper-sim it never fires.
const STALLED_TICKS: u32 = 10;
/// Distance from the goal [m] beyond which a stopped plan counts as stalled.
const ARRIVAL_RADIUS: f64 = 0.01;
/// A plan that stands still for its first `STALL_STEPS` steps away from the goal counts
/// as stalled (see `stalled`).
const STALL_STEPS: usize = 3;

impl Controller {
    /// A go-to-goal rollout of `n` steps from `x0` that steers around the (inflated)
    /// obstacles: the cold-start initial guess of the SQP.
    /// Robots (`robots`: positions) are passed keeping them on the left (the
    /// right-hand rule), obstacles on the side the goal direction suggests.
    pub(crate) fn heuristic(
        &self,
        goal: State,
        x0: State,
        margin: f64,
        robots: &[[f64; 2]],
        out_x: &mut [State],
        out_u: &mut [Input],
    ) {
        self.heuristic_around(goal, x0, margin, robots, false, out_x, out_u);
    }

    /// [`Self::heuristic`], passing obstacles on the other side when `other_side`.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn heuristic_around(
        &self,
        goal: State,
        x0: State,
        margin: f64,
        robots: &[[f64; 2]],
        other_side: bool,
        out_x: &mut [State],
        out_u: &mut [Input],
    ) {
        let c = &self.cfg;
        let mut x = x0;
        out_x[0] = x;
        let discs: Vec<([f64; 2], f64, bool)> = c
            .obstacles
            .iter()
            .map(|o| (o.center, o.radius + c.d_safe + margin + 0.05, false))
            .chain(robots.iter().map(|p| (*p, self.g_prime + 0.05, true)))
            .collect();
        for k in 0..out_u.len() {
            let (mut dx, mut dy) = (goal[0] - x[0], goal[1] - x[1]);
            let d = dx.hypot(dy);
            for &(center, r, robot) in &discs {
                let (ox, oy) = (x[0] - center[0], x[1] - center[1]);
                let od = ox.hypot(oy).max(1e-9);
                if od < r + 0.25 {
                    // Tangential detour, side chosen by the goal direction (left on a tie).
                    let cross = ox * dy - oy * dx;
                    let side = if robot || (cross >= 0.0) != other_side {
                        1.0
                    } else {
                        -1.0
                    };
                    let (tx, ty) = (-oy / od * side, ox / od * side);
                    let w = ((r + 0.25 - od) / 0.25).clamp(0.0, 1.0);
                    let dn = d.max(1e-9);
                    dx = (1.0 - w) * dx / dn + w * (tx + 0.5 * ox / od);
                    dy = (1.0 - w) * dy / dn + w * (ty + 0.5 * oy / od);
                }
            }
            let head = model::wrap_angle(dy.atan2(dx) - x[2]);
            let u = if let RobotModel::Omni3(_) = c.model {
                // An omni robot drives along the direction (in its body frame) and turns
                // to the goal heading meanwhile, within U.
                let dn = dx.hypot(dy).max(1e-9);
                let speed = if d < self.settle {
                    0.0
                } else {
                    (0.8 * d).min(0.8 * self.v_max)
                };
                let (s, co) = x[2].sin_cos();
                let (wx, wy) = (speed * dx / dn, speed * dy / dn);
                let e = model::wrap_angle(goal[2] - x[2]);
                self.u_set.saturate([
                    co * wx + s * wy,
                    (e / c.dt).clamp(c.omega_bounds[0] * 0.5, c.omega_bounds[1] * 0.5),
                    -s * wx + co * wy,
                ])
            } else if d < self.settle {
                // Arrived: turn to the goal heading, the short way. Steering at the goal
                // point from a few centimetres (it flips behind the robot as soon as it
                // is passed) spun the seed round and round, and the SQP kept the spins
                // (a robot pirouetting for seconds at its goal).
                let e = model::wrap_angle(goal[2] - x[2]);
                [
                    c.v_bounds[0].max(0.0),
                    (e / c.dt).clamp(c.omega_bounds[0] * 0.5, c.omega_bounds[1] * 0.5),
                    0.0,
                ]
            } else {
                [
                    (0.8 * d).min(c.v_bounds[1]).max(c.v_bounds[0]) * head.cos().max(0.0),
                    (head / c.dt).clamp(c.omega_bounds[0] * 0.5, c.omega_bounds[1] * 0.5),
                    0.0,
                ]
            };
            x = c.model.step(&x, &u, c.dt, c.integrator);
            out_u[k] = u;
            out_x[k + 1] = x;
        }
    }

    /// γ₀ from the terminal distance `d` of the first plan, capped at the settle radius
    /// ([`Controller::settle_radius`]) so that a plan that ends in the ball ends settled.
    pub(crate) fn initial_gamma(&self, d: f64) -> f64 {
        d.min(self.settle).max(self.cfg.terminal_min)
    }

    /// Whether a plan has stalled short of the goal: it ends farther than a fifth of the
    /// settle-scale radius (1 cm) from the goal while hardly moving, or it starts more
    /// than four settle radii away and stands still for its first
    /// [`STALL_STEPS`] steps (procrastination: it plans to move later, and at the next
    /// tick again later). One SQP iteration linearised at a stopped unicycle cannot find
    /// the turn-then-drive manoeuvre (at v = 0 the linearisation has no lateral
    /// direction), so such ticks re-seed the linearisation with the go-to-goal rollout
    /// and take cold iterations; a robot that waits for a neighbour still waits.
    pub(crate) fn stalled(&self, p: &Plan) -> bool {
        let last = p.states.last().copied().unwrap_or(self.goal);
        let d = (last[0] - self.goal[0]).hypot(last[1] - self.goal[1]);
        let slow = 0.1 * self.cfg.v_bounds[1];
        let model = self.cfg.model;
        let vmax = p.inputs.iter().map(|u| model.speed(u)).fold(0.0, f64::max);
        let first = p.states.first().copied().unwrap_or(self.goal);
        let d0 = (first[0] - self.goal[0]).hypot(first[1] - self.goal[1]);
        let waits = p.inputs.len() >= STALL_STEPS
            && p.inputs[..STALL_STEPS]
                .iter()
                .all(|u| model.speed(u) < slow);
        (d > ARRIVAL_RADIUS && vmax < slow) || (waits && d0 > 4.0 * self.settle)
    }

    /// Whether the goal lies more than 90° off the heading of a robot at `x` that is
    /// more than four settle radii from it (the robot has to turn round).
    /// Never for an omni robot, which drives in any direction.
    pub(crate) fn goal_behind(&self, x: &State) -> bool {
        if self.cfg.model != RobotModel::Unicycle {
            return false;
        }
        let (dx, dy) = (self.goal[0] - x[0], self.goal[1] - x[1]);
        dx.hypot(dy) > 4.0 * self.settle
            && model::wrap_angle(dy.atan2(dx) - x[2]).abs() > std::f64::consts::FRAC_PI_2
    }

    /// The goal and terminal radius Stage 2 uses this tick. Normally the goal and γ_k.
    /// A robot is wedged when, for `WEDGED_TICKS` solving ticks in a row, it made less
    /// than 5 mm of progress, a coupled neighbour was within 0.15 m of the coupled
    /// separation, and its Stage 2 needed a safety slack (it cannot even find a plan
    /// that keeps every row: pressed between a neighbour and an obstacle or another
    /// neighbour); so is one stuck beside a neighbour for `STALLED_TICKS` solving ticks
    /// whatever its plans. A wedged robot aims, for the next `ESCAPE_TICKS` ticks, at a subgoal
    /// 0.4 m away, 120° to the right of the goal direction (back off and turn: with
    /// v ≥ 0 it cannot move sideways), with the terminal ball relaxed; then the goal
    /// again. All robots turn the same way, so a symmetric jam turns into a roundabout.
    /// The safety rows are unchanged. Seen in lock step over 36 % plan loss (seed 85)
    /// and in a 20 % loss netns run: two robots face to face in the gap between
    /// paper-sim's obstacles 0 and 1, each against its obstacle, every tick needing a
    /// slack, for good; the test
    /// `safety::two_robots_wedged_between_two_obstacles_back_off_and_arrive`.
    pub(crate) fn deadlock_goal(
        &mut self,
        k: u64,
        x: &State,
        robots: &[[f64; 2]],
    ) -> (State, Option<f64>) {
        let g = self.goal;
        let d = (x[0] - g[0]).hypot(x[1] - g[1]);
        let close = robots
            .iter()
            .any(|p| (p[0] - x[0]).hypot(p[1] - x[1]) < self.g_prime + 2.0 * self.tube.r_p + 0.15);
        let stuck = self
            .last_distance
            .is_some_and(|l| l - d < 0.005 && d > 2.0 * self.settle);
        self.last_distance = Some(d);
        self.blocked_ticks = if stuck && close && self.last_needed_slack {
            self.blocked_ticks + 1
        } else {
            0
        };
        self.stalled_ticks = if stuck && close {
            self.stalled_ticks + 1
        } else {
            0
        };
        if self.blocked_ticks >= WEDGED_TICKS || self.stalled_ticks >= STALLED_TICKS {
            self.escape_until = k + ESCAPE_TICKS;
            self.blocked_ticks = 0;
            self.stalled_ticks = 0;
        }
        if k < self.escape_until && d > 1e-9 {
            let (ux, uy) = ((g[0] - x[0]) / d, (g[1] - x[1]) / d);
            let (s, c) = (-ESCAPE_ANGLE).sin_cos();
            let (rx, ry) = (c * ux - s * uy, s * ux + c * uy);
            let l = 0.4f64.min(d);
            // A unicycle faces the way it backs off to; an omni robot keeps its heading.
            let heading = match self.cfg.model {
                RobotModel::Unicycle => ry.atan2(rx),
                RobotModel::Omni3(_) => g[2],
            };
            ([x[0] + l * rx, x[1] + l * ry, heading], None)
        } else {
            (g, self.gamma)
        }
    }

    /// A re-seeded (stalled) plan whose goal lies behind the robot and that does not
    /// drive now is replaced by turning in place towards the goal for one step, then
    /// standing. The cost makes such a robot put the turn off (turning away from the
    /// goal heading costs heading error at once, the position it gains is little), so
    /// a robot that had overshot its goal facing away turned 0.06 rad a tick and never
    /// came back. Turning in place moves no position: taken when the rollout keeps
    /// every exact safety constraint, as any plan.
    pub(crate) fn turn_first(
        ocp: &mut Ocp,
        c: &ControllerConfig,
        settle: f64,
        goal: State,
        data: &OcpData<'_>,
        out: &mut SqpOut,
    ) {
        if c.model != RobotModel::Unicycle {
            return;
        }
        let x0 = ocp.states()[0];
        let (dx, dy) = (goal[0] - x0[0], goal[1] - x0[1]);
        let head = model::wrap_angle(dy.atan2(dx) - x0[2]);
        let first = ocp.inputs().first().copied().unwrap_or([0.0; 3]);
        let slow = 0.1 * c.v_bounds[1];
        if dx.hypot(dy) <= 2.0 * settle
            || head.abs() <= std::f64::consts::FRAC_PI_2
            || first[0].abs() >= slow
        {
            return;
        }
        let mut us = vec![[0.0; 3]; ocp.inputs().len()];
        us[0] = [0.0, head / c.dt, 0.0];
        Self::take_if_safe(ocp, x0, &us, data, out);
    }

    /// Replaces the solution by the rollout of `us` (clamped into the tightened input
    /// box) from `x0` when that rollout keeps every exact safety constraint.
    pub(crate) fn take_if_safe(
        ocp: &mut Ocp,
        x0: State,
        us: &[Input],
        data: &OcpData<'_>,
        out: &mut SqpOut,
    ) {
        let keep = ocp.snapshot();
        let set = InputSet {
            boxes: ocp.spec().u_bounds,
            rows: ocp.spec().u_rows.clone(),
        };
        let clamped: Vec<Input> = us.iter().map(|h| set.saturate(*h)).collect();
        ocp.seed(x0, &clamped);
        let v = ocp.rollout_violation(data);
        if v <= crate::ocp::ROLLOUT_TOL {
            out.rollout_violation = v;
        } else {
            ocp.restore(keep);
        }
    }
}
