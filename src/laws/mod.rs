//! Contact laws, one slot per effect and one file per law (design.md):
//! - normal: [`linear_dashpot::LinearDashpot`] (physics.md §1) or [`hertz_mindlin::Hertz`]
//!   (Hertz with viscoelastic damping, the normal half of the Hertz–Mindlin model, whose
//!   material [`hertz_mindlin::HertzMindlin`] lives in the same file);
//! - tangential: [`coulomb_spring::CoulombSpring`] (spring with history, Coulomb cap), with
//!   the Hertz law [`mindlin::Mindlin`] (the same with a stiffness that follows the contact),
//!   or [`Off`] (frictionless: no history, no code in the kernel);
//! - cohesion: [`capillary::Capillary`] (liquid bridges, physics.md §3) or [`Off`] (dry: no
//!   bridge data on the contacts, no capillary code in the kernel, no wider halo).
//!
//! The kernel (`md::kernel`) is generic over the slots, so a disabled slot compiles to
//! nothing and its per-contact history is `()`. The compiled combinations are listed in
//! [`combos`].

pub mod capillary;
pub mod combos;
pub mod coulomb_spring;
pub mod hertz_mindlin;
pub mod linear_dashpot;
pub mod mindlin;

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

/// A pair of bodies as the laws see it: its reduced mass and effective radius
/// (`R* = Ra Rb / (Ra + Rb)`; for a wall contact `m* = m`, `R* = R`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pair {
    /// Reduced mass m*, kg.
    pub meff: f64,
    /// Effective radius R*, m (computed only for the laws that read it: see
    /// [`NormalLaw::USES_RADIUS`]; 0 otherwise).
    pub reff: f64,
}

/// A touching contact as the laws see it: its overlap `−δn > 0` and its pair.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Touch {
    /// Overlap `−δn`, m (> 0 in contact).
    pub overlap: f64,
    /// The pair.
    pub pair: Pair,
}

/// Normal slot: the compressive normal force of a contact, and the characteristic
/// quantities the set-up asks of it (contact time, damping, stiffness).
pub trait NormalLaw: Copy + Send + Sync + 'static {
    /// Whether the law reads the effective radius `R*` (the kernel computes it only then).
    const USES_RADIUS: bool;
    /// The law's name in the log and in `granmpi check`.
    const NAME: &'static str;
    /// Compressive normal force (fn > 0 repulsive) of a touching contact, for the normal
    /// relative velocity `vn` of b with respect to a along n (a → b; vn < 0 when
    /// approaching).
    fn force(&self, t: &Touch, vn: f64) -> f64;
    /// Elastic energy stored at the contact's overlap.
    fn energy(&self, t: &Touch) -> f64;
    /// The viscous part alone, for a bond across a gap (no overlap): `−c vn`.
    fn damping_force(&self, vn: f64, pair: &Pair) -> f64;
    /// Duration of an undamped head-on collision of `pair` (a nonlinear law: at its reference
    /// impact): the time step is a fraction of it.
    fn contact_time(&self, pair: &Pair) -> f64;
    /// Normal damping coefficient of `pair`, N·s/m (a nonlinear law: at the largest overlap
    /// of its reference impact): the explicit step must resolve `c dt / m*`.
    fn damping_coefficient(&self, pair: &Pair) -> f64;
    /// Normal stiffness of `pair`, N/m (a nonlinear law: at the largest overlap of its
    /// reference impact): what a servo wall feels per contact.
    fn stiffness(&self, pair: &Pair) -> f64;
}

