//! The two kinds of maps between shape 1 and shape 2 (pyFM's conventions, course section 2.2):
//!
//! * [`FMap`]: a functional map `C12`, (k2 x k1). For a function f on shape 1 with coefficients
//!   `a = Phi1^T M1 f` (k1,), `C12 a` are the coefficients of the transported function on shape
//!   2. It is the adjoint of the point map's pull-back: `C12 = Phi2^T M2 Pi21 Phi1`.
//! * [`PointMap`]: `p2p_21`, (n2,), for each vertex of shape 2 a vertex of shape 1 (so that
//!   `Pi21 f = f[p2p_21]` pulls functions on shape 1 back to shape 2). Validated once, when built,
//!   against both shapes' sizes; every algorithm that takes one can index with it unchecked.

use crate::error::{FmError, Result};
use crate::spectral::Spectrum;
use faer::{Mat, MatRef};

/// A functional map C12: (k2 x k1), maps coefficients on shape 1 to shape 2.
#[derive(Debug, Clone, PartialEq)]
pub struct FMap {
    c12: Mat<f64>,
}

impl FMap {
    /// Wrap a (k2 x k1) matrix `c12`; error when empty or not finite.
    pub fn new(c12: Mat<f64>) -> Result<FMap> {
        if c12.nrows() == 0 || c12.ncols() == 0 {
            return Err(FmError::input(format!("functional map is {}x{}", c12.nrows(), c12.ncols())));
        }
        crate::io::npy::check_finite_mat(c12.as_ref(), "functional map")?;
        Ok(FMap { c12 })
    }
    /// Rows: the basis size on shape 2.
    pub fn k2(&self) -> usize {
        self.c12.nrows()
    }
    /// Columns: the basis size on shape 1.
    pub fn k1(&self) -> usize {
        self.c12.ncols()
    }
    pub fn as_ref(&self) -> MatRef<'_, f64> {
        self.c12.as_ref()
    }
    pub fn into_mat(self) -> Mat<f64> {
        self.c12
    }
    /// The map from a point map: `C12 = Phi2^T M2 Pi21 Phi1` on the first k1, k2 eigenvectors.
    pub fn from_point_map(p: &PointMap, s1: &Spectrum, s2: &Spectrum, k1: usize, k2: usize) -> Result<FMap> {
        p.check_sizes(s1.n(), s2.n())?;
        let c = super::convert::p2p_to_fmap(p.as_slice(), s1.basis(k1)?, s2.basis(k2)?, &s2.mass)?;
        Ok(FMap { c12: c })
    }
    /// The point map by nearest neighbours of the spectral embeddings (pyFM's `FM_to_p2p`).
    pub fn to_point_map(&self, s1: &Spectrum, s2: &Spectrum, adjoint: bool) -> Result<PointMap> {
        let p = super::convert::fmap_to_p2p(self.as_ref(), s1.evecs.as_ref(), s2.evecs.as_ref(), adjoint)?;
        PointMap::new(p, s1.n())
    }
}

/// A point map p2p_21: for each vertex of shape 2 (n2 entries), a vertex of shape 1 (< n1).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PointMap {
    p2p_21: Vec<usize>,
    n1: usize,
}

impl PointMap {
    /// Wrap indices, checking every entry against n1.
    pub fn new(p2p_21: Vec<usize>, n1: usize) -> Result<PointMap> {
        if let Some((i, &v)) = p2p_21.iter().enumerate().find(|(_, &v)| v >= n1) {
            return Err(out_of_range(i, v as i64, n1));
        }
        Ok(PointMap { p2p_21, n1 })
    }

    /// Validate a point map as read from a file (signed integers): `n2` entries when given,
    /// every entry in `0..n1`. The one validator of point maps: every tool reports the same
    /// messages, "point map has N entries but shape 2 has M vertices" and "point map entry I is
    /// V, out of range for shape 1 with N vertices".
    pub fn from_i64(raw: &[i64], n1: usize, n2: Option<usize>) -> Result<PointMap> {
        if raw.is_empty() {
            return Err(FmError::input("empty point map"));
        }
        if let Some(n2) = n2 {
            if raw.len() != n2 {
                return Err(FmError::input(format!("point map has {} entries but shape 2 has {n2} vertices", raw.len())));
            }
        }
        let p = raw
            .iter()
            .enumerate()
            .map(|(i, &v)| if v < 0 || v as u64 >= n1 as u64 { Err(out_of_range(i, v, n1)) } else { Ok(v as usize) })
            .collect::<Result<Vec<usize>>>()?;
        Ok(PointMap { p2p_21: p, n1 })
    }

