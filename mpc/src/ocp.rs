//! The optimal-control problems of Stage 1 (eq. 6), Stage 2 (eq. 17–18) and the DMPC
//! baseline, transcribed as one sparse QP per SQP iteration (DESIGN.md, "Solving").
//!
//! Variables z = (x₀, u₀, x₁, u₁, …, x_N, s_safe, s_cons[0..N], s_term): states and
//! inputs interleaved (a banded KKT system), then slacks; each u_κ has the model's
//! [`RobotModel::nu`] columns (a unicycle's `[v, ω]`, an omni robot's `[v_x, ω, v_y]`).
//! Rows, in cone order:
//! - zero cone: x₀ = anchor (Stage 1 and DMPC only) and the dynamics linearised about the
//!   current iterate, x_{κ+1} = f(x̄_κ, ū_κ) + A_κ(x_κ − x̄_κ) + B_κ(u_κ − ū_κ);
//! - non-negative cone: the heading half of (18a) |θ₀ − θ[k]| ≤ h_θ (Stage 2); input boxes
//!   (with the trust region) and the input set's linear rows (an omni robot's wheels);
//!   slacks ≥ 0; per step κ the safety rows (κ ≥ 1 when x₀ is fixed): the
//!   [`LOCAL_SLOTS`] nearest local constraints at the iterate — an obstacle as the
//!   tangent half-plane of its (inflated) disc (conservative: the disc is convex), or a
//!   side of the workspace box — together with the neighbour half-planes (see
//!   [`NB_SLOTS`]); at step 1, an obstacle's disc on the arc of the first period
//!   where that arc comes nearer than its samples ([`Ocp::arc_row`]); the nearest faces
//!   of the consistency box (18d) (Stage 2, [`CONS_SLOTS`]);
//! - second-order cones: the position half of (18a), ‖p₀ − p[k]‖ ≤ r_p (Stage 2), and the
//!   terminal ball (18e) ‖p_N − p_g‖ ≤ γ_k + s_term.
//!
//! Every safety row shares the elastic slack s_safe (penalised linearly, an exact
//! penalty of the largest violation); the controller treats any s_safe > 0 as a
//! failed tick. The
//! consistency rows share s_cons[κ] and the terminal ball has s_term: these two are
//! *liveness* constraints (guidance and arrival), penalised but allowed, and reported.
//! Unused rows (inactive neighbour slots) stay in the pattern as a never-binding copy of
//! the workspace bound relaxed by 1 m. The row count depends only on the spec: the
//! pattern is fixed, and which constraint a local slot holds changes from one
//! linearisation to the next (its entries are always at x_κ, y_κ and s_safe).
//! The safety rows carry a small buffer (`LIN_BUFFER`) that absorbs the linearisation
//! error of the nonlinear rollout; the rollout is then checked against the exact
//! (unbuffered) constraints.

// Index loops mirror the row/column algebra of the transcription.
#![allow(clippy::needless_range_loop)]

use crate::model::{nearest_angle, Input, Integrator, Mat3, RobotModel, State};
use crate::qp::{Cones, QpStatus, SparseQp};