pub use crate::domain::History;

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
    /// Whether the law reads the contact's effective radius (see [`NormalLaw::USES_RADIUS`]).
    const USES_RADIUS: bool;
    /// Tangential force on a, given the history, the unit normal n (a → b), the tangential
    /// relative velocity `vt` of b with respect to a at the contact point, the compressive
    /// normal force `fn_` (for the Coulomb cap), the contact and the time step.
    fn force(&self, h: &mut Self::History, n: &V3, vt: &V3, fn_: f64, t: &Touch, dt: f64) -> V3;
    /// Elastic energy stored in the history.
    fn energy(&self, h: &Self::History, t: &Touch) -> f64;
    /// The history as a vector (zero when off), for output.
    fn history_vector(h: &Self::History) -> V3;
    /// The same law with another friction coefficient (walls have their own).
    fn with_mu(&self, mu: f64) -> Self;
    /// Tangential damping coefficient of `pair`, N·s/m (see
    /// [`NormalLaw::damping_coefficient`]; 0 when off).
    fn damping_coefficient(&self, pair: &Pair) -> f64;
}

/// A disabled slot: zero-sized, no history, no force.
#[derive(Debug, Clone, Copy, Default)]
pub struct Off;

impl TangentialLaw for Off {
    type History = ();
    const ACTIVE: bool = false;
    const USES_RADIUS: bool = false;
    #[inline(always)]
    fn force(&self, _: &mut (), _: &V3, _: &V3, _: f64, _: &Touch, _: f64) -> V3 {
        V3::zeros()
    }
    fn energy(&self, _: &(), _: &Touch) -> f64 {
        0.0
    }
    fn history_vector(_: &()) -> V3 {
        V3::zeros()
    }
    fn with_mu(&self, _: f64) -> Self {
        Off
    }
    fn damping_coefficient(&self, _: &Pair) -> f64 {
        0.0
    }
}

/// Cohesion slot: an attractive normal force carried by a per-pair bond, which may act
/// across a gap. The repulsive normal force and the friction are the other slots'
/// business; the kernel adds this force to theirs (physics.md §3: `fn = fn_r + fn_c`).
///
/// What every cohesion law needs is here (its reach, when a bond forms and breaks, its
/// force); the liquid a bond may hold is a slot of its own, [`CohesionLaw::Liquid`]
/// ([`Off`] for a law whose bonds hold none).
pub trait CohesionLaw: Copy + Send + Sync + 'static {
    /// Per-pair history (`()` when the slot is off).
    type History: History;
    /// Whether the slot does anything.
    const ACTIVE: bool;
    /// The liquid the bonds hold, and its bookkeeping ([`Off`]: none, and no code).
    type Liquid: LiquidLaw<Self::History>;
    /// The law's name in the log.
    const NAME: &'static str;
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
    /// The adhesion coefficient κ: the adhesion of a bond in contact is κ √(Ri Rj), and the
    /// force scale of the results κ R_max, N/m.
    fn kappa(&self) -> f64;
    /// The liquid slot.
    fn liquid(&self) -> &Self::Liquid;
    /// The liquid slot, to start it.
    fn liquid_mut(&mut self) -> &mut Self::Liquid;
}

/// The liquid slot of a cohesion law: the liquid its bonds (histories `H`) hold, counted in
/// integer quanta (see [`capillary`]), so that the total is conserved exactly, whatever the
/// order of the sums; and what its distribution and its migration at the rebuilds need.
pub trait LiquidLaw<H>: Copy + Send + Sync + 'static {
    /// Whether the slot does anything (the liquid pass, the held liquid of the particles).
    const ACTIVE: bool;
    /// Liquid held, in quanta.
    fn quanta(h: &H) -> u64;
    /// Sets the liquid held (quanta), with what depends on it (decay length, rupture distance).
    fn set_quanta(&self, h: &mut H, q: u64, ra: f64, rb: f64);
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
}

impl CohesionLaw for Off {
    type History = ();
    const ACTIVE: bool = false;
    type Liquid = Off;
    const NAME: &'static str = "dry";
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
    fn kappa(&self) -> f64 {
        0.0
    }
    fn liquid(&self) -> &Off {
        self
    }
    fn liquid_mut(&mut self) -> &mut Off {
        self
    }
}

impl<H> LiquidLaw<H> for Off {
    const ACTIVE: bool = false;
    fn quanta(_: &H) -> u64 {
        0
    }
    fn set_quanta(&self, _: &mut H, _: u64, _: f64, _: f64) {}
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
}
