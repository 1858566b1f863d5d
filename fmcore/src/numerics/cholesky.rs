//! Sparse Cholesky factorisation A = P^T L L^T P of a symmetric positive definite CSC matrix,
//! on faer's low-level API (`faer::sparse::linalg::cholesky`): one symbolic analysis with an AMD
//! fill-reducing ordering (simplicial or supernodal, chosen by faer's flop-ratio heuristic),
//! numeric LL^T, and dense multi-column triangular solves.
//!
//! The symbolic analysis is kept, so [`SparseCholesky::refactor`] on a matrix with the same
//! sparsity pattern (e.g. a new shift W + s M) only redoes the numeric phase.

use crate::error::{FmError, Result};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::SparseColMat;
use faer::{Conj, MatMut, Par, Side};

/// A factored SPD matrix: the symbolic structure and the numeric values of L.
pub struct SparseCholesky {
    symbolic: SymbolicCholesky<usize>,
    values: Vec<f64>,
    /// Pattern fingerprint (nnz per column of the input) to reject `refactor` on another pattern.
    col_ptr: Vec<usize>,
}

impl std::fmt::Debug for SparseCholesky {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SparseCholesky {{ n: {}, nnz(L): {} }}", self.n(), self.values.len())
    }
}

fn check_square(a: &SparseColMat<usize, f64>) -> Result<()> {
    if a.nrows() != a.ncols() {
        return Err(FmError::input(format!("matrix to factor is not square ({} x {})", a.nrows(), a.ncols())));
    }
    if let Some(v) = a.val().iter().find(|v| !v.is_finite()) {
        return Err(FmError::numeric(format!("matrix to factor contains a non-finite value ({v})")));
    }
    Ok(())
}

fn numeric(symbolic: &SymbolicCholesky<usize>, values: &mut [f64], a: &SparseColMat<usize, f64>) -> Result<()> {
    let par = crate::numerics::threads::par();
    let mut mem = MemBuffer::new(symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()));
    symbolic
        .factorize_numeric_llt(
            values,
            a.as_ref(),
            Side::Lower,
            LltRegularization::default(),
            par,
            MemStack::new(&mut mem),
            Default::default(),
        )
        .map(|_| ())
        .map_err(|e| {
            FmError::numeric(format!(
                "sparse Cholesky failed: the {} x {} matrix is not (numerically) positive definite ({e:?})",
                a.nrows(),
                a.ncols()
            ))
        })
}

impl SparseCholesky {
    /// Factor a symmetric positive definite CSC matrix (both triangles or only the lower one
    /// stored; only the lower triangle is read).
    pub fn factor(a: &SparseColMat<usize, f64>) -> Result<Self> {
        Self::factor_variant(a, None)
    }

    /// [`factor`](SparseCholesky::factor) with the variant forced: `Some(true)` supernodal,
    /// `Some(false)` simplicial, `None` faer's choice.
    pub fn factor_variant(a: &SparseColMat<usize, f64>, supernodal: Option<bool>) -> Result<Self> {
        check_square(a)?;
        let mut params = CholeskySymbolicParams::default();
        params.supernodal_flop_ratio_threshold = match supernodal {
            Some(true) => SupernodalThreshold::FORCE_SUPERNODAL,
            Some(false) => SupernodalThreshold::FORCE_SIMPLICIAL,
            None => SupernodalThreshold::AUTO,
        };
        let symbolic = factorize_symbolic_cholesky(a.symbolic(), Side::Lower, SymmetricOrdering::Amd, params)
        .map_err(|e| FmError::numeric(format!("sparse Cholesky symbolic analysis failed: {e:?}")))?;
        let mut values = vec![0.0; symbolic.len_val()];
        numeric(&symbolic, &mut values, a)?;
        Ok(SparseCholesky { symbolic, values, col_ptr: a.symbolic().col_ptr().to_vec() })
    }

    /// Refactor a matrix with the same sparsity pattern as the one given to [`factor`]
    /// (reuses the symbolic analysis).
    ///
    /// [`factor`]: SparseCholesky::factor
    pub fn refactor(&mut self, a: &SparseColMat<usize, f64>) -> Result<()> {
        check_square(a)?;
        if a.symbolic().col_ptr() != self.col_ptr.as_slice() {
            return Err(FmError::numeric("sparse Cholesky refactor: the sparsity pattern changed"));
        }
        numeric(&self.symbolic, &mut self.values, a)
    }