/// Linearisation buffer on safety rows [m].
pub const LIN_BUFFER: f64 = 2e-3;
/// Safety slack a solve may use and still count as solved [m]: none beyond solver
/// rounding. Half the buffer was tried (a start wedged a few µm short of an obstacle
/// row and a neighbour row then drove on instead of braking), but rows that keep a
/// tight pair from getting nearer are relative to the previous plans, so an accepted
/// millimetre a tick added up: over 20 % packet loss pairs came to 0.15–0.23 m
/// (g_min 0.25) in 2 of 3 netns runs.
pub const SLACK_ACCEPT: f64 = 1e-6;
/// Violation of an exact safety constraint by the rollout that is tolerated at κ ≥ 1 [m]
/// (κ = 0 of Stage 2 is a QP variable and exact). For the robots it is far below
/// g' − g_min ≈ 19 mm; obstacles and the workspace are tightened by it on top of H
/// (the true state is within H of x*[1|k], which may be this much inside).
pub const ROLLOUT_TOL: f64 = 1e-3;
/// How much nearer than the anchor already is a relaxed clearance lets the nominal
/// start [m]: the linearisation buffer plus 1 mm, so that the anchor itself is feasible.
/// See [`Ocp::obstacle_radius`].
pub const RELAX_GAP: f64 = LIN_BUFFER + 1e-3;
/// Steps a relaxation beyond `OcpSpec::relaxable` holds before it grows back (see
/// [`Ocp::obstacle_radius`]): time to turn away first (a half turn at the tightened turn
/// rate takes about four steps).
pub const RECOVER_AFTER: usize = 4;
/// How fast [m per step] such a relaxation grows back: 0.1 m/s, a fifth of the paper's
/// top speed.
pub const RECOVER_RATE: f64 = 0.02;
/// Trust region of one SQP iteration on (v, ω, v_y) around the linearisation point: keeps
/// the linearisation error of the nonlinear rollout small (real-time iteration).
pub const TRUST: [f64; 3] = [0.5, 3.0, 0.5];
/// Proximal weights λ on (v, ω, v_y) of one SQP iteration.
pub const PROX: [f64; 3] = [0.5, 0.05, 0.5];
/// Rows per horizon step for the local safety constraints (obstacle discs and the four
/// workspace sides): the `LOCAL_SLOTS` of them with the smallest margin at the iterate
/// (fewer when there are fewer constraints). The rest are far from the iterate; the
/// rollout check covers every exact constraint, so one that the QP did not see and the
/// step violated triggers another SQP iteration, in which it is among the nearest.
pub const LOCAL_SLOTS: usize = 3;
/// Extra rows per step for the neighbour half-planes (at most `neighbour_rows`); they
/// share the pool with the local constraints: the step's rows are the
/// `LOCAL_SLOTS + NB_SLOTS` constraints of smallest margin at the iterate.
pub const NB_SLOTS: usize = 2;
/// Arcs whose lower bound ([`crate::arc::lower_bound`]) is this far outside an obstacle disc
/// get no row of their own [m]: they are not among a step's nearest constraints.
pub const ARC_NEAR: f64 = 0.1;
/// Rows per step for the consistency box (18d): the `CONS_SLOTS` of its six faces with
/// the smallest margin at the iterate (the box is soft; the exact box is checked on the
/// result and reported in `max_soft_slack`).
pub const CONS_SLOTS: usize = 2;
/// Penalty on safety slacks [cost / m].
pub const PEN_SAFE: f64 = 1e4;
/// Penalty on consistency slacks.
pub const PEN_CONS: f64 = 2e3;
/// Penalty on the terminal slack.
pub const PEN_TERM: f64 = 2e3;

/// Which problem.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Stage 1: fixed x₀ (anchor), δ-tightened local constraints, no neighbours.
    Stage1,
    /// Stage 2: x₀ in the tube of x[k], tube-tightened, neighbours, consistency, terminal.
    Stage2,
    /// DMPC baseline: fixed x₀ = x[k], no tube (obstacles and workspace tightened only by
    /// one step of disturbance plus the rollout tolerance), neighbours, terminal.
    Dmpc,
}

/// Fixed data of one problem.
#[derive(Debug, Clone)]
pub struct OcpSpec {
    /// Which problem.
    pub kind: Kind,
    /// Horizon N.
    pub n: usize,
    /// Sampling period.
    pub dt: f64,
    /// Integrator.
    pub integrator: Integrator,
    /// The robot model (its inputs and dynamics).
    pub model: RobotModel,
    /// diag Q.
    pub q: [f64; 3],
    /// diag R on (v, ω, v_y) (the third unused by a unicycle).
    pub r: [f64; 3],
    /// diag of the terminal weight.
    pub q_terminal: [f64; 3],
    /// Obstacles: centre and effective radius (radius + d_safe + tightening).
    pub obstacles: Vec<([f64; 2], f64)>,
    /// Tightened workspace `[[x_lo, y_lo], [x_hi, y_hi]]`.
    pub workspace: [[f64; 2]; 2],
    /// Input bounds `[[v_lo, v_hi], [w_lo, w_hi], [vy_lo, vy_hi]]` (the third unused by
    /// a unicycle).
    pub u_bounds: [[f64; 2]; 3],
    /// Linear input rows aᵀu ≤ b on every step (the omni robot's wheel limits; empty for
    /// a unicycle).
    pub u_rows: Vec<([f64; 3], f64)>,
    /// Neighbour row slots per step (`[κ · neighbour_rows + slot]` in [`OcpData::neighbours`]).
    pub neighbour_rows: usize,
    /// Connectivity cones per step (`[κ · conn_slots + slot]` in [`OcpData::conn`]).
    pub conn_slots: usize,
    /// Consistency half-widths (Stage 2).
    pub consistency: [f64; 3],
    /// Tube: position radius and heading half-width of (18a) (Stage 2).
    pub tube: (f64, f64),
    /// How far [m] an obstacle radius or workspace side may be relaxed towards the
    /// anchor when the anchor is already inside it (see [`Ocp::obstacle_radius`]).
    pub relaxable: f64,
    /// The QP solver.
    pub solver: crate::qp::Backend,
}

