//! Contact laws, one slot per effect and one file per law (design.md):
//! - normal: [`linear_dashpot::LinearDashpot`] (physics.md §1);
//! - tangential: [`coulomb_spring::CoulombSpring`] (spring with history, Coulomb cap) or
//!   [`Off`] (frictionless: no history, no code in the kernel);
//! - cohesion: comes with the wet-media issue, as a third slot.
//!
//! The kernel (`md::kernel`) is generic over the slots, so a disabled slot compiles to
//! nothing and its per-contact history is `()`. The compiled combinations are listed in
//! [`combos`].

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
    /// Normal stiffness (for the wall servo).
    fn stiffness(&self) -> f64;
}

/// Tangential slot: a per-contact history and a tangential force.
pub trait TangentialLaw: Copy + Send + Sync + 'static {
    /// Per-contact history (`()` when the slot is off).
    type History: Copy + Default + Send + Sync + PartialEq + std::fmt::Debug + 'static;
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
    /// A history from a stored vector.
    fn history_from(v: V3) -> Self::History;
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
    fn history_from(_: V3) {}
    fn with_mu(&self, _: f64) -> Self {
        Off
    }
}
