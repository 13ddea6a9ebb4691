//! Sparse QP with a fixed sparsity pattern over Clarabel, allocated once and re-solved
//! with `update_P/q/A/b`.
//!
//! minimise ½ zᵀ P z + qᵀ z  subject to  A z + s = b, s ∈ K, where K is, in row order,
//! a zero cone (equalities), a non-negative cone (inequalities `a·z ≤ b`) and a list of
//! 3-dimensional second-order cones. P is diagonal here (all our costs are).
//!
//! The constraint matrix is written through [`Assembly`]: the caller emits
//! `(row, col, value)` in the same order every time. The first assembly records the
//! pattern; later ones only write values (a mismatch in the pattern is an error, never a
//! silent re-allocation). Rows that are not used in a solve keep their entries with value
//! 0 and a moderate `b` (e.g. a workspace bound relaxed by a metre): Clarabel 0.11 caps
//! infinite `b` only at construction (an infinite `b` passed to `update_b` reaches the
//! iterates as is), and its presolver, which removes infinite rows, disables updates.
//! We therefore build with `presolve_enable = false` and never pass infinities.
//!
//! A [`Deadline`] set with [`SparseQp::set_deadline`] bounds each solve: a QP does not
//! start once it is spent, and otherwise Clarabel's `time_limit` is what is left
//! ([`crate::deadline`]). Without one the limit is infinite, Clarabel's default.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use crate::deadline::Deadline;
use crate::ipm::{Ipm, IpmSettings};

/// QPs solved by both backends in this thread (tests only, see [`cross_check`]).
#[cfg(test)]
type CrossLog = Vec<(QpStatus, Vec<f64>, QpStatus, Vec<f64>)>;

#[cfg(test)]
thread_local! {
    static CROSS: std::cell::RefCell<Option<CrossLog>> = const { std::cell::RefCell::new(None) };
}

/// From now on, every QP this thread solves with Clarabel is solved again with the IPM
/// on the same data; [`cross_check_take`] returns (Clarabel's status and solution, the
/// IPM's) for each. Tests only.
#[cfg(test)]
pub(crate) fn cross_check() {
    CROSS.with(|c| *c.borrow_mut() = Some(Vec::new()));
}

/// The QPs recorded since [`cross_check`], which it ends.
#[cfg(test)]
pub(crate) fn cross_check_take() -> CrossLog {
    CROSS.with(|c| c.borrow_mut().take().unwrap_or_default())
}

/// Which solver a QP is solved with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// Clarabel's interior point on the full KKT system (the default).
    #[default]
    Clarabel,
    /// tubefleet's interior point on the reduced KKT system ([`crate::ipm`]).
    Ipm,
}

impl Backend {
    /// Every backend, in the order the docs list them.
    pub const ALL: [Backend; 2] = [Backend::Clarabel, Backend::Ipm];

    /// The name in scenario files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Clarabel => "clarabel",
            Self::Ipm => "ipm",
        }
    }

    /// The backend of that name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|b| b.name() == name)
    }
}

/// Row counts of each cone, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cones {
    /// Equality rows.
    pub zero: usize,
    /// Inequality rows.
    pub nonneg: usize,
    /// Number of 3-dimensional second-order cones.
    pub soc3: usize,
}

impl Cones {
    /// Total rows.
    pub fn rows(&self) -> usize {
        self.zero + self.nonneg + 3 * self.soc3
    }
}

/// Outcome of one QP solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpStatus {
    /// Solved to tolerance (or to reduced accuracy).
    Solved,
    /// Infeasible, iteration limit or numerical failure.
    Failed,
    /// The deadline was spent before the solve began, or ran out during it (Clarabel's
    /// `MaxTime`): no solution.
    OverBudget,
}

/// Why a QP could not be set up or updated.
#[derive(Debug)]
pub enum QpError {
    /// The emitted pattern differs from the recorded one.
    Pattern,
    /// Clarabel refused the data.
    Solver(String),
}

impl std::fmt::Display for QpError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Pattern => write!(f, "QP sparsity pattern changed between assemblies"),
            Self::Solver(e) => write!(f, "solver: {e}"),
        }
    }
}

impl std::error::Error for QpError {}

/// The values (and, the first time, the pattern) of one assembly.
#[derive(Debug)]
pub struct Assembly {
    recording: bool,
    rows: Vec<usize>,
    cols: Vec<usize>,
    vals: Vec<f64>,
    cursor: usize,
    mismatch: bool,
    /// Right-hand side b (length m).
    pub b: Vec<f64>,
    /// Linear cost q (length n).
    pub q: Vec<f64>,
    /// Diagonal of P (length n).
    pub p: Vec<f64>,
}