/// One connectivity row at one step: ‖p − centre‖ ≤ radius (a second-order cone).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConnRow {
    /// Centre \[m\].
    pub centre: [f64; 2],
    /// Radius \[m\].
    pub radius: f64,
}

/// One neighbour row at one step: nᵀp ≤ rhs (rhs without the buffer).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NbRow {
    /// Unit normal.
    pub n: [f64; 2],
    /// Right-hand side [m].
    pub rhs: f64,
}

/// Per-solve data.
#[derive(Debug, Clone, Copy)]
pub struct OcpData<'a> {
    /// Stage 1 / DMPC: the fixed x₀. Stage 2: the measured x[k].
    pub anchor: State,
    /// Goal.
    pub goal: State,
    /// Terminal radius γ_k (None: no terminal ball this solve — the row is relaxed).
    pub gamma: Option<f64>,
    /// Consistency centres x_warm[κ], κ = 0..N (Stage 2).
    pub warm: &'a [State],
    /// Neighbour rows, `[κ · neighbour_rows + slot]`, κ = 0..=N.
    pub neighbours: &'a [Option<NbRow>],
    /// Connectivity cones, `[κ · conn_slots + slot]`, κ = 0..=N (short or empty: none).
    pub conn: &'a [Option<ConnRow>],
    /// Extra linear cost on p_κ, κ = 0..=N (empty: none).
    pub lin_p: &'a [[f64; 2]],
    /// Obstacle discs of this solve only, beside the spec's (centre, tightened radius):
    /// the neighbours that stand still, for Stage 1 (empty: none).
    pub discs: &'a [([f64; 2], f64)],
    /// Inputs of the plan the tick falls back to (the shifted previous plan; empty:
    /// none): a second base of the line search, for ticks whose linearisation point is
    /// not that plan (cold starts, re-seeds).
    pub fallback_us: &'a [Input],
}

impl OcpData<'_> {
    /// The filled neighbour rows of horizon step `k`, `rows` slots a step
    /// ([`OcpSpec::neighbour_rows`]).
    pub(crate) fn neighbour_rows_at(
        &self,
        rows: usize,
        k: usize,
    ) -> impl Iterator<Item = NbRow> + '_ {
        self.neighbours
            .iter()
            .skip(k * rows)
            .take(rows)
            .filter_map(|r| *r)
    }
}

/// Result of an SQP run.
#[derive(Debug, Clone, Default)]
pub struct SqpOut {
    /// SQP iterations.
    pub sqp_iterations: u32,
    /// Interior-point iterations.
    pub qp_iterations: u32,
    /// Largest safety slack.
    pub max_safe_slack: f64,
    /// Horizon step of the largest violation of the exact safety constraints by the
    /// rollout (the safety rows share one slack).
    pub max_safe_slack_step: u32,
    /// Largest consistency / terminal slack.
    pub max_soft_slack: f64,
    /// Largest violation of the exact safety constraints on the rollout [m]; one of an
    /// obstacle or the workspace counts [`ROLLOUT_TOL`] more (they get no tolerance).
    pub rollout_violation: f64,
    /// A QP failed (infeasible / numerical).
    pub failed: bool,
}

