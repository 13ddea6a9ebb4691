//! The per-robot controller: DI-DTMPC (Stage 1 + Stage 2 + control law (19)) or the
//! single-stage DMPC baseline, behind one API that the simulator, the networked agent,
//! the benchmarks and the tests all call.
//!
//! # One tick (DI-DTMPC)
//! 1. [`Controller::stage1`]: the decoupled warm start (eq. 6), anchored at x*[k|k−1]
//!    (eq. 22; the measured x[0] at the first tick), obstacles and workspace tightened by
//!    δ, solved by SQP (8 iterations at the first tick, then one real-time iteration from
//!    the shifted previous warm start).
//! 2. [`Controller::stage2`]: the tube MPC (eq. 17–18) — x[k|k] in the tube of x[k]
//!    (18a), Û (18c), consistency with the warm start (18d), the terminal ball (18e),
//!    obstacles/workspace tightened by the tube radius r_p, coupled rows against the
//!    neighbours — linearised at the warm start at the first tick and at the shifted
//!    previous Stage-2 plan afterwards (real-time iteration: 1 SQP iteration, a second
//!    one when the nonlinear rollout violates an exact safety constraint), then the
//!    control law (19) u = sat_U(u*[k|k] + K(x[k], x*[k|k])). See [`crate::tube`] for
//!    K, H and Û, and [`crate::ocp`] for the QP.
//!
//! # Choices the paper leaves open
//! - **Cost**: Σ‖x − x_g‖²_Q + ‖u‖²_R (u_{x_g} = 0) and terminal cost ‖x_N − x_g‖²_{P_f}
//!   with P_f = 10·Q, an approximation of the cost-to-go of a stopped robot that still
//!   has to arrive; heading errors use the goal heading's representative nearest the
//!   iterate. Same cost in Stage 1, Stage 2 and DMPC.
//! - **Terminal set** (18e): the position ball ‖p_N − p_g‖ ≤ γ_k (second-order cone),
//!   γ₀ = the terminal distance of the first warm start (Assumption 4; for DMPC of its
//!   first solution) capped at the settle radius, γ_k = max(γ_min, ρ_γ γ_{k−1}).
//!   The cap matters: with a first warm start that ends decimetres short (a detour, or
//!   the stall below) the ball would shrink too slowly to ever pull the robot in within
//!   the tolerance. The first warm start itself aims at
//!   a ball of the settle radius (elastic), and later warm starts at γ_k, so that
//!   γ₀ is small whenever the goal is reachable within the horizon (with a stalled first
//!   warm start γ₀ would be decimetres and shrink too slowly to matter). It is elastic (penalised slack,
//!   reported in `max_soft_slack`) because with a shrinking ball the shifted plan need
//!   not stay feasible.
//! - **Arrival and deadlocks**: [`crate::liveness`]. **Neighbours** (which robots are
//!   coupled, the separating half-planes, late and silent robots): [`crate::coupling`].
//! - **Line search**: when the last SQP step's nonlinear rollout violates an exact
//!   safety constraint, blends of the step with the linearisation point and with the
//!   fallback plan are tried and checked exactly (`Ocp::sqp`); this removed most
//!   fallbacks.
//! - **Fallback**: a QP failure, a safety slack (`ocp::SLACK_ACCEPT`) or a rollout that
//!   still violates
//!   an exact safety constraint after the second iteration discards the fresh plan: the
//!   tick publishes the shifted previous plan (its inputs shifted, u = 0 once exhausted —
//!   braking in place, which the terminal hold of `Plan::state_at` already announces),
//!   stopped before its first step that crosses one of this tick's neighbour rows
//!   (`brake_before_conflict`: the old plan knows nothing of a neighbour that has just
//!   died in its way), and applies (19) around it. A unicycle whose fallback plan stands
//!   keeps station instead (`Controller::station_keep`: (19) cannot hold a unicycle at
//!   rest, so its position random-walks under the disturbance tick after tick while no
//!   new plan starts where it is; it turns towards its stand point and drives back once
//!   it has drifted, and stays within r_p of it).
//!   A non-finite measured state follows the shifted plan
//!   open loop. A measured state far outside the tube around the nominal (the wheels
//!   did not follow) stops the robot where it is instead (`tracking_lost`). Each is a
//!   [`TickStatus::Fallback`] with its reason.
//! - **Time budget** ([`crate::deadline`]): a caller in real time passes a [`Deadline`]
//!   ([`Controller::step_within`]); Stage 1 may use [`STAGE1_SHARE`] of it, Stage 2 the
//!   rest. A stage whose QP the budget cut keeps the last SQP iterate when at least one QP
//!   of it solved and, for Stage 2, that iterate passes the same checks as a finished
//!   solve (no safety slack, the exact rollout check); a Stage 1 with nothing usable
//!   gives the shifted previous warm start (as a failed one), a Stage 2 with nothing
//!   usable falls back ([`FallbackReason::OverBudget`]). Either stage's
//!   [`StageReport::over_budget`] records the cut. Without a deadline nothing changes.
//!
//! The controller is pure: no I/O, no clock, no threads; callers time the stages and
//! supply the clock of the budget.

