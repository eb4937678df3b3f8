//! Linear spring–dashpot normal force (physics.md §1; the paper's MD model, §2):
//!
//! `fn = kn (−δn) − c vn`, with `c = 2 ζ √(kn m*)`, `ζ = −ln e / √(π² + ln² e)` when a
//! restitution coefficient e is given, or `c = m* γn` when a damping rate γn is given (the
//! LAMMPS granular convention). With `clamp`, fn is never negative (damping cannot make a dry
//! contact attractive); LAMMPS's gran/hooke/history does not clamp.

use super::{DampingCoef as Coef, NormalLaw};
use crate::config::{Damping, Material};

/// The normal law.
#[derive(Debug, Clone, Copy)]
pub struct LinearDashpot {
    kn: f64,
    coef: Coef,
    clamp: bool,
}

/// Damping ratio ζ of a restitution coefficient e.
pub fn damping_ratio(e: f64) -> f64 {
    if e >= 1.0 {
        0.0
    } else {
        let l = e.ln();
        -l / (std::f64::consts::PI.powi(2) + l * l).sqrt()
    }
}

impl LinearDashpot {
    /// From the material.
    pub fn new(m: &Material) -> Self {
        let coef = match m.damping {
            Damping::Restitution(e) => Coef::Sqrt(2.0 * damping_ratio(e) * m.kn.sqrt()),
            Damping::Rate(g) => Coef::Rate(g),
        };
        Self {
            kn: m.kn,
            coef,
            clamp: m.normal_clamp,
        }
    }

    /// Damping coefficient c for a reduced mass.
    #[inline(always)]
    pub fn damping(&self, meff: f64) -> f64 {
        self.coef.at(meff)
    }

    /// The damping law, c as a function of m*.
    pub fn damping_coef(&self) -> Coef {
        self.coef
    }
}

impl NormalLaw for LinearDashpot {
    #[inline(always)]
    fn force(&self, overlap: f64, vn: f64, meff: f64) -> f64 {
        let f = self.kn * overlap - self.damping(meff) * vn;
        if self.clamp {
            f.max(0.0)
        } else {
            f
        }
    }
    #[inline(always)]
    fn damping_force(&self, vn: f64, meff: f64) -> f64 {
        -self.damping(meff) * vn
    }
    fn energy(&self, overlap: f64) -> f64 {
        0.5 * self.kn * overlap * overlap
    }
    fn stiffness(&self) -> f64 {
        self.kn
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn damping_ratio_limits() {
        assert_eq!(damping_ratio(1.0), 0.0);
        assert!((damping_ratio(1e-12) - 1.0).abs() < 0.02);
        // e = exp(-π ζ / √(1 − ζ²)) inverts it.
        let z = damping_ratio(0.5);
        let e = (-std::f64::consts::PI * z / (1.0 - z * z).sqrt()).exp();
        assert!((e - 0.5).abs() < 1e-12);
    }
}
