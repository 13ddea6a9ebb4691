//! Liveness: how a robot keeps making progress towards its goal.
//!
//! **Arrival (the stall trap)**: the shrinking terminal ball is what makes robots
//! arrive: with v ≥ 0 and these weights the bare stage cost has a local optimum a few
//! centimetres short of the goal (turning costs more than the remaining position
//! error), but p_N must reach the ball, whose radius shrinks to γ_min, at a linear
//! penalty far above that cost.
//! **Symmetric encounters**: antipodal swaps and the four-way crossing at paper-sim's
//! central obstacle stall BVC-like schemes. The symmetry breaker is inside the safety
//! argument: each cooperative pair's separating plane is rotated counter-clockwise by
//! the same angle φ(d) ≤ 0.7 rad on both sides (see `Controller::tilt` for why the
//! pairwise sum still gives the separation and why the shifted plans stay feasible), so
//! a blocked pair slides past keeping right. A linear right-hand cost term is kept but
//! off (weight 0).
//!
//! **Yielding** (`Controller::yield_goal`): what the tilt cannot break, a robot pressed
//! against an obstacle by a neighbour pressed against another, or a robot whose way a
//! neighbour parked on its goal closes, is broken by an order. A robot *waits* when it
//! made less than 5 mm of progress in a tick from farther than two settle radii of its
//! goal, or its plan is parked; a coupled neighbour *stands* when its plan's position
//! moved less than 5 mm in a tick and its plan is not parked. Robots are ranked: every
//! unparked robot above every parked one, then by id, lower first
//! (`Controller::outranks`); a silent robot (an obstacle-role neighbour: its agent is
//! gone or silent, and it is held where its gateway stops it) always stands and ranks
//! above all: it will not move out of anyone's way. A robot that has waited for 1 s next
//! to (within the coupled separation plus 0.15 m) a neighbour that has stood as long and
//! outranks it *yields* for 6 ticks: it drives towards a subgoal 0.4 m straight away from
//! the neighbours it yields to (held inside the workspace as Stage 2 tightens it), with
//! the terminal ball relaxed and every safety row kept; then it takes its goal again.
//! Stage 2 of a yield is not held in the consistency box (18d) around the Stage-1 warm
//! start, which heads for the goal, not the subgoal (the box is centred on its own
//! iterate), and its seeding turns a unicycle first when the subgoal is behind it: held
//! in the box, a unicycle that yielded turned to and fro where it stood.
//! The inputs are the robot's own progress and the plans it received:
//! ids and the parked flag travel with every plan, so the two robots of a pair agree on
//! who yields without a message of their own. Only the goal of one tick changes, never
//! a safety row, so the safety arguments hold whatever the order decides.
//!
//! Why robots make progress. Among the unparked robots of a jam (robots that wait),
//! take r, the one of lowest id: no standing neighbour outranks it, so it never yields.
//! Every neighbour that waits within reach of r, parked or not, yields to it within 1 s
//! and drives 0.4 m away, beyond the range at which it blocks; r's separation rows
//! against them loosen as they go, and r is left with the obstacles alone, which its
//! Stage 2 and the re-seeds below handle (the tilt keeps acting on the robots that
//! still move). So r makes progress until it arrives; there it parks and drops to the
//! bottom of the order, and the next unparked robot takes its place. By induction over
//! the unparked robots, each gets its turn. A silent robot is part of the room for this
//! argument (it never arrives, so the induction runs over the live robots): a robot that
//! waits beside it backs off and comes again from elsewhere, where the re-seeds choose
//! the side, which is a new start for the SQP, not a proof that it gets round; the stall
//! escape that yielding replaced did the same beside any neighbour. The argument
//! assumes what it cannot enforce, and these are where a run can still fail: a
//! yielding robot has room behind it to leave (it keeps its safety rows, so in a dead
//! end it stays); the obstacles alone do not trap r (a local solution the re-seeds do
//! not leave); a robot that
//! yielded and came back does not close r's way again for good (it waits 1 s before it
//! can yield again, and r outranks it each time); and under plan loss each of these
//! judgements is made on plans as old as the plans missed. A robot cannot tell whether
//! it is in a waiting neighbour's way (plans carry no goals), so a parked robot yields to
//! any waiting neighbour in range and may leave its goal for nothing; it comes back
//! once the yield is over. A yielding robot whose Stage 2 needs a slack falls back and
//! stands: the yield changes the goal of a solve, not the fallback.
//!
//! **Seeding** (not deadlock rules: they choose where the SQP linearises, never the
//! problem it solves). A plan that has stalled short of the goal is re-seeded with a
//! go-to-goal rollout that passes neighbours on their right-hand side; when that seed's
//! way round an obstacle is closed (the Stage 2 needs a slack), the seed that passes
//! obstacles on the other side is tried; a stalled robot whose goal is behind it turns
//! first (`Controller::turn_first`).
//!
//! **Parked neighbours**: the tilt makes every close pair circulate counter-clockwise
//! round each other; that is what slides a head-on pair past, but it is a topological
//! rule: within the tilt's range a robot can only get nearer to its neighbour by going
//! round it counter-clockwise. When the neighbour is parked at its goal it will not
//! move out of the way, and a robot whose goal lies clockwise of it, near it, can then
//! only reach that goal by going all the way round: it stops short, turning to and fro
//! beside the parked robot, for good. A parked robot is in no symmetric jam, so a pair
//! with a parked plan keeps its plane untilted: the robot goes round the parked one
//! as round an obstacle, on whichever side its cost prefers (the stall re-seed, on the
//! right, when it stops straight in front). The flag travels with the plan
//! ([`Plan::parked`]; bit 1 of the plan message), so both robots of the pair use the
//! same φ, and the safety argument of `Controller::tilt` holds for φ = 0 as for any φ.

