//! [`Comm`] over MPI (rsmpi).

use super::Comm;
use crate::exact::ExactSum;
use mpi::collective::SystemOperation;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;

/// The world communicator.
pub struct MpiComm {
    /// The communicator.
    pub world: SimpleCommunicator,
}

impl Comm for MpiComm {
    fn rank(&self) -> usize {
        self.world.rank() as usize
    }
    fn size(&self) -> usize {
        self.world.size() as usize
    }
    fn sum_exact(&self, acc: &mut [ExactSum]) {
        if self.size() == 1 {
            return;
        }
        let n = acc.first().map(|a| a.limbs().len()).unwrap_or(0);
        let mut send: Vec<i64> = Vec::with_capacity(acc.len() * (n + 1));
        for a in acc.iter() {
            send.extend_from_slice(a.limbs());
            send.push(a.has_non_finite() as i64);
        }
        let mut recv = vec![0i64; send.len()];
        self.world
            .all_reduce_into(&send[..], &mut recv[..], SystemOperation::sum());
        for (k, a) in acc.iter_mut().enumerate() {
            let s = &recv[k * (n + 1)..(k + 1) * (n + 1)];
            *a = ExactSum::from_limbs(&s[..n], s[n] != 0);
        }
    }
    fn max_f64(&self, x: f64) -> f64 {
        if self.size() == 1 {
            return x;
        }
        let mut y = 0.0f64;
        self.world
            .all_reduce_into(&x, &mut y, SystemOperation::max());
        y
    }
    fn sum_u64(&self, x: &mut [u64]) {
        if self.size() == 1 {
            return;
        }
        let send = x.to_vec();
        self.world
            .all_reduce_into(&send[..], x, SystemOperation::sum());
    }
    fn barrier(&self) {
        self.world.barrier();
    }
}