/// One local safety row of step κ: cpᵀp_κ + cxᵀx_{κ−1} + cuᵀu_{κ−1} ≤ rhs (cx, cu zero
/// for a row on p_κ alone; the arc rows of [`Ocp::arc_row`] use them).
#[derive(Debug, Clone, Copy)]
struct LocalRow {
    cp: [f64; 2],
    cx: [f64; 3],
    cu: [f64; 3],
    rhs: f64,
}

impl LocalRow {
    fn on_point(n: [f64; 2], rhs: f64) -> Self {
        Self {
            cp: n,
            cx: [0.0; 3],
            cu: [0.0; 3],
            rhs,
        }
    }
}

/// A saved SQP iterate ([`Ocp::snapshot`]).
#[derive(Debug, Clone)]
pub struct Iterate {
    xs: Vec<State>,
    us: Vec<Input>,
}

/// One problem, allocated once.
#[derive(Debug)]
pub struct Ocp {
    spec: OcpSpec,
    qp: SparseQp,
    lin: Vec<(State, Mat3, [[f64; 3]; 3])>,
    /// Inputs at the start of an SQP run, and of the last full step (line search).
    us_start: Vec<Input>,
    us_step: Vec<Input>,
    /// Scratch: the local constraints of one step, with their margin at the iterate.
    local: Vec<(f64, LocalRow)>,
    /// Current iterate: N + 1 states.
    xs: Vec<State>,
    /// Current iterate: N inputs.
    us: Vec<Input>,
    ncol_traj: usize,
    /// Inputs per step (the model's) and columns per step (3 + nu).
    nu: usize,
    stride: usize,
}

impl Ocp {
    /// Allocates the problem.
    pub fn new(spec: OcpSpec) -> Self {
        let n = spec.n;
        let nu = spec.model.nu();
        let stride = 3 + nu;
        let ntraj = stride * n + 3;
        let cons = spec.kind == Kind::Stage2;
        let nvar = ntraj + 1 + if cons { n } else { 0 } + 1;
        let fixed = spec.kind != Kind::Stage2;
        let nslack = nvar - ntraj;
        let per_step = Self::safety_slots(&spec);
        // With x₀ fixed (Stage 1, DMPC) the κ = 0 safety rows would constrain nothing.
        let safe_steps = if fixed { n } else { n + 1 };
        let cones = Cones {
            zero: if fixed { 3 } else { 0 } + 3 * n,
            nonneg: if fixed { 0 } else { 2 }
                + (2 * nu + spec.u_rows.len()) * n
                + nslack
                + safe_steps * per_step
                + if cons { CONS_SLOTS * n } else { 0 },
            soc3: 1 + usize::from(!fixed) + safe_steps * spec.conn_slots,
        };
        let mut qp = if spec.kind == Kind::Stage1 {
            SparseQp::with_settings(nvar, cones, crate::qp::warm_start_settings())
        } else {
            SparseQp::new(nvar, cones)
        };
        qp.set_backend(spec.solver);
        Self {
            qp,
            lin: vec![([0.0; 3], [[0.0; 3]; 3], [[0.0; 3]; 3]); n],
            local: Vec::with_capacity(2 * spec.obstacles.len() + 4),
            us_start: vec![[0.0; 3]; n],
            us_step: vec![[0.0; 3]; n],
            xs: vec![[0.0; 3]; n + 1],
            us: vec![[0.0; 3]; n],
            ncol_traj: ntraj,
            nu,
            stride,
            spec,
        }
    }

    /// The fixed data the problem was built with.
    pub fn spec(&self) -> &OcpSpec {
        &self.spec
    }

    /// The current iterate's N + 1 states (the nonlinear rollout of its inputs after
    /// [`Self::seed`] and [`Self::sqp`]).
    pub fn states(&self) -> &[State] {
        &self.xs
    }

    /// The current iterate's N inputs.
    pub fn inputs(&self) -> &[Input] {
        &self.us
    }

    /// The QP this problem is solved through (the controller sets the tick's deadline on
    /// it and asks it whether the deadline cut a solve, `crate::deadline`).
    pub(crate) fn qp_mut(&mut self) -> &mut SparseQp {
        &mut self.qp
    }