use std::collections::BTreeMap;

use crate::config::ControllerConfig;
use crate::controller::Controller;
use crate::coupling::{Neighbour, NeighbourRole};
use crate::model::{self, Input, InputSet, RobotModel, State};
use crate::ocp::{Ocp, OcpData, SqpOut};
use crate::plan::Plan;

/// Progress per tick [m] below which a robot waits, and motion per tick below which a
/// neighbour stands (5 mm: 5 % of a step at full speed).
const STILL_STEP: f64 = 0.005;
/// Ticks in a row a robot and the neighbour it yields to must have waited and stood
/// (1 s at 5 Hz). Shorter, ordinary encounters that the tilted planes resolve by
/// themselves (the robots slow down, then slide past) would turn into yields.
const WAIT_TICKS: u32 = 5;
/// Ticks a yield lasts: time for a unicycle to turn round (at most 0.5 s at the paper's
/// ω bound) and drive [`YIELD_DISTANCE`] at full speed.
const YIELD_TICKS: u64 = 6;
/// How far away [m] the subgoal of a yield lies: more than the coupled separation, so
/// that the neighbour yielded to finds the room it needs to pass.
const YIELD_DISTANCE: f64 = 0.4;
/// Range beyond the coupled separation [m] within which a standing neighbour blocks.
const CLOSE_EXTRA: f64 = 0.15;
/// Distance from the goal [m] beyond which a stopped plan counts as stalled.
const ARRIVAL_RADIUS: f64 = 0.01;
/// A plan that stands still for its first `STALL_STEPS` steps away from the goal counts
/// as stalled (see `stalled`).
const STALL_STEPS: usize = 3;

impl Controller {
    /// Whether `plan` is parked ([`Plan::parked`]): every state within twice the settle
    /// radius of the goal (where the robot settles, `Controller::settle_radius`).
    pub(crate) fn is_parked(&self, plan: &Plan) -> bool {
        let r = 2.0 * self.settle;
        !plan.states.is_empty()
            && plan
                .states
                .iter()
                .all(|s| (s[0] - self.goal[0]).hypot(s[1] - self.goal[1]) <= r)
    }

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

    /// Whether `goal` (this tick's: the goal, or a yield's subgoal) lies more than 90°
    /// off the heading of a robot at `x` that is outside its parked radius, two settle
    /// radii (the robot has to turn round: with v ≥ 0 a robot that overshot its goal,
    /// or yields away from the way it faces, gets there no other way).
    /// Never for an omni robot, which drives in any direction.
    pub(crate) fn goal_behind(&self, x: &State, goal: &State) -> bool {
        if self.cfg.model != RobotModel::Unicycle {
            return false;
        }
        let (dx, dy) = (goal[0] - x[0], goal[1] - x[1]);
        dx.hypot(dy) > 2.0 * self.settle
            && model::wrap_angle(dy.atan2(dx) - x[2]).abs() > std::f64::consts::FRAC_PI_2
    }

