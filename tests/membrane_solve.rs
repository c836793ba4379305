//! The banded membrane solve (`membrane::banded`) against the PETSc LU (MUMPS) solve of the
//! same semi-implicit system. One test: MPI/PETSc initialise once per
//! process.

use capflow::bench::MembraneSystem;
use capflow::petsc::Petsc;

/// Open axisymmetric and closed planar membranes of the thesis's capsule, without and with
/// bending (tridiagonal and pentadiagonal blocks, pinned end points, a cyclic band): the
/// banded δ equals the MUMPS δ to 1e-10 relative, and δ is not trivial (it moves the points
/// by a visible fraction of the segment length).
#[test]
fn banded_solve_equals_petsc_lu() {
    let petsc = Petsc::init(&[], "").expect("PETSc");
    for (n, closed, bending) in [(300, false, false), (300, false, true), (300, true, false), (300, true, true), (41, true, false), (7, true, true)] {
        let sys = MembraneSystem::new(n, closed, bending);
        let p = sys.solve_petsc().expect("PETSc solve");
        let b = sys.solve_banded().expect("banded solve");
        let scale = p.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let diff = p.iter().zip(&b).fold(0.0f64, |a, (x, y)| a.max((x - y).abs()));
        eprintln!("n = {n}, closed = {closed}, bending = {bending}: max |δ| = {scale:.3e} m, max difference {diff:.3e} m");
        assert!(scale > 1e-9, "n = {n}: δ is trivial ({scale:e} m)");
        assert!(diff <= 1e-10 * scale, "n = {n}, closed = {closed}, bending = {bending}: {diff:e} vs {scale:e}");
        for &d in &sys.pinned {
            assert_eq!(b[d], 0.0, "pinned unknown {d} moved");
        }
    }
    drop(petsc);
}
