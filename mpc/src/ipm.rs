//! tubefleet's own QP backend: a primal-dual interior point (Mehrotra predictor-corrector,
//! Nesterov-Todd scaling) on the reduced KKT system of the same data [`crate::qp`] gives
//! Clarabel.
//!
//! The problem is the one of [`crate::qp`]: minimise ½ zᵀ P z + qᵀ z subject to
//! A z + s = b with s in a zero cone, a non-negative cone and 3-dimensional second-order
//! cones. The equality rows stay in the linear system with their multipliers; every
//! inequality row is eliminated into the variables' block, so each iteration factors
//!
//! ```text
//! [ P + Gᵀ W⁻² G + δ I    Eᵀ  ]
//! [ E                    −δ I ]
//! ```
//!
//! (E the equality rows, G the cone rows, W the Nesterov-Todd scaling) instead of
//! Clarabel's system with one row and column per constraint. For our problems that is
//! about 280 unknowns instead of 600. The transcription interleaves states and inputs,
//! so this is the banded stage structure an OCP solver such as HPIPM factors by a Riccati
//! recursion; the shared safety slack adds one dense row and column. It is ordered once,
//! at the first solve, and factored in envelope storage ([`crate::envelope`]): dense
//! loops over a band about two steps wide, the dense column last.
//!
//! What it leaves out, because our problems do not need it: infeasibility certificates
//! (every safety row has its elastic slack, so a problem of ours is never infeasible; an
//! infeasible QP ends at the iteration limit, [`QpStatus::Failed`]) and equilibration (our
//! data are on the scale of metres and radians).
//!
//! Stopping: the relative primal and dual residuals below `tol_feas` and the duality gap
//! sᵀz below `tol_gap_abs` or below `tol_gap_rel` times the cost, as Clarabel's tests
//! (with infinity norms); an iteration limit or a step that cannot move ends the solve,
//! which then counts as solved only within Clarabel's reduced tolerances.

// Index loops mirror the row/column algebra.
#![allow(clippy::needless_range_loop)]

mod cones;

use cones::{mat3_mul, mat3_vec, soc_div, soc_prod, soc_scaling, soc_step, Soc};

use crate::envelope::Envelope;

use crate::deadline::Deadline;
use crate::qp::{Cones, QpStatus};

/// Static regularisation of the reduced system (both blocks). No iterative refinement
/// follows: the stopping test reads residuals computed from the data, not from the
/// factors, and refining against the unregularised system cost time without changing
/// the iteration counts.
const STATIC_REG: f64 = 1e-9;
/// Fraction of the step to the cone boundary an iteration takes.
const STEP_FRACTION: f64 = 0.99;

/// Stopping tolerances of one solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IpmSettings {
    /// Absolute duality gap.
    pub tol_gap_abs: f64,
    /// Duality gap relative to the cost.
    pub tol_gap_rel: f64,
    /// Relative primal and dual residuals.
    pub tol_feas: f64,
    /// The same three once the iterations stall or run out.
    pub reduced_tol_gap_abs: f64,
    /// See `reduced_tol_gap_abs`.
    pub reduced_tol_gap_rel: f64,
    /// See `reduced_tol_gap_abs`.
    pub reduced_tol_feas: f64,
    /// Iteration limit.
    pub max_iter: u32,
}