use std::collections::BTreeMap;

use crate::config::{ConfigError, ControllerConfig, ControllerKind, Stage2Init};
use crate::coupling::{Neighbour, ROWS_PER_NEIGHBOUR};
use crate::deadline::{Deadline, STAGE1_SHARE};
use crate::model::{Input, InputSet, RobotModel, State};
use crate::ocp::{ConnRow, Kind, NbRow, Ocp, OcpData, OcpSpec};
use crate::plan::Plan;
use crate::tick::{FallbackReason, StageReport, TickOutput, TickStatus};
use crate::tube::Tube;

/// Terminal weight P_f = `TERMINAL_WEIGHT`·Q.
pub const TERMINAL_WEIGHT: f64 = 10.0;
/// SQP iterations at the first tick (cold start).
const COLD_ITERATIONS: u32 = 8;
/// Safety slack above which a tick falls back [m]: see [`crate::ocp::SLACK_ACCEPT`].
const SLACK_TOL: f64 = crate::ocp::SLACK_ACCEPT;

/// One robot's controller, allocated once and re-solved every tick.
#[derive(Debug)]
pub struct Controller {
    pub(crate) cfg: ControllerConfig,
    pub(crate) id: u32,
    pub(crate) goal: State,
    pub(crate) tube: Tube,
    /// The input set U (the applied input is saturated into it).
    pub(crate) u_set: InputSet,
    /// The largest translational speed in U [m/s].
    pub(crate) v_max: f64,
    pub(crate) g_prime: f64,
    pub(crate) stage1_ocp: Option<Ocp>,
    pub(crate) stage2_ocp: Ocp,
    pub(crate) prev: Option<Plan>,
    pub(crate) warm: Option<Plan>,
    pub(crate) prev_warm: Option<Plan>,
    pub(crate) stage1_report: StageReport,
    pub(crate) stage1_failed: bool,
    pub(crate) gamma: Option<f64>,
    pub(crate) gamma_k: u64,
    pub(crate) coupled: BTreeMap<u32, bool>,
    /// Coupled neighbours of this tick whose previous plan is missing (late).
    pub(crate) late: Vec<u32>,
    /// Those of them of which no plan has arrived at all: the tick holds its course.
    pub(crate) hold_for: Vec<u32>,
    /// [`Controller::settle_radius`] [m].
    pub(crate) settle: f64,
    pub(crate) nb_rows: Vec<Option<NbRow>>,
    /// This tick's coupled neighbours that are not late: their plans' positions at
    /// κ = 0..=N (what the fallback brakes before, `Controller::brake_before_conflict`).
    pub(crate) nb_paths: Vec<Vec<[f64; 2]>>,
    /// The connectivity partners of this robot ([`crate::connectivity`]).
    pub(crate) conn_partners: Vec<u32>,
    /// Their cones of this tick, `[κ · partners + slot]`.
    pub(crate) conn_rows: Vec<Option<ConnRow>>,
    pub(crate) rh_terms: Vec<[f64; 2]>,
    /// Distance to the goal at the last solving tick (progress, [`crate::liveness`]).
    pub(crate) last_distance: Option<f64>,
    /// Solving ticks in a row this robot has waited: made no progress, or stood parked.
    pub(crate) waiting_ticks: u32,
    /// Each coupled neighbour's position at the last solving tick and the ticks in a
    /// row it has stood still there, unparked ([`crate::liveness`], "Yielding").
    pub(crate) nb_still: BTreeMap<u32, ([f64; 2], u32)>,
    /// Ticks before which this robot yields, and to whom.
    pub(crate) yield_until: u64,
    pub(crate) yield_to: Vec<u32>,
}

