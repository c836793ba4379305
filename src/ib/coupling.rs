//! The distributed side of the coupling (SPEC §7): the membrane is replicated on every rank;
//! each rank spreads the forces of points in elements it owns, and the velocity at a membrane
//! point is evaluated by the rank owning its element and shared with one reduction.

use super::{interpolate, Location, Locator};
use crate::error::{Error, FailureKind, Result};
use crate::petsc::reduce_sum;
use crate::flow::problem::{FluidProblem, LocalField};
use mpi::topology::SimpleCommunicator;

/// Locate every point; a point outside the fluid is a solver failure naming it.
pub fn locate_all(locator: &Locator, points: &[[f64; 2]]) -> Result<Vec<Location>> {
    points
        .iter()
        .enumerate()
        .map(|(k, x)| {
            locator.locate(*x).ok_or_else(|| {
                Error::Failed(FailureKind::LeftFluid, format!(
                    "membrane point {k} at ({:e}, {:e}) m left the fluid domain",
                    x[0], x[1]
                ))
            })
        })
        .collect()
}

/// The point forces G_k (eq. 4-8) of points in this rank's elements as (element, basis values
/// at the point, G_k): what the spreading adds to the momentum residual.
pub fn point_force_list(problem: &FluidProblem, locs: &[Location], forces: &[[f64; 2]]) -> Vec<(usize, [f64; 9], [f64; 2])> {
    locs.iter()
        .zip(forces)
        .filter_map(|(l, g)| problem.owned_element(l.ex, l.ey).map(|e| (e, l.basis(), *g)))
        .collect()
}

/// Hand the point forces G_k (eq. 4-8) of points in owned elements to the fluid residual.
pub fn set_point_forces(problem: &mut FluidProblem, locs: &[Location], forces: &[[f64; 2]]) {
    problem.point_forces = point_force_list(problem, locs, forces);
}

/// Velocity of the state `field` at `points`, on every rank. Collective. With `mirrored`
/// (a half domain over a symmetry line y = 0) a point just across the line takes the mirror
/// image of the velocity at (x, −y): an update may carry a point next to a pole there.
pub fn velocities_at(
    comm: &SimpleCommunicator,
    locator: &Locator,
    (problem, field): (&FluidProblem, &LocalField),
    points: &[[f64; 2]],
    mirrored: bool,
) -> Result<Vec<[f64; 2]>> {
    let image: Vec<[f64; 2]> = points.iter().map(|p| if mirrored { [p[0], p[1].abs()] } else { *p }).collect();
    let locs = locate_all(locator, &image)?;
    let mut v = velocities(comm, problem, field, &locs)?;
    for (u, p) in v.iter_mut().zip(points) {
        if mirrored && p[1] < 0.0 {
            u[1] = -u[1];
        }
    }
    Ok(v)
}

/// Velocity of the state `x` at every located point, on every rank. Collective.
pub fn velocities(
    comm: &SimpleCommunicator,
    problem: &FluidProblem,
    field: &LocalField,
    locs: &[Location],
) -> Result<Vec<[f64; 2]>> {
    let mut flat = vec![0.0; 2 * locs.len()];
    for (k, l) in locs.iter().enumerate() {
        if let Some(e) = problem.owned_element(l.ex, l.ey) {
            let (u, _) = field.gather(&problem.elements[e].local);
            let v = interpolate(l, &u);
            flat[2 * k] = v[0];
            flat[2 * k + 1] = v[1];
        }
    }
    let out = reduce_sum(comm, &flat);
    Ok(out.chunks(2).map(|c| [c[0], c[1]]).collect())
}
