// Scratch: time multi-RHS sparse Cholesky solves on a mesh's W + sM: faer's solve against
// SparseCholesky::solve_interleaved, back to back.
use fmcore::numerics::cholesky::SparseCholesky;
use fmcore::operators::laplacian::{laplacian, MassKind};
use faer::{Mat, Par};
use std::time::Instant;
fn main() {
    let path = std::env::args().nth(1).unwrap();
    fmcore::numerics::threads::init(2);
    let bytes = std::fs::read(&path).unwrap();
    let mesh = fmcore::io::mesh::read_mesh(&bytes, &path).unwrap();
    let lap = laplacian(&mesh, MassKind::Barycentric).unwrap();
    let w = &lap.stiffness;
    let d = lap.mass.lumped();
    let mut t = Vec::new();
    let (cp, ri, v) = (w.symbolic().col_ptr(), w.symbolic().row_idx(), w.val());
    for j in 0..w.ncols() {
        for p in cp[j]..cp[j + 1] {
            t.push(faer::sparse::Triplet::new(ri[p], j, v[p]));
        }
        t.push(faer::sparse::Triplet::new(j, j, 1e-3 * d[j]));
    }
    let n = w.nrows();
    let a = faer::sparse::SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &t).unwrap();
    for (name, var) in [("simplicial", Some(false)), ("supernodal", Some(true))] {
        let t = Instant::now();
        let chol = SparseCholesky::factor_variant(&a, var).unwrap();
        println!("{name}: nnz {} factor {:.3} s", chol.nnz_factor(), t.elapsed().as_secs_f64());
        for rep in 0..3 {
            let mut line = format!("  rep {rep}");
            for &r in &[8usize, 16] {
                let b = Mat::<f64>::from_fn(n, r, |i, j| ((i * 7 + j * 13) % 17) as f64);
                let mut x = b.clone();
                let t = Instant::now();
                {
                    let (l, rr) = x.as_mut().split_at_col_mut(r / 2);
                    rayon::join(|| chol.solve_in_place_par(l, Par::Seq), || chol.solve_in_place_par(rr, Par::Seq));
                }
                let f2 = t.elapsed().as_secs_f64();
                let mut x = b.clone();
                let t = Instant::now();
                chol.solve_in_place_par(x.as_mut(), Par::Seq);
                let f1 = t.elapsed().as_secs_f64();
                let mut y = b.clone();
                let t = Instant::now();
                {
                    let (l, rr) = y.as_mut().split_at_col_mut(r / 2);
                    rayon::join(|| chol.solve_interleaved(l), || chol.solve_interleaved(rr));
                }
                let i2 = t.elapsed().as_secs_f64();
                let mut y = b.clone();
                let t = Instant::now();
                chol.solve_interleaved(y.as_mut());
                let i1 = t.elapsed().as_secs_f64();
                let diff = (&x - &y).norm_max() / x.norm_max();
                line += &format!(" | r{r} ms/col: faer halves {:.2} one {:.2}, ours halves {:.2} one {:.2} (diff {diff:.1e})",
                    1e3 * f2 / r as f64, 1e3 * f1 / r as f64, 1e3 * i2 / r as f64, 1e3 * i1 / r as f64);
            }
            println!("{line}");
        }
    }
}
