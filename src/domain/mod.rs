//! The simulation box and the communication interface.
//!
//! Physics code talks to other ranks only through [`Comm`]: global reductions now, halo
//! exchange and migration with the domain-decomposition issue. [`Serial`] runs everything in
//! one process (unit tests); `mpi_comm::MpiComm` is the real thing. Nothing outside this
//! module and `io` imports `mpi`.

pub mod mpi_comm;

use crate::exact::ExactSum;
use crate::particles::V3;

/// The box: corners and periodic axes. On a wall axis, `lo`/`hi` are the wall positions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimBox {
    /// Lower corner, m.
    pub lo: V3,
    /// Upper corner, m.
    pub hi: V3,
    /// Periodic axes.
    pub periodic: [bool; 3],
}

impl SimBox {
    /// Edge lengths.
    pub fn len(&self) -> V3 {
        self.hi - self.lo
    }
    /// Volume.
    pub fn volume(&self) -> f64 {
        let l = self.len();
        l.x * l.y * l.z
    }
    /// Image counts of a position along periodic axes: x = wrapped + k L.
    #[inline]
    pub fn image(&self, x: &V3) -> [i32; 3] {
        let l = self.len();
        let mut k = [0i32; 3];
        for a in 0..3 {
            if self.periodic[a] {
                k[a] = ((x[a] - self.lo[a]) / l[a]).floor() as i32;
            }
        }
        k
    }
    /// The position brought into the box along periodic axes.
    #[inline]
    pub fn wrap(&self, x: &V3) -> V3 {
        let k = self.image(x);
        let l = self.len();
        V3::new(
            x.x - k[0] as f64 * l.x,
            x.y - k[1] as f64 * l.y,
            x.z - k[2] as f64 * l.z,
        )
    }
}

/// Wall index convention in contact output: wall `w` (0 = x lo, 1 = x hi, 2 = y lo,
/// 3 = y hi, 4 = z lo, 5 = z hi) has the partner id `u64::MAX - w`.
pub fn wall_id(w: usize) -> u64 {
    u64::MAX - w as u64
}

/// The collective operations the physics needs. All are collective: every rank calls them
/// in the same order.
pub trait Comm {
    /// This rank.
    fn rank(&self) -> usize;
    /// Number of ranks.
    fn size(&self) -> usize;
    /// Exact global sums, in place.
    fn sum_exact(&self, acc: &mut [ExactSum]);
    /// Global maximum.
    fn max_f64(&self, x: f64) -> f64;
    /// Global integer sums, in place.
    fn sum_u64(&self, x: &mut [u64]);
    /// Waits for every rank.
    fn barrier(&self);
}

/// One process, no messages.
#[derive(Debug, Clone, Copy, Default)]
pub struct Serial;

impl Comm for Serial {
    fn rank(&self) -> usize {
        0
    }
    fn size(&self) -> usize {
        1
    }
    fn sum_exact(&self, _: &mut [ExactSum]) {}
    fn max_f64(&self, x: f64) -> f64 {
        x
    }
    fn sum_u64(&self, _: &mut [u64]) {}
    fn barrier(&self) {}
}