    /// The goal and terminal radius Stage 2 uses this tick: the goal and γ_k, or, while
    /// this robot yields, a subgoal [`YIELD_DISTANCE`] away from the neighbours it yields
    /// to, with the terminal ball relaxed (the module docs, "Yielding").
    ///
    /// Bookkeeping, once per solving tick: this robot *waits* when it made less than
    /// [`STILL_STEP`] of progress towards its goal from farther than two settle radii, or
    /// its plan is parked; a coupled neighbour *stands* when its plan's position moved
    /// less than [`STILL_STEP`] and its plan is not parked. A robot that has waited for
    /// [`WAIT_TICKS`] ticks yields, for [`YIELD_TICKS`] ticks, to every neighbour within
    /// the coupled separation plus [`CLOSE_EXTRA`] that has stood as long and outranks it
    /// ([`Controller::outranks`]).
    pub(crate) fn yield_goal(
        &mut self,
        k: u64,
        x: &State,
        neighbours: &[Neighbour<'_>],
        coupled: &[u32],
    ) -> (State, Option<f64>) {
        let g = self.goal;
        let d = (x[0] - g[0]).hypot(x[1] - g[1]);
        let parked = self.prev.as_ref().is_some_and(|p| p.parked);
        let stuck = self
            .last_distance
            .is_some_and(|l| l - d < STILL_STEP && d > 2.0 * self.settle);
        self.last_distance = Some(d);
        let yielding = k < self.yield_until;
        self.waiting_ticks = if (stuck || parked) && !yielding {
            self.waiting_ticks + 1
        } else {
            0
        };
        let mut still = BTreeMap::new();
        let mut silent = Vec::new();
        for nb in neighbours.iter().filter(|nb| coupled.contains(&nb.id)) {
            // A silent neighbour comes as an obstacle where it was held (and, while its
            // token is there, also as late): that entry is the one that stands.
            if matches!(nb.role, NeighbourRole::Late { .. }) && still.contains_key(&nb.id) {
                continue;
            }
            let s = nb.plan.state_at(k);
            let p = [s[0], s[1]];
            let stood = match self.nb_still.get(&nb.id) {
                Some((q, n)) if (p[0] - q[0]).hypot(p[1] - q[1]) < STILL_STEP => n + 1,
                _ => 0,
            };
            let stands = match nb.role {
                NeighbourRole::Cooperative => !nb.plan.parked,
                NeighbourRole::Obstacle { .. } => {
                    silent.push(nb.id);
                    true
                }
                NeighbourRole::Late { .. } => false,
            };
            still.insert(nb.id, (p, if stands { stood } else { 0 }));
        }
        self.nb_still = still;
        let close = self.g_prime + 2.0 * self.tube.r_p + CLOSE_EXTRA;
        if !yielding && self.waiting_ticks >= WAIT_TICKS {
            let to: Vec<u32> = self
                .nb_still
                .iter()
                .filter(|(id, (p, n))| {
                    *n >= WAIT_TICKS
                        && (p[0] - x[0]).hypot(p[1] - x[1]) < close
                        && (silent.contains(id) || self.outranks(**id, parked))
                })
                .map(|(id, _)| *id)
                .collect();
            if !to.is_empty() {
                self.yield_until = k + YIELD_TICKS;
                self.yield_to = to;
                self.waiting_ticks = 0;
            }
        }
        if k >= self.yield_until {
            return (g, self.gamma);
        }
        // Away from the neighbours yielded to (their unit directions summed); straight
        // back from the goal if they cancel out or have gone.
        let (mut ax, mut ay) = (0.0, 0.0);
        for id in &self.yield_to {
            if let Some((p, _)) = self.nb_still.get(id) {
                let (dx, dy) = (x[0] - p[0], x[1] - p[1]);
                let l = dx.hypot(dy).max(1e-9);
                ax += dx / l;
                ay += dy / l;
            }
        }
        if ax.hypot(ay) < 1e-6 {
            (ax, ay) = (x[0] - g[0], x[1] - g[1]);
        }
        let l = ax.hypot(ay);
        if l < 1e-9 {
            return (g, self.gamma);
        }
        let (ux, uy) = (ax / l, ay / l);
        // A unicycle faces the way it yields to; an omni robot keeps its heading.
        let heading = match self.cfg.model {
            RobotModel::Unicycle => uy.atan2(ux),
            RobotModel::Omni3(_) => g[2],
        };
        // Inside the workspace as Stage 2 tightens it: a subgoal beyond a wall pulls the
        // robot into the wall, where it turns to and fro and stays in the way.
        let w = self.cfg.workspace;
        let m = self.tube.r_p;
        let inside = |v: f64, c: usize| v.clamp(w[0][c] + m, (w[1][c] - m).max(w[0][c] + m));
        (
            [
                inside(x[0] + YIELD_DISTANCE * ux, 0),
                inside(x[1] + YIELD_DISTANCE * uy, 1),
                heading,
            ],
            None,
        )
    }

    /// The neighbours this robot yields to at tick `k` (empty: none).
    pub(crate) fn yielding(&self, k: u64) -> Vec<u32> {
        if k < self.yield_until {
            self.yield_to.clone()
        } else {
            Vec::new()
        }
    }

    /// Whether neighbour `id` outranks this robot (`parked`: whether this robot's plan
    /// is parked) in the yielding order: every unparked robot outranks every parked one,
    /// and among the unparked the lower id ranks first. Only standing, unparked
    /// neighbours are asked, so the order is total among the robots that can be
    /// yielded to; a silent neighbour ranks above all and is not asked (`yield_goal`).
    pub(crate) fn outranks(&self, id: u32, parked: bool) -> bool {
        parked || id < self.id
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
