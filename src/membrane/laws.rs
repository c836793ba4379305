//! Membrane constitutive laws (thesis §3.2.1–3.2.2, SPEC §3).
//!
//! All functions return membrane **stresses** T in Pa, as in the thesis: the tension (force per
//! unit length) is T·h with h the membrane thickness. The stretches are principal stretches
//! measured against the *unstressed* reference state, so an inflated capsule (α > 0) carries
//! its prestress T0 through the law itself (eq. 3-10/3-11) and no separate T0 term is added.
//!
//! Moduli: G = Gs/h (Skalak, Neo-Hookean; Gs the surface shear modulus in N/m) and, for Hooke,
//! E = 2(1+ν) Gs / h (from Gs = E h / (2(1+ν)), §5.2), so that E/(1−ν²) = 2G/(1−ν).
//!
//! Small-strain agreement: with λi = 1 + ei and |ei| ≪ 1 the three laws linearise to
//! Hooke:   T1 ≈ 2G/(1−ν) (e1 + ν e2),
//! Skalak:  T1 ≈ G [2 e1 + 2C (e1 + e2)]   = 4G e1 + 2G e2   (C = 1),
//! Neo-H.:  T1 ≈ G [4 e1 + 2 e2],
//! so Skalak (C = 1) and Neo-Hookean coincide with Hooke at ν = 1/2 to leading order (the
//! area-incompressible-like 2-D Poisson ratio of Skalak, C/(1+C) = 1/2). The planar slope
//! dT1/dλ1 at λ1 = 1 (λ2 = 1) is therefore 4G for all three laws when ν = 1/2.
//! At large stretch Skalak hardens and Neo-Hookean softens: for the planar strip (λ2 = 1) at
//! λ1 = 2, T_SK = 12G > T_HK = 6G (Green strain, eq. 3-19) ≥ 4G (linear, eq. 3-8) > T_NH = 1.875G.

use super::metrics::Measure;

/// Membrane constitutive laws (SPEC §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Law {
    Hooke,
    Skalak,
    NeoHookean,
}

/// Skalak's area-dilation parameter C (eq. 3-20); the thesis uses C = 1 [44].
pub const SKALAK_C: f64 = 1.0;

/// Membrane law parameters: law, shear modulus Gs (N/m), Poisson ratio ν (Hooke only),
/// thickness h (m).
#[derive(Clone, Copy, Debug)]
pub struct LawParams {
    pub law: Law,
    pub shear_modulus: f64,
    pub poisson: f64,
    pub thickness: f64,
}

impl LawParams {
    /// Material shear modulus G = Gs/h (Pa), used by eq. 3-20 and 3-21.
    pub fn shear_stress_modulus(&self) -> f64 {
        debug_assert!(self.thickness > 0.0, "membrane thickness must be positive");
        self.shear_modulus / self.thickness
    }

    /// Young's modulus E = 2(1+ν) Gs / h (Pa) of the Hooke membrane (§5.2).
    pub fn young_modulus(&self) -> f64 {
        2.0 * (1.0 + self.poisson) * self.shear_stress_modulus()
    }

    /// The plane modulus E/(1−ν²) = 2G/(1−ν) of eq. 3-8 and 3-19 (Pa).
    pub fn plane_modulus(&self) -> f64 {
        debug_assert!(
            self.poisson.abs() < 1.0,
            "Poisson ratio must lie in (-1, 1)"
        );
        2.0 * self.shear_stress_modulus() / (1.0 - self.poisson)
    }
}

