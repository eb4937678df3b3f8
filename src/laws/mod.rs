//! Contact laws, one slot per effect and one file per law (design.md):
//! - normal: [`linear_dashpot::LinearDashpot`] (physics.md §1);
//! - tangential: [`coulomb_spring::CoulombSpring`] (spring with history, Coulomb cap) or
//!   [`Off`] (frictionless: no history, no code in the kernel);
//! - cohesion: [`capillary::Capillary`] (liquid bridges, physics.md §3) or [`Off`] (dry: no
//!   bridge data on the contacts, no capillary code in the kernel, no wider halo).
//!
//! The kernel (`md::kernel`) is generic over the slots, so a disabled slot compiles to
//! nothing and its per-contact history is `()`. The compiled combinations are listed in
//! [`combos`].

pub mod capillary;
pub mod combos;
pub mod coulomb_spring;
pub mod linear_dashpot;

use crate::particles::V3;

/// A viscous damping coefficient as a function of the reduced mass m*.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DampingCoef {
    /// c = factor × √(m*) (from a restitution coefficient: factor = 2ζ√kn).
    Sqrt(f64),
    /// c = rate × m* (the LAMMPS granular convention, rate in 1/s).
    Rate(f64),
}

impl DampingCoef {
    /// c for a reduced mass.
    #[inline(always)]
    pub fn at(&self, meff: f64) -> f64 {
        match *self {
            DampingCoef::Sqrt(f) => f * meff.sqrt(),
            DampingCoef::Rate(g) => g * meff,
        }
    }

    /// The same law scaled by `k`.
    pub fn scaled(&self, k: f64) -> Self {
        match *self {
            DampingCoef::Sqrt(f) => DampingCoef::Sqrt(k * f),
            DampingCoef::Rate(g) => DampingCoef::Rate(k * g),
        }
    }
}

/// Normal slot: the compressive normal force of a contact.
pub trait NormalLaw: Copy + Send + Sync + 'static {
    /// Compressive normal force (fn > 0 repulsive) for an overlap `overlap = -δn > 0`, the
    /// normal relative velocity `vn` of b with respect to a along n (a → b; vn < 0 when
    /// approaching) and the reduced mass `meff`.
    fn force(&self, overlap: f64, vn: f64, meff: f64) -> f64;
    /// Elastic energy stored at `overlap`.
    fn energy(&self, overlap: f64) -> f64;
    /// The viscous part alone, for a bond across a gap (no overlap): `−c(m*) vn`.
    fn damping_force(&self, vn: f64, meff: f64) -> f64;
    /// Normal stiffness (for the wall servo).
    fn stiffness(&self) -> f64;
}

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

/// The history of a pair: the tangential slot's and the cohesion slot's. With both slots off
/// it is zero-sized; with cohesion off it is the tangential history alone.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PairHist<A, B> {
    /// Tangential spring.
    pub t: A,
    /// Liquid bridge.
    pub c: B,
}

impl<A: History, B: History> History for PairHist<A, B> {
    const WORDS: usize = A::WORDS + B::WORDS;
    fn encode(&self, out: &mut Vec<u64>) {
        self.t.encode(out);
        self.c.encode(out);
    }
    fn decode(w: &[u64]) -> Self {
        Self {
            t: A::decode(&w[..A::WORDS]),
            c: B::decode(&w[A::WORDS..]),
        }
    }
}

/// Tangential slot: a per-contact history and a tangential force.
pub trait TangentialLaw: Copy + Send + Sync + 'static {
    /// Per-contact history (`()` when the slot is off).
    type History: History;
    /// Whether the slot does anything.
    const ACTIVE: bool;
    /// Tangential force on a, given the history, the unit normal n (a → b), the tangential
    /// relative velocity `vt` of b with respect to a at the contact point, the compressive
    /// normal force `fn_` (for the Coulomb cap), the reduced mass and the time step.
    fn force(&self, h: &mut Self::History, n: &V3, vt: &V3, fn_: f64, meff: f64, dt: f64) -> V3;
    /// Elastic energy stored in the history.
    fn energy(&self, h: &Self::History) -> f64;
    /// The history as a vector (zero when off), for output.
    fn history_vector(h: &Self::History) -> V3;
    /// The same law with another friction coefficient (walls have their own).
    fn with_mu(&self, mu: f64) -> Self;
}

