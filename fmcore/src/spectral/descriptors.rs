//! Point descriptors on a shape from its Laplace-Beltrami eigenpairs (step 1 of Algorithm 1 of the
//! functional maps course), computed exactly as pyFM 1.3.1 (`pyFM/signatures/*_functions.py`
//! and `FunctionalMapping.compute_spectral_descriptors`):
//!
//! * Heat Kernel Signature (Sun, Ovsjanikov, Guibas 2009):
//!   `HKS(x, t) = sum_k exp(-t lambda_k) phi_k(x)^2 / sum_k exp(-t lambda_k)`,
//!   with `num_T` times geometrically spaced in `[4 ln 10 / lambda_max, 4 ln 10 / lambda_1]`
//!   (`lambda_1` the first non-zero eigenvalue, i.e. the second one).
//! * Wave Kernel Signature (Aubry, Schlickewei, Cremers 2011):
//!   `WKS(x, e) = sum_k g_e(lambda_k) phi_k(x)^2 / sum_k g_e(lambda_k)`,
//!   `g_e(lambda) = exp(-(e - ln lambda)^2 / (2 sigma^2))`, the sum over the eigenpairs with
//!   `lambda > 1e-8 lambda_max` (the constant ones dropped); with `e_min = ln lambda_1`,
//!   `e_max = ln lambda_max`, `sigma = 7 (e_max - e_min) / num_E` and `num_E` energies spaced
//!   linearly in `[e_min + 2 sigma, e_max - 2 sigma]`.
//! * Landmark versions: the kernel centred at landmark `l` instead of the diagonal:
//!   `sum_k w_k phi_k(l) phi_k(x) / sum_k w_k`; columns ordered landmark-major
//!   (`column = landmark_index * num + time_index`), as pyFM's `lm_HKS`/`lm_WKS`.
//! * Segment indicators (not in pyFM): one column per distinct non-negative label, `1` on the
//!   vertices with that label.
//!
//! Like pyFM, the eigenvalues are used as `sorted(|lambda|)` while the eigenvector columns are
//! kept in stored order (the same thing for an ascending non-negative spectrum).

use crate::error::{FmError, Result};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

/// The spectral descriptor families.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Hks,
    Wks,
}

/// Parameters of [`compute`], with pyFM's defaults in [`Params::default`].
#[derive(Debug, Clone)]
pub struct Params {
    /// Number of times (HKS) or energies (WKS): pyFM's `n_descr`, default 100.
    pub n_descr: usize,
    /// Number of eigenpairs used: pyFM's `k_descr`, default 128.
    pub k: usize,
    /// Keep every `s`-th descriptor column (pyFM's `subsample_step`, default 1).
    pub subsample_step: usize,
    /// Landmark vertices: landmark descriptors are appended after the plain ones.
    pub landmarks: Option<Vec<usize>>,
    /// With landmarks, compute only the landmark descriptors (pyFM's `landmarks_only`).
    pub landmarks_only: bool,
}

impl Default for Params {
    fn default() -> Self {
        Params { n_descr: 100, k: 128, subsample_step: 1, landmarks: None, landmarks_only: false }
    }
}

fn par() -> faer::Par {
    crate::numerics::threads::par()
}

/// `sorted(|evals|)`, as pyFM's `auto_HKS`/`auto_WKS`.
fn abs_sorted(evals: &[f64]) -> Vec<f64> {
    let mut a: Vec<f64> = evals.iter().map(|v| v.abs()).collect();
    a.sort_by(|x, y| x.partial_cmp(y).unwrap());
    a
}

/// numpy's `linspace(start, stop, num)`: `start + i * step`, the last value exactly `stop`.
pub fn linspace(start: f64, stop: f64, num: usize) -> Vec<f64> {
    match num {
        0 => vec![],
        1 => vec![start],
        _ => {
            let step = (stop - start) / (num - 1) as f64;
            let mut v: Vec<f64> = (0..num).map(|i| i as f64 * step + start).collect();
            v[num - 1] = stop;
            v
        }
    }
}

