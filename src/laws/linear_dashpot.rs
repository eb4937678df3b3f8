//! Linear spring–dashpot normal force (physics.md §1; the paper's MD model, §2):
//!
//! `fn = kn (−δn) − c vn`, with `c = 2 ζ √(kn m*)`, `ζ = −ln e / √(π² + ln² e)` when a
//! restitution coefficient e is given, or `c = m* γn` when a damping rate γn is given (the
//! LAMMPS granular convention). With `clamp`, fn is never negative (damping cannot make a dry
//! contact attractive); LAMMPS's gran/hooke/history does not clamp.

use super::{DampingCoef as Coef, NormalLaw, Pair, Touch};

/// How the normal damping is given.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Damping {
    /// Restitution coefficient e: c = 2ζ√(kn m*), ζ = −ln e / √(π² + ln² e).
    Restitution(f64),
    /// Rate γn (1/s): c = m* γn.
    Rate(f64),
}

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
    /// Stiffness `kn` (N/m), the damping, and whether fn is clamped at zero.
    pub fn new(kn: f64, damping: Damping, clamp: bool) -> Self {
        let coef = match damping {
            Damping::Restitution(e) => Coef::Sqrt(2.0 * damping_ratio(e) * kn.sqrt()),
            Damping::Rate(g) => Coef::Rate(g),
        };
        Self { kn, coef, clamp }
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
    const USES_RADIUS: bool = false;
    const NAME: &'static str = "linear spring-dashpot";

    #[inline(always)]
    fn force(&self, t: &Touch, vn: f64) -> f64 {
        let f = self.kn * t.overlap - self.damping(t.pair.meff) * vn;
        if self.clamp {
            f.max(0.0)
        } else {
            f
        }
    }
    #[inline(always)]
    fn damping_force(&self, vn: f64, pair: &Pair) -> f64 {
        -self.damping(pair.meff) * vn
    }
    fn energy(&self, t: &Touch) -> f64 {
        0.5 * self.kn * t.overlap * t.overlap
    }
    /// `tc = π / √(kn / m*)`, the half period of the undamped spring.
    fn contact_time(&self, pair: &Pair) -> f64 {
        std::f64::consts::PI / (self.kn / pair.meff).sqrt()
    }
    fn damping_coefficient(&self, pair: &Pair) -> f64 {
        self.damping(pair.meff)
    }
    fn stiffness(&self, _: &Pair) -> f64 {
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