    /// Solve A X = B in place; B is n x r (any strides). Uses faer's global parallelism.
    pub fn solve_in_place(&self, b: MatMut<'_, f64>) {
        self.solve_in_place_par(b, crate::numerics::threads::par());
    }

    /// [`solve_in_place`](SparseCholesky::solve_in_place) with an explicit parallelism.
    pub fn solve_in_place_par(&self, b: MatMut<'_, f64>, par: Par) {
        assert_eq!(b.nrows(), self.n(), "right-hand side has the wrong number of rows");
        let mut mem = MemBuffer::new(self.symbolic.solve_in_place_scratch::<f64>(b.ncols(), par));
        LltRef::new(&self.symbolic, &self.values).solve_in_place_with_conj(Conj::No, b, par, MemStack::new(&mut mem));
    }

    /// Solve A X = B in place like [`solve_in_place_par`](SparseCholesky::solve_in_place_par),
    /// with our own triangular sweeps over the factor on an interleaved copy of B (row i of
    /// a panel of up to 8 right-hand sides is contiguous, so each stored value of L costs one
    /// short contiguous update instead of a call per supernode). Each column gets exactly the
    /// same arithmetic whatever the panel it is in, so the result does not depend on how the
    /// columns are grouped or split over threads. Measured in docs/eigs.md.
    pub fn solve_interleaved(&self, mut b: MatMut<'_, f64>) {
        let n = self.n();
        assert_eq!(b.nrows(), n, "right-hand side has the wrong number of rows");
        let perm = self.symbolic.perm().map(|p| p.arrays());
        let mut c0 = 0;
        let mut buf: Vec<f64> = Vec::new();
        while c0 < b.ncols() {
            let w = match b.ncols() - c0 {
                r if r >= 8 => 8,
                r if r >= 4 => 4,
                r if r >= 2 => 2,
                _ => 1,
            };
            buf.clear();
            buf.resize(n * w, 0.0);
            // x[i] = b[fwd[i]] (A = P^T L L^T P).
            for jj in 0..w {
                let col = b.as_ref().col(c0 + jj);
                match perm {
                    Some((fwd, _)) => {
                        for i in 0..n {
                            buf[i * w + jj] = col[fwd[i]];
                        }
                    }
                    None => {
                        for i in 0..n {
                            buf[i * w + jj] = col[i];
                        }
                    }
                }
            }
            match w {
                8 => self.sweeps::<8>(&mut buf),
                4 => self.sweeps::<4>(&mut buf),
                2 => self.sweeps::<2>(&mut buf),
                _ => self.sweeps::<1>(&mut buf),
            }
            for jj in 0..w {
                let mut col = b.as_mut().col_mut(c0 + jj);
                match perm {
                    Some((_, inv)) => {
                        for i in 0..n {
                            col[i] = buf[inv[i] * w + jj];
                        }
                    }
                    None => {
                        for i in 0..n {
                            col[i] = buf[i * w + jj];
                        }
                    }
                }
            }
            c0 += w;
        }
    }

