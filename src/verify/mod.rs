//! Verification studies that need their own set-up (manufactured solutions, variable viscosity).

pub mod mms;
pub mod viscous;