impl Controller {
    /// A controller for robot `id` driving to `goal` under `cfg`.
    ///
    /// # Errors
    /// [`ConfigError`] (key `disturbance`) when no tube exists for the disturbance bound
    /// at this sampling period and speed limit.
    pub fn new(cfg: &ControllerConfig, id: u32, goal: State) -> Result<Self, ConfigError> {
        let c = cfg;
        let tube = Tube::for_config(c)?;
        let u_set = c.input_set();
        let tighten = |m: f64| {
            [
                [c.workspace[0][0] + m, c.workspace[0][1] + m],
                [c.workspace[1][0] - m, c.workspace[1][1] - m],
            ]
        };
        let obstacles = |m: f64| -> Vec<([f64; 2], f64)> {
            c.obstacles
                .iter()
                .map(|o| (o.center, o.radius + c.d_safe + m))
                .collect()
        };
        let q_terminal = c.q.map(|v| v * TERMINAL_WEIGHT);
        let u_hat = tube.tightened(&u_set);
        let partners = Self::partners_of(c, id);
        let base = OcpSpec {
            kind: Kind::Stage1,
            n: c.horizon,
            dt: c.dt,
            integrator: c.integrator,
            model: c.model,
            q: c.q,
            r: [c.r[0], c.r[1], c.r[0]],
            q_terminal,
            obstacles: obstacles(c.delta),
            workspace: tighten(c.delta),
            u_bounds: u_set.boxes,
            u_rows: u_set.rows.clone(),
            neighbour_rows: 0,
            conn_slots: 0,
            consistency: c.consistency,
            tube: (tube.r_p, tube.h_theta),
            // Stage 1 is a warm start, not a safety constraint: its δ-tightened sets are
            // relaxed to wherever its anchor is (Stage 2's nominal may legitimately be
            // nearer than δ). Stage 2 and DMPC get the configured bound below.
            relaxable: f64::INFINITY,
            solver: c.solver,
        };
        let relaxable = c.relaxable.unwrap_or(tube.r_p);
        let dmpc_margin = c.disturbance[0].hypot(c.disturbance[1]) + crate::ocp::ROLLOUT_TOL;
        let (stage1_ocp, stage2_ocp) = match c.kind {
            ControllerKind::DiDtmpc => (
                Some(Ocp::new(base.clone())),
                Ocp::new(OcpSpec {
                    kind: Kind::Stage2,
                    obstacles: obstacles(tube.r_p),
                    workspace: tighten(tube.r_p),
                    u_bounds: u_hat.boxes,
                    u_rows: u_hat.rows,
                    neighbour_rows: ROWS_PER_NEIGHBOUR * c.max_neighbours,
                    conn_slots: partners.len(),
                    relaxable,
                    ..base
                }),
            ),
            ControllerKind::Dmpc => (
                None,
                Ocp::new(OcpSpec {
                    kind: Kind::Dmpc,
                    // No tube: only what one step of the disturbance (‖w̄_xy‖) and the
                    // tolerated linearisation error of the accepted rollout can take.
                    obstacles: obstacles(dmpc_margin),
                    workspace: tighten(dmpc_margin),
                    neighbour_rows: ROWS_PER_NEIGHBOUR * c.max_neighbours,
                    conn_slots: partners.len(),
                    relaxable: c.relaxable.unwrap_or(dmpc_margin),
                    ..base
                }),
            ),
        };
        let v_max = match c.model {
            RobotModel::Unicycle => c.v_bounds[1].abs().max(c.v_bounds[0].abs()),
            RobotModel::Omni3(_) => u_set.max_speed(),
        };
        let step = v_max * c.dt;
        let ctl = Self {
            cfg: cfg.clone(),
            id,
            goal,
            tube,
            u_set,
            v_max,
            g_prime: c.g_min.hypot(step),
            stage1_ocp,
            stage2_ocp,
            prev: None,
            warm: None,
            prev_warm: None,
            stage1_report: StageReport::default(),
            stage1_failed: false,
            gamma: None,
            gamma_k: 0,
            coupled: BTreeMap::new(),
            late: Vec::new(),
            hold_for: Vec::new(),
            settle: tube.r_p.max(0.25 * step),
            nb_rows: vec![None; (c.horizon + 1) * ROWS_PER_NEIGHBOUR * c.max_neighbours],
            nb_paths: Vec::new(),
            conn_rows: vec![None; (c.horizon + 1) * partners.len()],
            conn_partners: partners,
            rh_terms: vec![[0.0; 2]; c.horizon + 1],
            last_distance: None,
            waiting_ticks: 0,
            nb_still: BTreeMap::new(),
            yield_until: 0,
            yield_to: Vec::new(),
        };
        if ctl.connectivity_radius().is_some_and(|r| r <= 0.0) {
            return Err(ConfigError::new(
                "connectivity",
                "max_distance leaves no room beyond the tube and the margins",
            ));
        }
        Ok(ctl)
    }

