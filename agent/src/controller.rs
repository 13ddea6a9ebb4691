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
//!   first solution) capped at half the goal tolerance, γ_k = max(γ_min, ρ_γ γ_{k−1}).
//!   The cap matters: with a first warm start that ends decimetres short (a detour, or
//!   the stall below) the ball would shrink too slowly to ever pull the robot in within
//!   the tolerance. The first warm start itself aims at
//!   a ball of half the goal tolerance (elastic), and later warm starts at γ_k, so that
//!   γ₀ is small whenever the goal is reachable within the horizon (with a stalled first
//!   warm start γ₀ would be decimetres and shrink too slowly to matter). It is elastic (penalised slack,
//!   reported in `max_soft_slack`) because with a shrinking ball the shifted plan need
//!   not stay feasible.
//! - **Arrival (the stall trap)**: the shrinking terminal ball is what makes robots
//!   arrive: with v ≥ 0 and these weights the bare stage cost has a local optimum a few
//!   centimetres short of the goal (turning costs more than the remaining position
//!   error), but p_N must reach the ball, whose radius shrinks to γ_min, at a linear
//!   penalty far above that cost.
//! - **Neighbours** (DESIGN.md, "Safety when everyone solves at once"): robot j is coupled
//!   when the two previously exchanged plans bring the pair within
//!   max(r_comm, 2 v_max N dt + g') at some step of the horizon (closest approach, not
//!   only the current distance: two plans made while decoupled may already cross
//!   further ahead, and the shifted plans are the fallback; with a smaller range, e.g.
//!   r_comm alone, such a pair can collide, see `neighbour_rows`;
//!   released 0.1 m beyond: hysteresis; both robots of a pair compute the same
//!   distance from the same two plans, so they agree), at most `max_neighbours`, nearest
//!   first (ties by id). For each coupled j and κ = 0..N, with p̄_i, p̄_j the two previous
//!   plans at time k+κ (holding their last point) and n = (p̄_j − p̄_i)/‖·‖:
//!   nᵀ(p_i − p̄_i) ≤ ‖p̄_j − p̄_i‖/2 − g'/2 − r_p, with g' = √(g_min² + (v_max dt)²) so the
//!   chord between two samples also keeps g_min. Summing i's and j's rows gives
//!   ‖p_i − p_j‖ ≥ g' + 2 r_p for the new nominal plans, hence ≥ g' ≥ g_min for the true
//!   positions (each within r_p of its nominal by (18a)); the shifted plans satisfy the
//!   rows of the next tick, which keeps them feasible. When the previous plans are
//!   nearer than that (a fallback braked one of them, or real time put them there), the
//!   right-hand side is floored at 0: neither robot moves towards the other from its
//!   previous plan, so the pair does not get nearer and the rows stay feasible.
//!   Obstacle-role neighbours (silent or gone, held where they stop): nᵀ(p_i − p̄_j) ≤
//!   −(g' + r_p + extra), relaxed to the distance the robot already has when it is
//!   nearer (`obstacle_clearance`: a neighbour becomes an obstacle suddenly, nearer
//!   than that). A neighbour whose previous plan did not arrive must be given the
//!   `Late` role by the caller; while one is coupled the tick holds its course (the
//!   shifted previous plan, `FallbackReason::NeighbourLate`): the late robot solves
//!   against this robot's previous plan or holds its own course, and either way the
//!   pair keeps the separation of the two previous plans. (Keeping clear of its older
//!   plan as an obstacle instead let pairs come to 0.1 m over 20 % packet loss: both
//!   robots could move into the gap each thought the other had left.) A neighbour with
//!   non-finite data is not coupled (and is counted in `TickOutput::coupled` only when
//!   used).
//! - **Deadlocks**: symmetric encounters (antipodal swaps, the four-way crossing at the
//!   central obstacle of paper-sim) stall BVC-like schemes. The symmetry breaker is
//!   inside the safety argument: each cooperative pair's separating plane is rotated
//!   counter-clockwise by the same angle φ(d) ≤ 0.7 rad on both sides (see
//!   `Controller::tilt` for why the pairwise sum still gives the separation and why the
//!   shifted plans stay feasible), so a blocked pair slides past keeping right. A robot
//!   *wedged* for 1 s (no progress, a neighbour at the coupled separation, and every
//!   Stage 2 needing a slack: pressed between a neighbour and an obstacle) backs off
//!   for 3 ticks towards a subgoal 120° right of its goal direction
//!   (`Controller::deadlock_goal`). A linear right-hand cost term is kept but off
//!   (weight 0).
//!   A plan that has stalled short of the goal is re-seeded with a go-to-goal rollout
//!   that passes neighbours on their right-hand side; when that seed's way round an
//!   obstacle is closed (the Stage 2 needs a slack), the seed that passes obstacles on
//!   the other side is tried.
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
//!   died in its way), and applies (19) around it. A non-finite measured state follows the shifted plan
//!   open loop. A measured state far outside the tube around the nominal (the wheels
//!   did not follow) stops the robot where it is instead (`tracking_lost`). Each is a
//!   [`TickStatus::Fallback`] with its reason.
//!
//! The controller is pure: no I/O, no clock, no threads; callers time the stages.

use std::collections::BTreeMap;

use crate::model::{self, Input, State};
use crate::ocp::{Kind, NbRow, Ocp, OcpData, OcpSpec, SqpOut};
use crate::scenario::{ControllerKind, Integrator, Obstacle, RobotSpec, Scenario};
use crate::tube::{saturate, Tube};