/// numpy's `geomspace(start, stop, num)` for positive bounds: `10^linspace(log10 a, log10 b)`,
/// with the end points set exactly.
pub fn geomspace(start: f64, stop: f64, num: usize) -> Vec<f64> {
    let mut v: Vec<f64> = linspace(start.log10(), stop.log10(), num).into_iter().map(|e| 10f64.powf(e)).collect();
    if num > 0 {
        v[0] = start;
        v[num - 1] = stop;
    }
    v
}

fn check_spectrum(evals: &[f64], evecs: MatRef<'_, f64>) -> Result<()> {
    if evals.len() != evecs.ncols() {
        return Err(FmError::input(format!("{} eigenvalues for {} eigenvectors", evals.len(), evecs.ncols())));
    }
    if evals.len() < 2 {
        return Err(FmError::input("at least 2 eigenpairs are needed for spectral descriptors"));
    }
    Ok(())
}

/// pyFM's automatic HKS times: `geomspace(4 ln 10 / lambda_max, 4 ln 10 / lambda_1, num_t)`.
pub fn hks_times(evals: &[f64], num_t: usize) -> Result<Vec<f64>> {
    let a = abs_sorted(evals);
    if a.len() < 2 || a[1] <= 0.0 {
        return Err(FmError::input("HKS needs a non-zero second eigenvalue"));
    }
    let c = 4.0 * 10f64.ln();
    Ok(geomspace(c / a[a.len() - 1], c / a[1], num_t))
}

/// pyFM's automatic WKS energies and sigma (see the module documentation).
pub fn wks_energies(evals: &[f64], num_e: usize) -> Result<(Vec<f64>, f64)> {
    let a = abs_sorted(evals);
    if a.len() < 2 || a[1] <= 0.0 {
        return Err(FmError::input("WKS needs a non-zero second eigenvalue"));
    }
    let (mut e_min, mut e_max) = (a[1].ln(), a[a.len() - 1].ln());
    let sigma = 7.0 * (e_max - e_min) / num_e as f64;
    if !(sigma > 0.0) {
        return Err(FmError::input("WKS needs at least two distinct non-zero eigenvalues"));
    }
    e_min += 2.0 * sigma;
    e_max -= 2.0 * sigma;
    Ok((linspace(e_min, e_max, num_e), sigma))
}

/// Kernel weights `W (K, num)` and their column sums for a family, over the eigenpairs kept.
/// Returns (kept eigenvector column indices, weights[k][j], scale[j] = sum_k weights[k][j]).
fn kernel_weights(kind: Kind, evals: &[f64], num: usize) -> Result<(Vec<usize>, Mat<f64>, Vec<f64>)> {
    let a = abs_sorted(evals);
    match kind {
        Kind::Hks => {
            let times = hks_times(evals, num)?;
            let cols: Vec<usize> = (0..a.len()).collect();
            let w = Mat::from_fn(a.len(), num, |k, j| (-times[j] * a[k]).exp());
            let s = (0..num).map(|j| (0..a.len()).map(|k| w[(k, j)]).sum()).collect();
            Ok((cols, w, s))
        }
        Kind::Wks => {
            let (energies, sigma) = wks_energies(evals, num)?;
            // Drop the (numerically) constant eigenpairs: lambda <= 1e-8 * lambda_max.
            let max = a.iter().cloned().fold(f64::MIN, f64::max);
            let cols: Vec<usize> = (0..a.len()).filter(|&k| a[k] > 1e-8 * max).collect();
            let w = Mat::from_fn(cols.len(), num, |i, j| {
                let d = energies[j] - a[cols[i]].ln();
                (-(d * d) / (2.0 * sigma * sigma)).exp()
            });
            let s = (0..num).map(|j| (0..cols.len()).map(|k| w[(k, j)]).sum()).collect();
            Ok((cols, w, s))
        }
    }
}