    /// L Y = X then L^T Z = Y on an interleaved panel x (n rows of W values).
    fn sweeps<const W: usize>(&self, x: &mut [f64]) {
        #[inline(always)]
        fn row<const W: usize>(x: &[f64], i: usize) -> [f64; W] {
            x[i * W..i * W + W].try_into().unwrap()
        }
        #[inline(always)]
        fn axpy<const W: usize>(x: &mut [f64], i: usize, l: f64, v: &[f64; W]) {
            let r: &mut [f64; W] = (&mut x[i * W..i * W + W]).try_into().unwrap();
            for t in 0..W {
                r[t] -= l * v[t];
            }
        }
        #[inline(always)]
        fn dot<const W: usize>(acc: &mut [f64; W], x: &[f64], i: usize, l: f64) {
            let r: &[f64; W] = (&x[i * W..i * W + W]).try_into().unwrap();
            for t in 0..W {
                acc[t] -= l * r[t];
            }
        }
        let vals = &self.values;
        match self.symbolic.raw() {
            SymbolicCholeskyRaw::Simplicial(sym) => {
                let (cp, ri) = (sym.col_ptr(), sym.row_idx());
                let n = sym.nrows();
                // Each column stores its diagonal first.
                for j in 0..n {
                    let d = vals[cp[j]];
                    let mut v = row::<W>(x, j);
                    for t in 0..W {
                        v[t] /= d;
                    }
                    x[j * W..j * W + W].copy_from_slice(&v);
                    for p in cp[j] + 1..cp[j + 1] {
                        axpy::<W>(x, ri[p], vals[p], &v);
                    }
                }
                for j in (0..n).rev() {
                    let mut acc = row::<W>(x, j);
                    for p in cp[j] + 1..cp[j + 1] {
                        dot::<W>(&mut acc, x, ri[p], vals[p]);
                    }
                    let d = vals[cp[j]];
                    for t in 0..W {
                        acc[t] /= d;
                    }
                    x[j * W..j * W + W].copy_from_slice(&acc);
                }
            }
            SymbolicCholeskyRaw::Supernodal(sym) => {
                let (sb, se) = (sym.supernode_begin(), sym.supernode_end());
                let (cpr, cpv, ri) = (sym.col_ptr_for_row_idx(), sym.col_ptr_for_val(), sym.row_idx());
                let ns = sym.n_supernodes();
                // Supernode s: columns sb..se, a column-major block of (nc + nr) x nc values
                // whose first nc rows are the diagonal block and the rest the rows ri[cpr..].
                for s in 0..ns {
                    let (c0, nc) = (sb[s], se[s] - sb[s]);
                    let rows = &ri[cpr[s]..cpr[s + 1]];
                    let ld = nc + rows.len();
                    let blk = &vals[cpv[s]..cpv[s + 1]];
                    for jj in 0..nc {
                        let colv = &blk[jj * ld..(jj + 1) * ld];
                        let mut v = row::<W>(x, c0 + jj);
                        for t in 0..W {
                            v[t] /= colv[jj];
                        }
                        x[(c0 + jj) * W..(c0 + jj) * W + W].copy_from_slice(&v);
                        for ii in jj + 1..nc {
                            axpy::<W>(x, c0 + ii, colv[ii], &v);
                        }
                        for (t, &r) in rows.iter().enumerate() {
                            axpy::<W>(x, r, colv[nc + t], &v);
                        }
                    }
                }
                for s in (0..ns).rev() {
                    let (c0, nc) = (sb[s], se[s] - sb[s]);
                    let rows = &ri[cpr[s]..cpr[s + 1]];
                    let ld = nc + rows.len();
                    let blk = &vals[cpv[s]..cpv[s + 1]];
                    for jj in (0..nc).rev() {
                        let colv = &blk[jj * ld..(jj + 1) * ld];
                        let mut acc = row::<W>(x, c0 + jj);
                        for (t, &r) in rows.iter().enumerate() {
                            dot::<W>(&mut acc, x, r, colv[nc + t]);
                        }
                        for ii in jj + 1..nc {
                            dot::<W>(&mut acc, x, c0 + ii, colv[ii]);
                        }
                        for t in 0..W {
                            acc[t] /= colv[jj];
                        }
                        x[(c0 + jj) * W..(c0 + jj) * W + W].copy_from_slice(&acc);
                    }
                }
            }
        }
    }

    /// Order of the matrix.
    pub fn n(&self) -> usize {
        self.symbolic.nrows()
    }