/// A disabled slot: zero-sized, no history, no force.
#[derive(Debug, Clone, Copy, Default)]
pub struct Off;

impl TangentialLaw for Off {
    type History = ();
    const ACTIVE: bool = false;
    #[inline(always)]
    fn force(&self, _: &mut (), _: &V3, _: &V3, _: f64, _: f64, _: f64) -> V3 {
        V3::zeros()
    }
    fn energy(&self, _: &()) -> f64 {
        0.0
    }
    fn history_vector(_: &()) -> V3 {
        V3::zeros()
    }
    fn with_mu(&self, _: f64) -> Self {
        Off
    }
}

/// Cohesion slot: an attractive normal force carried by a per-pair bond (a liquid bridge),
/// which may act across a gap. The repulsive normal force and the friction are the other
/// slots' business; the kernel adds this force to theirs (physics.md §3: `fn = fn_r + fn_c`).
///
/// The liquid a bridge holds is counted in integer quanta (see [`capillary`]), so that the
/// total liquid is conserved exactly, whatever the order of the sums.
pub trait CohesionLaw: Copy + Send + Sync + 'static {
    /// Per-pair history (`()` when the slot is off).
    type History: History;
    /// Whether the slot does anything.
    const ACTIVE: bool;
    /// How far beyond contact (gap, m) the bond of `h` still acts: its rupture distance when
    /// bonded, 0 otherwise.
    fn reach(h: &Self::History) -> f64;
    /// Called when the two particles touch: forms the bond (when bonds may form).
    fn bond(&self, h: &mut Self::History);
    /// Called when the pair stops interacting (gap beyond the reach): the bond breaks; what
    /// it held stays on the pair until the liquid pass collects it.
    fn release(h: &mut Self::History);
    /// Attractive (tensile) force magnitude, N (≥ 0), at gap `gap` for radii `ra`, `rb`.
    fn force(&self, h: &Self::History, gap: f64, ra: f64, rb: f64) -> f64;
    /// Whether the bond is formed.
    fn bonded(h: &Self::History) -> bool;
    /// Liquid held, in quanta.
    fn quanta(h: &Self::History) -> u64;
    /// Sets the liquid held (quanta), with what depends on it (decay length, rupture distance).
    fn set_quanta(&self, h: &mut Self::History, q: u64, ra: f64, rb: f64);
    /// Volume of one quantum, m³.
    fn quantum(&self) -> f64;
    /// Starts the wet physics: a quantum of `quantum` m³, and bonds form from now on.
    fn start(&mut self, quantum: f64);
    /// Whether bonds form (the liquid has been distributed).
    fn started(&self) -> bool;
    /// Weight of a pair in the distribution of liquid.
    fn weight(ra: f64, rb: f64) -> f64;
    /// Rupture distance of a bridge of `v` m³, m.
    fn rupture_distance(&self, v: f64) -> f64;
    /// The adhesion coefficient κ (adhesion in contact is κ √(Ri Rj)), N/m.
    fn kappa(&self) -> f64;
}

impl CohesionLaw for Off {
    type History = ();
    const ACTIVE: bool = false;
    #[inline(always)]
    fn reach(_: &()) -> f64 {
        0.0
    }
    #[inline(always)]
    fn bond(&self, _: &mut ()) {}
    #[inline(always)]
    fn release(_: &mut ()) {}
    #[inline(always)]
    fn force(&self, _: &(), _: f64, _: f64, _: f64) -> f64 {
        0.0
    }
    fn bonded(_: &()) -> bool {
        false
    }
    fn quanta(_: &()) -> u64 {
        0
    }
    fn set_quanta(&self, _: &mut (), _: u64, _: f64, _: f64) {}
    fn quantum(&self) -> f64 {
        0.0
    }
    fn start(&mut self, _: f64) {}
    fn started(&self) -> bool {
        false
    }
    fn weight(_: f64, _: f64) -> f64 {
        0.0
    }
    fn rupture_distance(&self, _: f64) -> f64 {
        0.0
    }
    fn kappa(&self) -> f64 {
        0.0
    }
}