/// The solver for one fixed pattern (built at the first solve of a [`crate::qp::SparseQp`]).
pub struct Ipm {
    n: usize,
    m0: usize,
    m1: usize,
    nsoc: usize,
    /// A by rows: entries `row_start[r]..row_start[r + 1]` of `row_col` / `row_src`
    /// (`row_src` indexes the emitted values; `av` holds them in row order during a
    /// solve, and the `a` of the methods below is that).
    row_start: Vec<usize>,
    row_col: Vec<usize>,
    row_src: Vec<usize>,
    av: Vec<f64>,
    /// Value position of (i, i) in the reduced system (upper triangle in CSC, dimension
    /// n + m0).
    kkt_diag: Vec<usize>,
    /// Per equality-row entry (row order): position of (col, n + row).
    eq_pos: Vec<usize>,
    /// Per non-negative row: pairs (a ≤ b) of its entries, positions from `nn_start[r]`.
    nn_start: Vec<usize>,
    nn_pos: Vec<usize>,
    /// Per cone: the columns of its three rows (`soc_cols_start`), and the positions of
    /// their pairs (a ≤ b) from `soc_pos_start`.
    soc_cols_start: Vec<usize>,
    soc_cols: Vec<usize>,
    soc_pos_start: Vec<usize>,
    soc_pos: Vec<usize>,
    ldl: Envelope,
    /// Values of the reduced system.
    kv: Vec<f64>,
    /// Primal solution of the last solve.
    pub x: Vec<f64>,
    /// Iterations of the last solve.
    pub iterations: u32,
    // Work vectors.
    y: Vec<f64>,
    s: Vec<f64>,
    z: Vec<f64>,
    rx: Vec<f64>,
    ry: Vec<f64>,
    rz: Vec<f64>,
    dx: Vec<f64>,
    dy: Vec<f64>,
    ds: Vec<f64>,
    dz: Vec<f64>,
    ds_a: Vec<f64>,
    dz_a: Vec<f64>,
    lam: Vec<f64>,
    /// W⁻² of the non-negative rows.
    mnn: Vec<f64>,
    soc: Vec<Soc>,
    t: Vec<f64>,
    rhs: Vec<f64>,
    sol: Vec<f64>,
    tmp_m: Vec<f64>,
    tmp_n: Vec<f64>,
}

impl std::fmt::Debug for Ipm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ipm")
            .field("n", &self.n)
            .field("m0", &self.m0)
            .field("m1", &self.m1)
            .field("nsoc", &self.nsoc)
            .field("kkt_nnz", &self.kv.len())
            .finish()
    }
}

