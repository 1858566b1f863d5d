//! The robust Laplacian on meshes with needle triangles (vertices pushed onto an edge of a
//! neighbouring face): its first eigenvalues stay closer to those of the clean mesh than the
//! cotangent Laplacian's (Sharp and Crane 2020, section 6).
//!
//! Asserted for vertices exactly on the edge (zero-area faces, which the cotangent assembly
//! skips, leaving slits). Vertices a relative 1e-3 off the edge (valid but near-degenerate
//! triangles) are only measured: there the P1 cotangent Laplacian stays conforming and was the
//! closer one when this was written (FAUST: mean relative error of eigenvalues 1..49 cotan
//! 2.1e-3, robust 3.1e-3; square: 4.3e-3 vs 4.8e-3).

use fmcore::operators::laplacian::{laplacian, MassKind};
use fmcore::operators::robust_laplacian::{robust_laplacian, DEFAULT_MOLLIFY};
use fmcore::shape::primitives::grid;
use fmcore::spectral::eigs::{laplacian_eigs, EigsOptions};
use fmcore::Mesh;

fn evals(lap: &fmcore::operators::laplacian::Laplacian, k: usize) -> Vec<f64> {
    laplacian_eigs(lap, &EigsOptions::new(k), &mut |_| {}).unwrap().evals
}

/// Mean relative error of eigenvalues 1..k (the constant mode left out).
fn rel_err(a: &[f64], reference: &[f64]) -> f64 {
    let k = a.len().min(reference.len());
    (1..k).map(|i| (a[i] - reference[i]).abs() / reference[i]).sum::<f64>() / (k - 1) as f64
}

/// Push vertex c of some faces (a, b, c) onto the edge a-b, at (1-t) a + t b moved back towards c
/// by `s` (0 = exactly on the edge: a zero-area face), never moving two vertices of one face.
fn needles(mesh: &Mesh, every: usize, s: f64) -> (Mesh, usize) {
    let mut out = mesh.clone();
    let mut touched = vec![false; mesh.n_vertices()];
    let mut moved = 0;
    for (fi, f) in mesh.faces.iter().enumerate() {
        if fi % every != 0 {
            continue;
        }
        let [a, b, c] = *f;
        if touched[a] || touched[b] || touched[c] {
            continue;
        }
        // Vertices around c must stay put too (so no face has two moved vertices).
        let t = 0.3 + 0.4 * ((fi * 7919) % 100) as f64 / 100.0;
        let (pa, pb, pc) = (mesh.vertices[a], mesh.vertices[b], mesh.vertices[c]);
        for k in 0..3 {
            let on = (1.0 - t) * pa[k] + t * pb[k];
            out.vertices[c][k] = on + s * (pc[k] - on);
        }
        for g in &mesh.faces {
            if g.contains(&c) {
                for &v in g {
                    touched[v] = true;
                }
            }
        }
        moved += 1;
    }
    (out, moved)
}

fn compare(clean: &Mesh, bad: &Mesh, k: usize) -> (f64, f64) {
    let reference = evals(&laplacian(clean, MassKind::Barycentric).unwrap(), k);
    let cot = evals(&laplacian(bad, MassKind::Barycentric).unwrap(), k);
    let (rob, _) = robust_laplacian(bad, DEFAULT_MOLLIFY).unwrap();
    let rob = evals(&rob, k);
    (rel_err(&cot, &reference), rel_err(&rob, &reference))
}

#[test]
fn robust_needles_on_a_flat_square() {
    // In the plane the shape does not change: only the triangulation gets bad.
    let clean = grid(24, 24);
    for s in [0.0, 1e-3] {
        let (bad, moved) = needles(&clean, 3, s);
        assert!(moved > 30, "{moved}");
        let (e_cot, e_rob) = compare(&clean, &bad, 30);
        eprintln!("square, s = {s}: {moved} needles, eigenvalue error cotan {e_cot:.3e}, robust {e_rob:.3e}");
        if s == 0.0 {
            assert!(e_rob < 0.7 * e_cot, "s = {s}: robust {e_rob} vs cotan {e_cot}");
        }
    }
}

#[test]
fn robust_needles_on_faust() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/faust_r/tr_reg_000.off");
    let Ok(bytes) = std::fs::read(path) else {
        eprintln!("{path} missing: skipped");
        return;
    };
    let clean = fmcore::io::mesh::read_mesh(&bytes, path).unwrap();
    for s in [0.0, 1e-3] {
        let (bad, moved) = needles(&clean, 4, s);
        assert!(moved > 300, "{moved}");
        let (e_cot, e_rob) = compare(&clean, &bad, 50);
        eprintln!("FAUST, s = {s}: {moved} needles, eigenvalue error cotan {e_cot:.3e}, robust {e_rob:.3e}");
        if s == 0.0 {
            assert!(e_rob < 0.5 * e_cot, "s = {s}: robust {e_rob} vs cotan {e_cot}");
        }
    }
}