    /// A point map that may leave vertices of shape 2 unmatched (entry -1, as fm-partial
    /// --clutter writes for scene vertices outside the matched part, and as DPFM's `.map` files
    /// mark them): the map with those entries set to 0, and per entry whether it is unmatched.
    /// Every other entry is validated as in [`PointMap::from_i64`] (-2 and below stay errors).
    pub fn from_i64_partial(raw: &[i64], n1: usize, n2: Option<usize>) -> Result<(PointMap, Vec<bool>)> {
        let unmatched: Vec<bool> = raw.iter().map(|&v| v == -1).collect();
        let cleaned: Vec<i64> = raw.iter().map(|&v| if v == -1 { 0 } else { v }).collect();
        if n1 == 0 && unmatched.iter().all(|&u| u) && !raw.is_empty() {
            return Ok((PointMap { p2p_21: vec![0; raw.len()], n1 }, unmatched));
        }
        let pm = PointMap::from_i64(&cleaned, n1, n2)?;
        Ok((pm, unmatched))
    }

    /// The identity map of a shape with n vertices.
    pub fn identity(n: usize) -> PointMap {
        PointMap { p2p_21: (0..n).collect(), n1: n }
    }

    /// Error unless the map goes from a shape with `n1` vertices to one with `n2`.
    pub fn check_sizes(&self, n1: usize, n2: usize) -> Result<()> {
        if self.n2() != n2 {
            return Err(FmError::input(format!("point map has {} entries but shape 2 has {n2} vertices", self.n2())));
        }
        if self.n1 > n1 {
            if let Some((i, &v)) = self.p2p_21.iter().enumerate().find(|(_, &v)| v >= n1) {
                return Err(out_of_range(i, v as i64, n1));
            }
        }
        Ok(())
    }

    pub fn as_slice(&self) -> &[usize] {
        &self.p2p_21
    }
    pub fn into_vec(self) -> Vec<usize> {
        self.p2p_21
    }
    /// Vertices of shape 1 the map was checked against.
    pub fn n1(&self) -> usize {
        self.n1
    }
    /// Entries: the vertices of shape 2.
    pub fn n2(&self) -> usize {
        self.p2p_21.len()
    }
    /// As signed integers, for `.npy` output.
    pub fn to_i64(&self) -> Vec<i64> {
        self.p2p_21.iter().map(|&v| v as i64).collect()
    }
}

fn out_of_range(i: usize, v: i64, n1: usize) -> FmError {
    FmError::input(format!("point map entry {i} is {v}, out of range for shape 1 with {n1} vertices"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_maps_are_validated_once() {
        assert_eq!(PointMap::from_i64(&[0, 2, 1], 3, Some(3)).unwrap().as_slice(), &[0, 2, 1]);
        let e = PointMap::from_i64(&[0, 3], 3, Some(2)).unwrap_err().to_string();
        assert!(e.contains("point map entry 1 is 3, out of range for shape 1 with 3 vertices"), "{e}");
        let e = PointMap::from_i64(&[0, -1], 3, None).unwrap_err().to_string();
        assert!(e.contains("entry 1 is -1"), "{e}");
        let e = PointMap::from_i64(&[0, 1], 3, Some(4)).unwrap_err().to_string();
        assert!(e.contains("point map has 2 entries but shape 2 has 4 vertices"), "{e}");
        assert!(PointMap::from_i64(&[], 3, None).is_err());
        let p = PointMap::identity(4);
        assert!(p.check_sizes(4, 4).is_ok());
        assert!(p.check_sizes(3, 4).unwrap_err().to_string().contains("entry 3 is 3"));
        assert!(p.check_sizes(4, 5).is_err());
    }

    #[test]
    fn a_permutation_round_trips_through_the_functional_map() {
        // On one shape, the permutation map's C is the identity when the basis is complete and
        // the map is the identity; to_point_map recovers it.
        let m = crate::shape::primitives::icosphere(1);
        let lap = crate::operators::laplacian::laplacian(&m, crate::operators::laplacian::MassKind::Barycentric).unwrap();
        let e = crate::spectral::eigs::laplacian_eigs(&lap, &crate::spectral::eigs::EigsOptions::new(20), &mut |_| {}).unwrap();
        let (evals, evecs) = (e.evals, e.evecs);
        let s = Spectrum { evals, evecs, mass: lap.mass.lumped(), mesh: None };
        let id = PointMap::identity(s.n());
        let c = FMap::from_point_map(&id, &s, &s, 20, 20).unwrap();
        for i in 0..20 {
            for j in 0..20 {
                assert!((c.as_ref()[(i, j)] - if i == j { 1.0 } else { 0.0 }).abs() < 1e-10);
            }
        }
        assert_eq!(c.to_point_map(&s, &s, false).unwrap(), id);
    }
}