/// Principal membrane stresses (T1, T2) in Pa for principal stretches (λ1, λ2).
///
/// - Hooke (eq. 3-19 without the T0 term, the prestress coming from the stretch against the
///   unstressed state): εi = (λi² − 1)/2 (Green strain) and
///   T1 = E/(1−ν²) (ε1 + ν ε2), T2 = E/(1−ν²) (ε2 + ν ε1).
/// - Skalak (eq. 3-20, C = [`SKALAK_C`]), with J = λ1 λ2:
///   T1 = G/J [λ1²(λ1² − 1) + C J²(J² − 1)].
/// - Neo-Hookean (eq. 3-21): T1 = G/J [λ1² − 1/J²].
///
/// T2 follows by interchanging the indices. G = Gs/h.
pub fn tensions(p: &LawParams, lambda1: f64, lambda2: f64) -> (f64, f64) {
    debug_assert!(lambda1 > 0.0 && lambda2 > 0.0, "stretches must be positive");
    match p.law {
        Law::Hooke => {
            let k = p.plane_modulus();
            let nu = p.poisson;
            let e1 = 0.5 * (lambda1 * lambda1 - 1.0);
            let e2 = 0.5 * (lambda2 * lambda2 - 1.0);
            (k * (e1 + nu * e2), k * (e2 + nu * e1))
        }
        Law::Skalak => {
            let g = p.shear_stress_modulus();
            let j = lambda1 * lambda2;
            let area = SKALAK_C * j * j * (j * j - 1.0);
            let l1 = lambda1 * lambda1;
            let l2 = lambda2 * lambda2;
            (
                g / j * (l1 * (l1 - 1.0) + area),
                g / j * (l2 * (l2 - 1.0) + area),
            )
        }
        Law::NeoHookean => {
            let g = p.shear_stress_modulus();
            let j = lambda1 * lambda2;
            let inv_j2 = 1.0 / (j * j);
            (
                g / j * (lambda1 * lambda1 - inv_j2),
                g / j * (lambda2 * lambda2 - inv_j2),
            )
        }
    }
}

/// The planar law (no deformation along the cylinder axis: λ2 = 1, ε2 = 0; eq. 3-8), in Pa.
///
/// Hooke: T1 = E/(1−ν²)(λ1 − 1), the linear engineering strain of eq. 3-8/3-9 measured from
/// the unstressed state (so T1 = T0 = α E/(1−ν²) at t = 0, eq. 3-10).
/// Skalak and Neo-Hookean: `tensions(p, λ1, 1).0`.
pub fn planar_tension(p: &LawParams, lambda1: f64) -> f64 {
    match p.law {
        Law::Hooke => p.plane_modulus() * (lambda1 - 1.0),
        Law::Skalak | Law::NeoHookean => tensions(p, lambda1, 1.0).0,
    }
}

/// Out-of-plane stress T2 of the planar membrane (λ2 = 1): Hooke ν T1 (plane strain,
/// Appendix A.1, consistent with [`planar_tension`]), Skalak / Neo-Hookean
/// `tensions(p, λ1, 1).1`. It does not enter the planar force (eq. 3-7); it is reported only.
pub fn planar_out_of_plane(p: &LawParams, lambda1: f64) -> f64 {
    match p.law {
        Law::Hooke => p.poisson * planar_tension(p, lambda1),
        Law::Skalak | Law::NeoHookean => tensions(p, lambda1, 1.0).1,
    }
}

/// Tension-field relaxation of [`tensions`] (Pipkin's relaxed energy, SPEC `capsule.tension_field`):
/// a membrane without bending stiffness cannot carry compression, it wrinkles instead.
///
/// - taut (T1 ≥ 0, T2 ≥ 0): the law's (T1, T2);
/// - wrinkled across direction 1 (λ1 below its natural width w1(λ2), the root of
///   T1(w1, λ2) = 0, and T2(w1, λ2) > 0): (0, T2(w1, λ2)) — the uniaxial tension of the
///   wrinkled sheet, whose smeared stretch λ1 < w1 costs nothing; likewise across 2;
/// - slack (neither uniaxial state in tension): (0, 0).
///
/// The relaxed tensions are continuous in (λ1, λ2) and equal the law's wherever both are
/// tensile. Natural widths come from bisection of T1 (resp. T2), increasing in its own
/// stretch for the three laws, to 1e-14 relative; Neo-Hookean's is w1 = λ2^(−1/2) exactly
/// (unit test).
pub fn relaxed_tensions(p: &LawParams, lambda1: f64, lambda2: f64) -> (f64, f64) {
    let (t1, t2) = tensions(p, lambda1, lambda2);
    if t1 >= 0.0 && t2 >= 0.0 {
        return (t1, t2);
    }
    match relaxed_state(p, lambda1, lambda2, t1, t2) {
        Relaxed::Taut => (t1, t2),
        // the tension at the natural width, per unit of the smeared (wrinkled) width
        Relaxed::WrinkledAcross1(w1) => (0.0, tensions(p, w1, lambda2).1 * w1 / lambda1),
        Relaxed::WrinkledAcross2(w2) => (tensions(p, lambda1, w2).0 * w2 / lambda2, 0.0),
        Relaxed::Slack => (0.0, 0.0),
    }
}