    /// Sets the iterate to the rollout of `us` (N inputs; missing ones are zero, extra
    /// ones ignored) from `x0`.
    pub fn seed(&mut self, x0: State, us: &[Input]) {
        for (i, u) in self.us.iter_mut().enumerate() {
            *u = us.get(i).copied().unwrap_or([0.0; 3]);
            // Inputs the model does not have stay 0 (a unicycle's v_y).
            for c in self.nu..3 {
                u[c] = 0.0;
            }
        }
        self.rollout(x0);
    }

    /// A copy of the current iterate, to [`Self::restore`] after trying another seed.
    pub fn snapshot(&self) -> Iterate {
        Iterate {
            xs: self.xs.clone(),
            us: self.us.clone(),
        }
    }

    /// Puts back an iterate taken by [`Self::snapshot`] of this problem.
    pub fn restore(&mut self, it: Iterate) {
        if it.xs.len() == self.xs.len() && it.us.len() == self.us.len() {
            self.xs = it.xs;
            self.us = it.us;
        }
    }

    fn safety_slots(spec: &OcpSpec) -> usize {
        (spec.obstacles.len() + 4).min(LOCAL_SLOTS) + spec.neighbour_rows.min(NB_SLOTS)
    }

    /// Rolls `us` out of `x0` into `xs` through the nonlinear model.
    fn rollout(&mut self, x0: State) {
        self.xs[0] = x0;
        for k in 0..self.spec.n {
            self.xs[k + 1] =
                self.spec
                    .model
                    .step(&self.xs[k], &self.us[k], self.spec.dt, self.spec.integrator);
        }
    }

    /// Runs `iterations` SQP iterations from the current iterate (`xs`, `us`), stopping
    /// early once the rollout satisfies the exact safety constraints and `min_iterations`
    /// were done. The iterate ends as the nonlinear rollout of the last QP's inputs.
    pub fn sqp(&mut self, data: &OcpData<'_>, min_iterations: u32, iterations: u32) -> SqpOut {
        let mut out = SqpOut::default();
        self.us_start.copy_from_slice(&self.us);
        for it in 0..iterations.max(1) {
            out.sqp_iterations = it + 1;
            if !self.solve_qp(data, &mut out) {
                out.failed = true;
                return out;
            }
            (out.rollout_violation, out.max_safe_slack_step) = self.violation_and_step(data);
            if it + 1 >= min_iterations
                && out.rollout_violation <= ROLLOUT_TOL
                && out.max_safe_slack <= SLACK_ACCEPT
            {
                break;
            }
        }
        if out.rollout_violation > ROLLOUT_TOL && out.max_safe_slack <= SLACK_ACCEPT {
            self.line_search(data, &mut out);
        }
        out
    }

    /// Backtracking on the exact safety constraints: when the last QP step's rollout
    /// still violates one (linearisation error), try the inputs
    /// ū + α(u − ū) for α = ½, ¼, ⅛ between the SQP's starting inputs ū (the shifted
    /// previous plan) and the step, from the same x₀, then the same with ū the
    /// fallback plan's inputs (`OcpData::fallback_us`). The first whose rollout meets every
    /// exact constraint is taken (it is checked exactly like a full step); otherwise the
    /// full step and its violation stay (and the controller falls back).
    fn line_search(&mut self, data: &OcpData<'_>, out: &mut SqpOut) {
        self.us_step.copy_from_slice(&self.us);
        let x0 = self.xs[0];
        let n = self.spec.n;
        let fb = data.fallback_us.len() == n;
        for base in [false, true] {
            if base && !fb {
                continue;
            }
            for alpha in [0.5, 0.25, 0.125] {
                for k in 0..n {
                    for c in 0..self.nu {
                        let a = if base {
                            data.fallback_us[k][c]
                        } else {
                            self.us_start[k][c]
                        };
                        let b = self.us_step[k][c];
                        self.us[k][c] = a + alpha * (b - a);
                    }
                }
                self.rollout(x0);
                let (v, step) = self.violation_and_step(data);
                if v <= ROLLOUT_TOL {
                    out.rollout_violation = v;
                    out.max_safe_slack_step = step;
                    return;
                }
            }
        }
        self.us.copy_from_slice(&self.us_step);
        self.rollout(x0);
    }

