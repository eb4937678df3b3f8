//! [`Comm`] over MPI (rsmpi).

use super::Comm;
use crate::exact::ExactSum;
use mpi::collective::SystemOperation;
use mpi::datatype::{Equivalence, Partition, PartitionMut};
use mpi::request::{Request, Scope};
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use mpi::Count;

/// The world communicator.
pub struct MpiComm {
    /// The communicator.
    pub world: SimpleCommunicator,
    /// Wait for messages by testing and yielding the core instead of spinning: set when the
    /// ranks on this node outnumber its cores (an oversubscribed run, e.g. 4 ranks on a
    /// 2-core workstation), where a spinning rank would hold the core its partner needs.
    pub polite: bool,
}

// SAFETY: Open MPI's `MPI_Comm` is a pointer, so rsmpi's communicator is not `Sync` there
// (MPICH's is an `int`, and it is). The job shares `&MpiComm` with the pool thread that runs
// it (`pool.install`), and only that thread calls MPI, one call at a time, as with MPICH.
unsafe impl Sync for MpiComm {}

impl MpiComm {
    /// Wraps the world communicator; waits politely when the node is oversubscribed.
    pub fn new(world: SimpleCommunicator) -> Self {
        let local = world.split_shared(0).size() as usize;
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        Self {
            world,
            polite: local > cores,
        }
    }

    fn finish<'a, D: ?Sized, S: Scope<'a>>(&self, req: Request<'a, D, S>) {
        if !self.polite {
            req.wait();
            return;
        }
        let mut req = req;
        let mut spins = 0u32;
        loop {
            match req.test() {
                Ok(_) => return,
                Err(r) => req = r,
            }
            spins += 1;
            if spins < 64 {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
    }

    fn all_reduce<T: Equivalence + Copy>(&self, send: &[T], recv: &mut [T], op: SystemOperation) {
        mpi::request::scope(|scope| {
            let req = self.world.immediate_all_reduce_into(scope, send, recv, op);
            self.finish(req);
        });
    }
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
        self.all_reduce(&send[..], &mut recv[..], SystemOperation::sum());
        for (k, a) in acc.iter_mut().enumerate() {
            let s = &recv[k * (n + 1)..(k + 1) * (n + 1)];
            *a = ExactSum::from_limbs(&s[..n], s[n] != 0);
        }
    }
    fn max_f64(&self, x: f64) -> f64 {
        if self.size() == 1 {
            return x;
        }
        let mut y = [0.0f64];
        self.all_reduce(&[x], &mut y, SystemOperation::max());
        y[0]
    }
    fn sum_u64(&self, x: &mut [u64]) {
        if self.size() == 1 {
            return;
        }
        let send = x.to_vec();
        self.all_reduce(&send[..], x, SystemOperation::sum());
    }
    fn barrier(&self) {
        if self.size() > 1 {
            mpi::request::scope(|_| self.finish(self.world.immediate_barrier()));
        }
    }
    fn max_f64s(&self, x: &mut [f64]) {
        if self.size() == 1 {
            return;
        }
        let send = x.to_vec();
        self.all_reduce(&send[..], x, SystemOperation::max());
    }
    fn all_to_all(&self, send: &[Vec<u64>]) -> Vec<Vec<u64>> {
        let n = self.size();
        assert_eq!(send.len(), n);
        if n == 1 {
            return send.to_vec();
        }
        let counts: Vec<Count> = send.iter().map(|v| v.len() as Count).collect();
        let mut rcounts: Vec<Count> = vec![0; n];
        self.world.all_to_all_into(&counts[..], &mut rcounts[..]);
        let displs = offsets(&counts);
        let rdispls = offsets(&rcounts);
        let flat: Vec<u64> = send.concat();
        let total = rcounts.iter().map(|&c| c as usize).sum();
        let mut recv = vec![0u64; total];
        {
            let sp = Partition::new(&flat[..], &counts[..], &displs[..]);
            let mut rp = PartitionMut::new(&mut recv[..], &rcounts[..], &rdispls[..]);
            self.world.all_to_all_varcount_into(&sp, &mut rp);
        }
        (0..n)
            .map(|r| {
                let s = rdispls[r] as usize;
                recv[s..s + rcounts[r] as usize].to_vec()
            })
            .collect()
    }
    fn exchange_f64(&self, sends: &[(usize, &[f64])], recvs: &mut [(usize, &mut [f64])]) {
        mpi::request::scope(|scope| {
            let mut reqs = Vec::with_capacity(sends.len() + recvs.len());
            for (r, buf) in recvs.iter_mut() {
                reqs.push(
                    self.world
                        .process_at_rank(*r as i32)
                        .immediate_receive_into_with_tag(scope, &mut buf[..], 7),
                );
            }
            for (r, buf) in sends {
                reqs.push(
                    self.world
                        .process_at_rank(*r as i32)
                        .immediate_send_with_tag(scope, &buf[..], 7),
                );
            }
            for q in reqs {
                self.finish(q);
            }
        });
    }
}

fn offsets(counts: &[Count]) -> Vec<Count> {
    let mut d = Vec::with_capacity(counts.len());
    let mut s = 0;
    for &c in counts {
        d.push(s);
        s += c;
    }
    d
}