/// The state of the relaxed membrane at (λ1, λ2) (see [`relaxed_tensions`]).
enum Relaxed {
    Taut,
    /// Wrinkled across direction 1, with its natural width w1(λ2).
    WrinkledAcross1(f64),
    /// Wrinkled across direction 2, with its natural width w2(λ1).
    WrinkledAcross2(f64),
    Slack,
}

fn relaxed_state(p: &LawParams, lambda1: f64, lambda2: f64, t1: f64, t2: f64) -> Relaxed {
    if t1 >= 0.0 && t2 >= 0.0 {
        return Relaxed::Taut;
    }
    if t1 < 0.0 {
        if let Some(w1) = natural_width(|l| tensions(p, l, lambda2).0, lambda1) {
            if tensions(p, w1, lambda2).1 > 0.0 {
                return Relaxed::WrinkledAcross1(w1);
            }
        }
    }
    if t2 < 0.0 {
        if let Some(w2) = natural_width(|l| tensions(p, lambda1, l).1, lambda2) {
            if tensions(p, lambda1, w2).0 > 0.0 {
                return Relaxed::WrinkledAcross2(w2);
            }
        }
    }
    Relaxed::Slack
}

/// Strain energy per unit reference area w(λ1, λ2) (J/m²) of the hyperelastic laws, whose
/// tensions are T_i h = (1/λ_j) ∂w/∂λ_i (so the point forces of eq. 4-15 are the exact
/// gradient of W = Σ_e ℓ_e,ref r_e,ref w(λ1, λ2)):
/// - Skalak: w = (Gs/4) [I1² + 2 I1 − 2 I2 + C I2²], I1 = λ1² + λ2² − 2, I2 = λ1² λ2² − 1;
/// - Neo-Hookean: w = (Gs/2) [λ1² + λ2² + 1/(λ1² λ2²) − 3].
///
/// Hooke's law (eq. 3-19) is a stress–strain relation: its tensions satisfy the symmetry
/// ∂(λ2 T1)/∂λ2 = ∂(λ1 T2)/∂λ1 only where (ε1 − ε2)(1 − 3ν) = 0, so it has no energy
/// (None) and its axisymmetric forces are not conservative.
pub fn energy_density(p: &LawParams, lambda1: f64, lambda2: f64) -> Option<f64> {
    let gs = p.shear_modulus;
    let (l1, l2) = (lambda1 * lambda1, lambda2 * lambda2);
    match p.law {
        Law::Hooke => None,
        Law::Skalak => {
            let (i1, i2) = (l1 + l2 - 2.0, l1 * l2 - 1.0);
            Some(0.25 * gs * (i1 * i1 + 2.0 * i1 - 2.0 * i2 + SKALAK_C * i2 * i2))
        }
        Law::NeoHookean => Some(0.5 * gs * (l1 + l2 + 1.0 / (l1 * l2) - 3.0)),
    }
}