    fn solve_qp(&mut self, d: &OcpData<'_>, out: &mut SqpOut) -> bool {
        let sp = &self.spec;
        let n = sp.n;
        for k in 0..n {
            self.lin[k] = sp
                .model
                .discretise(&self.xs[k], &self.us[k], sp.dt, sp.integrator);
        }
        let (nu, stride) = (self.nu, self.stride);
        let xc = |k: usize| stride * k;
        let uc = |k: usize| stride * k + 3;
        let fixed = sp.kind != Kind::Stage2;
        let cons = sp.kind == Kind::Stage2;
        let ntraj = self.ncol_traj;
        let s_safe = ntraj;
        let s_cons = |k: usize| ntraj + 1 + k;
        let s_term = ntraj + 1 + if cons { n } else { 0 };
        let nslots = Self::safety_slots(sp);
        let nvar = self.qp.n();
        let inactive_b = sp.workspace[1][0] + 1.0;
        let a = self.qp.begin();
        // Cost.
        for k in 0..=n {
            let w = if k < n { sp.q } else { sp.q_terminal };
            let x = xc(k);
            // One representative of the goal heading for the whole horizon, the one
            // nearest the start, so that every step aims at the same heading: per step
            // (nearest each step's iterate) an iterate that had turned past the
            // antipode was pulled a turn further. Lock-step paper-sim seeds 21-80:
            // mean travel 5.65 -> 5.42 s with this alone.
            let g = [
                d.goal[0],
                d.goal[1],
                nearest_angle(d.goal[2], self.xs[0][2]),
            ];
            for c in 0..3 {
                a.p[x + c] = 2.0 * w[c];
                a.q[x + c] = -2.0 * w[c] * g[c];
            }
            if k < n {
                // Stage cost on u plus the proximal term λ‖u − ū‖² that damps the
                // real-time iteration (it vanishes at a converged iterate).
                for c in 0..nu {
                    a.p[uc(k) + c] = 2.0 * (sp.r[c] + PROX[c]);
                    a.q[uc(k) + c] = -2.0 * PROX[c] * self.us[k][c];
                }
            }
        }
        for (k, c) in d.lin_p.iter().enumerate().take(n + 1) {
            a.q[xc(k)] += c[0];
            a.q[xc(k) + 1] += c[1];
        }
        // One slack for all N + 1 steps: N + 1 times the per-step penalty, so that it
        // still outweighs the liveness slacks of every step together (exact penalty).
        a.q[s_safe] = PEN_SAFE * (n + 1) as f64;
        if cons {
            for k in 0..n {
                a.q[s_cons(k)] = PEN_CONS;
            }
        }
        a.q[s_term] = PEN_TERM;
        let mut row = 0;
        // Zero cone.
        if fixed {
            for c in 0..3 {
                a.a(row, xc(0) + c, 1.0);
                a.b[row] = d.anchor[c];
                row += 1;
            }
        }
        for k in 0..n {
            let (f, am, bm) = &self.lin[k];
            let (xb, ub) = (&self.xs[k], &self.us[k]);
            for r in 0..3 {
                let mut rhs = f[r];
                for c in 0..3 {
                    a.a(row, xc(k) + c, -am[r][c]);
                    rhs -= am[r][c] * xb[c];
                }
                for c in 0..nu {
                    a.a(row, uc(k) + c, -bm[r][c]);
                    rhs -= bm[r][c] * ub[c];
                }
                a.a(row, xc(k + 1) + r, 1.0);
                a.b[row] = rhs;
                row += 1;
            }
        }
        // Non-negative cone.
        if !fixed {
            let th = nearest_angle(d.anchor[2], self.xs[0][2]);
            a.a(row, xc(0) + 2, 1.0);
            a.b[row] = th + sp.tube.1;
            row += 1;
            a.a(row, xc(0) + 2, -1.0);
            a.b[row] = -th + sp.tube.1;
            row += 1;
        }
        for k in 0..n {
            for c in 0..nu {
                // Input box ∩ trust region around the linearisation point.
                let (lo, hi) = (sp.u_bounds[c][0], sp.u_bounds[c][1]);
                let ub = self.us[k][c].clamp(lo, hi);
                a.a(row, uc(k) + c, 1.0);
                a.b[row] = hi.min(ub + TRUST[c]);
                row += 1;
                a.a(row, uc(k) + c, -1.0);
                a.b[row] = -(lo.max(ub - TRUST[c]));
                row += 1;
            }
            for (arow, b) in &sp.u_rows {
                for c in 0..nu {
                    a.a(row, uc(k) + c, arow[c]);
                }
                a.b[row] = *b;
                row += 1;
            }
        }
        for col in ntraj..nvar {
            a.a(row, col, -1.0);
            a.b[row] = 0.0;
            row += 1;
        }
        let first = usize::from(fixed);
        // Arc rows (Ocp::arc_row) for the first period only: it is the one the robot
        // drives before it plans again, and the one a start inside or beside a margin
        // cannot leave without them. Later periods' arcs are checked on the rollout and
        // are the first period of a later tick; rows for all of them crowd the step's
        // slots (paper-sim seeds 1-20: mean travel 5.36 s with the first, 5.60 s with all).
        let arc_rows = !sp.obstacles.is_empty();
        for k in first..=n {
            let x = xc(k);
            let p = [self.xs[k][0], self.xs[k][1]];
            // Local constraints as half-planes nᵀp ≤ rhs at the iterate, with their margin.
            self.local.clear();
            for &(c, r) in sp.obstacles.iter().chain(d.discs) {
                let r_eff = Self::obstacle_radius(sp, d, k, c, r);
                let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
                let dist = dx.hypot(dy);
                // The tangent half-plane of the disc at the iterate (conservative).
                let nrm = if dist > 1e-9 {
                    [dx / dist, dy / dist]
                } else {
                    [1.0, 0.0]
                };
                let rhs = -(nrm[0] * c[0] + nrm[1] * c[1] + r_eff);
                self.local
                    .push((dist - r_eff, LocalRow::on_point([-nrm[0], -nrm[1]], rhs)));
                if k == 1 && arc_rows {
                    if let Some(row) = Self::arc_row(sp, &self.xs, &self.us, k - 1, c, r_eff) {
                        self.local.push(row);
                    }
                }
            }
            for c in 0..2 {
                let mut e = [0.0; 2];
                e[c] = 1.0;
                let [lo, hi] = Self::workspace_bounds(sp, d, k, c);
                self.local.push((hi - p[c], LocalRow::on_point(e, hi)));
                e[c] = -1.0;
                self.local.push((p[c] - lo, LocalRow::on_point(e, -lo)));
            }
            for nb in d.neighbour_rows_at(sp.neighbour_rows, k) {
                let margin = nb.rhs - nb.n[0] * p[0] - nb.n[1] * p[1];
                self.local.push((margin, LocalRow::on_point(nb.n, nb.rhs)));
            }
            if self.local.len() > nslots {
                self.local
                    .select_nth_unstable_by(nslots - 1, |a, b| a.0.total_cmp(&b.0));
            }
            for i in 0..nslots {
                let (lr, rhs) = match self.local.get(i) {
                    Some(&(_, lr)) => (lr, lr.rhs - LIN_BUFFER),
                    None => (LocalRow::on_point([1.0, 0.0], 0.0), inactive_b),
                };
                // Pattern fixed: with obstacles, every slot of step 1 also touches x₀
                // and u₀ (the arc rows' columns; zero in other rows).
                if k == 1 && arc_rows {
                    for c in 0..3 {
                        a.a(row, xc(k - 1) + c, lr.cx[c]);
                    }
                    for c in 0..nu {
                        a.a(row, uc(k - 1) + c, lr.cu[c]);
                    }
                }
                a.a(row, x, lr.cp[0]);
                a.a(row, x + 1, lr.cp[1]);
                a.b[row] = rhs;
                a.a(row, s_safe, -1.0);
                row += 1;
            }
        }
        if cons {
            for k in 0..n {
                let w = d.warm.get(k).copied().unwrap_or(self.xs[k]);
                let w = [w[0], w[1], nearest_angle(w[2], self.xs[k][2])];
                // The faces nearest the iterate: (margin, coordinate, sign).
                let mut faces = [(0.0, 0usize, 1.0); 6];
                for c in 0..3 {
                    let off = self.xs[k][c] - w[c];
                    faces[2 * c] = (sp.consistency[c] - off, c, 1.0);
                    faces[2 * c + 1] = (sp.consistency[c] + off, c, -1.0);
                }
                faces.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
                for &(_, c, sign) in faces.iter().take(CONS_SLOTS) {
                    // Pattern fixed: every slot touches x, y and θ of step k.
                    for cc in 0..3 {
                        a.a(row, xc(k) + cc, if cc == c { sign } else { 0.0 });
                    }
                    a.a(row, s_cons(k), -1.0);
                    a.b[row] = sign * w[c] + sp.consistency[c];
                    row += 1;
                }
            }
        }
        // Second-order cones: s = b − A z.
        if !fixed {
            a.b[row] = sp.tube.0;
            row += 1;
            a.a(row, xc(0), -1.0);
            a.b[row] = -d.anchor[0];
            row += 1;
            a.a(row, xc(0) + 1, -1.0);
            a.b[row] = -d.anchor[1];
            row += 1;
        }
        a.a(row, s_term, -1.0);
        a.b[row] = d.gamma.unwrap_or(100.0);
        row += 1;
        a.a(row, xc(n), -1.0);
        a.b[row] = -d.goal[0];
        row += 1;
        a.a(row, xc(n) + 1, -1.0);
        a.b[row] = -d.goal[1];
        row += 1;
        // Connectivity: ‖p_κ − c‖ ≤ radius + s_safe (a safety row: any slack fails the
        // tick). An unused cone is centred on the iterate with a 1 m radius.
        for k in usize::from(fixed)..=n {
            for slot in 0..sp.conn_slots {
                let cr = d.conn.get(k * sp.conn_slots + slot).copied().flatten();
                let (centre, radius) = match cr {
                    Some(c) => (c.centre, c.radius),
                    None => ([self.xs[k][0], self.xs[k][1]], 1.0),
                };
                a.a(row, s_safe, -1.0);
                a.b[row] = radius;
                row += 1;
                a.a(row, xc(k), -1.0);
                a.b[row] = -centre[0];
                row += 1;
                a.a(row, xc(k) + 1, -1.0);
                a.b[row] = -centre[1];
                row += 1;
            }
        }
        let _ = row;

        let status = self.qp.solve();
        out.qp_iterations += self.qp.iterations;
        if !matches!(status, Ok(QpStatus::Solved)) {
            return false;
        }
        let z = &self.qp.z;
        let mut x0 = [z[0], z[1], z[2]];
        if fixed {
            x0 = d.anchor;
        } else {
            // Project onto (18a) exactly (the solver is accurate to its tolerance).
            let (dx, dy) = (x0[0] - d.anchor[0], x0[1] - d.anchor[1]);
            let dist = dx.hypot(dy);
            if dist > sp.tube.0 {
                let s = sp.tube.0 / dist;
                x0[0] = d.anchor[0] + dx * s;
                x0[1] = d.anchor[1] + dy * s;
            }
            let th = nearest_angle(d.anchor[2], x0[2]);
            x0[2] = x0[2].clamp(th - sp.tube.1, th + sp.tube.1);
        }
        let safe = z[s_safe];
        let mut soft = z[s_term].max(0.0);
        if cons {
            for k in 0..n {
                soft = soft.max(z[s_cons(k)]);
            }
        }
        out.max_safe_slack = safe.max(0.0);
        out.max_soft_slack = soft;
        for k in 0..n {
            let mut u = [0.0; 3];
            for c in 0..nu {
                u[c] = z[uc(k) + c].clamp(sp.u_bounds[c][0], sp.u_bounds[c][1]);
            }
            self.us[k] = u;
        }
        self.rollout(x0);
        if cons {
            // The exact consistency box on the rollout (the QP held only its nearest faces).
            for k in 0..n {
                if let Some(w) = d.warm.get(k) {
                    let x = self.xs[k];
                    let e = [x[0] - w[0], x[1] - w[1], x[2] - nearest_angle(w[2], x[2])];
                    for c in 0..3 {
                        soft = soft.max(e[c].abs() - self.spec.consistency[c]);
                    }
                }
            }
            out.max_soft_slack = soft;
        }
        true
    }
}

#[path = "ocp_safety.rs"]
mod safety;

#[cfg(test)]
#[path = "ocp_tests.rs"]
mod tests;