    /// Number of stored values of the factor L.
    pub fn nnz_factor(&self) -> usize {
        self.values.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::sparse::Triplet;
    use faer::Mat;

    /// 1-D Laplacian on n points plus a shift: tridiagonal SPD (both triangles stored).
    fn spd(n: usize, shift: f64) -> SparseColMat<usize, f64> {
        let mut t = Vec::new();
        for i in 0..n {
            t.push(Triplet::new(i, i, 2.0 + shift + 0.1 * i as f64));
            if i + 1 < n {
                t.push(Triplet::new(i, i + 1, -1.0));
                t.push(Triplet::new(i + 1, i, -1.0));
            }
            if i + 5 < n {
                t.push(Triplet::new(i, i + 5, -0.3));
                t.push(Triplet::new(i + 5, i, -0.3));
            }
        }
        SparseColMat::try_new_from_triplets(n, n, &t).unwrap()
    }

    fn residual(a: &SparseColMat<usize, f64>, x: &Mat<f64>, b: &Mat<f64>) -> f64 {
        let ax = a * x;
        let r = &ax - b;
        r.norm_l2() / b.norm_l2()
    }

    #[test]
    fn solve_residual_and_refactor() {
        let n = 60;
        let a = spd(n, 0.5);
        let b = Mat::<f64>::from_fn(n, 3, |i, j| ((i * 7 + j * 3) % 11) as f64 - 5.0);
        let chol = SparseCholesky::factor(&a).unwrap();
        assert_eq!(chol.n(), n);
        let mut x = b.clone();
        chol.solve_in_place(x.as_mut());
        assert!(residual(&a, &x, &b) < 1e-13, "residual {}", residual(&a, &x, &b));

        let a2 = spd(n, 3.0);
        let mut chol = chol;
        chol.refactor(&a2).unwrap();
        let mut x2 = b.clone();
        chol.solve_in_place_par(x2.as_mut(), Par::Seq);
        assert!(residual(&a2, &x2, &b) < 1e-13);
        // The old solution is not a solution of the new system: the refactor took effect.
        assert!(residual(&a2, &x, &b) > 1e-3);

        // Lower triangle only gives the same factor.
        let t: Vec<_> = (0..n)
            .flat_map(|j| {
                let a2 = &a2;
                let cp = a2.symbolic().col_ptr();
                let ri = a2.symbolic().row_idx();
                (cp[j]..cp[j + 1]).filter(move |&p| ri[p] >= j).map(move |p| Triplet::new(ri[p], j, a2.val()[p]))
            })
            .collect();
        let lower = SparseColMat::try_new_from_triplets(n, n, &t).unwrap();
        let mut x3 = b.clone();
        SparseCholesky::factor(&lower).unwrap().solve_in_place(x3.as_mut());
        assert!(residual(&a2, &x3, &b) < 1e-13);
    }

    #[test]
    fn interleaved_solve_equals_faer_solve() {
        // 2-D grid Laplacian plus shift: large enough for real supernodes.
        let m = 30;
        let n = m * m;
        let mut t = Vec::new();
        for i in 0..m {
            for j in 0..m {
                let v = i * m + j;
                t.push(Triplet::new(v, v, 6.1 + 0.01 * (v % 7) as f64));
                for (di, dj) in [(0, 1), (1, 0), (1, 1)] {
                    if i + di < m && j + dj < m {
                        let u = (i + di) * m + j + dj;
                        t.push(Triplet::new(u, v, -1.0));
                        t.push(Triplet::new(v, u, -1.0));
                    }
                }
            }
        }
        let a = SparseColMat::try_new_from_triplets(n, n, &t).unwrap();
        let b = Mat::<f64>::from_fn(n, 15, |i, j| ((i * 7 + j * 3) % 11) as f64 - 5.0);
        for variant in [Some(false), Some(true), None] {
            let chol = SparseCholesky::factor_variant(&a, variant).unwrap();
            let mut x0 = b.clone();
            chol.solve_in_place_par(x0.as_mut(), Par::Seq);
            let mut x1 = b.clone();
            chol.solve_interleaved(x1.as_mut());
            assert!(residual(&a, &x1, &b) < 1e-12, "{variant:?}: residual {}", residual(&a, &x1, &b));
            assert!((&x0 - &x1).norm_max() < 1e-12 * x0.norm_max(), "{variant:?}");
            // Grouping does not change a column: column 3 alone, in a panel of 8, of 2.
            let mut x2 = b.subcols(3, 1).to_owned();
            chol.solve_interleaved(x2.as_mut());
            let mut x3 = b.subcols(2, 2).to_owned();
            chol.solve_interleaved(x3.as_mut());
            for i in 0..n {
                assert_eq!(x2[(i, 0)].to_bits(), x1[(i, 3)].to_bits());
                assert_eq!(x3[(i, 1)].to_bits(), x1[(i, 3)].to_bits());
            }
        }
    }

    #[test]
    fn indefinite_is_a_numeric_error() {
        let a = spd(20, -4.0); // diagonal 2 - 4 + 0.1 i: indefinite
        let e = SparseCholesky::factor(&a).unwrap_err();
        assert_eq!(e.kind, crate::error::ErrorKind::Numeric);
        assert!(e.msg.contains("not (numerically) positive definite"), "{}", e.msg);
        let mut chol = SparseCholesky::factor(&spd(20, 1.0)).unwrap();
        assert!(chol.refactor(&a).is_err());
        assert!(chol.refactor(&spd(21, 1.0)).is_err());
    }
}
