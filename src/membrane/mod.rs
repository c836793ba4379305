//! The capsule membrane: a Lagrangian polyline carrying its unstressed reference state
//! (SPEC §3; thesis §3.2.1–3.2.2).
//!
//! - [`laws`]: the constitutive laws T(λ1, λ2) — Hooke (eq. 3-8/3-9 planar, 3-19
//!   axisymmetric), Skalak (eq. 3-20, C = 1), Neo-Hookean (eq. 3-21) — and the prestress
//!   T0(α) of fig. 3.5.
//! - [`curve`]: the [`Membrane`] polyline (open upper half for the channel/capillary scenes,
//!   closed curve for the shear box), its stretches λ1 = |ΔX|/|ΔX_ref| and λ2 = r/r_ref,
//!   tangents and normals.
//! - [`remesh`]: the dynamic membrane grid (split long / merge short segments, carrying the
//!   reference length and radius so no spurious stress appears).
//! - [`banded`]: the O(n) banded LU (partial pivoting, cyclic bands folded) of the
//!   semi-implicit update's system I + Δt M K.
//! - [`crossing`]: the first self-crossing of the polyline, by binning segments in a grid.
//! - [`stiffness`]: the tangent stiffness ∂G/∂X of the point forces and the grid-scale
//!   mobility, for the semi-implicit membrane update.
//! - [`bending`]: the optional bending stiffness (linear law with the unstressed capsule's
//!   spontaneous curvature, `capsule.bending`), exact gradient of its discrete energy.
//! - [`contact`]: the short-range wall repulsion standing in for lubrication films thinner
//!   than the mesh (`capsule.wall_contact`).
//! - [`forces`]: the force terms (elastic, bending, wall contact), each with its energy, and
//!   their sum, the point forces the fluid receives.
//! - [`folds`]: grid-scale folds of a compressed membrane, cut out.
//! - [`metrics`]: enclosed area/volume, centroid, extents, D_xy and θ, the area/volume
//!   correction and the film thickness to the wall.
//!
//! Everything here is plain Rust on `f64` and is replicated on every rank.

pub mod banded;
pub mod bending;
pub mod contact;
pub mod crossing;
pub mod curve;
pub mod folds;
pub mod forces;
pub mod laws;
pub mod metrics;
pub mod remesh;
pub mod stiffness;

pub use curve::{Membrane, Topology};
