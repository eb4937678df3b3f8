//! Tangential spring with history and Coulomb cap (physics.md §1):
//!
//! `ξ ← P_n(ξ) + vt dt`, `ft = kt ξ + c_t vt` (force on a, vt: velocity of b relative to a at
//! the contact; `c_t = m* γt`, or by default half the normal damping coefficient, LAMMPS's
//! default — without it a sticking contact is an undamped oscillator), and if `|ft| > μ |fn|`: `ft ← μ |fn| ft/|ft|`,
//! `ξ ← (ft − c_t vt)/kt` (the spring slides, so that the cap holds exactly).
//!
//! `P_n` brings ξ into the current tangent plane by removing its normal component: a
//! first-order rotation, as LAMMPS's gran/hooke/history does (the magnitude lost is of
//! second order in the rotation of the contact normal over one step).

use super::{DampingCoef, Pair, TangentialLaw, Touch};
use crate::particles::V3;

/// The tangential law.
#[derive(Debug, Clone, Copy)]
pub struct CoulombSpring {
    /// Tangential stiffness, N/m.
    pub kt: f64,
    /// Tangential damping coefficient as a function of m*.
    pub damping: DampingCoef,
    /// Friction coefficient.
    pub mu: f64,
}

impl TangentialLaw for CoulombSpring {
    type History = V3;
    const ACTIVE: bool = true;
    const USES_RADIUS: bool = false;

    #[inline(always)]
    fn force(&self, h: &mut V3, n: &V3, vt: &V3, fn_: f64, t: &Touch, dt: f64) -> V3 {
        let xi = *h - n * n.dot(h) + vt * dt;
        let ct = self.damping.at(t.pair.meff);
        let ft = xi * self.kt + vt * ct;
        let cap = self.mu * fn_.abs();
        let f2 = ft.norm_squared();
        if f2 > cap * cap {
            let ft = ft * (cap / f2.sqrt());
            *h = if self.kt > 0.0 {
                (ft - vt * ct) / self.kt
            } else {
                V3::zeros()
            };
            ft
        } else {
            *h = xi;
            ft
        }
    }

    fn energy(&self, h: &V3, _: &Touch) -> f64 {
        0.5 * self.kt * h.norm_squared()
    }
    fn history_vector(h: &V3) -> V3 {
        *h
    }
    fn with_mu(&self, mu: f64) -> Self {
        Self { mu, ..*self }
    }
    fn damping_coefficient(&self, pair: &Pair) -> f64 {
        self.damping.at(pair.meff)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sticks_below_and_slides_at_the_coulomb_threshold() {
        let law = CoulombSpring {
            kt: 100.0,
            damping: DampingCoef::Rate(0.0),
            mu: 0.5,
        };
        let n = V3::new(0.0, 0.0, 1.0);
        let vt = V3::new(1e-3, 0.0, 0.0);
        let mut h = V3::zeros();
        let fn_ = 1.0;
        let dt = 1e-3;
        let unit = Touch {
            overlap: 0.0,
            pair: Pair {
                meff: 1.0,
                reff: 0.0,
            },
        };
        // Sticking: ft grows linearly, kt × accumulated displacement.
        for k in 1..=4 {
            let ft = law.force(&mut h, &n, &vt, fn_, &unit, dt);
            assert!((ft.x - 100.0 * 1e-6 * k as f64).abs() < 1e-15);
        }
        // Drive far: the force saturates at μ fn and the spring length follows.
        for _ in 0..10_000 {
            law.force(&mut h, &n, &vt, fn_, &unit, dt);
        }
        let ft = law.force(&mut h, &n, &vt, fn_, &unit, dt);
        assert!((ft.norm() - 0.5).abs() < 1e-12);
        assert!((h.norm() * 100.0 - 0.5).abs() < 1e-12);
        // The normal part of a stale history is removed.
        let mut h2 = V3::new(0.0, 0.0, 1e-4);
        let ft = law.force(&mut h2, &n, &V3::zeros(), fn_, &unit, dt);
        assert_eq!(ft, V3::zeros());
    }
}