/// Plain (diagonal) signature with automatic parameters, scaled as pyFM (`scaled=True`): (n, num).
pub fn signature(kind: Kind, evals: &[f64], evecs: MatRef<'_, f64>, num: usize) -> Result<Mat<f64>> {
    check_spectrum(evals, evecs)?;
    let (cols, w, s) = kernel_weights(kind, evals, num)?;
    let n = evecs.nrows();
    // D = (Phi o Phi) W, then each column divided by its kernel sum; by blocks of rows, so the
    // squares stay in a small reused buffer instead of an n x K matrix of fresh pages.
    const BLOCK: usize = 512;
    let mut d = Mat::<f64>::zeros(n, num);
    let mut sq = Mat::<f64>::zeros(BLOCK.min(n), cols.len());
    let inv: Vec<f64> = s.iter().map(|&x| 1.0 / x).collect();
    let mut start = 0;
    while start < n {
        let len = BLOCK.min(n - start);
        for (k, &c) in cols.iter().enumerate() {
            let src = evecs.col(c).subrows(start, len);
            for (i, x) in sq.col_as_slice_mut(k)[..len].iter_mut().enumerate() {
                let v = src[i];
                *x = v * v;
            }
        }
        matmul(d.as_mut().subrows_mut(start, len), Accum::Replace, sq.as_ref().subrows(0, len), w.as_ref(), 1.0, Par::Seq);
        for (j, &iv) in inv.iter().enumerate() {
            for x in &mut d.col_as_slice_mut(j)[start..start + len] {
                *x *= iv;
            }
        }
        start += len;
    }
    Ok(d)
}

/// Landmark signature: (n, p * num), column `l * num + j` is the kernel at landmark `l`, time or
/// energy `j`.
pub fn landmark_signature(
    kind: Kind,
    evals: &[f64],
    evecs: MatRef<'_, f64>,
    landmarks: &[usize],
    num: usize,
) -> Result<Mat<f64>> {
    check_spectrum(evals, evecs)?;
    let n = evecs.nrows();
    if let Some(&l) = landmarks.iter().find(|&&l| l >= n) {
        return Err(FmError::input(format!("landmark {l} out of range (0..{n})")));
    }
    let (cols, w, s) = kernel_weights(kind, evals, num)?;
    let p = landmarks.len();
    // Coefficients (K, p*num): w[k, j] * phi_k(l) / s[j]; then D = Phi_kept * coefs.
    let coef = Mat::from_fn(cols.len(), p * num, |k, c| {
        let (l, j) = (c / num, c % num);
        w[(k, j)] * evecs[(landmarks[l], cols[k])] / s[j]
    });
    let phi = Mat::from_fn(n, cols.len(), |i, k| evecs[(i, cols[k])]);
    let mut d = Mat::<f64>::zeros(n, p * num);
    matmul(d.as_mut(), Accum::Replace, phi.as_ref(), coef.as_ref(), 1.0, par());
    Ok(d)
}

/// Indicator functions of the segments of a per-vertex label vector: one column per distinct
/// label >= 0 (ascending); negative labels mean "no segment". Returns the matrix and the labels.
pub fn segment_indicators(labels: &[i64]) -> Result<(Mat<f64>, Vec<i64>)> {
    let mut uniq: Vec<i64> = labels.iter().cloned().filter(|&l| l >= 0).collect();
    uniq.sort_unstable();
    uniq.dedup();
    if uniq.is_empty() {
        return Err(FmError::input("no non-negative segment label"));
    }
    let m = Mat::from_fn(labels.len(), uniq.len(), |i, j| if labels[i] == uniq[j] { 1.0 } else { 0.0 });
    Ok((m, uniq))
}

