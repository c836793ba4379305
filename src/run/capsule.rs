//! The capsule of a case: built at t = 0 or restored from a checkpoint, and the summary keys
//! known at t = 0 (prestress, Laplace jump, the policy of its membrane stages).

use crate::case::{Case, Scene};
use crate::error::{Error, Result};
use crate::fem::geometry::Geometry;
use crate::ib::capsule::{CapsuleStage, MembraneNumerics};
use crate::ib::viscosity::ViscosityRatio;
use crate::membrane::bending::{sphere_pressure, Bending};
use crate::membrane::contact::WallContact;
use crate::membrane::forces::{BendingTerm, Elastic, MembraneForces};
use crate::membrane::laws::{prestress_axisymmetric, prestress_planar, LawParams};
use crate::membrane::metrics::Measure;
use crate::membrane::{Membrane, Topology};
use crate::output::{Checkpoint, Summary};

/// The measure of a case's membrane: per unit depth (planar) or per radian (axisymmetric).
pub fn measure(case: &Case) -> Measure {
    if case.geometry == Geometry::Planar {
        Measure::Planar
    } else {
        Measure::Axisymmetric
    }
}

/// The force terms of a case's capsule: the law, and bending and the wall repulsion when on.
fn force_terms(case: &Case, c: &crate::case::CapsuleParams) -> MembraneForces {
    let measure = measure(case);
    let law = LawParams { law: c.law, shear_modulus: c.shear_modulus, poisson: c.poisson, thickness: c.thickness };
    let stiff = c.shear_modulus > 0.0;
    let bending = (c.bending > 0.0 && stiff).then(|| BendingTerm {
        bending: Bending { modulus: c.bending_modulus(), curvature0: c.unstressed_curvature() },
        measure,
    });
    let contact = (c.wall_contact > 0.0 && stiff).then(|| WallContact {
        range_fraction: c.wall_contact,
        pressure_scale: c.shear_modulus / c.radius,
        wall_row: case.grading.wall_row_fraction(case.ney),
        wall: case.wall_profile(),
        measure,
    });
    MembraneForces { elastic: Elastic { law, measure, tension_field: c.tension_field }, bending, contact }
}

/// The capsule of a case at t = 0.
pub fn build_capsule(case: &Case) -> Option<CapsuleStage> {
    let c = case.capsule.as_ref()?;
    let topology = if case.scene == Scene::ShearBox { Topology::Closed } else { Topology::OpenHalf };
    let membrane = Membrane::circle(topology, c.center, c.radius, c.preinflation, c.points);
    let mut stage = CapsuleStage::new(membrane, force_terms(case, c), c.volume_correction);
    let n = &case.numerics;
    stage.numerics = MembraneNumerics {
        split_fraction: n.split_fraction,
        merge_fraction: n.merge_fraction,
        max_fold: n.max_fold,
        stability_factor: n.stability_factor,
        contact_fade: n.contact_fade,
    };
    stage.coupling = case.membrane_update;
    stage.implicit = case.numerics.implicit;
    stage.membrane_iterations = case.membrane_iterations;
    stage.viscosity = (c.viscosity_ratio != 1.0).then_some(ViscosityRatio { ratio: c.viscosity_ratio, width: n.viscosity_interface });
    Some(stage)
}

/// The membrane of a checkpoint.
pub fn restore_capsule(case: &Case, c: &Checkpoint) -> Result<Option<CapsuleStage>> {
    let Some(mut stage) = build_capsule(case) else { return Ok(None) };
    let bad = |what: &str| Error::Input(format!("--restart: checkpoint membrane {what} missing or inconsistent"));
    let pts = c.array("membrane_points").ok_or_else(|| bad("points"))?;
    let rl = c.array("membrane_ref_length").ok_or_else(|| bad("reference lengths"))?;
    let rr = c.array("membrane_ref_radius").ok_or_else(|| bad("reference radii"))?;
    let m = &mut stage.membrane;
    m.points = pts.chunks(2).map(|p| [p[0], p[1]]).collect();
    m.ref_length = rl.to_vec();
    m.ref_radius = rr.to_vec();
    if m.ref_length.len() != m.n_segments() || m.ref_radius.len() != m.n_segments() {
        return Err(bad("segment counts"));
    }
    stage.target = c.meta["capsule_target"].as_f64().ok_or_else(|| bad("target volume"))?;
    // X_{n−1} of a BDF2 run's membrane, where the interrupted run had one
    stage.history = c.array("membrane_history").map(|h| h.chunks(2).map(|p| [p[0], p[1]]).collect());
    Ok(Some(stage))
}

/// The capsule keys of the summary known at t = 0: prestress, Laplace jump, correction.
pub fn capsule_summary(case: &Case, c: &CapsuleStage, s: &mut Summary) {
    let p = &c.forces.elastic.law;
    let alpha = case.capsule.as_ref().map_or(0.0, |k| k.preinflation);
    let t0 = if case.geometry == Geometry::Planar { prestress_planar(p, alpha) } else { prestress_axisymmetric(p, alpha) };
    let a = case.capsule.as_ref().map_or(1.0, |k| k.radius);
    let gs_h = p.shear_modulus / p.thickness;
    let factor = if case.geometry == Geometry::Planar { 1.0 } else { 2.0 };
    s.t0_over_gs_h = Some(if gs_h > 0.0 { t0 / gs_h } else { 0.0 });
    s.t0 = Some(t0);
    s.laplace_jump = Some(factor * t0 * p.thickness / a);
    s.volume_correction = Some(if c.volume_correction { "on" } else { "off" }.into());
    s.membrane_update = Some(case.membrane_update.name().into());
    s.membrane_points_initial = Some(c.membrane.n_points());
    s.tension_field = Some(c.forces.elastic.tension_field);
    if let Some(b) = &c.forces.bending {
        s.bending_modulus = Some(b.bending.modulus);
        s.bending_jump = Some(sphere_pressure(&b.bending, a, c.measure));
    }
    s.wall_contact = Some(c.forces.contact.as_ref().map_or(0.0, |w| w.range_fraction));
    s.viscosity_ratio = Some(c.viscosity.map_or(1.0, |v| v.ratio));
}
