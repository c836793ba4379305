//! capflow: an elastic capsule flowing with a Newtonian liquid through a pore throat.
//!
//! ### Module layers
//!
//! A module imports only from the layers below its own; modules of one layer do not import
//! each other, and the submodules of one directory import each other without a cycle
//! (`tests/layers.rs` reads every `crate::` and `super::` path of src/ and checks both). Lowest
//! first:
//!
//! 1. `petsc`: the safe wrapper of PETSc and the MPI reductions (the only `unsafe`);
//! 2. `output`: HDF5/XDMF, CSV and JSON writers of plain arrays and records;
//! 3. `error`: the crate's error type, over PETSc's and the writers' errors;
//! 4. `fem`: reference elements, quadrature, the isoparametric map, pure element kernels and
//!    the dual numbers of forward-mode differentiation;
//! 5. `mesh`: the structured Q2 mesh, its grading, the wall profile and the slab partition;
//! 6. `membrane`: the membrane curve, its laws (the `Law` enum), energies, point forces and
//!    metrics, plain Rust replicated on every rank;
//! 7. `flow`: the fluid problem: boundary conditions (from a [`flow::bc::SceneBoundary`]),
//!    assembly, SNES, post-processing;
//! 8. `ib`: the immersed-boundary coupling of membrane and flow (locate, interpolate, spread,
//!    the capsule stage, the implicit coupling);
//! 9. `case`: the validated input, stated in the types of the layers below (the geometry, the
//!    grading and wall profile, the law, the coupling and time schemes), with `describe`;
//! 10. `stepper` (the time loop), `verify` (manufactured solutions), `mobility` (the mobility
//!     map; pure Rust), `sweep` (parameter sweeps, local and Slurm);
//! 11. `run`: a whole run from a case;
//! 12. `bench`: the cost breakdown, on top of `run`.
//!
//! The `capflow` binary (src/main.rs) is the command line above them all: it parses
//! arguments and hands them to these modules.
//!
//! `case` sits above the numerics rather than below them because it is built from their
//! types: a low `case` would have to own the geometry, grading, wall profile, law and scheme
//! types that the numerics use, while a high one costs only that the boundary conditions take
//! a `SceneBoundary` instead of the whole case.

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