    /// This robot's id.
    pub fn id(&self) -> u32 {
        self.id
    }

    /// Current goal.
    pub fn goal(&self) -> State {
        self.goal
    }

    /// The tube (K, H, ΔU) this controller uses (zero for DMPC).
    pub fn tube(&self) -> &Tube {
        &self.tube
    }

    /// The input set U the applied input is kept in.
    pub fn input_set(&self) -> &InputSet {
        &self.u_set
    }

    /// Replaces the goal; taken at the next tick (the terminal ball is re-initialised).
    pub fn set_goal(&mut self, goal: State) {
        self.goal = goal;
        self.gamma = None;
        self.prev_warm = None;
    }

    /// The plan of the last tick (what neighbours hold of this robot).
    pub fn previous_plan(&self) -> Option<&Plan> {
        self.prev.as_ref()
    }

    /// Stage 1 (eq. 6) for tick `k` from measured state `x` (used only when there is no
    /// previous plan to anchor at, eq. 22). A no-op for DMPC. Callers time it.
    ///
    /// Stage 1 is decoupled from the other robots, except that `neighbours` which
    /// stand still as obstacles (gone or silent robots, held where they stop; see
    /// [`Controller::standing`]) are obstacles of the warm start too: a robot that will
    /// not move is part of the room, and a warm start through it would pull Stage 2
    /// (consistency tube) into a stall behind it.
    pub fn stage1(&mut self, k: u64, x: &State, neighbours: &[Neighbour<'_>]) {
        self.stage1_within(k, x, neighbours, None);
    }

    /// [`Controller::stage1`] within [`STAGE1_SHARE`] of `deadline`'s budget (None: no
    /// limit). See [`Controller::step_within`].
    pub fn stage1_within(
        &mut self,
        k: u64,
        x: &State,
        neighbours: &[Neighbour<'_>],
        deadline: Option<&Deadline>,
    ) {
        self.stage1_report = StageReport::default();
        self.stage1_failed = false;
        if self.cfg.kind != ControllerKind::DiDtmpc {
            return;
        }
        let anchor = self.prev.as_ref().map_or(*x, |p| p.state_at(k));
        if !anchor.iter().all(|v| v.is_finite()) {
            self.stage1_failed = true;
            self.warm = None;
            return;
        }
        let standing = self.standing(neighbours);
        let n = self.cfg.horizon;
        let mut xs = vec![[0.0; 3]; n + 1];
        let mut us = vec![[0.0; 3]; n];
        let cold = match self.prev_warm.as_ref() {
            Some(pw) if pw.is_finite() && !self.stalled(pw) => {
                let sh = pw.shifted(k);
                us.copy_from_slice(&sh.inputs);
                false
            }
            _ => {
                let around: Vec<[f64; 2]> = standing.iter().map(|d| d.0).collect();
                self.heuristic(self.goal, anchor, self.cfg.delta, &around, &mut xs, &mut us);
                true
            }
        };
        let goal = self.goal;
        let Some(ocp) = self.stage1_ocp.as_mut() else {
            return;
        };
        ocp.seed(anchor, &us);
        // The warm start aims at the same terminal ball; before γ₀ exists (first tick)
        // at a ball of the settle radius.
        let gamma = Some(self.gamma.unwrap_or(self.settle));
        let data = OcpData {
            anchor,
            goal,
            gamma,
            warm: &[],
            neighbours: &[],
            conn: &[],
            lin_p: &[],
            discs: &standing,
            fallback_us: &[],
        };
        let iters = if cold { COLD_ITERATIONS } else { 1 };
        ocp.qp_mut()
            .set_deadline(deadline.map(|d| d.share(STAGE1_SHARE)));
        let out = ocp.sqp(&data, iters, iters);
        let cut = ocp.qp_mut().ran_out();
        ocp.qp_mut().set_deadline(None);
        self.stage1_report = StageReport::from_sqp(&out);
        self.stage1_report.over_budget = cut;
        // Cut after a QP that solved: the iterate is that QP's rollout (`Ocp::sqp` leaves
        // it so), an SQP iterate that is short of converged, which a warm start may be.
        let usable = !out.failed || (cut && out.sqp_iterations >= 2);
        if !usable {
            self.stage1_failed = true;
            // The shifted previous warm start, rolled out from the anchor.
            ocp.seed(anchor, &us);
        }
        // A warm start is never published, so it is never flagged parked.
        let plan = Plan {
            k,
            states: ocp.states().to_vec(),
            inputs: ocp.inputs().to_vec(),
            parked: false,
        };
        if self.gamma.is_none() {
            let last = plan.state_at(k + n as u64);
            let d = (last[0] - goal[0]).hypot(last[1] - goal[1]);
            self.gamma = Some(self.initial_gamma(d));
            self.gamma_k = k;
        }
        self.warm = Some(plan);
    }

    /// Stage 2 (eq. 17–18) and the control law (19) for tick `k`. Callers time it.
    pub fn stage2(&mut self, k: u64, x: &State, neighbours: &[Neighbour<'_>]) -> TickOutput {
        self.stage2_within(k, x, neighbours, None)
    }

    /// [`Controller::stage2`] within what is left of `deadline` (None: no limit). See
    /// [`Controller::step_within`].
    pub fn stage2_within(
        &mut self,
        k: u64,
        x: &State,
        neighbours: &[Neighbour<'_>],
        deadline: Option<&Deadline>,
    ) -> TickOutput {
        let n = self.cfg.horizon;
        let warm_start = self.warm.take();
        if let Some(w) = &warm_start {
            self.prev_warm = Some(w.clone());
        }
        if !x.iter().all(|v| v.is_finite()) {
            // No rows this tick: the fallback follows the shifted plan unchecked.
            self.nb_rows.iter_mut().for_each(|r| *r = None);
            self.nb_paths.clear();
            self.late.clear();
            self.hold_for.clear();
            return self.fallback(
                k,
                x,
                FallbackReason::InvalidState,
                StageReport::default(),
                warm_start,
                Vec::new(),
            );
        }
        // Terminal radius of this tick.
        if let Some(g) = self.gamma {
            if k > self.gamma_k {
                let steps = (k - self.gamma_k).min(10_000) as i32;
                self.gamma =
                    Some((g * self.cfg.terminal_shrink.powi(steps)).max(self.cfg.terminal_min));
                self.gamma_k = k;
            }
        }
        let mut coupled = self.neighbour_rows(k, x, neighbours);
        for id in self.connectivity_rows(k, x, neighbours) {
            if !self.hold_for.contains(&id) {
                self.hold_for.push(id);
            }
        }
        coupled.extend_from_slice(&self.hold_for);
        if self.tracking_lost(k, x) {
            return self.stop_here(k, x, warm_start, coupled);
        }
        if !self.hold_for.is_empty() {
            // Hold the course: a coupled neighbour of which no plan has arrived may be
            // anywhere; the shifted previous plan is what it was told about (or, if it
            // was told nothing either, what it is holding its own course against).
            return self.fallback(
                k,
                x,
                FallbackReason::NeighbourLate,
                StageReport::default(),
                warm_start,
                coupled,
            );
        }
        let robots: Vec<[f64; 2]> = neighbours
            .iter()
            .filter(|nb| coupled.contains(&nb.id))
            .map(|nb| {
                let p = nb.plan.state_at(k);
                [p[0], p[1]]
            })
            .collect();
        let kind = self.cfg.kind;
        let (goal, gamma) = self.yield_goal(k, x, neighbours, &coupled);
        let escaping = k < self.yield_until;
        // Linearisation point.
        let mut xs0 = vec![[0.0; 3]; n + 1];
        let mut us0 = vec![[0.0; 3]; n];
        let mut cold = false;
        let mut reseeded = false;
        let from_stage1 = self.cfg.stage2_init == Stage2Init::Stage1;
        let x0 = match (kind, self.prev.as_ref(), warm_start.as_ref()) {
            (ControllerKind::DiDtmpc, Some(p), Some(w))
                if from_stage1
                    && p.is_finite()
                    && w.is_finite()
                    && !escaping
                    && !self.stalled(p) =>
            {
                // The paper's initialisation (Sec. III, Remark 3.2): Stage 2 starts from
                // this tick's Stage-1 warm start, which is anchored at x*[k|k−1] (eq. 22).
                us0.copy_from_slice(&w.inputs);
                p.state_at(k)
            }
            (ControllerKind::DiDtmpc, Some(p), _)
                if p.is_finite() && !escaping && !self.stalled(p) =>
            {
                us0.copy_from_slice(&p.shifted(k).inputs);
                p.state_at(k)
            }
            (ControllerKind::DiDtmpc, None, Some(w)) => {
                us0.copy_from_slice(&w.inputs);
                cold = true;
                w.states[0]
            }
            (ControllerKind::DiDtmpc, Some(p), _) if p.is_finite() => {
                // Stalled: re-seed with the go-to-goal rollout around the neighbours.
                let x0 = p.state_at(k);
                self.heuristic(goal, x0, 0.0, &robots, &mut xs0, &mut us0);
                cold = true;
                reseeded = true;
                x0
            }
            (ControllerKind::Dmpc, Some(p), _)
                if p.is_finite() && !escaping && !self.stalled(p) =>
            {
                us0.copy_from_slice(&p.shifted(k).inputs);
                *x
            }
            _ => {
                self.heuristic(goal, *x, 0.0, &robots, &mut xs0, &mut us0);
                cold = true;
                *x
            }
        };
        let fallback_us: Vec<Input> = match self.prev.as_ref() {
            Some(p) if p.is_finite() => p.shifted(k).inputs,
            _ => Vec::new(),
        };
        // The consistency box (18d) keeps Stage 2 near the Stage-1 warm start, which
        // heads for the goal; a yield heads for its subgoal, so its box is centred on the
        // SQP's own iterate instead (an empty warm start). Kept, the box held a unicycle
        // that yields within 0.6 rad of a heading that faces the neighbour: it turned to
        // and fro where it stood for the whole yield.
        let warm_states: Vec<State> = match warm_start.as_ref() {
            Some(w) if !escaping => w.states.clone(),
            _ => Vec::new(),
        };
        let turning_round = reseeded && self.goal_behind(x, &goal);
        let ocp = &mut self.stage2_ocp;
        ocp.qp_mut().set_deadline(deadline.cloned());
        ocp.seed(x0, &us0);
        let data = OcpData {
            anchor: *x,
            goal,
            gamma,
            warm: &warm_states,
            neighbours: &self.nb_rows,
            conn: &self.conn_rows,
            lin_p: &self.rh_terms,
            discs: &[],
            fallback_us: &fallback_us,
        };
        let (min_it, max_it) = if cold {
            (COLD_ITERATIONS / 2, COLD_ITERATIONS)
        } else {
            (1, 3)
        };
        let mut out = ocp.sqp(&data, min_it, max_it);
        // Whether the budget cut the solve `out` comes from (the other-side re-seed below
        // replaces it only when that one solved).
        let cut = ocp.qp_mut().ran_out();
        if reseeded && (out.failed || out.max_safe_slack > SLACK_TOL) {
            // The seed's way round an obstacle may be closed (by a neighbour's plane), and
            // the SQP does not change sides: every tick re-seeds the same and needs the
            // same slack. A robot south of paper-sim's central obstacle whose way round
            // its east side a robot standing at its goal closed stood so for 6 s
            // (`fleet run`, one run in about 30). Try the other way round.
            let mut hx = vec![[0.0; 3]; n + 1];
            let mut hu = vec![[0.0; 3]; n];
            self.heuristic_around(goal, x0, 0.0, &robots, true, &mut hx, &mut hu);
            let ocp = &mut self.stage2_ocp;
            let keep = ocp.snapshot();
            ocp.seed(x0, &hu);
            let other = ocp.sqp(&data, min_it, max_it);
            if !other.failed && other.max_safe_slack <= SLACK_TOL {
                out = other;
            } else {
                ocp.restore(keep);
            }
        }
        let ocp = &mut self.stage2_ocp;
        let any_cut = ocp.qp_mut().ran_out();
        ocp.qp_mut().set_deadline(None);
        if out.failed && cut && out.sqp_iterations >= 2 && out.max_safe_slack <= SLACK_TOL {
            // Cut after a QP that solved: the iterate is that QP's rollout (`Ocp::sqp`
            // leaves it so, with that QP's slack in `out`). It is the plan when it passes
            // the exact checks of a finished solve; otherwise the tick falls back below.
            let v = ocp.rollout_violation(&data);
            if v <= crate::ocp::ROLLOUT_TOL {
                out.failed = false;
                out.rollout_violation = v;
            }
        }
        let slow = 0.1 * self.cfg.v_bounds[1];
        let model = self.cfg.model;
        let waits = ocp.inputs().first().is_none_or(|u| model.speed(u) < slow);
        if turning_round && !out.failed && out.max_safe_slack <= SLACK_TOL && waits {
            // A stalled robot whose goal is behind it, and whose plan does not drive now:
            // the go-to-goal rollout (turn towards the goal, then drive) from the measured
            // state itself, when it keeps every exact constraint. The optimal plan can
            // stand still for good: its nominal start takes the tube's freedom (18a) so
            // that the control law cancels its first turn (the lateral and heading
            // terms against a nominal −1.9 rad/s left ω ≈ 0), and the next tick plans
            // the same (lock step with the agents' margins, seed 27; a netns mTLS run).
            // From the measured state the feedback is zero and the turn is the robot's.
            let mut hx = vec![[0.0; 3]; n + 1];
            let mut hu = vec![[0.0; 3]; n];
            self.heuristic(goal, *x, 0.0, &robots, &mut hx, &mut hu);
            Self::take_if_safe(&mut self.stage2_ocp, *x, &hu, &data, &mut out);
        }
        let ocp = &mut self.stage2_ocp;
        if cold && !out.failed && out.max_safe_slack <= SLACK_TOL {
            Self::turn_first(ocp, &self.cfg, self.settle, goal, &data, &mut out);
        }
        let mut report = StageReport::from_sqp(&out);
        report.over_budget = any_cut;
        let reason = if out.failed && cut {
            Some(FallbackReason::OverBudget)
        } else if out.failed {
            Some(FallbackReason::Stage2Failed)
        } else if out.max_safe_slack > SLACK_TOL {
            Some(FallbackReason::SlackActive)
        } else if out.rollout_violation > crate::ocp::ROLLOUT_TOL {
            Some(FallbackReason::RolloutViolation)
        } else {
            None
        };
        if let Some(r) = reason {
            return self.fallback(k, x, r, report, warm_start, coupled);
        }
        let mut plan = Plan {
            k,
            states: ocp.states().to_vec(),
            inputs: ocp.inputs().to_vec(),
            parked: false,
        };
        plan.parked = self.is_parked(&plan);
        let goal = self.goal;
        if self.gamma.is_none() {
            // DMPC: γ₀ from its first solution.
            let last = plan.states[n];
            self.gamma = Some(self.initial_gamma((last[0] - goal[0]).hypot(last[1] - goal[1])));
            self.gamma_k = k;
        }
        let u_nominal = plan.inputs[0];
        let u = self.apply(x, &plan.states[0], &u_nominal);
        self.prev = Some(plan.clone());
        TickOutput {
            u,
            u_nominal,
            plan,
            warm_start,
            status: if self.stage1_failed {
                TickStatus::Fallback(FallbackReason::Stage1Failed)
            } else {
                TickStatus::Solved
            },
            stage1: self.stage1_report,
            stage2: report,
            coupled,
            late: self.late.clone(),
            yielding: self.yielding(k),
        }
    }

    /// Control law (19) within U, held to an arc that keeps clear of the obstacles
    /// ([`Self::clear_arc`]). DMPC applies the nominal input itself, saturated: its
    /// plan starts at the measured state, so the path it drives is the nominal's own,
    /// which the plan's arc check already kept clear.
    pub(crate) fn apply(&self, x: &State, nominal: &State, u_nominal: &Input) -> Input {
        let c = &self.cfg;
        match c.kind {
            ControllerKind::DiDtmpc if x.iter().all(|v| v.is_finite()) => {
                self.clear_arc(x, self.tube.control_in(x, nominal, u_nominal, &self.u_set))
            }
            _ => self.u_set.saturate(*u_nominal),
        }
    }

    /// The input actually applied, checked on the arc it drives from the measured
    /// state: the period's true path (held input, [`crate::arc::closest`]) must keep
    /// d_safe + ‖w̄_xy‖ from every obstacle (the disturbance of one period on top). The
    /// nominal's own arcs keep the tightened radius ([`crate::ocp`]), and the true
    /// robot is within r_p of them at the samples but may stray further in between
    /// ([`crate::tube::Tube::r_c`]); where the applied input's arc would cut in, its
    /// translational part is scaled by ½, ¼, then 0 (turning on the spot), whichever
    /// first keeps clear. A robot already inside that margin (a late command) must not
    /// get nearer than it is. Standing where it is keeps a robot as clear as it is now,
    /// so the last resort always passes.
    pub(crate) fn clear_arc(&self, x: &State, u: Input) -> Input {
        let c = &self.cfg;
        if !x.iter().all(|v| v.is_finite()) || c.obstacles.is_empty() {
            return u;
        }
        let margin = c.d_safe + c.disturbance[0].hypot(c.disturbance[1]);
        let clear = |u: &Input| {
            c.obstacles.iter().all(|o| {
                let now = (x[0] - o.center[0]).hypot(x[1] - o.center[1]);
                // A robot already inside the margin must not get nearer than it is.
                let keep = (o.radius + margin).min(now);
                now - u[0].hypot(u[2]) * c.dt >= keep
                    || crate::arc::closest(x, u, c.dt, o.center).distance >= keep - 1e-12
            })
        };
        if clear(&u) {
            return u;
        }
        for scale in [0.5, 0.25] {
            let v = [u[0] * scale, u[1], u[2] * scale];
            if self.u_set.violation(&v) <= 0.0 && clear(&v) {
                return v;
            }
        }
        self.u_set.saturate([0.0, u[1], 0.0])
    }

    /// The radius [m] of the terminal ball the nominal plan is held to at its goal (γ₀ is
    /// capped at it), and the scale of what the liveness rules count as at, near or far
    /// from the goal: the larger of r_p (the tube: the true state stays within r_p of
    /// the nominal, so the robot settles within twice this radius of its goal, what the
    /// tube can honour) and a quarter of a step at top speed (finer than one period of
    /// control places a driving robot; the floor of the tube-less DMPC, and what the
    /// paper scenario's small tube gets). It follows from the dynamics and the
    /// disturbance only: the scenario's `goal_tolerance` is a reporting key and does not
    /// enter control.
    pub fn settle_radius(&self) -> f64 {
        self.settle
    }

    /// The speed [m/s] the coupling range assumes a robot drives at: an omni robot's
    /// largest speed in U, a unicycle's `v_max` (the forward bound, as always).
    pub(crate) fn reach_speed(&self) -> f64 {
        match self.cfg.model {
            RobotModel::Unicycle => self.cfg.v_bounds[1].abs(),
            RobotModel::Omni3(_) => self.v_max,
        }
    }

    /// Stage 1 then Stage 2.
    pub fn step(&mut self, k: u64, x: &State, neighbours: &[Neighbour<'_>]) -> TickOutput {
        self.step_within(k, x, neighbours, None)
    }

    /// Stage 1 then Stage 2 within the time budget `deadline` (None: no limit, exactly
    /// [`Controller::step`]). Stage 1 may use [`STAGE1_SHARE`] of the budget and Stage 2
    /// what is left of the whole; a QP does not start once its share is spent. What a cut
    /// stage keeps is in the module docs ("Time budget"); the tick is then a solved tick
    /// with [`TickOutput::over_budget`] set, a [`FallbackReason::Stage1Failed`] tick (Stage 1
    /// had nothing usable, Stage 2 solved), or a [`FallbackReason::OverBudget`] fallback. A
    /// deadline that does not run out gives the plans of no deadline, bit for bit.
    pub fn step_within(
        &mut self,
        k: u64,
        x: &State,
        neighbours: &[Neighbour<'_>],
        deadline: Option<&Deadline>,
    ) -> TickOutput {
        self.stage1_within(k, x, neighbours, deadline);
        self.stage2_within(k, x, neighbours, deadline)
    }
}

#[cfg(test)]
#[path = "controller_tests.rs"]
mod tests;