fn inf_norm(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

impl Ipm {
    /// Builds the solver for the pattern `(rows[i], cols[i])` of A (emission order; no
    /// duplicates) with `n` columns and the given cones (the caller checks the pattern
    /// against `n` and the row count first).
    pub fn new(n: usize, cones: Cones, rows: &[usize], cols: &[usize]) -> Self {
        let m = cones.rows();
        let (m0, m1, nsoc) = (cones.zero, cones.nonneg, cones.soc3);
        let mut row_start = vec![0usize; m + 1];
        for &r in rows {
            row_start[r + 1] += 1;
        }
        for r in 0..m {
            row_start[r + 1] += row_start[r];
        }
        let mut fill = row_start.clone();
        let mut row_col = vec![0; rows.len()];
        let mut row_src = vec![0; rows.len()];
        for (i, (&r, &c)) in rows.iter().zip(cols).enumerate() {
            row_col[fill[r]] = c;
            row_src[fill[r]] = i;
            fill[r] += 1;
        }
        // The reduced system's upper-triangle pattern.
        let nk = n + m0;
        let mut entries: Vec<(usize, usize)> = (0..nk).map(|i| (i, i)).collect();
        for r in 0..m0 {
            for e in row_start[r]..row_start[r + 1] {
                entries.push((row_col[e], n + r));
            }
        }
        let pair = |a: usize, b: usize| (a.min(b), a.max(b));
        for r in m0..m0 + m1 {
            for ea in row_start[r]..row_start[r + 1] {
                for eb in ea..row_start[r + 1] {
                    entries.push(pair(row_col[ea], row_col[eb]));
                }
            }
        }
        let mut soc_cols_start = vec![0];
        let mut soc_cols = Vec::new();
        for c in 0..nsoc {
            let r0 = m0 + m1 + 3 * c;
            let mut u: Vec<usize> = (row_start[r0]..row_start[r0 + 3])
                .map(|e| row_col[e])
                .collect();
            u.sort_unstable();
            u.dedup();
            for a in 0..u.len() {
                for b in a..u.len() {
                    entries.push(pair(u[a], u[b]));
                }
            }
            soc_cols.extend_from_slice(&u);
            soc_cols_start.push(soc_cols.len());
        }
        // CSC by (col, row).
        entries.sort_unstable_by_key(|&(i, j)| (j, i));
        entries.dedup();
        let mut kkt_colptr = vec![0usize; nk + 1];
        let mut kkt_rowval = Vec::with_capacity(entries.len());
        for &(i, j) in &entries {
            kkt_colptr[j + 1] += 1;
            kkt_rowval.push(i);
        }
        for j in 0..nk {
            kkt_colptr[j + 1] += kkt_colptr[j];
        }
        let pos = |i: usize, j: usize| -> usize {
            let (i, j) = (i.min(j), i.max(j));
            let lo = kkt_colptr[j];
            lo + kkt_rowval[lo..kkt_colptr[j + 1]]
                .binary_search(&i)
                .unwrap_or(0)
        };
        let kkt_diag: Vec<usize> = (0..nk).map(|i| pos(i, i)).collect();
        let mut eq_pos = Vec::new();
        for r in 0..m0 {
            for e in row_start[r]..row_start[r + 1] {
                eq_pos.push(pos(row_col[e], n + r));
            }
        }
        let mut nn_start = vec![0];
        let mut nn_pos = Vec::new();
        for r in m0..m0 + m1 {
            for ea in row_start[r]..row_start[r + 1] {
                for eb in ea..row_start[r + 1] {
                    nn_pos.push(pos(row_col[ea], row_col[eb]));
                }
            }
            nn_start.push(nn_pos.len());
        }
        let mut soc_pos_start = vec![0];
        let mut soc_pos = Vec::new();
        for c in 0..nsoc {
            let u = &soc_cols[soc_cols_start[c]..soc_cols_start[c + 1]];
            for a in 0..u.len() {
                for b in a..u.len() {
                    soc_pos.push(pos(u[a], u[b]));
                }
            }
            soc_pos_start.push(soc_pos.len());
        }
        let nnz = kkt_rowval.len();
        let mut signs = vec![1i8; n];
        signs.extend(std::iter::repeat_n(-1i8, m0));
        let ldl = Envelope::new(&kkt_colptr, &kkt_rowval, &signs);
        let mi = m - m0;
        Self {
            n,
            m0,
            m1,
            nsoc,
            row_start,
            row_col,
            av: Vec::with_capacity(row_src.len()),
            row_src,
            kkt_diag,
            eq_pos,
            nn_start,
            nn_pos,
            soc_cols_start,
            soc_cols,
            soc_pos_start,
            soc_pos,
            ldl,
            kv: vec![0.0; nnz],
            x: vec![0.0; n],
            iterations: 0,
            y: vec![0.0; m0],
            s: vec![0.0; mi],
            z: vec![0.0; mi],
            rx: vec![0.0; n],
            ry: vec![0.0; m0],
            rz: vec![0.0; mi],
            dx: vec![0.0; n],
            dy: vec![0.0; m0],
            ds: vec![0.0; mi],
            dz: vec![0.0; mi],
            ds_a: vec![0.0; mi],
            dz_a: vec![0.0; mi],
            lam: vec![0.0; mi],
            mnn: vec![0.0; m1],
            soc: vec![
                Soc {
                    w: [[0.0; 3]; 3],
                    winv: [[0.0; 3]; 3]
                };
                nsoc
            ],
            t: vec![0.0; mi],
            rhs: vec![0.0; nk],
            sol: vec![0.0; nk],
            tmp_m: vec![0.0; mi],
            tmp_n: vec![0.0; n],
        }
    }

    /// out = A_rows(r0..r1) · x (out has r1 − r0 entries).
    fn rows_mul(&self, a: &[f64], r0: usize, r1: usize, x: &[f64], out: &mut [f64]) {
        for (o, se) in out[..r1 - r0]
            .iter_mut()
            .zip(self.row_start[r0..=r1].windows(2))
        {
            let (e0, e1) = (se[0], se[1]);
            let mut acc = 0.0;
            for (v, &c) in a[e0..e1].iter().zip(&self.row_col[e0..e1]) {
                acc += v * x[c];
            }
            *o = acc;
        }
    }

    /// out += A_rows(r0..r1)ᵀ · w.
    fn rows_tmul(&self, a: &[f64], r0: usize, r1: usize, w: &[f64], out: &mut [f64]) {
        for (&wr, se) in w[..r1 - r0].iter().zip(self.row_start[r0..=r1].windows(2)) {
            if wr != 0.0 {
                let (e0, e1) = (se[0], se[1]);
                for (v, &c) in a[e0..e1].iter().zip(&self.row_col[e0..e1]) {
                    out[c] += v * wr;
                }
            }
        }
    }

    /// The reduced system for the current scaling (`mnn`, `soc`); false if it cannot be
    /// factored.
    fn factor(&mut self, a: &[f64], p: &[f64]) -> bool {
        self.kv.iter_mut().for_each(|v| *v = 0.0);
        for (c, &pc) in p.iter().enumerate() {
            self.kv[self.kkt_diag[c]] += pc;
        }
        let mut k = 0;
        for r in 0..self.m0 {
            for e in self.row_start[r]..self.row_start[r + 1] {
                self.kv[self.eq_pos[k]] = a[e];
                k += 1;
            }
        }
        for i in 0..self.m1 {
            let r = self.m0 + i;
            let d = self.mnn[i];
            let (e0, e1) = (self.row_start[r], self.row_start[r + 1]);
            let mut k = self.nn_start[i];
            for ea in e0..e1 {
                let va = d * a[ea];
                for eb in ea..e1 {
                    self.kv[self.nn_pos[k]] += va * a[eb];
                    k += 1;
                }
            }
        }
        for c in 0..self.nsoc {
            let r0 = self.m0 + self.m1 + 3 * c;
            let cols = &self.soc_cols[self.soc_cols_start[c]..self.soc_cols_start[c + 1]];
            let u = cols.len();
            // G (3 × u, at most 8 columns here) and M = W⁻².
            let mut g = [[0.0; 8]; 3];
            if u > 8 {
                return false;
            }
            for i in 0..3 {
                for e in self.row_start[r0 + i]..self.row_start[r0 + i + 1] {
                    let j = cols.binary_search(&self.row_col[e]).unwrap_or(0);
                    g[i][j] = a[e];
                }
            }
            let winv = &self.soc[c].winv;
            let mm = mat3_mul(winv, winv);
            let mut k = self.soc_pos_start[c];
            for ja in 0..u {
                let mut t = [0.0; 3];
                for i in 0..3 {
                    t[i] = mm[i][0] * g[0][ja] + mm[i][1] * g[1][ja] + mm[i][2] * g[2][ja];
                }
                for jb in ja..u {
                    self.kv[self.soc_pos[k]] += t[0] * g[0][jb] + t[1] * g[1][jb] + t[2] * g[2][jb];
                    k += 1;
                }
            }
        }
        for i in 0..self.n {
            self.kv[self.kkt_diag[i]] += STATIC_REG;
        }
        for r in 0..self.m0 {
            self.kv[self.kkt_diag[self.n + r]] -= STATIC_REG;
        }
        if !self.kv.iter().all(|v| v.is_finite()) {
            return false;
        }
        self.ldl.factor(&self.kv)
    }

    /// sol = K⁻¹ rhs.
    fn kkt_solve(&mut self) {
        self.sol.copy_from_slice(&self.rhs);
        self.ldl.solve(&mut self.sol);
    }

    /// The Newton direction for t = r_z − W(λ ⋄ d): (dx, dy) from the reduced system,
    /// dz = W⁻²(G dx + t), ds = −r_z − G dx.
    fn newton(&mut self, a: &[f64]) {
        let (n, m0, m) = (self.n, self.m0, self.m0 + self.s.len());
        // tmp_m = W⁻² t.
        self.scale_m2();
        self.tmp_n.iter_mut().for_each(|v| *v = 0.0);
        let tm = std::mem::take(&mut self.tmp_m);
        let mut tn = std::mem::take(&mut self.tmp_n);
        self.rows_tmul(a, m0, m, &tm, &mut tn);
        self.tmp_m = tm;
        for i in 0..n {
            self.rhs[i] = -self.rx[i] - tn[i];
        }
        self.tmp_n = tn;
        for r in 0..m0 {
            self.rhs[n + r] = -self.ry[r];
        }
        self.kkt_solve();
        self.dx.copy_from_slice(&self.sol[..n]);
        self.dy.copy_from_slice(&self.sol[n..]);
        // G dx into ds (then ds = −r_z − G dx, and t + G dx into dz for the scaling).
        let dx = std::mem::take(&mut self.dx);
        let mut gdx = std::mem::take(&mut self.ds);
        self.rows_mul(a, m0, m, &dx, &mut gdx);
        self.dx = dx;
        for i in 0..gdx.len() {
            self.dz[i] = gdx[i] + self.t[i];
            gdx[i] = -self.rz[i] - gdx[i];
        }
        self.ds = gdx;
        // dz = W⁻² (G dx + t).
        for i in 0..self.m1 {
            self.dz[i] *= self.mnn[i];
        }
        for c in 0..self.nsoc {
            let o = self.m1 + 3 * c;
            let mut u = [0.0; 3];
            let winv = self.soc[c].winv;
            mat3_vec(&winv, &self.dz[o..o + 3], &mut u);
            let mut v = [0.0; 3];
            mat3_vec(&winv, &u, &mut v);
            self.dz[o..o + 3].copy_from_slice(&v);
        }
    }

    /// tmp_m = W⁻² t.
    fn scale_m2(&mut self) {
        for i in 0..self.m1 {
            self.tmp_m[i] = self.mnn[i] * self.t[i];
        }
        for c in 0..self.nsoc {
            let o = self.m1 + 3 * c;
            let winv = self.soc[c].winv;
            let mut u = [0.0; 3];
            mat3_vec(&winv, &self.t[o..o + 3], &mut u);
            let mut v = [0.0; 3];
            mat3_vec(&winv, &u, &mut v);
            self.tmp_m[o..o + 3].copy_from_slice(&v);
        }
    }

    /// The largest step ≤ 1 that keeps s + α ds and z + α dz in the cones.
    fn max_step(&self) -> f64 {
        let mut alpha: f64 = 1.0;
        // A division only where the row limits the step below the current alpha.
        for ((&s, &ds), (&z, &dz)) in self.s[..self.m1]
            .iter()
            .zip(&self.ds[..self.m1])
            .zip(self.z[..self.m1].iter().zip(&self.dz[..self.m1]))
        {
            if s + alpha * ds < 0.0 {
                alpha = alpha.min(-s / ds);
            }
            if z + alpha * dz < 0.0 {
                alpha = alpha.min(-z / dz);
            }
        }
        for c in 0..self.nsoc {
            let o = self.m1 + 3 * c;
            alpha = soc_step(&self.s[o..o + 3], &self.ds[o..o + 3], alpha);
            alpha = soc_step(&self.z[o..o + 3], &self.dz[o..o + 3], alpha);
        }
        alpha.max(0.0)
    }

    /// Moves `v` into the interior of the cones the way CVXOPT starts: shifted by
    /// (1 + α) e when its smallest eigenvalue −α is not positive.
    fn shift_into_cones(m1: usize, nsoc: usize, v: &mut [f64]) {
        let mut worst = f64::NEG_INFINITY;
        for &x in &v[..m1] {
            worst = worst.max(-x);
        }
        for c in 0..nsoc {
            let o = m1 + 3 * c;
            worst = worst.max(-(v[o] - v[o + 1].hypot(v[o + 2])));
        }
        if worst >= -1e-8 {
            let shift = 1.0 + worst.max(0.0);
            for x in &mut v[..m1] {
                *x += shift;
            }
            for c in 0..nsoc {
                v[m1 + 3 * c] += shift;
            }
        }
    }

    /// The starting point: a primal point from the cone rows' least squares without the
    /// cost (W = I), a dual point from the same system without the right-hand side, each
    /// shifted into the cones. (One least-squares system with both, CVXOPT's start, gives
    /// z = −s: with the slack penalties of 10⁴ the start was 10⁸ from optimal and needed
    /// a quarter more iterations.)
    fn start(&mut self, a: &[f64], b: &[f64], q: &[f64], p: &[f64]) -> bool {
        let (n, m0, m1, nsoc) = (self.n, self.m0, self.m1, self.nsoc);
        let m = b.len();
        let (beq, h) = b.split_at(m0);
        self.mnn.iter_mut().for_each(|v| *v = 1.0);
        let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        self.soc
            .iter_mut()
            .for_each(|c| *c = Soc { w: id, winv: id });
        if !self.factor(a, p) {
            return false;
        }
        // Primal: [P + GᵀG, Eᵀ; E, 0] (x, ·) = (Gᵀh, b_E), s = h − G x.
        let mut tn = std::mem::take(&mut self.tmp_n);
        tn.iter_mut().for_each(|v| *v = 0.0);
        self.rows_tmul(a, m0, m, h, &mut tn);
        self.rhs[..n].copy_from_slice(&tn);
        self.tmp_n = tn;
        self.rhs[n..].copy_from_slice(beq);
        self.kkt_solve();
        self.x.copy_from_slice(&self.sol[..n]);
        let mut gx = std::mem::take(&mut self.s);
        self.rows_mul(a, m0, m, &self.sol[..n], &mut gx);
        for (g, hi) in gx.iter_mut().zip(h) {
            *g = hi - *g;
        }
        self.s = gx;
        // Dual: the same system with (−q, 0), z = G x_d, y its multipliers.
        for i in 0..n {
            self.rhs[i] = -q[i];
        }
        self.rhs[n..].iter_mut().for_each(|v| *v = 0.0);
        self.kkt_solve();
        self.y.copy_from_slice(&self.sol[n..]);
        let mut z = std::mem::take(&mut self.z);
        self.rows_mul(a, m0, m, &self.sol[..n], &mut z);
        self.z = z;
        Self::shift_into_cones(m1, nsoc, &mut self.s);
        Self::shift_into_cones(m1, nsoc, &mut self.z);
        true
    }

    /// Solves the QP with A's values in emission order `a`, right-hand side `b`, linear
    /// cost `q` and diagonal `p`. The primal solution is in [`Ipm::x`] when Solved.
    pub fn solve(
        &mut self,
        a: &[f64],
        b: &[f64],
        q: &[f64],
        p: &[f64],
        settings: &IpmSettings,
        deadline: Option<&Deadline>,
    ) -> QpStatus {
        // A's values in row order, once: every product below reads them in that order.
        let mut av = std::mem::take(&mut self.av);
        av.clear();
        av.extend(self.row_src.iter().map(|&i| a[i]));
        let status = self.solve_rows(&av, b, q, p, settings, deadline);
        self.av = av;
        status
    }

    /// [`Ipm::solve`] with A's values in row order.
    fn solve_rows(
        &mut self,
        a: &[f64],
        b: &[f64],
        q: &[f64],
        p: &[f64],
        settings: &IpmSettings,
        deadline: Option<&Deadline>,
    ) -> QpStatus {
        let (n, m0, m1, nsoc) = (self.n, self.m0, self.m1, self.nsoc);
        let m = b.len();
        let mi = m - m0;
        let nu = (m1 + nsoc) as f64;
        self.iterations = 0;
        let (beq, h) = b.split_at(m0);
        let norm_b = inf_norm(b);
        let norm_q = inf_norm(q);
        if !self.start(a, b, q, p) {
            return QpStatus::Failed;
        }

        let mut best_ok_reduced = false;
        let mut status = QpStatus::Failed;
        for it in 0..settings.max_iter {
            // Residuals.
            for i in 0..n {
                self.rx[i] = p[i] * self.x[i] + q[i];
            }
            let mut rx = std::mem::take(&mut self.rx);
            self.rows_tmul(a, 0, m0, &self.y, &mut rx);
            let z = std::mem::take(&mut self.z);
            self.rows_tmul(a, m0, m, &z, &mut rx);
            self.z = z;
            self.rx = rx;
            let x = std::mem::take(&mut self.x);
            let mut ry = std::mem::take(&mut self.ry);
            self.rows_mul(a, 0, m0, &x, &mut ry);
            for r in 0..m0 {
                ry[r] -= beq[r];
            }
            self.ry = ry;
            let mut rz = std::mem::take(&mut self.rz);
            self.rows_mul(a, m0, m, &x, &mut rz);
            self.x = x;
            for i in 0..mi {
                rz[i] += self.s[i] - h[i];
            }
            self.rz = rz;
            let gap = dot(&self.s, &self.z);
            let pcost: f64 = (0..n)
                .map(|i| 0.5 * p[i] * self.x[i] * self.x[i] + q[i] * self.x[i])
                .sum();
            let norm_x = inf_norm(&self.x);
            let pres = inf_norm(&self.ry).max(inf_norm(&self.rz))
                / (norm_b + norm_x + inf_norm(&self.s)).max(1.0);
            let dres = inf_norm(&self.rx)
                / (norm_q + norm_x + inf_norm(&self.z).max(inf_norm(&self.y))).max(1.0);
            let rel = gap / pcost.abs().max(1e-300);
            let within = |gabs: f64, grel: f64, feas: f64| {
                pres <= feas && dres <= feas && (gap <= gabs || rel <= grel)
            };
            if within(
                settings.tol_gap_abs,
                settings.tol_gap_rel,
                settings.tol_feas,
            ) {
                status = QpStatus::Solved;
                break;
            }
            best_ok_reduced = within(
                settings.reduced_tol_gap_abs,
                settings.reduced_tol_gap_rel,
                settings.reduced_tol_feas,
            );
            if deadline.is_some_and(|d| d.remaining() <= 0.0) {
                self.iterations = it;
                return QpStatus::OverBudget;
            }
            self.iterations = it + 1;

            // Scaling and λ.
            for i in 0..m1 {
                let (s, z) = (self.s[i], self.z[i]);
                self.mnn[i] = z / s;
                self.lam[i] = (s * z).sqrt();
            }
            let mut scaled = true;
            for c in 0..nsoc {
                let o = m1 + 3 * c;
                match soc_scaling(&self.s[o..o + 3], &self.z[o..o + 3]) {
                    Some(sc) => {
                        let mut l = [0.0; 3];
                        mat3_vec(&sc.w, &self.z[o..o + 3], &mut l);
                        self.lam[o..o + 3].copy_from_slice(&l);
                        self.soc[c] = sc;
                    }
                    None => scaled = false,
                }
            }
            if !scaled || !self.factor(a, p) {
                break;
            }
            let mu = gap / nu.max(1.0);

            // Affine direction: d = λ∘λ, so W(λ ⋄ d) = s.
            for i in 0..mi {
                self.t[i] = self.rz[i] - self.s[i];
            }
            self.newton(a);
            let alpha_aff = self.max_step();
            let mut gap_aff = 0.0;
            for i in 0..mi {
                gap_aff +=
                    (self.s[i] + alpha_aff * self.ds[i]) * (self.z[i] + alpha_aff * self.dz[i]);
            }
            let sigma = (gap_aff / gap).clamp(0.0, 1.0).powi(3);
            self.ds_a.copy_from_slice(&self.ds);
            self.dz_a.copy_from_slice(&self.dz);

            // Combined direction: d = λ∘λ + (W⁻¹ds_a)∘(W dz_a) − σμe; t = r_z − W(λ ⋄ d).
            for i in 0..m1 {
                let l = self.lam[i];
                let d = l * l + self.ds_a[i] * self.dz_a[i] - sigma * mu;
                self.t[i] = self.rz[i] - (self.s[i] / self.z[i]).sqrt() * (d / l);
            }
            for c in 0..nsoc {
                let o = m1 + 3 * c;
                let sc = self.soc[c];
                let l = [self.lam[o], self.lam[o + 1], self.lam[o + 2]];
                let mut ll = [0.0; 3];
                soc_prod(&l, &l, &mut ll);
                let (mut u, mut v) = ([0.0; 3], [0.0; 3]);
                mat3_vec(&sc.winv, &self.ds_a[o..o + 3], &mut u);
                mat3_vec(&sc.w, &self.dz_a[o..o + 3], &mut v);
                let mut uv = [0.0; 3];
                soc_prod(&u, &v, &mut uv);
                let d = [ll[0] + uv[0] - sigma * mu, ll[1] + uv[1], ll[2] + uv[2]];
                let mut ld = [0.0; 3];
                soc_div(&l, &d, &mut ld);
                let mut wld = [0.0; 3];
                mat3_vec(&sc.w, &ld, &mut wld);
                for i in 0..3 {
                    self.t[o + i] = self.rz[o + i] - wld[i];
                }
            }
            self.newton(a);
            let alpha = (STEP_FRACTION * self.max_step()).min(1.0);

            // (NaN counts as no step.)
            if alpha.is_nan() || alpha <= 1e-10 {
                break;
            }
            for i in 0..n {
                self.x[i] += alpha * self.dx[i];
            }
            for r in 0..m0 {
                self.y[r] += alpha * self.dy[r];
            }
            for i in 0..mi {
                self.s[i] += alpha * self.ds[i];
                self.z[i] += alpha * self.dz[i];
            }
            if !self.x.iter().all(|v| v.is_finite()) {
                return QpStatus::Failed;
            }
        }
        if status == QpStatus::Solved || best_ok_reduced {
            QpStatus::Solved
        } else {
            QpStatus::Failed
        }
    }
}
