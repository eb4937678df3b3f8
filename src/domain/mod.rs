//! The simulation box, the domain decomposition and the communication interface.
//!
//! Physics code talks to other ranks only through [`Comm`]: exact global reductions, an
//! all-to-all of words (migration, ghost creation, load balance) and a point-to-point
//! exchange of numbers (the halo refresh of every step). [`Serial`] runs everything in one
//! process (unit tests); `mpi_comm::MpiComm` is the real thing. Nothing outside this module,
//! `io` and `app` imports `mpi`.
//!
//! - [`decomp`]: recursive coordinate bisection of the box into one domain per rank;
//! - [`halo`]: migration of owned particles, ghost creation and the per-step ghost refresh.

pub mod decomp;
pub mod halo;
pub mod mpi_comm;

use crate::exact::ExactSum;
use crate::particles::V3;

/// A per-contact history: plain data that travels with migrating particles as `WORDS`
/// 64-bit words (bit-exact, so that a contact continues with the same bits on any rank).
pub trait History: Copy + Default + Send + Sync + PartialEq + std::fmt::Debug + 'static {
    /// Number of words.
    const WORDS: usize;
    /// Appends the words.
    fn encode(&self, out: &mut Vec<u64>);
    /// Reads the words back (`w.len() == WORDS`).
    fn decode(w: &[u64]) -> Self;
}

impl History for () {
    const WORDS: usize = 0;
    fn encode(&self, _: &mut Vec<u64>) {}
    fn decode(_: &[u64]) {}
}

impl History for V3 {
    const WORDS: usize = 3;
    fn encode(&self, out: &mut Vec<u64>) {
        out.extend(self.iter().map(|c| c.to_bits()));
    }
    fn decode(w: &[u64]) -> Self {
        V3::new(
            f64::from_bits(w[0]),
            f64::from_bits(w[1]),
            f64::from_bits(w[2]),
        )
    }
}

/// A flag (whether a pair touched at the last step, carried with its history).
impl History for bool {
    const WORDS: usize = 1;
    fn encode(&self, out: &mut Vec<u64>) {
        out.push(*self as u64);
    }
    fn decode(w: &[u64]) -> Self {
        w[0] != 0
    }
}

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
    /// Element-wise global maxima, in place.
    fn max_f64s(&self, x: &mut [f64]);
    /// All-to-all of words: `send[r]` goes to rank r; returns what each rank sent here.
    fn all_to_all(&self, send: &[Vec<u64>]) -> Vec<Vec<u64>>;
    /// Point-to-point exchange with known sizes: each `(rank, data)` of `sends` goes to that
    /// rank, each `(rank, buffer)` of `recvs` is filled from it. Every rank calls it at the
    /// same point; a rank exchanges only with the ranks it lists.
    fn exchange_f64(&self, sends: &[(usize, &[f64])], recvs: &mut [(usize, &mut [f64])]);
    /// What every rank gives (all-gather, through [`Comm::all_to_all`]).
    fn all_gather(&self, x: &[u64]) -> Vec<Vec<u64>> {
        let send = vec![x.to_vec(); self.size()];
        self.all_to_all(&send)
    }
    /// Rank `from`'s `text`, on every rank (collective; for short texts: a word a byte).
    fn text_from(&self, text: &str, from: usize) -> String {
        if self.size() == 1 {
            return text.to_string();
        }
        let words: Vec<u64> = text.bytes().map(u64::from).collect();
        let all = self.all_gather(&words);
        let bytes: Vec<u8> = all
            .get(from)
            .map(|w| w.iter().map(|&b| b as u8).collect())
            .unwrap_or_default();
        String::from_utf8_lossy(&bytes).into_owned()
    }
    /// The lowest rank where `flag` holds, if any (collective).
    fn first_rank_with(&self, flag: bool) -> Option<usize> {
        let v = self.max_f64(if flag {
            -(self.rank() as f64)
        } else {
            f64::NEG_INFINITY
        });
        (v > f64::NEG_INFINITY).then(|| (-v) as usize)
    }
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
    fn max_f64s(&self, _: &mut [f64]) {}
    fn all_to_all(&self, send: &[Vec<u64>]) -> Vec<Vec<u64>> {
        assert_eq!(send.len(), 1, "Serial: one rank");
        send.to_vec()
    }
    fn exchange_f64(&self, sends: &[(usize, &[f64])], recvs: &mut [(usize, &mut [f64])]) {
        assert!(
            sends.is_empty() && recvs.is_empty(),
            "Serial: no other rank to exchange with"
        );
    }
}
