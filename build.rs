//! Finds PETSc 3.18 and OpenMPI with pkg-config and generates PETSc bindings with bindgen.

use std::env;
use std::path::PathBuf;

const HEADER: &str = r#"
#include <petscsys.h>
#include <petscvec.h>
#include <petscmat.h>
#include <petscksp.h>
#include <petscsnes.h>
#include <petsc/private/petscimpl.h>
"#;

const FUNCTIONS: &[&str] = &[
    "PetscInitialize",
    "PetscInitialized",
    "PetscFinalize",
    "PetscFinalized",
    "PetscObjectGetComm",
    "PetscPushErrorHandler",
    "PetscPopErrorHandler",
    "PetscErrorMessage",
    "PetscOptionsInsertString",
    "PetscOptionsHasName",
    "PetscOptionsSetValue",
    "PetscOptionsLeftGet",
    "PetscOptionsLeftRestore",
    "PetscObjectStateGet",
    "VecCreateMPI",
    "VecCreateGhost",
    "VecDuplicate",
    "VecDestroy",
    "VecGetLocalSize",
    "VecGetSize",
    "VecGetOwnershipRange",
    "VecSet",
    "VecCopy",
    "VecAXPY",
    "VecWAXPY",
    "VecScale",
    "VecNorm",
    "VecGetArray",
    "VecRestoreArray",
    "VecGetArrayRead",
    "VecRestoreArrayRead",
    "VecGhostGetLocalForm",
    "VecGhostRestoreLocalForm",
    "VecGhostUpdateBegin",
    "VecGhostUpdateEnd",
    "VecScatterCreateToZero",
    "VecScatterCreateToAll",
    "VecScatterBegin",
    "VecScatterEnd",
    "VecScatterDestroy",
    "MatCreate",
    "MatDestroy",
    "MatSetSizes",
    "MatSetType",
    "MatSeqAIJSetPreallocation",
    "MatMPIAIJSetPreallocation",
    "MatSetOption",
    "MatZeroEntries",
    "MatSetValues",
    "MatAssemblyBegin",
    "MatAssemblyEnd",
    "MatGetInfo",
    "MatMult",
    "MatCreateShell",
    "MatShellSetOperation",
    "MatShellGetContext",
    "KSPCreate",
    "KSPDestroy",
    "KSPSetType",
    "KSPGetPC",
    "KSPSetOptionsPrefix",
    "KSPSetErrorIfNotConverged",
    "KSPSetFromOptions",
    "KSPSetOperators",
    "KSPSetUp",
    "KSPSolve",
    "KSPGetIterationNumber",
    "PCSetType",
    "PCFactorSetMatSolverType",
    "PCFactorGetMatrix",
    "PCGetType",
    "PCSetFromOptions",
    "PCShellSetApply",
    "PCShellSetContext",
    "PCShellGetContext",
    "KSPSetTolerances",
    "KSPSetPCSide",
    "PCFieldSplitSetIS",
    "PCFieldSplitSetSchurPre",
    "ISCreateStride",
    "ISDestroy",
    "ISSetBlockSize",
    "PetscObjectCompose",
    "MatNullSpaceCreate",
    "MatNullSpaceCreateRigidBody",
    "MatNullSpaceDestroy",
    "MatSetBlockSize",
    "VecSetBlockSize",
    "SNESCreate",
    "SNESDestroy",
    "SNESSetFunction",
    "SNESSetJacobian",
    "SNESGetKSP",
    "SNESSetTolerances",
    "SNESSetFromOptions",
    "SNESSetOptionsPrefix",
    "SNESSolve",
    "SNESGetConvergedReason",
    "SNESGetIterationNumber",
    "SNESGetLinearSolveIterations",
    "SNESGetFunctionNorm",
    "PetscLogStageRegister",
    "PetscLogStagePush",
    "PetscLogStagePop",
];

const TYPES: &[&str] = &["PetscErrorType", "MatInfo", "MatInfoType", "MatOption", "NormType", "PCFieldSplitSchurPreType", "MatOperation", "PCSide"];

const VARS: &[&str] = &["SNESConvergedReasons"];

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    // the flags of this build, for the warning of `capflow sweep --slurm` about a binary
    // tied to this machine's CPU (e.g. -C target-cpu=native)
    println!("cargo:rerun-if-env-changed=CARGO_ENCODED_RUSTFLAGS");
    let flags = env::var("CARGO_ENCODED_RUSTFLAGS").unwrap_or_default().replace('\x1f', " ");
    println!("cargo:rustc-env=CAPFLOW_BUILD_RUSTFLAGS={flags}");

    let petsc = pkg_config::Config::new()
        .cargo_metadata(true)
        .range_version("3.18".."3.19")
        .probe("PETSc")
        .unwrap_or_else(|e| panic!("PETSc 3.18 not found: install petsc-dev ({e})"));
    let ompi = pkg_config::Config::new()
        .cargo_metadata(false)
        .probe("ompi-c")
        .unwrap_or_else(|e| panic!("OpenMPI (pkg-config ompi-c) not found: install libopenmpi-dev ({e})"));

    let mut builder = bindgen::Builder::default()
        .header_contents("petsc_wrapper.h", HEADER)
        .default_enum_style(bindgen::EnumVariation::ModuleConsts)
        .blocklist_type("MPI_Comm")
        .blocklist_type("ompi_communicator_t")
        .blocklist_type("ompi_communicator_t_.*")
        .opaque_type("_p_PetscObject")
        .layout_tests(false)
        .generate_comments(false)
        .parse_callbacks(Box::new(bindgen::CargoCallbacks::new()));
    for path in petsc.include_paths.iter().chain(ompi.include_paths.iter()) {
        builder = builder.clang_arg(format!("-I{}", path.display()));
    }
    for f in FUNCTIONS {
        builder = builder.allowlist_function(f);
    }
    for t in TYPES {
        builder = builder.allowlist_type(t);
    }
    for v in VARS {
        builder = builder.allowlist_var(v);
    }

    let bindings = builder
        .generate()
        .unwrap_or_else(|e| panic!("bindgen failed on the PETSc headers: {e}"));
    let out = PathBuf::from(env::var("OUT_DIR").expect("OUT_DIR not set")).join("petsc_bindings.rs");
    bindings
        .write_to_file(&out)
        .unwrap_or_else(|e| panic!("cannot write {}: {e}", out.display()));
}