impl Assembly {
    /// Writes A[row, col] = val (call in the same order every assembly).
    #[inline]
    pub fn a(&mut self, row: usize, col: usize, val: f64) {
        if self.recording {
            self.rows.push(row);
            self.cols.push(col);
            self.vals.push(val);
        } else {
            let i = self.cursor;
            if i < self.rows.len() && self.rows[i] == row && self.cols[i] == col {
                self.vals[i] = val;
            } else {
                self.mismatch = true;
            }
        }
        self.cursor += 1;
    }
}

/// A QP of fixed size and pattern with its Clarabel solver.
pub struct SparseQp {
    n: usize,
    cones: Cones,
    asm: Assembly,
    /// Position of each emitted entry in the CSC value array.
    csc_pos: Vec<usize>,
    a_nz: Vec<f64>,
    a_csc: Option<CscMatrix<f64>>,
    p_csc: CscMatrix<f64>,
    solver: Option<DefaultSolver<f64>>,
    settings: DefaultSettings<f64>,
    backend: Backend,
    ipm: Option<Ipm>,
    /// Primal solution of the last solve.
    pub z: Vec<f64>,
    /// Interior-point iterations of the last solve.
    pub iterations: u32,
    /// The time budget of the solves ([`SparseQp::set_deadline`]).
    deadline: Option<Deadline>,
    /// A solve since the deadline was set ended [`QpStatus::OverBudget`].
    ran_out: bool,
}

impl std::fmt::Debug for SparseQp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SparseQp")
            .field("n", &self.n)
            .field("cones", &self.cones)
            .field("nnz", &self.a_nz.len())
            .finish()
    }
}

/// The solver settings shared by every stage and by the DMPC baseline.
pub fn settings() -> DefaultSettings<f64> {
    let mut s = DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .max_iter(60)
        .build()
        .unwrap_or_default();
    s.presolve_enable = false;
    s.input_sparse_dropzeros = false;
    s.verbose = false;
    s.tol_gap_abs = 1e-7;
    s.tol_gap_rel = 1e-7;
    s.tol_feas = 1e-7;
    s.tol_ktratio = 1e-5;
    // One backsolve per step is accurate enough at these tolerances and ~20% cheaper.
    s.iterative_refinement_enable = false;
    s
}

/// The looser settings of the Stage-1 warm start: its solution is a reference for the
/// consistency tube and a linearisation point, never applied or checked for safety;
/// 1e-5 on metre-scale data is far below the tube widths. About two interior-point
/// iterations fewer per QP.
pub fn warm_start_settings() -> DefaultSettings<f64> {
    let mut s = settings();
    s.tol_gap_abs = 1e-5;
    s.tol_gap_rel = 1e-5;
    s.tol_feas = 1e-5;
    s.tol_ktratio = 1e-3;
    s
}

impl SparseQp {
    /// A QP with `n` variables and the given cones, solved with [`settings`].
    pub fn new(n: usize, cones: Cones) -> Self {
        Self::with_settings(n, cones, settings())
    }

    /// A QP with `n` variables and the given cones, solved with `settings`.
    pub fn with_settings(n: usize, cones: Cones, settings: DefaultSettings<f64>) -> Self {
        let m = cones.rows();
        let p_csc = CscMatrix::new(n, n, (0..=n).collect(), (0..n).collect(), vec![0.0; n]);
        Self {
            n,
            cones,
            asm: Assembly {
                recording: true,
                rows: Vec::new(),
                cols: Vec::new(),
                vals: Vec::new(),
                cursor: 0,
                mismatch: false,
                b: vec![0.0; m],
                q: vec![0.0; n],
                p: vec![0.0; n],
            },
            csc_pos: Vec::new(),
            a_nz: Vec::new(),
            a_csc: None,
            p_csc,
            solver: None,
            settings,
            backend: Backend::default(),
            ipm: None,
            z: vec![0.0; n],
            iterations: 0,
            deadline: None,
            ran_out: false,
        }
    }

    /// Bounds the solves from now on by `deadline` (None: no limit), and clears
    /// [`SparseQp::ran_out`].
    pub fn set_deadline(&mut self, deadline: Option<Deadline>) {
        self.deadline = deadline;
        self.ran_out = false;
    }

    /// Solves with `backend` from now on.
    pub fn set_backend(&mut self, backend: Backend) {
        self.backend = backend;
    }

    /// The backend the solves use.
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// Whether a solve since the last [`SparseQp::set_deadline`] ran out of time.
    pub fn ran_out(&self) -> bool {
        self.ran_out
    }

