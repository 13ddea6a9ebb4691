//! LDLᵀ of a sparse symmetric quasi-definite matrix in envelope (skyline) storage, for
//! the reduced KKT systems of [`crate::ipm`].
//!
//! Our systems are chains of horizon steps: the dynamics couple step κ with κ + 1 only,
//! and every other row stays within one step, apart from a few columns that touch every
//! step (the shared safety slack). A reverse Cuthill–McKee ordering of the graph without
//! those dense columns, with them placed last, gives each row a short envelope (about
//! the width of two steps) and dense last rows whose entries each cost a short dot
//! product. The factor is then dense, contiguous loops over the envelope, without the
//! elimination-tree walks of a general sparse LDLᵀ (figures in `docs/measurements.md`).
//!
//! Pivots: D[i] keeps the sign the caller gives for row i (+ for variables, − for
//! equality multipliers); a pivot with the wrong sign or smaller than `REG_EPS` in
//! magnitude becomes `REG_DELTA` with that sign (as QDLDL's dynamic regularisation).

/// Pivots smaller than this (or of the wrong sign) are regularised.
const REG_EPS: f64 = 1e-13;
/// The value a regularised pivot gets (with its sign).
const REG_DELTA: f64 = 1e-7;

/// The factorisation for one pattern.
#[derive(Debug, Clone)]
pub struct Envelope {
    n: usize,
    /// perm[k] = original index of position k.
    perm: Vec<usize>,
    /// Row k (permuted) stores columns first[k]..k at env[start[k]..start[k + 1]].
    first: Vec<usize>,
    start: Vec<usize>,
    env: Vec<f64>,
    d: Vec<f64>,
    /// 1 / D: the factor's rows and the solves multiply by it instead of dividing.
    dinv: Vec<f64>,
    sign: Vec<f64>,
    /// Per input entry (upper-triangle CSC order): where its value goes, diagonal
    /// entries as `usize::MAX - k`.
    dest: Vec<usize>,
    work: Vec<f64>,
}

impl Envelope {
    /// Orders and lays out the pattern of the upper triangle `(colptr, rowval)` (CSC,
    /// every diagonal entry present), with pivot signs `signs` (±1 per row).
    pub fn new(colptr: &[usize], rowval: &[usize], signs: &[i8]) -> Self {
        let n = colptr.len() - 1;
        // Adjacency without self-loops.
        let mut adj: Vec<Vec<usize>> = vec![Vec::new(); n];
        for j in 0..n {
            for &i in &rowval[colptr[j]..colptr[j + 1]] {
                if i != j {
                    adj[i].push(j);
                    adj[j].push(i);
                }
            }
        }
        // Dense columns (degree beyond 4× the mean and 16) go last, in index order.
        let mean = adj.iter().map(Vec::len).sum::<usize>() as f64 / n.max(1) as f64;
        let dense: Vec<bool> = adj
            .iter()
            .map(|a| a.len() as f64 > (4.0 * mean).max(16.0))
            .collect();
        // Reverse Cuthill–McKee over the rest, component by component, each from a node
        // of least degree.
        let degree = |v: usize| adj[v].iter().filter(|&&u| !dense[u]).count();
        let mut order = Vec::with_capacity(n);
        let mut seen = dense.clone();
        let mut nodes: Vec<usize> = (0..n).filter(|&v| !dense[v]).collect();
        nodes.sort_by_key(|&v| (degree(v), v));
        for &root in &nodes {
            if seen[root] {
                continue;
            }
            seen[root] = true;
            let head = order.len();
            order.push(root);
            let mut k = head;
            while k < order.len() {
                let v = order[k];
                let mut next: Vec<usize> = adj[v].iter().copied().filter(|&u| !seen[u]).collect();
                next.sort_by_key(|&u| (degree(u), u));
                next.dedup();
                for u in next {
                    if !seen[u] {
                        seen[u] = true;
                        order.push(u);
                    }
                }
                k += 1;
            }
            order[head..].reverse();
        }
        order.extend((0..n).filter(|&v| dense[v]));
        let perm = order;
        let mut iperm = vec![0; n];
        for (k, &v) in perm.iter().enumerate() {
            iperm[v] = k;
        }
        // Envelope of each permuted row: from its first nonzero column. Fill of the
        // factor stays inside the envelope.
        let mut first: Vec<usize> = (0..n).collect();
        for j in 0..n {
            for &i in &rowval[colptr[j]..colptr[j + 1]] {
                let (a, b) = (iperm[i], iperm[j]);
                let (r, c) = (a.max(b), a.min(b));
                first[r] = first[r].min(c);
            }
        }
        let mut start = vec![0; n + 1];
        for k in 0..n {
            start[k + 1] = start[k] + (k - first[k]);
        }
        let mut dest = Vec::with_capacity(rowval.len());
        for j in 0..n {
            for &i in &rowval[colptr[j]..colptr[j + 1]] {
                let (a, b) = (iperm[i], iperm[j]);
                let (r, c) = (a.max(b), a.min(b));
                dest.push(if r == c {
                    usize::MAX - r
                } else {
                    start[r] + (c - first[r])
                });
            }
        }
        let sign = (0..n)
            .map(|k| if signs[perm[k]] < 0 { -1.0 } else { 1.0 })
            .collect();
        Self {
            n,
            perm,
            first,
            env: vec![0.0; start[n]],
            start,
            d: vec![0.0; n],
            dinv: vec![0.0; n],
            sign,
            dest,
            work: vec![0.0; n],
        }
    }

