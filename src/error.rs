//! The one error type of capflow and the exit codes of SPEC §5.

use std::fmt;

/// What went wrong, and so which exit code the run ends with.
#[derive(Debug)]
pub enum Error {
    /// Bad input: a case key, a value, a command-line argument, an unwritable directory (exit 2).
    Input(String),
    /// The solve failed, of a kind not told apart (exit 3).
    Solve(String),
    /// A step or run failed, of a known kind (exit 3): written to summary.json as
    /// `failure_kind`; the kind says whether a smaller Δt may cure it.
    Failed(FailureKind, String),
}

/// The kinds of a failed step or run (`failure_kind` in summary.json).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FailureKind {
    /// The fluid's Newton solve did not converge.
    NewtonDiverged,
    /// The implicit coupling's membrane Newton solve did not converge.
    CouplingDiverged,
    /// A membrane point left the fluid domain.
    LeftFluid,
    /// The membrane crossed itself farther than a grid-scale fold.
    MembraneCrossed,
    /// A membrane point crossed the symmetry axis far from a pole.
    AxisFold,
    /// A membrane point jumped farther than `numerics.reject_displacement` elements.
    Jump,
    /// A value became NaN or infinite.
    NotFinite,
    /// Non-physical states of a finished step (never a normal end): the membrane through
    /// the wall (negative film), the front past the outlet, the centroid moving more than an
    /// element in a step, ΔP/ΔPc below 0 in a pressure-driven scene.
    NegativeFilm,
    FrontPastOutlet,
    CentroidJump,
    NegativePressure,
    /// `time.max_steps` or `time.max_wall` spent.
    Budget,
    /// A PETSc call failed.
    Petsc,
    /// Writing an output failed.
    Output,
}

impl FailureKind {
    /// The name in summary.json.
    pub fn name(self) -> &'static str {
        match self {
            FailureKind::NewtonDiverged => "newton_diverged",
            FailureKind::CouplingDiverged => "coupling_diverged",
            FailureKind::LeftFluid => "left_fluid",
            FailureKind::MembraneCrossed => "membrane_crossed",
            FailureKind::AxisFold => "axis_fold",
            FailureKind::Jump => "jump",
            FailureKind::NotFinite => "not_finite",
            FailureKind::NegativeFilm => "negative_film",
            FailureKind::FrontPastOutlet => "front_past_outlet",
            FailureKind::CentroidJump => "centroid_jump",
            FailureKind::NegativePressure => "negative_pressure",
            FailureKind::Budget => "budget",
            FailureKind::Petsc => "petsc_error",
            FailureKind::Output => "output_error",
        }
    }

    /// Whether an adaptive run retries the step at half the Δt: the numerical failures of a
    /// step may; a spent budget or a failed output may not; a non-physical state is found
    /// after the step is written and ends the run.
    pub fn retryable(self) -> bool {
        use FailureKind::*;
        matches!(self, NewtonDiverged | CouplingDiverged | LeftFluid | MembraneCrossed | AxisFold | Jump | NotFinite | Petsc)
    }
}

impl Error {
    /// Exit code of SPEC §5: 2 for bad input, 3 for a failed solve.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Input(_) => 2,
            Error::Solve(_) | Error::Failed(..) => 3,
        }
    }

    /// The kind of a failure ("solver" for one not told apart); None for bad input.
    pub fn kind_name(&self) -> Option<&'static str> {
        match self {
            Error::Input(_) => None,
            Error::Solve(_) => Some("solver"),
            Error::Failed(k, _) => Some(k.name()),
        }
    }

    /// Whether an adaptive run may retry the failed step at a smaller Δt.
    pub fn retryable(&self) -> bool {
        match self {
            Error::Input(_) => false,
            Error::Solve(_) => true,
            Error::Failed(k, _) => k.retryable(),
        }
    }

    /// The message without its prefix.
    pub fn message(&self) -> &str {
        match self {
            Error::Input(m) | Error::Solve(m) | Error::Failed(_, m) => m,
        }
    }

    /// The same failure with `context` (e.g. the step, t and Δt) before its message.
    pub fn within(self, context: &str) -> Error {
        match self {
            Error::Solve(m) => Error::Solve(format!("{context}: {m}")),
            Error::Failed(k, m) => Error::Failed(k, format!("{context}: {m}")),
            other => other,
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Input(m) => write!(f, "error: {m}"),
            Error::Solve(m) | Error::Failed(_, m) => write!(f, "solver failure: {m}"),
        }
    }
}

impl std::error::Error for Error {}

impl From<crate::petsc::PetscError> for Error {
    fn from(e: crate::petsc::PetscError) -> Self {
        Error::Failed(FailureKind::Petsc, format!("PETSc error {}: {}", e.code, e.message))
    }
}

impl From<crate::output::OutputError> for Error {
    fn from(e: crate::output::OutputError) -> Self {
        Error::Failed(FailureKind::Output, format!("output: {}", e.0))
    }
}

pub type Result<T> = std::result::Result<T, Error>;

/// Shorthand for a bad-input error.
pub fn input<T>(msg: impl Into<String>) -> Result<T> {
    Err(Error::Input(msg.into()))
}