    /// Number of variables.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Starts an assembly: the caller fills `b`, `q`, `p` and emits every A entry.
    pub fn begin(&mut self) -> &mut Assembly {
        self.asm.cursor = 0;
        self.asm.mismatch = false;
        self.asm.b.iter_mut().for_each(|v| *v = 0.0);
        self.asm.q.iter_mut().for_each(|v| *v = 0.0);
        self.asm.p.iter_mut().for_each(|v| *v = 0.0);
        &mut self.asm
    }

    /// Solves the assembled QP.
    ///
    /// # Errors
    /// [`QpError`] when the pattern changed or Clarabel refused the data (an outcome such
    /// as infeasibility is a [`QpStatus`], not an error).
    pub fn solve(&mut self) -> Result<QpStatus, QpError> {
        let m = self.cones.rows();
        if self.asm.recording {
            self.asm.recording = false;
            self.build_pattern(m)?;
        } else if self.asm.mismatch || self.asm.cursor != self.asm.rows.len() {
            return Err(QpError::Pattern);
        }
        for (i, v) in self.asm.vals.iter().enumerate() {
            self.a_nz[self.csc_pos[i]] = *v;
        }
        let data_ok = self.asm.vals.iter().all(|v| v.is_finite())
            && self.asm.b.iter().all(|v| v.is_finite())
            && self.asm.q.iter().all(|v| v.is_finite())
            && self.asm.p.iter().all(|v| v.is_finite());
        if !data_ok {
            return Ok(QpStatus::Failed);
        }
        let limit = self
            .deadline
            .as_ref()
            .map_or(f64::INFINITY, Deadline::remaining);
        if limit <= 0.0 {
            self.iterations = 0;
            self.ran_out = true;
            return Ok(QpStatus::OverBudget);
        }
        if self.backend == Backend::Ipm {
            return self.solve_ipm();
        }
        self.settings.time_limit = limit;
        match self.solver.as_mut() {
            Some(s) => {
                // Only the limit changes, and only when there is a deadline (the settings
                // are copied: Clarabel checks an update against what it was built with).
                if s.settings().time_limit.to_bits() != limit.to_bits() {
                    s.update_settings(self.settings.clone())
                        .map_err(|e| QpError::Solver(e.to_string()))?;
                }
                s.update_P(&self.asm.p)
                    .and_then(|_| s.update_q(&self.asm.q))
                    .and_then(|_| s.update_A(&self.a_nz))
                    .and_then(|_| s.update_b(&self.asm.b))
                    .map_err(|e| QpError::Solver(e.to_string()))?;
            }
            None => {
                let a = self.a_csc.as_mut().ok_or(QpError::Pattern)?;
                a.nzval.copy_from_slice(&self.a_nz);
                self.p_csc.nzval.copy_from_slice(&self.asm.p);
                let mut cones = Vec::new();
                if self.cones.zero > 0 {
                    cones.push(SupportedConeT::ZeroConeT(self.cones.zero));
                }
                if self.cones.nonneg > 0 {
                    cones.push(SupportedConeT::NonnegativeConeT(self.cones.nonneg));
                }
                for _ in 0..self.cones.soc3 {
                    cones.push(SupportedConeT::SecondOrderConeT(3));
                }
                let s = DefaultSolver::new(
                    &self.p_csc,
                    &self.asm.q,
                    a,
                    &self.asm.b,
                    &cones,
                    self.settings.clone(),
                )
                .map_err(|e| QpError::Solver(e.to_string()))?;
                if !s.is_data_update_allowed() {
                    return Err(QpError::Solver("data updates not allowed".into()));
                }
                self.solver = Some(s);
            }
        }
        let Some(s) = self.solver.as_mut() else {
            return Err(QpError::Pattern);
        };
        s.solve();
        self.iterations = s.solution.iterations;
        if s.solution.status == SolverStatus::MaxTime {
            self.ran_out = true;
            return Ok(QpStatus::OverBudget);
        }
        let ok = matches!(
            s.solution.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ) && s.solution.x.iter().all(|v| v.is_finite());
        #[cfg(test)]
        if CROSS.with(|c| c.borrow().is_some()) {
            let clarabel = (
                if ok {
                    QpStatus::Solved
                } else {
                    QpStatus::Failed
                },
                s.solution.x.clone(),
            );
            let deadline = self.deadline.take();
            let (z, iterations) = (self.z.clone(), self.iterations);
            let ipm = self.solve_ipm();
            (self.z, self.iterations) = (z, iterations);
            self.deadline = deadline;
            if let Some(i) = self.ipm.as_ref() {
                let rec = (
                    clarabel.0,
                    clarabel.1,
                    ipm.unwrap_or(QpStatus::Failed),
                    i.x.clone(),
                );
                CROSS.with(|c| c.borrow_mut().as_mut().map(|v| v.push(rec)));
            }
        }
        let Some(s) = self.solver.as_mut() else {
            return Err(QpError::Pattern);
        };
        if ok {
            self.z.copy_from_slice(&s.solution.x);
            Ok(QpStatus::Solved)
        } else {
            Ok(QpStatus::Failed)
        }
    }