/// Everything the controller needs from the scenario, per robot (shared by all robots).
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    /// Distance to the goal position that counts as arrived [m] (sizes the first terminal ball).
    pub goal_tolerance: f64,
    /// DI-DTMPC or the DMPC baseline.
    pub kind: ControllerKind,
    /// Discretisation.
    pub integrator: Integrator,
    /// Sampling period h [s].
    pub dt: f64,
    /// Horizon N.
    pub horizon: usize,
    /// Workspace `[[x_min, y_min], [x_max, y_max]]`.
    pub workspace: [[f64; 2]; 2],
    /// `[v_min, v_max]`.
    pub v_bounds: [f64; 2],
    /// `[omega_min, omega_max]`.
    pub omega_bounds: [f64; 2],
    /// diag(Q).
    pub q: [f64; 3],
    /// diag(R).
    pub r: [f64; 2],
    /// w̄.
    pub disturbance: [f64; 3],
    /// g_min.
    pub g_min: f64,
    /// d_safe.
    pub d_safe: f64,
    /// Stage-1 δ.
    pub delta: f64,
    /// Ĉ half-widths.
    pub consistency: [f64; 3],
    /// r_comm.
    pub r_comm: f64,
    /// ρ_γ.
    pub terminal_shrink: f64,
    /// γ_min.
    pub terminal_min: f64,
    /// Obstacles.
    pub obstacles: Vec<Obstacle>,
    /// Upper bound on coupled neighbours per tick (fixes the QP's row count).
    pub max_neighbours: usize,
    /// How far [m] a fresh plan may cut into its tightened safety constraints (slack
    /// or nonlinear rollout) and still be used instead of falling back. 0 in the
    /// lock-step simulator and in the networked agent (any slack falls back): a robot
    /// that finds itself inside a tightened set has that row relaxed to where it is,
    /// which needs no slack.
    pub safety_tolerance: f64,
    /// How far [m] an obstacle or workspace constraint may be relaxed towards a robot
    /// that finds itself inside it (`Ocp::obstacle_radius`). `None` (the lock-step
    /// simulator): the tube radius r_p, so the nominal still keeps d_safe itself. The
    /// networked agent: its real-time margin, what real time may eat; the scenario's
    /// clearance plus the tube is never relaxed there.
    pub relaxable: Option<f64>,
}

impl ControllerConfig {
    /// The controller configuration of a (validated) scenario.
    pub fn from_scenario(s: &Scenario) -> Self {
        Self {
            kind: s.controller,
            goal_tolerance: s.goal_tolerance,
            integrator: s.integrator,
            dt: s.dt,
            horizon: s.horizon,
            workspace: s.workspace,
            v_bounds: s.v_bounds,
            omega_bounds: s.omega_bounds,
            q: s.q,
            r: s.r,
            disturbance: s.disturbance,
            g_min: s.g_min,
            d_safe: s.d_safe,
            delta: s.delta,
            consistency: s.consistency,
            r_comm: s.r_comm,
            terminal_shrink: s.terminal_shrink,
            terminal_min: s.terminal_min,
            obstacles: s.obstacles.clone(),
            max_neighbours: s.robots.len().saturating_sub(1).min(8),
            safety_tolerance: 0.0,
            relaxable: None,
        }
    }
}

/// A nominal plan made at tick `k`: `states[κ]` is the predicted nominal state at
/// time `(k + κ)·dt`, κ = 0..=N, and `inputs[κ]` the nominal input on that step.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Tick at which the plan was made.
    pub k: u64,
    /// N + 1 predicted states.
    pub states: Vec<State>,
    /// N predicted inputs.
    pub inputs: Vec<Input>,
}

impl Plan {
    /// The predicted state at absolute tick `t` (≥ `self.k`); past the end of the
    /// horizon the plan holds its last state (the terminal controller is u = 0).
    /// An empty plan gives NaNs.
    pub fn state_at(&self, t: u64) -> State {
        let i = t.saturating_sub(self.k) as usize;
        match self.states.len() {
            0 => [f64::NAN; 3],
            n => self.states[i.min(n - 1)],
        }
    }

    /// A robot standing still at `x` from tick `k` on (what a robot announces before
    /// its first plan), with `horizon` steps.
    pub fn stationary(k: u64, x: State, horizon: usize) -> Self {
        Self {
            k,
            states: vec![x; horizon + 1],
            inputs: vec![[0.0, 0.0]; horizon],
        }
    }

    /// This plan shifted to start at tick `k` (≥ `self.k`): states from k on, holding
    /// the last one, inputs shifted with u = 0 once exhausted; same length.
    pub fn shifted(&self, k: u64) -> Self {
        let n = self.inputs.len();
        let off = k.saturating_sub(self.k) as usize;
        Self {
            k,
            states: (0..=n)
                .map(|i| self.state_at(self.k + (off + i) as u64))
                .collect(),
            inputs: (0..n)
                .map(|i| self.inputs.get(off + i).copied().unwrap_or([0.0, 0.0]))
                .collect(),
        }
    }

    fn is_finite(&self) -> bool {
        !self.states.is_empty()
            && self.states.iter().all(|s| s.iter().all(|v| v.is_finite()))
            && self.inputs.iter().all(|u| u.iter().all(|v| v.is_finite()))
    }
}

/// How a neighbour's plan is used in Stage 2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NeighbourRole {
    /// A live, punctual neighbour: the separation is shared (each robot keeps to its
    /// half of the gap between the two previously exchanged plans; DESIGN.md, "Safety
    /// when everyone solves at once").
    Cooperative,
    /// A neighbour that will not move from the given plan's points but cannot be trusted
    /// to do its half (silent or gone, held where its gateway stops it): this robot
    /// keeps the whole `g_min` plus `extra_margin` [m] from the given plan.
    Obstacle {
        /// Additional clearance [m], e.g. how far the robot may have driven since.
        extra_margin: f64,
    },
    /// A live neighbour whose plan from the previous tick did not arrive (the given plan
    /// is older). It may be solving right now from this robot's previous plan (it got
    /// that one) and keep to its half of the gap to it, or be holding its own course
    /// (it did not): so while it is coupled this robot holds its course too, and the
    /// tick follows the shifted previous plan (`FallbackReason::NeighbourLate`).
    /// `extra_margin` [m] is how far it may have moved since the given plan (used to
    /// decide whether it is in coupling range; infinite when no plan of it has
    /// arrived yet and the given one is a placeholder: it may be anywhere).
    Late {
        /// How far [m] the neighbour may be from the given plan.
        extra_margin: f64,
    },
}

/// A neighbour's latest plan as this robot holds it.
#[derive(Debug, Clone, Copy)]
pub struct Neighbour<'a> {
    /// Its robot id.
    pub id: u32,
    /// Its latest plan.
    pub plan: &'a Plan,
    /// How to treat it.
    pub role: NeighbourRole,
}

/// Why a tick did not use a fresh optimal plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FallbackReason {
    /// Stage 1 QP failed; Stage 2 ran on the shifted previous warm start.
    Stage1Failed,
    /// Stage 2 was infeasible or the solver failed.
    Stage2Failed,
    /// Stage 2 needed a slack on a hard constraint.
    SlackActive,
    /// The nonlinear rollout of Stage 2's solution violated an exact safety constraint.
    RolloutViolation,
    /// The measured state was not finite; the shifted previous plan is followed open loop.
    InvalidState,
    /// A coupled neighbour's plan of the previous tick did not arrive
    /// ([`NeighbourRole::Late`]): the robot holds its course (the shifted previous plan),
    /// which keeps the pair apart whichever plan of this robot the neighbour solves
    /// against.
    NeighbourLate,
    /// The measured state was far outside the tube around the nominal
    /// ([`Controller::tracking_lost`]): the robot did not follow its commands (a gateway
    /// or motor link that stalled, a robot held or pushed). The tick stops the robot
    /// where it is and publishes that; the next tick plans afresh from there.
    TrackingLost,
    /// A networked agent's tick that fell back for a reason the recorder does not know
    /// (a status code of a newer agent).
    Unreported,
}

