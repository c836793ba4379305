//! Reductions over the ranks of a communicator: the crate's only `all_reduce` calls.

use mpi::collective::SystemOperation;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;

/// Sum `values` over all ranks (deterministic for a given rank count).
pub fn reduce_sum(comm: &SimpleCommunicator, values: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; values.len()];
    comm.all_reduce_into(values, &mut out[..], SystemOperation::sum());
    out
}

/// Maximum of `values` over all ranks.
pub fn reduce_max(comm: &SimpleCommunicator, values: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; values.len()];
    comm.all_reduce_into(values, &mut out[..], SystemOperation::max());
    out
}
