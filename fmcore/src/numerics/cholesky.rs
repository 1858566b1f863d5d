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
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky, SymmetricOrdering,
};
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
        check_square(a)?;
        let symbolic = factorize_symbolic_cholesky(
            a.symbolic(),
            Side::Lower,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams::default(),
        )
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