impl FallbackReason {
    /// The code a status message carries (`proto::Status::fallback_reason`; 0 is "did
    /// not fall back").
    pub fn code(self) -> u8 {
        match self {
            Self::Stage1Failed => 1,
            Self::Stage2Failed => 2,
            Self::SlackActive => 3,
            Self::RolloutViolation => 4,
            Self::InvalidState => 5,
            Self::NeighbourLate => 6,
            Self::TrackingLost => 7,
            Self::Unreported => 255,
        }
    }

    /// The reason of a status code: `None` for 0, `Unreported` for a code this version
    /// does not know.
    pub fn from_code(code: u8) -> Option<Self> {
        Some(match code {
            0 => return None,
            1 => Self::Stage1Failed,
            2 => Self::Stage2Failed,
            3 => Self::SlackActive,
            4 => Self::RolloutViolation,
            5 => Self::InvalidState,
            6 => Self::NeighbourLate,
            7 => Self::TrackingLost,
            _ => Self::Unreported,
        })
    }
}

/// Outcome of a tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TickStatus {
    /// Both stages solved; the applied input comes from the fresh plan.
    Solved,
    /// The tick fell back to the shifted previous plan (braking when none is left).
    Fallback(FallbackReason),
}

/// Solver figures of one stage in one tick.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageReport {
    /// SQP iterations taken.
    pub sqp_iterations: u32,
    /// Total interior-point iterations over those QPs.
    pub qp_iterations: u32,
    /// Largest slack used on a safety row (obstacle, workspace, neighbour) [m]; 0 when
    /// none. Stage 2 falls back when it is positive.
    pub max_slack: f64,
    /// Horizon step κ of that slack.
    pub max_slack_step: u32,
    /// Largest slack on the liveness rows (consistency (18d), terminal ball (18e)) [m].
    pub max_soft_slack: f64,
    /// Largest violation of the exact safety constraints by the nonlinear rollout [m].
    pub rollout_violation: f64,
}

impl StageReport {
    fn from_sqp(o: &SqpOut) -> Self {
        Self {
            sqp_iterations: o.sqp_iterations,
            qp_iterations: o.qp_iterations,
            max_slack: o.max_safe_slack,
            max_slack_step: o.max_safe_slack_step,
            max_soft_slack: o.max_soft_slack,
            rollout_violation: o.rollout_violation,
        }
    }
}

/// What one tick produces.
#[derive(Debug, Clone)]
pub struct TickOutput {
    /// Input to apply on [t, t + dt): u*[k|k] + K(x[k], x*[k|k]) (eq. 19), within U.
    pub u: Input,
    /// Nominal part u*[k|k].
    pub u_nominal: Input,
    /// The nominal plan x*[·|k], u*[·|k] (to publish to neighbours).
    pub plan: Plan,
    /// The Stage-1 warm start of this tick (None for DMPC).
    pub warm_start: Option<Plan>,
    /// Solved or fell back, and why.
    pub status: TickStatus,
    /// Stage-1 figures.
    pub stage1: StageReport,
    /// Stage-2 figures.
    pub stage2: StageReport,
    /// Ids of the neighbours coupled in this tick's Stage 2.
    pub coupled: Vec<u32>,
}

impl TickOutput {
    /// A networked agent's first tick (at start and after a restart): it announces that
    /// it stands where it is and commands zero. A robot that plans before its
    /// neighbours hold a plan of it could pick a plan that crosses theirs (nobody is
    /// coupled to anybody), and a fallback to crossing plans is not safe; from the next
    /// tick on every pair shares a pair of plans.
    pub fn announce(k: u64, x: &State, horizon: usize) -> Self {
        Self {
            u: [0.0, 0.0],
            u_nominal: [0.0, 0.0],
            plan: Plan::stationary(k, *x, horizon),
            warm_start: None,
            status: TickStatus::Solved,
            stage1: StageReport::default(),
            stage2: StageReport::default(),
            coupled: Vec::new(),
        }
    }
}

/// Errors building a controller (bad configuration).
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    /// The configuration cannot produce a controller.
    #[error("controller configuration: {0}")]
    Config(String),
}

/// Hysteresis of the neighbour selection [m] beyond r_comm.
pub const NEIGHBOUR_HYSTERESIS: f64 = 0.1;
/// Right-hand rule: range beyond the coupled separation [m] and weight [cost/m].
/// (Off by default: in our runs it slowed paper-sim down more than it helped the swaps;
/// the deadlock escape below does that job.)
const RH_RANGE: f64 = 0.3;
const RH_WEIGHT: f64 = 0.0;
/// Largest rotation of a cooperative separating plane [rad] (see `Controller::tilt`).
const PLANE_TILT_MAX: f64 = 0.7;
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
/// Terminal weight P_f = `TERMINAL_WEIGHT`·Q.
pub const TERMINAL_WEIGHT: f64 = 10.0;
/// Distance from the goal [m] beyond which a stopped plan counts as stalled.
const ARRIVAL_RADIUS: f64 = 0.01;
/// A plan that stands still for its first `STALL_STEPS` steps away from the goal counts
/// as stalled (see `stalled`).
const STALL_STEPS: usize = 3;
/// SQP iterations at the first tick (cold start).
const COLD_ITERATIONS: u32 = 8;
/// How fast [m per step] a relaxed obstacle-role clearance grows back to the full one
/// (see `Controller::obstacle_clearance`): 0.1 m/s, a fifth of the top speed.
const ESCAPE_RATE: f64 = 0.02;
/// Steps before that growth starts: time to turn away first (a half turn at the
/// tightened turn rate takes about four steps).
const ESCAPE_AFTER: usize = 4;
/// Safety slack above which a tick falls back [m]: see [`crate::ocp::SLACK_ACCEPT`].
const SLACK_TOL: f64 = crate::ocp::SLACK_ACCEPT;

/// How far beyond the tube and the relaxable margin the measured position may be from
/// the nominal [m], and the heading beyond h_θ [rad], before the tick counts the
/// tracking as lost (`Controller::tracking_lost`). Networked agents on paper-sim are
/// within 34 mm and 0.49 rad of their nominal (11 lossy netns runs, 3700 ticks: r_p
/// 13 mm, margin 15 mm, h_θ 0.18 rad); a gateway that stalled for 2.4 s put one 86 mm and
/// 1.3 rad off after a tick and 0.4 m off later.
const TRACKING_SLACK: [f64; 2] = [0.03, 0.6];

