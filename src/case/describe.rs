//! What `capflow check` prints: the derived dimensional parameters of a validated case.

use super::{Case, Scene};
use crate::fem::geometry::Geometry;
use crate::ib::capsule::CouplingScheme;

/// The derived dimensional parameters of a case.
pub fn describe(c: &Case) -> String {
    let mut s = format!("case OK: scene {}\n", c.scene.name());
    let geom = if c.geometry == Geometry::Planar { "planar" } else { "axisymmetric" };
    s += &format!("  geometry      {geom}, L = {:.4e} m, half height {:.4e} m, β = {:.4}, H0 = {:.4e} m\n",
        c.length, c.half_height, c.beta, c.throat_half_height());
    s += &format!("  mesh          {} × {} elements ({} nodes)\n", c.nex, c.ney, (2 * c.nex + 1) * (2 * c.ney + 1));
    if c.grading.is_graded() {
        let g = &c.grading;
        s += &format!(
            "  grading       rows {} to the wall (wall row {:.3e} m at the throat), columns {}× denser at the throat over ±{} L\n",
            g.wall_ratio,
            c.wall_element_height(0.5 * c.length),
            g.throat_ratio,
            g.throat_width
        );
    }
    s += &format!("  fluid         ρ = {} kg/m³, μ = {} Pa s, Re = {:.6}, inertia {}\n", c.density, c.viscosity, c.re, c.inertia);
    match c.scene {
        Scene::ShearBox => s += &format!("  shear rate    k = {:.6e} 1/s, V_wall = {:.6e} m/s\n", c.speed, c.velocity_scale()),
        _ => s += &format!("  mean speed    V̄ = {:.6e} m/s\n", c.speed),
    }
    if let Some((dt, t_end)) = c.time {
        s += &format!("  time          Δt = {dt:e} s, t_end = {t_end:e} s, {} steps\n", c.steps());
    } else {
        s += "  time          steady solve\n";
    }
    if let Some(k) = &c.capsule {
        s += &format!(
            "  capsule       a = {:.4e} m, α = {}, Gs = {:.4e} N/m, Ca_s = {}, law {:?}, ν = {}, h = {:e} m, centre ({:.4e}, {:.4e}), {} points\n",
            k.radius, k.preinflation, k.shear_modulus, k.ca_s, k.law, k.poisson, k.thickness, k.center[0], k.center[1], k.points
        );
        if c.time.is_some() {
            s += &match c.membrane_update {
                CouplingScheme::SemiImplicit => format!("  membrane      semi-implicit update, {} Newton iteration(s)\n", c.membrane_iterations),
                CouplingScheme::Implicit => "  membrane      implicit coupling (Newton–Krylov on the membrane positions, one fluid back-solve per product)\n".to_string(),
                CouplingScheme::Explicit => "  membrane      explicit update (RK4 in the frozen velocity)\n".to_string(),
            };
        }
        if k.tension_field {
            s += "  membrane      tension field: compressive tensions relaxed (wrinkling)\n";
        }
        if k.bending > 0.0 {
            s += &format!(
                "  bending       k_b = {} Gs a² = {:.4e} N m, spontaneous curvature 1/a0 = {:.4e} 1/m\n",
                k.bending,
                k.bending_modulus(),
                k.unstressed_curvature()
            );
        }
        if k.wall_contact > 0.0 {
            s += &format!(
                "  wall contact  repulsion within {} of the radial element size, p = Gs/a (δ/d − 1)² = {:.4e} Pa (δ/d − 1)²\n",
                k.wall_contact,
                k.shear_modulus / k.radius
            );
        }
    }
    if !c.petsc_options.is_empty() {
        s += &format!("  petsc         {}\n", c.petsc_options);
    }
    s
}