/// The relaxed energy of [`relaxed_tensions`]: w(λ1, λ2) where taut, w(w1(λ2), λ2) wrinkled
/// across 1 (the smeared stretch below the natural width costs nothing), likewise across 2,
/// and 0 where slack.
pub fn relaxed_energy_density(p: &LawParams, lambda1: f64, lambda2: f64) -> Option<f64> {
    let (t1, t2) = tensions(p, lambda1, lambda2);
    match relaxed_state(p, lambda1, lambda2, t1, t2) {
        Relaxed::Taut => energy_density(p, lambda1, lambda2),
        Relaxed::WrinkledAcross1(w1) => energy_density(p, w1, lambda2),
        Relaxed::WrinkledAcross2(w2) => energy_density(p, lambda1, w2),
        Relaxed::Slack => energy_density(p, 1.0, 1.0),
    }
}

/// Strain energy per unit reference length w(λ1) (J/m²) of the planar strip (λ2 = 1), with
/// T1 h = dw/dλ1 for all three laws: Hooke K h (λ1 − 1)²/2 with K = E/(1 − ν²) (eq. 3-8); Skalak and Neo-Hookean [`energy_density`](λ1, 1).
pub fn planar_energy_density(p: &LawParams, lambda1: f64) -> f64 {
    match p.law {
        Law::Hooke => 0.5 * p.plane_modulus() * p.thickness * (lambda1 - 1.0).powi(2),
        Law::Skalak | Law::NeoHookean => energy_density(p, lambda1, 1.0).unwrap_or(0.0),
    }
}

/// The relaxed planar energy: w(max(λ1, 1)) (the natural length is λ1 = 1 for all laws).
pub fn relaxed_planar_energy_density(p: &LawParams, lambda1: f64) -> f64 {
    planar_energy_density(p, lambda1.max(1.0))
}