/// How far [m] a fallback plan may cross a neighbour row before it brakes (rounding).
const BRAKE_TOL: f64 = 1e-3;

/// One robot's controller, allocated once and re-solved every tick.
#[derive(Debug)]
pub struct Controller {
    cfg: ControllerConfig,
    id: u32,
    goal: State,
    tube: Tube,
    g_prime: f64,
    stage1_ocp: Option<Ocp>,
    stage2_ocp: Ocp,
    prev: Option<Plan>,
    warm: Option<Plan>,
    prev_warm: Option<Plan>,
    stage1_report: StageReport,
    stage1_failed: bool,
    gamma: Option<f64>,
    gamma_k: u64,
    coupled: BTreeMap<u32, bool>,
    /// Coupled neighbours of this tick whose previous plan is missing (late).
    late: Vec<u32>,
    nb_rows: Vec<Option<NbRow>>,
    rh_terms: Vec<[f64; 2]>,
    last_distance: Option<f64>,
    blocked_ticks: u32,
    /// Solving ticks in a row stuck beside a neighbour, wedged or not.
    stalled_ticks: u32,
    /// The last Stage 2 solved needed a safety slack or failed (see `deadlock_goal`).
    last_needed_slack: bool,
    escape_until: u64,
}

impl Controller {
    /// A controller for `robot` under `cfg`.
    ///
    /// # Errors
    /// [`ControllerError::Config`] when the configuration is unusable (e.g. no tube exists
    /// for the disturbance bound).
    pub fn new(cfg: &ControllerConfig, robot: &RobotSpec) -> Result<Self, ControllerError> {
        let c = cfg;
        let ok = c.dt.is_finite() && c.dt > 0.0 && c.horizon >= 2 && c.v_bounds[1] > c.v_bounds[0];
        if !ok {
            return Err(ControllerError::Config(
                "dt, horizon or v_bounds unusable".into(),
            ));
        }
        let tube = match c.kind {
            ControllerKind::DiDtmpc => {
                Tube::design(c.disturbance, c.dt, c.v_bounds[1], c.integrator)
                    .map_err(|e| ControllerError::Config(e.to_string()))?
            }
            ControllerKind::Dmpc => Tube::none(),
        };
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
        let u_hat = [
            [
                c.v_bounds[0],
                (c.v_bounds[1] - tube.du[0]).max(c.v_bounds[0]),
            ],
            [
                (c.omega_bounds[0] + tube.du[1]).min(0.0),
                (c.omega_bounds[1] - tube.du[1]).max(0.0),
            ],
        ];
        let base = OcpSpec {
            kind: Kind::Stage1,
            n: c.horizon,
            dt: c.dt,
            integrator: c.integrator,
            q: c.q,
            r: c.r,
            q_terminal,
            obstacles: obstacles(c.delta),
            workspace: tighten(c.delta),
            u_bounds: [c.v_bounds, c.omega_bounds],
            max_neighbours: 0,
            consistency: c.consistency,
            tube: (tube.r_p, tube.h_theta),
            // Stage 1 is a warm start, not a safety constraint: its δ-tightened sets are
            // relaxed to wherever its anchor is (Stage 2's nominal may legitimately be
            // nearer than δ). Stage 2 and DMPC get the configured bound below.
            relaxable: f64::INFINITY,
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
                    u_bounds: u_hat,
                    max_neighbours: c.max_neighbours,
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
                    max_neighbours: c.max_neighbours,
                    relaxable: c.relaxable.unwrap_or(dmpc_margin),
                    ..base
                }),
            ),
        };
        let step = c.v_bounds[1].abs().max(c.v_bounds[0].abs()) * c.dt;
        Ok(Self {
            cfg: cfg.clone(),
            id: robot.id,
            goal: robot.goal,
            tube,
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
            nb_rows: vec![None; (c.horizon + 1) * c.max_neighbours],
            rh_terms: vec![[0.0; 2]; c.horizon + 1],
            last_distance: None,
            blocked_ticks: 0,
            stalled_ticks: 0,
            last_needed_slack: false,
            escape_until: 0,
        })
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

    /// A go-to-goal rollout of `n` steps from `x0` that steers around the (inflated)
    /// obstacles: the cold-start initial guess of the SQP.
    /// Robots (`robots`: positions) are passed keeping them on the left (the
    /// right-hand rule), obstacles on the side the goal direction suggests.
    fn heuristic(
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
    fn heuristic_around(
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
            let u = if d < 0.5 * c.goal_tolerance {
                // Arrived: turn to the goal heading, the short way. Steering at the goal
                // point from a few centimetres (it flips behind the robot as soon as it
                // is passed) spun the seed round and round, and the SQP kept the spins
                // (a robot pirouetting for seconds at its goal).
                let e = model::wrap_angle(goal[2] - x[2]);
                [
                    c.v_bounds[0].max(0.0),
                    (e / c.dt).clamp(c.omega_bounds[0] * 0.5, c.omega_bounds[1] * 0.5),
                ]
            } else {
                [
                    (0.8 * d).min(c.v_bounds[1]).max(c.v_bounds[0]) * head.cos().max(0.0),
                    (head / c.dt).clamp(c.omega_bounds[0] * 0.5, c.omega_bounds[1] * 0.5),
                ]
            };
            x = model::step(&x, &u, c.dt, c.integrator);
            out_u[k] = u;
            out_x[k + 1] = x;
        }
    }

    /// γ₀ from the terminal distance `d` of the first plan, capped at half the goal
    /// tolerance so that a plan that ends in the ball ends at an arrived position.
    fn initial_gamma(&self, d: f64) -> f64 {
        d.min(0.5 * self.cfg.goal_tolerance)
            .max(self.cfg.terminal_min)
    }

    /// Whether a plan has stalled short of the goal: it ends farther than a fifth of the
    /// goal tolerance-scale radius (1 cm) from the goal while hardly moving, or it
    /// starts more than twice the goal tolerance away and stands still for its first
    /// [`STALL_STEPS`] steps (procrastination: it plans to move later, and at the next
    /// tick again later). One SQP iteration linearised at a stopped unicycle cannot find
    /// the turn-then-drive manoeuvre (at v = 0 the linearisation has no lateral
    /// direction), so such ticks re-seed the linearisation with the go-to-goal rollout
    /// and take cold iterations; a robot that waits for a neighbour still waits.
    fn stalled(&self, p: &Plan) -> bool {
        let last = p.states.last().copied().unwrap_or(self.goal);
        let d = (last[0] - self.goal[0]).hypot(last[1] - self.goal[1]);
        let slow = 0.1 * self.cfg.v_bounds[1];
        let vmax = p.inputs.iter().map(|u| u[0].abs()).fold(0.0, f64::max);
        let first = p.states.first().copied().unwrap_or(self.goal);
        let d0 = (first[0] - self.goal[0]).hypot(first[1] - self.goal[1]);
        let waits = p.inputs.len() >= STALL_STEPS
            && p.inputs[..STALL_STEPS].iter().all(|u| u[0].abs() < slow);
        (d > ARRIVAL_RADIUS && vmax < slow) || (waits && d0 > 2.0 * self.cfg.goal_tolerance)
    }

    /// Whether the goal lies more than 90° off the heading of a robot at `x` that is
    /// more than twice the goal tolerance from it (the robot has to turn round).
    fn goal_behind(&self, x: &State) -> bool {
        let (dx, dy) = (self.goal[0] - x[0], self.goal[1] - x[1]);
        dx.hypot(dy) > 2.0 * self.cfg.goal_tolerance
            && model::wrap_angle(dy.atan2(dx) - x[2]).abs() > std::f64::consts::FRAC_PI_2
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
        let mut us = vec![[0.0; 2]; n];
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
        ocp.us.copy_from_slice(&us);
        ocp.rollout(anchor);
        // The warm start aims at the same terminal ball; before γ₀ exists (first tick)
        // at a ball of half the goal tolerance.
        let gamma = Some(self.gamma.unwrap_or(0.5 * self.cfg.goal_tolerance));
        let data = OcpData {
            anchor,
            goal,
            gamma,
            warm: &[],
            neighbours: &[],
            lin_p: &[],
            discs: &standing,
            fallback_us: &[],
        };
        let iters = if cold { COLD_ITERATIONS } else { 1 };
        let out = ocp.sqp(&data, iters, iters);
        self.stage1_report = StageReport::from_sqp(&out);
        let plan = if out.failed {
            self.stage1_failed = true;
            // The shifted previous warm start, rolled out from the anchor.
            ocp.us.copy_from_slice(&us);
            ocp.rollout(anchor);
            Plan {
                k,
                states: ocp.xs.clone(),
                inputs: ocp.us.clone(),
            }
        } else {
            Plan {
                k,
                states: ocp.xs.clone(),
                inputs: ocp.us.clone(),
            }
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
        let n = self.cfg.horizon;
        let warm_start = self.warm.take();
        if let Some(w) = &warm_start {
            self.prev_warm = Some(w.clone());
        }
        if !x.iter().all(|v| v.is_finite()) {
            // No rows this tick: the fallback follows the shifted plan unchecked.
            self.nb_rows.iter_mut().for_each(|r| *r = None);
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
        coupled.extend_from_slice(&self.late);
        if self.tracking_lost(k, x) {
            return self.stop_here(k, x, warm_start, coupled);
        }
        if !self.late.is_empty() {
            // Hold the course: the pair stays apart whichever plan of ours the late
            // neighbour solves against (it got our previous plan and keeps its half of
            // the gap to it, or it did not and holds its own course). Solving afresh
            // against its older plan could take the half it is entitled to.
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
        let (goal, gamma) = self.deadlock_goal(k, x, &robots);
        let escaping = k < self.escape_until;
        // Linearisation point.
        let mut xs0 = vec![[0.0; 3]; n + 1];
        let mut us0 = vec![[0.0; 2]; n];
        let mut cold = false;
        let mut reseeded = false;
        let x0 = match (kind, self.prev.as_ref(), warm_start.as_ref()) {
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
        let warm_states: Vec<State> = warm_start
            .as_ref()
            .map(|w| w.states.clone())
            .unwrap_or_default();
        let turning_round = reseeded && self.goal_behind(x);
        let ocp = &mut self.stage2_ocp;
        ocp.us.copy_from_slice(&us0);
        ocp.rollout(x0);
        let data = OcpData {
            anchor: *x,
            goal,
            gamma,
            warm: &warm_states,
            neighbours: &self.nb_rows,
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
        if reseeded && (out.failed || out.max_safe_slack > SLACK_TOL) {
            // The seed's way round an obstacle may be closed (by a neighbour's plane), and
            // the SQP does not change sides: every tick re-seeds the same and needs the
            // same slack. A robot south of paper-sim's central obstacle whose way round
            // its east side a robot standing at its goal closed stood so for 6 s
            // (`fleet run`, one run in about 30). Try the other way round.
            let mut hx = vec![[0.0; 3]; n + 1];
            let mut hu = vec![[0.0; 2]; n];
            self.heuristic_around(goal, x0, 0.0, &robots, true, &mut hx, &mut hu);
            let ocp = &mut self.stage2_ocp;
            let (keep_x, keep_u) = (ocp.xs.clone(), ocp.us.clone());
            ocp.us.copy_from_slice(&hu);
            ocp.rollout(x0);
            let other = ocp.sqp(&data, min_it, max_it);
            if !other.failed && other.max_safe_slack <= SLACK_TOL {
                out = other;
            } else {
                ocp.xs = keep_x;
                ocp.us = keep_u;
            }
        }
        let ocp = &mut self.stage2_ocp;
        let slow = 0.1 * self.cfg.v_bounds[1];
        let waits = ocp.us[0][0].abs() < slow;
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
            let mut hu = vec![[0.0; 2]; n];
            self.heuristic(goal, *x, 0.0, &robots, &mut hx, &mut hu);
            Self::take_if_safe(&mut self.stage2_ocp, *x, &hu, &data, &mut out);
        }
        let ocp = &mut self.stage2_ocp;
        if cold && !out.failed && out.max_safe_slack <= SLACK_TOL {
            Self::turn_first(ocp, &self.cfg, self.goal, &data, &mut out);
        }
        let report = StageReport::from_sqp(&out);
        let reason = if out.failed {
            Some(FallbackReason::Stage2Failed)
        } else if out.max_safe_slack > SLACK_TOL.max(self.cfg.safety_tolerance) {
            Some(FallbackReason::SlackActive)
        } else if out.rollout_violation > crate::ocp::ROLLOUT_TOL.max(self.cfg.safety_tolerance) {
            Some(FallbackReason::RolloutViolation)
        } else {
            None
        };
        self.last_needed_slack = matches!(
            reason,
            Some(FallbackReason::SlackActive | FallbackReason::Stage2Failed)
        );
        if let Some(r) = reason {
            return self.fallback(k, x, r, report, warm_start, coupled);
        }
        let plan = Plan {
            k,
            states: ocp.xs.clone(),
            inputs: ocp.us.clone(),
        };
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
        }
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
    fn deadlock_goal(&mut self, k: u64, x: &State, robots: &[[f64; 2]]) -> (State, Option<f64>) {
        let g = self.goal;
        let d = (x[0] - g[0]).hypot(x[1] - g[1]);
        let close = robots
            .iter()
            .any(|p| (p[0] - x[0]).hypot(p[1] - x[1]) < self.g_prime + 2.0 * self.tube.r_p + 0.15);
        let stuck = self
            .last_distance
            .is_some_and(|l| l - d < 0.005 && d > self.cfg.goal_tolerance);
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
            ([x[0] + l * rx, x[1] + l * ry, ry.atan2(rx)], None)
        } else {
            (g, self.gamma)
        }
    }

    /// Control law (19) within U (DMPC: the nominal input itself, saturated).
    fn apply(&self, x: &State, nominal: &State, u_nominal: &Input) -> Input {
        let c = &self.cfg;
        match c.kind {
            ControllerKind::DiDtmpc if x.iter().all(|v| v.is_finite()) => {
                self.tube
                    .control(x, nominal, u_nominal, c.v_bounds, c.omega_bounds)
            }
            _ => saturate(*u_nominal, c.v_bounds, c.omega_bounds),
        }
    }

    /// Whether the measured state `x` is so far from the nominal of tick `k` (the
    /// previous plan's state) that the tube no longer holds: the position more than
    /// r_p + the relaxable margin + `TRACKING_SLACK[0]` off, or the heading more than
    /// h_θ + `TRACKING_SLACK[1]`. Following the plan from there would be the control
    /// law (19) outside the set it is designed for, saturated, chasing a nominal that
    /// the neighbours believe is where the robot is: after a 2.4 s gateway stall it
    /// drove a robot through an obstacle's margin and to 0.11 m of another (netns,
    /// 20 % loss). Only DI-DTMPC has a nominal to lose (DMPC plans from `x`).
    pub fn tracking_lost(&self, k: u64, x: &State) -> bool {
        if self.cfg.kind != ControllerKind::DiDtmpc {
            return false;
        }
        let Some(p) = self.prev.as_ref().filter(|p| p.is_finite()) else {
            return false;
        };
        let z = p.state_at(k);
        let relax = self.cfg.relaxable.unwrap_or(self.tube.r_p);
        let pos = (x[0] - z[0]).hypot(x[1] - z[1]);
        let heading = model::wrap_angle(x[2] - z[2]).abs();
        pos > self.tube.r_p + relax + TRACKING_SLACK[0]
            || heading > self.tube.h_theta + TRACKING_SLACK[1]
    }

    /// The tick of a robot that lost its tracking: stop (u = 0; a unicycle stops at
    /// once) and publish a plan that stands at the measured state, so the neighbours
    /// see where the robot is; the next tick finds a stalled plan and re-seeds from it.
    fn stop_here(
        &mut self,
        k: u64,
        x: &State,
        warm_start: Option<Plan>,
        coupled: Vec<u32>,
    ) -> TickOutput {
        let plan = Plan::stationary(k, *x, self.cfg.horizon);
        self.prev = Some(plan.clone());
        TickOutput {
            u: saturate([0.0, 0.0], self.cfg.v_bounds, self.cfg.omega_bounds),
            u_nominal: [0.0, 0.0],
            plan,
            warm_start,
            status: TickStatus::Fallback(FallbackReason::TrackingLost),
            stage1: self.stage1_report,
            stage2: StageReport::default(),
            coupled,
        }
    }

    fn fallback(
        &mut self,
        k: u64,
        x: &State,
        reason: FallbackReason,
        stage2: StageReport,
        warm_start: Option<Plan>,
        coupled: Vec<u32>,
    ) -> TickOutput {
        let n = self.cfg.horizon;
        let plan = match self.prev.as_ref() {
            Some(p) if p.is_finite() => self.brake_before_conflict(p.shifted(k)),
            _ if x.iter().all(|v| v.is_finite()) => Plan::stationary(k, *x, n),
            _ => Plan::stationary(k, [0.0; 3], n),
        };
        let u_nominal = plan.inputs.first().copied().unwrap_or([0.0, 0.0]);
        let u = match self.prev {
            Some(_) => self.apply(x, &plan.states[0], &u_nominal),
            None => saturate([0.0, 0.0], self.cfg.v_bounds, self.cfg.omega_bounds),
        };
        if self.prev.is_some() || x.iter().all(|v| v.is_finite()) {
            self.prev = Some(plan.clone());
        }
        TickOutput {
            u,
            u_nominal,
            plan,
            warm_start,
            status: TickStatus::Fallback(reason),
            stage1: self.stage1_report,
            stage2,
            coupled,
        }
    }

    /// The fallback plan: `shifted` up to its last step that keeps this tick's neighbour
    /// rows, then stopped there (u = 0; a unicycle can stop at once). The shifted plan
    /// keeps the rows of cooperative neighbours by construction, but not those of a
    /// neighbour that has just become an obstacle somewhere its old plan did not go —
    /// following it would drive into that robot.
    fn brake_before_conflict(&self, mut plan: Plan) -> Plan {
        let m = self.cfg.max_neighbours;
        let n = plan.inputs.len();
        let breaks = |kk: usize, p: &State| {
            self.nb_rows[kk * m..(kk + 1) * m]
                .iter()
                .flatten()
                .any(|r| r.n[0] * p[0] + r.n[1] * p[1] > r.rhs + BRAKE_TOL)
        };
        let Some(first) = (0..=n).find(|&kk| breaks(kk, &plan.states[kk])) else {
            return plan;
        };
        let stop = first.saturating_sub(1);
        let hold = plan.states[stop];
        for kk in stop..=n {
            plan.states[kk] = hold;
        }
        for u in plan.inputs.iter_mut().skip(stop) {
            *u = [0.0, 0.0];
        }
        plan
    }

    /// Selects the coupled neighbours and fills the per-step rows; returns their ids.
    fn neighbour_rows(&mut self, k: u64, x: &State, neighbours: &[Neighbour<'_>]) -> Vec<u32> {
        let c = &self.cfg;
        let n = c.horizon;
        let m = c.max_neighbours;
        self.nb_rows.iter_mut().for_each(|r| *r = None);
        self.rh_terms.iter_mut().for_each(|r| *r = [0.0; 2]);
        self.late.clear();
        let own = match self.prev.as_ref() {
            Some(p) if p.is_finite() => p.clone(),
            _ => Plan::stationary(k, *x, n),
        };
        let p_own0 = own.state_at(k);
        let mut cands: Vec<(f64, u32, usize)> = Vec::new();
        for (idx, nb) in neighbours.iter().enumerate() {
            if nb.id == self.id || !nb.plan.is_finite() {
                continue;
            }
            // Closest approach of the two exchanged plans over the horizon.
            let d = (0..=n as u64)
                .map(|i| {
                    let (a, b) = (own.state_at(k + i), nb.plan.state_at(k + i));
                    (a[0] - b[0]).hypot(a[1] - b[1])
                })
                .fold(f64::INFINITY, f64::min);
            let was = self.coupled.get(&nb.id).copied().unwrap_or(false);
            let unsure = match nb.role {
                NeighbourRole::Late { extra_margin } => extra_margin.max(0.0),
                _ => 0.0,
            };
            // Coupling range: every robot that can be reached within the horizon. Two
            // robots that plan decoupled may each move their plan anywhere within
            // v_max·κ·dt of the old one at step κ, so a pair decoupled at r_comm < reach
            // can exchange plans that already conflict, and then neither the rows nor the
            // fallback (the shifted conflicting plans) can separate them (seen in tests
            // after a tick-0 fallback). The rows of far robots never bind and, through
            // the nearest-row slots of the QP, cost no QP size.
            let reach = c
                .r_comm
                .max(2.0 * c.v_bounds[1].abs() * c.dt * n as f64 + self.g_prime);
            let d_any = d - unsure;
            let within = d_any <= reach || (was && d_any <= reach + NEIGHBOUR_HYSTERESIS);
            self.coupled.insert(nb.id, within);
            if within && matches!(nb.role, NeighbourRole::Late { .. }) {
                // No rows: this tick holds its course (see `NeighbourRole::Late`).
                self.late.push(nb.id);
            } else if within {
                cands.push((d, nb.id, idx));
            }
        }
        cands.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        cands.truncate(m);
        let half_g = 0.5 * self.g_prime;
        let r_p = self.tube.r_p;
        let mut ids = Vec::with_capacity(cands.len());
        for (slot, &(_, id, idx)) in cands.iter().enumerate() {
            let nb = &neighbours[idx];
            ids.push(id);
            let d0 = {
                let pj = nb.plan.state_at(k);
                [pj[0] - p_own0[0], pj[1] - p_own0[1]]
            };
            for kk in 0..=n {
                let t = k + kk as u64;
                let pi = own.state_at(t);
                let pj = nb.plan.state_at(t);
                let mut dv = [pj[0] - pi[0], pj[1] - pi[1]];
                let mut dist = dv[0].hypot(dv[1]);
                if dist < 1e-9 {
                    // Degenerate: the direction between the current positions, else by id.
                    dv = d0;
                    let d0n = dv[0].hypot(dv[1]);
                    dv = if d0n > 1e-9 {
                        [dv[0] / d0n, dv[1] / d0n]
                    } else if self.id < id {
                        [1.0, 0.0]
                    } else {
                        [-1.0, 0.0]
                    };
                    dist = 0.0;
                } else {
                    dv = [dv[0] / dist, dv[1] / dist];
                }
                let (nrm, rhs) = match nb.role {
                    NeighbourRole::Cooperative => {
                        // Right-hand rule on the plane itself: rotate the normal
                        // counter-clockwise by φ(d), the same φ on both sides (both
                        // robots compute it from the same two plans), see `tilt`.
                        let phi = self.tilt(dist);
                        let (sp, cp) = phi.sin_cos();
                        let m = [cp * dv[0] - sp * dv[1], sp * dv[0] + cp * dv[1]];
                        let base = m[0] * pi[0] + m[1] * pi[1];
                        // Two previous plans nearer than the rows need (one robot
                        // braked out of a fallback, a late tick): each may then not move
                        // towards the other from its previous plan, so the pair does not
                        // get nearer and can move apart, instead of both rows being
                        // infeasible and both robots falling back, braked, for good.
                        let half_gap = 0.5 * dist * cp - half_g - r_p;
                        (m, base + half_gap.max(crate::ocp::LIN_BUFFER))
                    }
                    NeighbourRole::Obstacle { extra_margin }
                    | NeighbourRole::Late { extra_margin } => (
                        dv,
                        dv[0] * pj[0] + dv[1] * pj[1]
                            - self.obstacle_clearance(x, nb.plan.state_at(k), extra_margin, kk),
                    ),
                };
                self.nb_rows[kk * m + slot] = Some(NbRow { n: nrm, rhs });
                // Right-hand rule: a linear cost pulling p_i to its right of the line
                // towards j when the two plans come close (cost only: safety untouched).
                let near = self.g_prime + 2.0 * r_p;
                let (rh_range, rh_weight) = (RH_RANGE, RH_WEIGHT);
                if kk >= 1
                    && matches!(nb.role, NeighbourRole::Cooperative)
                    && dist < near + rh_range
                {
                    let w = rh_weight * (1.0 - (dist - near) / rh_range).clamp(0.0, 1.0);
                    self.rh_terms[kk][0] -= w * dv[1];
                    self.rh_terms[kk][1] += w * dv[0];
                }
            }
        }
        ids
    }

    /// The obstacle-role neighbours whose plan stands still (held where they stop) as
    /// Stage-1 discs: centre, and the clearance Stage 2 keeps from them with δ in place
    /// of the tube radius, g' + δ + extra margin (relaxed like any Stage-1 obstacle
    /// when the anchor is nearer).
    fn standing(&self, neighbours: &[Neighbour<'_>]) -> Vec<([f64; 2], f64)> {
        neighbours
            .iter()
            .filter_map(|nb| match nb.role {
                NeighbourRole::Obstacle { extra_margin } => {
                    let p0 = nb.plan.states.first()?;
                    let still = nb
                        .plan
                        .states
                        .iter()
                        .all(|s| (s[0] - p0[0]).abs() < 1e-9 && (s[1] - p0[1]).abs() < 1e-9);
                    let ok = still && p0[0].is_finite() && p0[1].is_finite();
                    ok.then(|| {
                        let r = self.g_prime + self.cfg.delta + extra_margin.max(0.0);
                        ([p0[0], p0[1]], r)
                    })
                }
                NeighbourRole::Cooperative | NeighbourRole::Late { .. } => None,
            })
            .collect()
    }

    /// A re-seeded (stalled) plan whose goal lies behind the robot and that does not
    /// drive now is replaced by turning in place towards the goal for one step, then
    /// standing. The cost makes such a robot put the turn off (turning away from the
    /// goal heading costs heading error at once, the position it gains is little), so
    /// a robot that had overshot its goal facing away turned 0.06 rad a tick and never
    /// came back. Turning in place moves no position: taken when the rollout keeps
    /// every exact safety constraint, as any plan.
    fn turn_first(
        ocp: &mut Ocp,
        c: &ControllerConfig,
        goal: State,
        data: &OcpData<'_>,
        out: &mut SqpOut,
    ) {
        let x0 = ocp.xs[0];
        let (dx, dy) = (goal[0] - x0[0], goal[1] - x0[1]);
        let head = model::wrap_angle(dy.atan2(dx) - x0[2]);
        let first = ocp.us.first().copied().unwrap_or([0.0, 0.0]);
        let slow = 0.1 * c.v_bounds[1];
        if dx.hypot(dy) <= c.goal_tolerance
            || head.abs() <= std::f64::consts::FRAC_PI_2
            || first[0].abs() >= slow
        {
            return;
        }
        let mut us = vec![[0.0, 0.0]; ocp.us.len()];
        us[0] = [0.0, head / c.dt];
        Self::take_if_safe(ocp, x0, &us, data, out);
    }

    /// The clearance [m] the nominal plan keeps at horizon step `kk` from an
    /// `Obstacle`-role neighbour whose plan is at `pj` now: g' + r_p + extra, or, when
    /// the robot at `x` is already nearer than that, the distance it has (less
    /// [`crate::ocp::RELAX_GAP`]) growing by [`ESCAPE_RATE`] a step after the first
    /// [`ESCAPE_AFTER`], up to the full clearance.
    ///
    /// A neighbour turns into an obstacle suddenly (it died, or went silent), and a
    /// cooperative pair is only g' + 2 r_p apart, less than the full clearance: the
    /// rows would be infeasible at once, every tick would fall back, and the fallback
    /// (the shifted plan, made when the neighbour was expected elsewhere) is what drove
    /// robots into a dead neighbour. Relaxed, the robot may not come nearer than it is
    /// (its true position stays within r_p of the nominal, so it can only creep by its
    /// tracking error), and its plan has to leave the extra margin — the disc where the
    /// neighbour may be — at a walking pace. Without that growth a plan could circle
    /// the hold point at the distance it had, inside the disc, and so pass the stopped
    /// robot at 0.21 m (g_min 0.25; a robot that died while driving with its last plan
    /// lost, `agent/tests/dead_neighbour.rs`). Never below g' for the nominal, so that
    /// creeping stops there (true distance ≥ g' − r_p); nearer than that the tick
    /// needs slack and falls back.
    /// Replaces the solution by the rollout of `us` (clamped into the tightened input
    /// box) from `x0` when that rollout keeps every exact safety constraint.
    fn take_if_safe(ocp: &mut Ocp, x0: State, us: &[Input], data: &OcpData<'_>, out: &mut SqpOut) {
        let (xs, keep) = (ocp.xs.clone(), ocp.us.clone());
        for (u, h) in ocp.us.iter_mut().zip(us) {
            for c in 0..2 {
                let [lo, hi] = ocp.spec.u_bounds[c];
                u[c] = h[c].clamp(lo, hi);
            }
        }
        ocp.rollout(x0);
        let v = ocp.rollout_violation(data);
        if v <= crate::ocp::ROLLOUT_TOL {
            out.rollout_violation = v;
        } else {
            ocp.us = keep;
            ocp.xs = xs;
        }
    }

    fn obstacle_clearance(&self, x: &State, pj: State, extra_margin: f64, kk: usize) -> f64 {
        let full = self.g_prime + self.tube.r_p + extra_margin.max(0.0);
        let now = (x[0] - pj[0]).hypot(x[1] - pj[1]) - crate::ocp::RELAX_GAP
            + ESCAPE_RATE * kk.saturating_sub(ESCAPE_AFTER) as f64;
        if now.is_finite() {
            full.min(now).max(self.g_prime)
        } else {
            full
        }
    }

    /// The rotation φ [rad] of a cooperative pair's separating plane when the two
    /// previous plans are `d` apart at that step: PLANE_TILT_MAX, reduced so that
    /// d·cos φ ≥ g' + 2 r_p + 2·buffer (the previous plans stay feasible), 0 when tight.
    ///
    /// Why it is safe: with m = R(φ) n, robot i keeps mᵀ(p_i − p̄_i) ≤ ½ d cos φ − ½ g'
    /// − r_p and robot j, whose normal −n rotates by the same φ to −m, keeps
    /// −mᵀ(p_j − p̄_j) ≤ the same; since mᵀ(p̄_j − p̄_i) = d cos φ the sum is
    /// mᵀ(p_j − p_i) ≥ g' + 2 r_p, so ‖p_j − p_i‖ ≥ g' + 2 r_p as with φ = 0. At
    /// p_i = p̄_i the row reads 0 ≤ ½ d cos φ − ½ g' − r_p, which the bound on φ keeps.
    /// Why it helps: a counter-clockwise rotation frees the half-plane towards the
    /// robot's right (relative to the direction to j) and narrows it to the left, on both
    /// sides at once, so a head-on or wedged pair slides past each other keeping right
    /// (the right-hand rule of buffered Voronoi cells, applied to the planes rather than
    /// to the goal) instead of stopping face to face.
    fn tilt(&self, d: f64) -> f64 {
        let need = self.g_prime + 2.0 * self.tube.r_p + 2.0 * crate::ocp::LIN_BUFFER;
        if d <= need {
            0.0
        } else {
            (need / d).acos().min(PLANE_TILT_MAX)
        }
    }

    /// Stage 1 then Stage 2.
    pub fn step(&mut self, k: u64, x: &State, neighbours: &[Neighbour<'_>]) -> TickOutput {
        self.stage1(k, x, neighbours);
        self.stage2(k, x, neighbours)
    }
}

#[cfg(test)]
mod tests {
    use super::FallbackReason;

    #[test]
    fn fallback_reasons_survive_the_status_code() {
        use FallbackReason::*;
        for r in [
            Stage1Failed,
            Stage2Failed,
            SlackActive,
            RolloutViolation,
            InvalidState,
            NeighbourLate,
            TrackingLost,
            Unreported,
        ] {
            assert_ne!(r.code(), 0);
            assert_eq!(FallbackReason::from_code(r.code()), Some(r));
        }
        assert_eq!(FallbackReason::from_code(0), None);
        assert_eq!(FallbackReason::from_code(77), Some(Unreported));
    }
}
