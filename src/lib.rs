//! capflow: an elastic capsule flowing with a Newtonian liquid through a pore throat.
//!
//! Layout: `petsc` (the only `unsafe`), `case` (schema, validation, dimensionless groups),
//! `mesh` (structured Q2 mesh, slab partition), `fem` (reference elements and pure element
//! kernels), `flow` (assembly, boundary conditions, SNES), `output` (HDF5/XDMF, CSV, JSON),
//! `stepper` (the time loop), `run` (a whole run from a case), `verify` (manufactured
//! solutions), `bench` (cost breakdown), `mobility` (interpolation in the mobility map; pure
//! Rust).

pub mod bench;
pub mod case;
pub mod error;
pub mod fem;
pub mod flow;
pub mod ib;
pub mod membrane;
pub mod mesh;
pub mod mobility;
pub mod output;
pub mod petsc;
pub mod run;
pub mod stepper;
pub mod sweep;
pub mod verify;