/// The stretch w > `below` at which the increasing function `t` changes sign (t(below) < 0),
/// by bracketing (doubling) and bisection; None when no sign change is found up to 2⁸·below.
fn natural_width(t: impl Fn(f64) -> f64, below: f64) -> Option<f64> {
    let mut lo = below;
    let mut hi = below * 2.0;
    let mut k = 0;
    while t(hi) < 0.0 {
        lo = hi;
        hi *= 2.0;
        k += 1;
        if k > 8 {
            return None;
        }
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if t(mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-14 * hi {
            break;
        }
    }
    Some(0.5 * (lo + hi))
}

/// The planar law with tension-field relaxation: max(T1, 0) (the strip is uniaxial).
pub fn relaxed_planar_tension(p: &LawParams, lambda1: f64) -> f64 {
    planar_tension(p, lambda1).max(0.0)
}

/// Isotropic prestress T0(α) (Pa) of the inflated sphere, λ1 = λ2 = 1 + α (fig. 3.5):
/// Hooke E/(1−ν) ((1+α)² − 1)/2; Skalak G[(λ² − 1) + C λ²(λ⁴ − 1)];
/// Neo-Hookean G(1 − λ⁻⁶).
pub fn prestress_axisymmetric(p: &LawParams, alpha: f64) -> f64 {
    let l = 1.0 + alpha;
    tensions(p, l, l).0
}

/// Prestress T0(α) (Pa) of the planar ring, λ1 = 1 + α, λ2 = 1: Hooke α E/(1−ν²) (eq. 3-10),
/// i.e. T0/(Gs/h) = 2α/(1−ν) = 0.399 at α = 0.1, ν = 0.499 (§5.2).
pub fn prestress_planar(p: &LawParams, alpha: f64) -> f64 {
    planar_tension(p, 1.0 + alpha)
}

/// Laplace pressure jump (Pa) of the prestressed capsule at rest with radius a (§5.2, [44]):
/// T0 h / a for the planar ring, 2 T0 h / a for the axisymmetric sphere.
pub fn laplace_jump(p: &LawParams, alpha: f64, radius: f64, measure: Measure) -> f64 {
    debug_assert!(radius > 0.0, "capsule radius must be positive");
    match measure {
        Measure::Planar => prestress_planar(p, alpha) * p.thickness / radius,
        Measure::Axisymmetric => 2.0 * prestress_axisymmetric(p, alpha) * p.thickness / radius,
    }
}

/// The tables of `capflow laws`: the prestress T0/G of the inflated sphere and planar ring
/// against α, and the uniaxial T1/G at λ2 = 1 against λ1, for the three laws (Hooke with
/// Poisson ratio `poisson`), as Markdown.
pub fn table(poisson: f64) -> String {
    let laws = [Law::Skalak, Law::Hooke, Law::NeoHookean];
    let p = |law| LawParams { law, shear_modulus: 1.0, poisson, thickness: 1.0 };
    let row = |f: &dyn Fn(&LawParams) -> f64| -> String {
        laws.iter().map(|l| format!("{:.4}", f(&p(*l)))).collect::<Vec<_>>().join(" | ")
    };
    let mut s = format!("Prestress T0/G (G = Gs/h) at λ1 = λ2 = 1 + α (sphere, eq. 3-19/3-20/3-21) and of the planar ring (λ1 = 1 + α, λ2 = 1); Hooke with ν = {poisson}.\n\n");
    s += "| α | sphere Skalak | sphere Hooke | sphere Neo-Hookean | ring Skalak | ring Hooke | ring Neo-Hookean |\n";
    s += "|---|---|---|---|---|---|---|\n";
    for k in 0..=8 {
        let a = 0.025 * k as f64;
        let (sph, ring) = (row(&|q| prestress_axisymmetric(q, a)), row(&|q| prestress_planar(q, a)));
        s += &format!("| {a:.3} | {sph} | {ring} |\n");
    }
    s += "\nUniaxial stretch, T1/G at λ2 = 1 (Skalak hardens, Neo-Hookean softens):\n\n";
    s += "| λ1 | Skalak | Hooke | Neo-Hookean |\n";
    s += "|---|---|---|---|\n";
    for k in 0..=10 {
        let l1 = 1.0 + 0.1 * k as f64;
        s += &format!("| {l1:.1} | {} |\n", row(&|q| tensions(q, l1, 1.0).0));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    const LAWS: [Law; 3] = [Law::Hooke, Law::Skalak, Law::NeoHookean];

    #[test]
    fn tension_field_relaxation() {
        for law in LAWS {
            let p = params(law, 0.499);
            // taut: unchanged
            assert_eq!(relaxed_tensions(&p, 1.2, 1.1), tensions(&p, 1.2, 1.1), "{law:?}");
            // slack: both stretches below one
            assert_eq!(relaxed_tensions(&p, 0.9, 0.95), (0.0, 0.0), "{law:?}");
            // wrinkled across 1 and across 2 (symmetric laws)
            let (a1, a2) = relaxed_tensions(&p, 0.7, 1.3);
            let (b1, b2) = relaxed_tensions(&p, 1.3, 0.7);
            assert_eq!(a1, 0.0);
            assert!(a2 > 0.0 && (a2 - b1).abs() < 1e-12 * a2 && b2 == 0.0, "{law:?}: {a2} {b1} {b2}");
            // the uniaxial tension is the law's at the natural width, where T1 vanishes
            let g = p.shear_stress_modulus();
            let w = natural_width(|l| tensions(&p, l, 1.3).0, 0.7).unwrap();
            assert!(tensions(&p, w, 1.3).0.abs() < 1e-10 * g, "{law:?}");
            // per unit of the smeared width λ1 = 0.7: the natural width's tension × w/λ1
            assert!((tensions(&p, w, 1.3).1 * w / 0.7 - a2).abs() < 1e-12 * a2);
            // continuous across the taut/wrinkled boundary λ1 = w
            let below = relaxed_tensions(&p, w * (1.0 - 1e-7), 1.3);
            let above = relaxed_tensions(&p, w * (1.0 + 1e-7), 1.3);
            assert!((below.0 - above.0).abs() < 1e-5 * g && (below.1 - above.1).abs() < 1e-5 * g, "{law:?}");
        }
        // Neo-Hookean natural width λ2^(−1/2)
        let p = params(Law::NeoHookean, 0.5);
        for l2 in [0.8, 1.2, 1.6] {
            let w = natural_width(|l| tensions(&p, l, l2).0, 0.3).unwrap();
            assert!((w - 1.0 / l2.sqrt()).abs() < 1e-12, "{l2}: {w}");
        }
        assert_eq!(relaxed_planar_tension(&p, 0.9), 0.0);
        assert_eq!(relaxed_planar_tension(&p, 1.1), planar_tension(&p, 1.1));
    }

    fn params(law: Law, nu: f64) -> LawParams {
        LawParams {
            law,
            shear_modulus: 0.0167,
            poisson: nu,
            thickness: 1.0e-5,
        }
    }

    #[test]
    fn unstretched_is_stress_free() {
        for law in LAWS {
            let p = params(law, 0.499);
            assert_eq!(tensions(&p, 1.0, 1.0), (0.0, 0.0), "{law:?}");
            assert_eq!(planar_tension(&p, 1.0), 0.0, "{law:?}");
            assert_eq!(prestress_axisymmetric(&p, 0.0), 0.0, "{law:?}");
            assert_eq!(prestress_planar(&p, 0.0), 0.0, "{law:?}");
        }
    }

    #[test]
    fn planar_hooke_prestress_matches_section_5_2() {
        let p = params(Law::Hooke, 0.499);
        let g = p.shear_stress_modulus();
        let t0 = prestress_planar(&p, 0.1) / g;
        assert!((t0 - 0.399).abs() < 1e-3, "T0/(Gs/h) = {t0}");
        assert!((t0 - 0.2 / 0.501).abs() < 1e-12);
        let e = p.young_modulus();
        assert!((e - 2.0 * 1.499 * g).abs() < 1e-9 * e);
        let jump = laplace_jump(&p, 0.1, 2.0e-4, Measure::Planar);
        assert!((jump - t0 * g * 1.0e-5 / 2.0e-4).abs() < 1e-12 * jump);
    }

    #[test]
    fn hooke_is_equation_3_19_with_green_strain() {
        let p = params(Law::Hooke, 0.3);
        let (l1, l2) = (1.2, 0.9);
        let k = p.young_modulus() / (1.0 - 0.09);
        let (e1, e2) = ((l1 * l1 - 1.0) / 2.0, (l2 * l2 - 1.0) / 2.0);
        let (t1, t2) = tensions(&p, l1, l2);
        assert!((t1 - k * (e1 + 0.3 * e2)).abs() < 1e-12 * k);
        assert!((t2 - k * (e2 + 0.3 * e1)).abs() < 1e-12 * k);
    }

    #[test]
    fn t2_is_t1_with_indices_swapped() {
        for law in LAWS {
            let p = params(law, 0.4);
            let (a1, a2) = tensions(&p, 1.3, 0.8);
            let (b1, b2) = tensions(&p, 0.8, 1.3);
            assert!((a1 - b2).abs() < 1e-12 * a1.abs().max(1.0), "{law:?}");
            assert!((a2 - b1).abs() < 1e-12 * a2.abs().max(1.0), "{law:?}");
        }
    }

    #[test]
    fn prestress_curves_are_monotone_on_0_to_0_2() {
        for law in LAWS {
            let p = params(law, 0.499);
            let mut last_axi = -1.0;
            let mut last_pl = -1.0;
            for k in 0..=200 {
                let alpha = 0.2 * k as f64 / 200.0;
                let axi = prestress_axisymmetric(&p, alpha);
                let pl = prestress_planar(&p, alpha);
                assert!(
                    axi > last_axi && pl > last_pl,
                    "{law:?} not increasing at α = {alpha}"
                );
                last_axi = axi;
                last_pl = pl;
            }
        }
    }

    /// Fig. 3.5 ordering of the sphere prestress at α = 0.2 (ν = 0.5 for Hooke):
    /// T0: SK = G[0.44 + 1.44·1.0736] = 1.986G > HK = 6G·0.22 = 1.32G > NH = G(1 − 1.2⁻⁶) = 0.665G.
    #[test]
    fn sphere_prestress_ordering_fig_3_5() {
        let g = params(Law::Hooke, 0.5).shear_stress_modulus();
        let t = |law| prestress_axisymmetric(&params(law, 0.5), 0.2) / g;
        let (sk, hk, nh) = (t(Law::Skalak), t(Law::Hooke), t(Law::NeoHookean));
        assert!((sk - (0.44 + 1.44 * (1.2f64.powi(4) - 1.0))).abs() < 1e-12);
        assert!((hk - 6.0 * 0.22).abs() < 1e-12);
        assert!((nh - (1.0 - 1.2f64.powi(-6))).abs() < 1e-12);
        assert!(sk > hk && hk > nh);
    }

    /// Small strains: all laws agree with Hooke at ν = 1/2 to leading order, for any (e1, e2).
    #[test]
    fn small_strain_limit_agrees_with_hooke_nu_half() {
        let eps = 1e-6;
        for (d1, d2) in [(1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (1.0, -0.7), (-0.3, 2.0)] {
            let (l1, l2) = (1.0 + eps * d1, 1.0 + eps * d2);
            let (h1, h2) = tensions(&params(Law::Hooke, 0.5), l1, l2);
            for law in [Law::Skalak, Law::NeoHookean] {
                let (t1, t2) = tensions(&params(law, 0.5), l1, l2);
                let scale = h1.abs().max(h2.abs());
                assert!((t1 - h1).abs() < 1e-5 * scale, "{law:?} T1 {t1} vs {h1}");
                assert!((t2 - h2).abs() < 1e-5 * scale, "{law:?} T2 {t2} vs {h2}");
            }
        }
        // planar slope 4G for all laws (Hooke at ν = 1/2)
        for law in LAWS {
            let p = params(law, 0.5);
            let slope = planar_tension(&p, 1.0 + eps) / eps / p.shear_stress_modulus();
            assert!((slope - 4.0).abs() < 1e-4, "{law:?} slope {slope}");
        }
    }

    /// Uniaxial stretch of the planar strip (λ2 = 1, the state of the planar scenes): Skalak
    /// hardens, Neo-Hookean softens relative to Hooke (ν = 1/2, same small-strain slope 4G).
    #[test]
    fn large_stretch_ordering_planar_strip() {
        for l1 in [1.5, 2.0] {
            let g = params(Law::Hooke, 0.5).shear_stress_modulus();
            let sk = planar_tension(&params(Law::Skalak, 0.5), l1) / g;
            let nh = planar_tension(&params(Law::NeoHookean, 0.5), l1) / g;
            let hk_lin = planar_tension(&params(Law::Hooke, 0.5), l1) / g;
            let hk_green = tensions(&params(Law::Hooke, 0.5), l1, 1.0).0 / g;
            assert!(
                sk > hk_green && hk_green > hk_lin && hk_lin > nh,
                "λ1 = {l1}"
            );
            if l1 == 2.0 {
                assert!((sk - 12.0).abs() < 1e-12);
                assert!((hk_green - 6.0).abs() < 1e-12);
                assert!((hk_lin - 4.0).abs() < 1e-12);
                assert!((nh - 1.875).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn laplace_jump_axisymmetric_is_twice_t0_h_over_a() {
        let p = params(Law::Skalak, 0.0);
        let t0 = prestress_axisymmetric(&p, 0.05);
        let jump = laplace_jump(&p, 0.05, 1.0e-4, Measure::Axisymmetric);
        assert!((jump - 2.0 * t0 * 1.0e-5 / 1.0e-4).abs() < 1e-12 * jump);
    }
}