    /// Entries of the envelope (the factor's storage).
    pub fn stored(&self) -> usize {
        self.env.len()
    }

    /// Factors the matrix with values `vals` (the pattern's order); false when a value
    /// is not finite.
    pub fn factor(&mut self, vals: &[f64]) -> bool {
        self.env.iter_mut().for_each(|v| *v = 0.0);
        self.d.iter_mut().for_each(|v| *v = 0.0);
        for (&t, &v) in self.dest.iter().zip(vals) {
            if t > usize::MAX - self.n - 1 {
                self.d[usize::MAX - t] += v;
            } else {
                self.env[t] += v;
            }
        }
        for i in 0..self.n {
            let (fi, si) = (self.first[i], self.start[i]);
            let mut di = self.d[i];
            // Row i of L: L[i][j] = (A[i][j] − Σ_k L[i][k] D[k] L[j][k]) / D[j] for
            // k from max(first i, first j) to j − 1; `work` holds L[i][k] D[k].
            for j in fi..i {
                let (fj, sj) = (self.first[j], self.start[j]);
                let k0 = fi.max(fj);
                let mut acc = self.env[si + (j - fi)];
                let li = &self.work[k0..j];
                let lj = &self.env[sj + (k0 - fj)..sj + (j - fj)];
                acc -= li.iter().zip(lj).map(|(a, b)| a * b).sum::<f64>();
                // acc is L[i][j] D[j].
                self.work[j] = acc;
                let l = acc * self.dinv[j];
                self.env[si + (j - fi)] = l;
                di -= acc * l;
            }
            if !di.is_finite() {
                return false;
            }
            if di * self.sign[i] < REG_EPS {
                di = REG_DELTA * self.sign[i];
            }
            self.d[i] = di;
            self.dinv[i] = 1.0 / di;
        }
        true
    }

    /// Solves in place: b ← A⁻¹ b (original ordering).
    pub fn solve(&mut self, b: &mut [f64]) {
        let n = self.n;
        for k in 0..n {
            self.work[k] = b[self.perm[k]];
        }
        // L y = b.
        for i in 0..n {
            let (fi, si) = (self.first[i], self.start[i]);
            let row = &self.env[si..si + (i - fi)];
            let s: f64 = row.iter().zip(&self.work[fi..i]).map(|(a, b)| a * b).sum();
            self.work[i] -= s;
        }
        for (w, di) in self.work.iter_mut().zip(&self.dinv) {
            *w *= di;
        }
        // Lᵀ x = y.
        for i in (0..n).rev() {
            let (fi, si) = (self.first[i], self.start[i]);
            let xi = self.work[i];
            if xi != 0.0 {
                for (j, l) in (fi..i).zip(&self.env[si..si + (i - fi)]) {
                    self.work[j] -= l * xi;
                }
            }
        }
        for k in 0..n {
            b[self.perm[k]] = self.work[k];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chain of 2×2 blocks with equality-like negative pivots and one dense column,
    /// solved against a known solution.
    #[test]
    fn a_chain_with_a_dense_column_solves_to_its_known_solution() {
        let n = 41;
        let dense = n - 1;
        let mut cols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
        let mut signs = vec![1i8; n];
        for j in 0..dense {
            let neg = j % 3 == 2;
            signs[j] = if neg { -1 } else { 1 };
            cols[j].push((j, if neg { -1e-3 } else { 4.0 + j as f64 * 0.1 }));
            if j >= 1 {
                cols[j].push((j - 1, 1.0));
            }
            if j >= 2 {
                cols[j].push((j - 2, 0.5));
            }
        }
        for i in (0..dense).step_by(2) {
            cols[dense].push((i, 0.3));
        }
        cols[dense].push((dense, 50.0));
        let mut colptr = vec![0];
        let (mut rowval, mut vals) = (Vec::new(), Vec::new());
        for c in &mut cols {
            c.sort_by_key(|e| e.0);
            for &(i, v) in c.iter() {
                rowval.push(i);
                vals.push(v);
            }
            colptr.push(rowval.len());
        }
        let x: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        // b = A x with A symmetric from its upper triangle.
        let mut b = vec![0.0; n];
        for j in 0..n {
            for k in colptr[j]..colptr[j + 1] {
                let i = rowval[k];
                b[i] += vals[k] * x[j];
                if i != j {
                    b[j] += vals[k] * x[i];
                }
            }
        }
        let mut f = Envelope::new(&colptr, &rowval, &signs);
        assert!(f.factor(&vals));
        // The dense column is last, so the chain keeps a short envelope.
        assert!(f.stored() < 3 * n + n, "{}", f.stored());
        f.solve(&mut b);
        for (a, e) in b.iter().zip(&x) {
            assert!((a - e).abs() < 1e-9, "{a} {e}");
        }
        // A value that is not finite is refused.
        let mut bad = vals.clone();
        bad[3] = f64::NAN;
        assert!(!f.factor(&bad));
    }
}