    fn solve_ipm(&mut self) -> Result<QpStatus, QpError> {
        let (n, cones, asm) = (self.n, self.cones, &self.asm);
        let ipm = self
            .ipm
            .get_or_insert_with(|| Ipm::new(n, cones, &asm.rows, &asm.cols));
        let s = &self.settings;
        let settings = IpmSettings {
            tol_gap_abs: s.tol_gap_abs,
            tol_gap_rel: s.tol_gap_rel,
            tol_feas: s.tol_feas,
            reduced_tol_gap_abs: s.reduced_tol_gap_abs,
            reduced_tol_gap_rel: s.reduced_tol_gap_rel,
            reduced_tol_feas: s.reduced_tol_feas,
            max_iter: s.max_iter,
        };
        let a = &self.asm;
        let status = ipm.solve(&a.vals, &a.b, &a.q, &a.p, &settings, self.deadline.as_ref());
        self.iterations = ipm.iterations;
        match status {
            QpStatus::OverBudget => self.ran_out = true,
            QpStatus::Solved => self.z.copy_from_slice(&ipm.x),
            QpStatus::Failed => {}
        }
        Ok(status)
    }

    fn build_pattern(&mut self, m: usize) -> Result<(), QpError> {
        let nnz = self.asm.rows.len();
        let mut order: Vec<usize> = (0..nnz).collect();
        order.sort_by_key(|&i| (self.asm.cols[i], self.asm.rows[i]));
        for w in order.windows(2) {
            let (a, b) = (w[0], w[1]);
            if self.asm.cols[a] == self.asm.cols[b] && self.asm.rows[a] == self.asm.rows[b] {
                return Err(QpError::Pattern);
            }
        }
        if self.asm.rows.iter().any(|&r| r >= m) || self.asm.cols.iter().any(|&c| c >= self.n) {
            return Err(QpError::Pattern);
        }
        let mut colptr = vec![0usize; self.n + 1];
        for &i in &order {
            colptr[self.asm.cols[i] + 1] += 1;
        }
        for c in 0..self.n {
            colptr[c + 1] += colptr[c];
        }
        let mut rowval = Vec::with_capacity(nnz);
        self.csc_pos = vec![0; nnz];
        for (pos, &i) in order.iter().enumerate() {
            rowval.push(self.asm.rows[i]);
            self.csc_pos[i] = pos;
        }
        self.a_nz = vec![0.0; nnz];
        self.a_csc = Some(CscMatrix::new(m, self.n, colptr, rowval, vec![0.0; nnz]));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// min ½(x² + y²) − x − y  s.t. x + y = 1 (zero), x ≤ 0.3 (nonneg),
    /// ‖(x, y)‖ ≤ 2 (SOC: (2, x, y)). By hand: on x + y = 1 the unconstrained optimum
    /// is x = y = 0.5; with x ≤ 0.3 it is x = 0.3, y = 0.7.
    #[test]
    fn small_qp_matches_the_hand_solution_and_updates() {
        for backend in Backend::ALL {
            small_qp_on(backend);
        }
    }

    fn small_qp_on(backend: Backend) {
        let mut qp = small_qp();
        qp.set_backend(backend);
        fill_bounded(&mut qp, 0.3);
        assert_eq!(qp.solve().ok(), Some(QpStatus::Solved));
        assert!(
            (qp.z[0] - 0.3).abs() < 1e-6 && (qp.z[1] - 0.7).abs() < 1e-6,
            "{:?}",
            qp.z
        );
        // Relax the bound: the inactive row keeps its entries, with a moderate b.
        fill_bounded(&mut qp, 10.0);
        assert_eq!(qp.solve().ok(), Some(QpStatus::Solved));
        assert!(
            (qp.z[0] - 0.5).abs() < 1e-6 && (qp.z[1] - 0.5).abs() < 1e-6,
            "{:?}",
            qp.z
        );
        // An infeasible instance is an outcome, not an error or a panic.
        {
            let a = qp.begin();
            a.p[0] = 1.0;
            a.p[1] = 1.0;
            a.a(0, 0, 1.0);
            a.a(0, 1, 1.0);
            a.b[0] = 5.0;
            a.a(1, 0, 1.0);
            a.b[1] = 0.3;
            a.b[2] = 2.0;
            a.a(3, 0, -1.0);
            a.a(4, 1, -1.0);
        }
        assert_eq!(qp.solve().ok(), Some(QpStatus::Failed));
        // A different pattern is refused.
        {
            let a = qp.begin();
            a.a(0, 1, 1.0);
        }
        assert!(qp.solve().is_err(), "{backend:?}");
    }

    #[test]
    fn the_ipm_reads_the_deadline_every_iteration_and_stops_when_it_is_spent() {
        use std::sync::atomic::{AtomicU32, Ordering};
        use std::sync::Arc;
        let mut free = small_qp();
        free.set_backend(Backend::Ipm);
        fill(&mut free);
        assert_eq!(free.solve().ok(), Some(QpStatus::Solved));
        let full = free.iterations;
        assert!(full >= 3, "{full}");
        // A clock that advances one second a reading, a budget of 2.5 s: the solve
        // starts (one reading) and stops after its second iteration.
        let reads = Arc::new(AtomicU32::new(0));
        let r = Arc::clone(&reads);
        let mut qp = small_qp();
        qp.set_backend(Backend::Ipm);
        qp.set_deadline(Some(Deadline::new(2.5, move || {
            f64::from(r.fetch_add(1, Ordering::Relaxed))
        })));
        fill(&mut qp);
        assert_eq!(qp.solve().ok(), Some(QpStatus::OverBudget));
        assert!(qp.ran_out());
        assert_eq!(qp.iterations, 2);
        // A clock that stands still: the very solution of no deadline.
        qp.set_deadline(Some(Deadline::new(1.0, || 0.0)));
        fill(&mut qp);
        assert_eq!(qp.solve().ok(), Some(QpStatus::Solved));
        assert_eq!(qp.iterations, full);
        assert_eq!(
            qp.z.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            free.z.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
    }

    fn small_qp() -> SparseQp {
        SparseQp::new(
            2,
            Cones {
                zero: 1,
                nonneg: 1,
                soc3: 1,
            },
        )
    }

    fn fill(qp: &mut SparseQp) {
        fill_bounded(qp, 0.3);
    }

    /// The small QP's data, with the bound x ≤ `xmax`.
    fn fill_bounded(qp: &mut SparseQp, xmax: f64) {
        let a = qp.begin();
        a.p[0] = 1.0;
        a.p[1] = 1.0;
        a.q[0] = -1.0;
        a.q[1] = -1.0;
        a.a(0, 0, 1.0);
        a.a(0, 1, 1.0);
        a.b[0] = 1.0;
        a.a(1, 0, 1.0);
        a.b[1] = xmax;
        // SOC rows: s = b − A z = (2, x, y).
        a.b[2] = 2.0;
        a.a(3, 0, -1.0);
        a.a(4, 1, -1.0);
    }

    #[test]
    fn a_spent_deadline_refuses_the_solve_and_one_with_time_left_changes_nothing() {
        let bits = |qp: &SparseQp| qp.z.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let mut free = small_qp();
        fill(&mut free);
        assert_eq!(free.solve().ok(), Some(QpStatus::Solved));
        // Spent before the first solve: nothing is built or solved, and the pattern
        // recorded by that assembly still holds for the next one.
        let mut qp = small_qp();
        qp.set_deadline(Some(Deadline::new(0.01, || 0.02)));
        fill(&mut qp);
        assert_eq!(qp.solve().ok(), Some(QpStatus::OverBudget));
        assert!(qp.ran_out());
        assert_eq!(qp.z, [0.0, 0.0]);
        // Time left (on a clock that stands still): Clarabel gets it as its limit and
        // the solution is the very one without a deadline.
        qp.set_deadline(Some(Deadline::new(1e6, || 0.0)));
        assert!(!qp.ran_out());
        fill(&mut qp);
        assert_eq!(qp.solve().ok(), Some(QpStatus::Solved));
        assert_eq!(bits(&qp), bits(&free));
        // A limit no interior-point iteration can keep: Clarabel's own `MaxTime`.
        qp.set_deadline(Some(Deadline::new(1e-12, || 0.0)));
        fill(&mut qp);
        assert_eq!(qp.solve().ok(), Some(QpStatus::OverBudget));
        assert!(qp.ran_out());
        // No deadline again: the limit is lifted.
        qp.set_deadline(None);
        fill(&mut qp);
        assert_eq!(qp.solve().ok(), Some(QpStatus::Solved));
        assert_eq!(bits(&qp), bits(&free));
    }
}
