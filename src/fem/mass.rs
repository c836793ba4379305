//! The P1disc pressure mass matrix, the Schur-complement preconditioner of the Stokes block.
//!
//! For the saddle-point Jacobian [A G; D 0] of [`super::kernels::ns_jacobian`] (D = −Gᵀ:
//! continuity rows +∫ χ_m ∇·φ, momentum rows −∫ χ_m ∇·φ), the pressure Schur complement
//! S = −D A⁻¹ G = Gᵀ A⁻¹ G is spectrally equivalent to M_p / μ for Stokes flow, with
//!
//! (M_p)_mn = ∫_e χ_m χ_n dΩ',
//!
//! χ the P1disc basis 1, (x − xc)/hx, (y − yc)/hy and dΩ' the measure of the momentum
//! equations (r dA in axisymmetric scenes). M_p is block-diagonal, one 3×3 block per element,
//! and positive definite like S.

use super::geometry::ElementGeometry;

/// The element block (M_p)_mn = ∫ χ_m χ_n dΩ' by the element's quadrature (exact for the
/// 3×3 Gauss rule on affine elements: the integrand is quadratic, times r when axisymmetric).
pub fn pressure_mass(g: &ElementGeometry) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for (chi, w) in g.chi.iter().zip(&g.weight) {
        for a in 0..3 {
            for b in 0..3 {
                m[a][b] += w * chi[a] * chi[b];
            }
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fem::geometry::Geometry;
    use crate::fem::quadrature::TensorRule;
    use crate::fem::testutil::bilinear_element;

    /// The rectangle [1, 3] × [2, 3]: frame (xc, yc) = (2, 2.5), (hx, hy) = (2, 1), so
    /// χ1, χ2 ∈ [−1/2, 1/2]. Planar: M = diag(2, 1/6, 1/6). Axisymmetric (measure y dA):
    /// M00 = ∫ y = 5, M11 = 2.5 · 1/6 = 5/12, M22 = 2 ∫ t² (t + 2.5) dt = 5/12,
    /// M02 = 2 ∫ t (t + 2.5) dt = 1/6, the others 0.
    #[test]
    fn rectangle_exact() {
        let c = bilinear_element([[1.0, 2.0], [3.0, 2.0], [1.0, 3.0], [3.0, 3.0]]);
        let rule = TensorRule::gauss(3);
        let planar = pressure_mass(&ElementGeometry::new(&c, &rule, Geometry::Planar));
        let expect = [[2.0, 0.0, 0.0], [0.0, 1.0 / 6.0, 0.0], [0.0, 0.0, 1.0 / 6.0]];
        let axi = pressure_mass(&ElementGeometry::new(&c, &rule, Geometry::Axisymmetric));
        let expect_axi = [[5.0, 0.0, 1.0 / 6.0], [0.0, 5.0 / 12.0, 0.0], [1.0 / 6.0, 0.0, 5.0 / 12.0]];
        for a in 0..3 {
            for b in 0..3 {
                assert!((planar[a][b] - expect[a][b]).abs() < 1e-14, "planar M[{a}][{b}] = {}", planar[a][b]);
                assert!((axi[a][b] - expect_axi[a][b]).abs() < 1e-14, "axi M[{a}][{b}] = {}", axi[a][b]);
            }
        }
    }
}