/// Every column of `d` times `1 / sqrt(sum_i mass_i d_i^2)` (unit M-norm, as pyFM's "l2"
/// normalisation). Error when a column has zero norm.
pub fn normalize_columns(d: &mut Mat<f64>, mass: &[f64]) -> Result<()> {
    for j in 0..d.ncols() {
        let sq: f64 = (0..d.nrows()).map(|i| mass[i] * d[(i, j)] * d[(i, j)]).sum();
        if !(sq > 0.0) || !sq.is_finite() {
            return Err(FmError::numeric(format!("descriptor column {j} has zero (or non-finite) M-norm")));
        }
        let inv = 1.0 / sq.sqrt();
        for i in 0..d.nrows() {
            d[(i, j)] *= inv;
        }
    }
    Ok(())
}

fn hstack(a: Mat<f64>, b: Mat<f64>) -> Mat<f64> {
    if a.ncols() == 0 {
        return b;
    }
    let (n, ca) = (a.nrows(), a.ncols());
    Mat::from_fn(n, ca + b.ncols(), |i, j| if j < ca { a[(i, j)] } else { b[(i, j - ca)] })
}

/// The descriptors of pyFM's `compute_spectral_descriptors` on the first `params.k` eigenpairs:
/// plain and/or landmark signatures, every `subsample_step`-th column, then unit M-norm columns.
pub fn compute(
    kind: Kind,
    evals: &[f64],
    evecs: MatRef<'_, f64>,
    mass: &[f64],
    params: &Params,
) -> Result<Mat<f64>> {
    let k = params.k;
    if k > evals.len() {
        return Err(FmError::input(format!("{k} eigenpairs asked for but only {} are stored", evals.len())));
    }
    if params.n_descr == 0 {
        return Err(FmError::usage("the number of descriptors must be positive"));
    }
    if params.subsample_step == 0 {
        return Err(FmError::usage("the subsample step must be positive"));
    }
    let (ev, phi) = (&evals[..k], evecs.subcols(0, k));
    let n = phi.nrows();
    let mut d = Mat::<f64>::zeros(n, 0);
    let lms = params.landmarks.as_deref().filter(|l| !l.is_empty());
    if lms.is_none() || !params.landmarks_only {
        d = hstack(d, signature(kind, ev, phi, params.n_descr)?);
    }
    if let Some(l) = lms {
        d = hstack(d, landmark_signature(kind, ev, phi, l, params.n_descr)?);
    }
    let keep: Vec<usize> = (0..d.ncols()).step_by(params.subsample_step).collect();
    let mut out = Mat::from_fn(n, keep.len(), |i, j| d[(i, keep[j])]);
    normalize_columns(&mut out, mass)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A path graph's Laplacian (n vertices, unit masses): eigenpairs in closed form,
    /// lambda_k = 2 - 2 cos(pi k / n), phi_k(i) = c_k cos(pi k (i + 1/2) / n).
    fn path_spectrum(n: usize, k: usize) -> (Vec<f64>, Mat<f64>) {
        let pi = std::f64::consts::PI;
        let ev = (0..k).map(|j| 2.0 - 2.0 * (pi * j as f64 / n as f64).cos()).collect();
        let phi = Mat::from_fn(n, k, |i, j| {
            let c = if j == 0 { (1.0 / n as f64).sqrt() } else { (2.0 / n as f64).sqrt() };
            c * (pi * j as f64 * (i as f64 + 0.5) / n as f64).cos()
        });
        (ev, phi)
    }

    #[test]
    fn spacing_matches_numpy() {
        assert_eq!(linspace(0.0, 1.0, 5), vec![0.0, 0.25, 0.5, 0.75, 1.0]);
        let g = geomspace(1.0, 1000.0, 4);
        for (a, b) in g.iter().zip([1.0, 10.0, 100.0, 1000.0]) {
            assert!((a - b).abs() < 1e-12 * b);
        }
    }

    #[test]
    fn hks_direct_formula() {
        let (ev, phi) = path_spectrum(30, 8);
        let d = signature(Kind::Hks, &ev, phi.as_ref(), 5).unwrap();
        let t = hks_times(&ev, 5).unwrap();
        assert!((t[0] - 4.0 * 10f64.ln() / ev[7]).abs() < 1e-12 * t[0]);
        assert!((t[4] - 4.0 * 10f64.ln() / ev[1]).abs() < 1e-12 * t[4]);
        for x in [0, 7, 29] {
            for (j, &tj) in t.iter().enumerate() {
                let num: f64 = (0..8).map(|k| (-tj * ev[k]).exp() * phi[(x, k)].powi(2)).sum();
                let den: f64 = (0..8).map(|k| (-tj * ev[k]).exp()).sum();
                assert!((d[(x, j)] - num / den).abs() < 1e-14);
            }
        }
    }

    #[test]
    fn wks_drops_constant_and_landmark_kernel_is_symmetric() {
        let (ev, phi) = path_spectrum(40, 10);
        let (e, sigma) = wks_energies(&ev, 6).unwrap();
        let d = signature(Kind::Wks, &ev, phi.as_ref(), 6).unwrap();
        // Value at x=3, energy 2, by the formula (constant pair k=0 excluded).
        let g = |k: usize| (-(e[2] - ev[k].ln()).powi(2) / (2.0 * sigma * sigma)).exp();
        let num: f64 = (1..10).map(|k| g(k) * phi[(3, k)].powi(2)).sum();
        let den: f64 = (1..10).map(g).sum();
        assert!((d[(3, 2)] - num / den).abs() < 1e-14);
        // Landmark kernel k(l, x) = k(x, l); diagonal equals the plain signature.
        let lm = landmark_signature(Kind::Wks, &ev, phi.as_ref(), &[5, 17], 6).unwrap();
        assert_eq!(lm.ncols(), 12);
        let lm2 = landmark_signature(Kind::Wks, &ev, phi.as_ref(), &[17], 6).unwrap();
        let lm5 = landmark_signature(Kind::Wks, &ev, phi.as_ref(), &[5], 6).unwrap();
        for j in 0..6 {
            assert!((lm[(17, j)] - lm2[(5, j)]).abs() < 1e-14);
            assert!((lm[(5, j)] - d[(5, j)]).abs() < 1e-14);
            assert!((lm[(3, 6 + j)] - lm2[(3, j)]).abs() < 1e-14);
            assert!((lm5[(3, j)] - lm[(3, j)]).abs() < 1e-14);
        }
    }

    #[test]
    fn compute_normalises_and_subsamples() {
        let (ev, phi) = path_spectrum(25, 9);
        let mass = vec![0.5; 25];
        let p = Params { n_descr: 7, k: 9, subsample_step: 2, ..Default::default() };
        let d = compute(Kind::Hks, &ev, phi.as_ref(), &mass, &p).unwrap();
        assert_eq!(d.ncols(), 4);
        let raw = signature(Kind::Hks, &ev, phi.as_ref(), 7).unwrap();
        for j in 0..4 {
            let sq: f64 = (0..25).map(|i| 0.5 * d[(i, j)].powi(2)).sum();
            assert!((sq - 1.0).abs() < 1e-13);
            assert!((d[(3, j)] / d[(9, j)] - raw[(3, 2 * j)] / raw[(9, 2 * j)]).abs() < 1e-12);
        }
        let bad = Params { k: 10, ..p.clone() };
        assert!(compute(Kind::Hks, &ev, phi.as_ref(), &mass, &bad).is_err());
        let (s, labels) = segment_indicators(&[2, -1, 0, 2, 0]).unwrap();
        assert_eq!(labels, vec![0, 2]);
        assert_eq!(s[(0, 1)], 1.0);
        assert_eq!(s[(1, 0)] + s[(1, 1)], 0.0);
    }
}
