//! Mindlin tangential spring with history and Coulomb cap: the tangential half of the
//! Hertz–Mindlin model ([`super::hertz_mindlin`]), as LIGGGHTS's `model hertz tangential
//! history` (src/normal_model_hertz.h, src/tangential_model_history.h) and LAMMPS's
//! `pair_style granular` `tangential mindlin` with `k_t = NULL` (doc pair_granular).
//!
//! With the contact radius `a = √(R* δ)` (δ the overlap):
//!
//! - stiffness `S_t = 8 G* a` (Mindlin 1949, the no-slip solution; Di Renzo & Di Maio, Chem.
//!   Eng. Sci. 59 (2004) 525), `1/G* = 2(2 − νi)(1 + νi)/Ei + 2(2 − νj)(1 + νj)/Ej`, i.e.
//!   `G* = E / (4(2 − ν)(1 + ν))` for one material (LIGGGHTS global_properties.cpp
//!   `createGeff`; for one material `8 G* = 4G/(2 − ν)`, LAMMPS's doc);
//! - damping `c_t = 2 √(5/6) |β| √(S_t m*)`, the normal law's with `S_t` for `S_n` (LIGGGHTS's
//!   `gammat`);
//! - `ξ ← P_n(ξ) + vt dt`, `ft = S_t ξ + c_t vt` (force on a, vt the velocity of b relative to a
//!   at the contact), and if `|ft| > μ |fn|`: `ft ← μ |fn| ft/|ft|`, `ξ ← (ft − c_t vt)/S_t`,
//!   exactly as [`super::coulomb_spring`] does (the same projection `P_n` of the history into
//!   the current tangent plane, removing its normal component; the same cap of the whole
//!   force, damping included, as LAMMPS; LIGGGHTS caps the spring part and drops the damping
//!   while sliding).
//!
//! **The history is the displacement**, not the force: it is kept as it is when the stiffness
//! changes with the overlap, and the force is the current `S_t` times it (LIGGGHTS's choice,
//! and LAMMPS's `mindlin`; LAMMPS's `mindlin_rescale` scales ξ by `a/a_prev` on unloading).
//! A contact that unloads at fixed ξ thus loses tangential force, and one that loads gains
//! it; the stored energy `½ S_t |ξ|²` is not a potential of the displacements (Thornton et al.,
//! Powder Technol. 233 (2013) 30, discuss the consequences).

use super::hertz_mindlin::ReferenceImpact;
use super::{Pair, TangentialLaw, Touch};
use crate::particles::V3;

/// The tangential law.
#[derive(Debug, Clone, Copy)]
pub struct Mindlin {
    /// `8 G*`, Pa: `S_t = st a`.
    st: f64,
    /// `2 √(5/6) |β|`: `c_t = damp √(S_t m*)`.
    damp: f64,
    /// Friction coefficient.
    mu: f64,
    /// The reference impact of the characteristic damping.
    reference: ReferenceImpact,
}

impl Mindlin {
    /// From `8 G*` (Pa), the damping factor `2 √(5/6) |β|`, the friction coefficient and the
    /// reference impact (see [`super::hertz_mindlin::HertzMindlin::tangential`]).
    pub fn new(st: f64, damp: f64, mu: f64, reference: ReferenceImpact) -> Self {
        Self {
            st,
            damp,
            mu,
            reference,
        }
    }

    /// Tangential stiffness `S_t = 8 G* √(R* δ)` at overlap `overlap`, N/m.
    #[inline(always)]
    pub fn stiffness(&self, overlap: f64, pair: &Pair) -> f64 {
        self.st * (pair.reff * overlap).sqrt()
    }

    /// The friction coefficient.
    pub fn mu(&self) -> f64 {
        self.mu
    }
}

impl TangentialLaw for Mindlin {
    type History = V3;
    const ACTIVE: bool = true;
    const USES_RADIUS: bool = true;

    #[inline(always)]
    fn force(&self, h: &mut V3, n: &V3, vt: &V3, fn_: f64, t: &Touch, dt: f64) -> V3 {
        let kt = self.stiffness(t.overlap, &t.pair);
        let xi = *h - n * n.dot(h) + vt * dt;
        let ct = self.damp * (kt * t.pair.meff).sqrt();
        let ft = xi * kt + vt * ct;
        let cap = self.mu * fn_.abs();
        let f2 = ft.norm_squared();
        if f2 > cap * cap {
            let ft = ft * (cap / f2.sqrt());
            *h = if kt > 0.0 {
                (ft - vt * ct) / kt
            } else {
                V3::zeros()
            };
            ft
        } else {
            *h = xi;
            ft
        }
    }

    /// `½ S_t(δ) |ξ|²`.
    fn energy(&self, h: &V3, t: &Touch) -> f64 {
        0.5 * self.stiffness(t.overlap, &t.pair) * h.norm_squared()
    }
    fn history_vector(h: &V3) -> V3 {
        *h
    }
    fn with_mu(&self, mu: f64) -> Self {
        Self { mu, ..*self }
    }
    /// `c_t` at the largest overlap of the reference impact.
    fn damping_coefficient(&self, pair: &Pair) -> f64 {
        self.damp * (self.stiffness(self.reference.overlap(pair), pair) * pair.meff).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::laws::hertz_mindlin::HertzMindlin;
    use crate::laws::NormalLaw;

    fn material(e: f64) -> HertzMindlin {
        HertzMindlin {
            young: 1e8,
            poisson: 0.3,
            restitution: e,
            impact_velocity: 1.0,
        }
    }

    fn touch(overlap: f64) -> Touch {
        Touch {
            overlap,
            pair: Pair {
                meff: 7e-7,
                reff: 2.5e-4,
            },
        }
    }

    #[test]
    fn stiffness_and_damping_follow_the_contact() {
        let m = material(0.5);
        let law = m.tangential(0.4);
        let g = 1e8 / (4.0 * 1.7 * 1.3);
        let l = 0.5f64.ln();
        let beta = l / (l * l + std::f64::consts::PI.powi(2)).sqrt();
        let n = V3::new(0.0, 0.0, 1.0);
        for d in [1e-8, 1e-7, 1e-6] {
            let t = touch(d);
            let st = 8.0 * g * (t.pair.reff * d).sqrt();
            assert!((law.stiffness(d, &t.pair) - st).abs() <= 1e-12 * st);
            // one step from a fresh history, sticking: ft = S_t vt dt + c_t vt
            let mut h = V3::zeros();
            let vt = V3::new(1e-4, -2e-4, 0.0);
            let ct = -2.0 * (5.0f64 / 6.0).sqrt() * beta * (st * t.pair.meff).sqrt();
            let ft = law.force(&mut h, &n, &vt, 1.0, &t, 1e-6);
            let want = vt * (st * 1e-6 + ct);
            assert!((ft - want).norm() <= 1e-12 * want.norm(), "δ = {d}");
            assert_eq!(h, vt * 1e-6);
        }
        // the characteristic damping is c_t at δ_max of the reference impact
        let p = touch(0.0).pair;
        let dmax = m.reference().overlap(&p);
        let st = law.stiffness(dmax, &p);
        let ct = law.damping_coefficient(&p);
        assert!(
            (ct - 2.0 * (5.0f64 / 6.0).sqrt() * m.beta() * (st * p.meff).sqrt()).abs()
                <= 1e-12 * ct
        );
        // in the ratio of the stiffnesses to the normal law's: S_t/S_n = 4G*/E*
        let normal = m.normal(false);
        let ratio = ct / normal.damping_coefficient(&p);
        let want = (4.0 * g / m.effective_modulus()).sqrt();
        assert!((ratio - want).abs() < 1e-12, "{ratio} vs {want}");
    }

    #[test]
    fn history_is_the_displacement_and_the_force_follows_the_stiffness() {
        // LIGGGHTS's choice: ξ is kept when the overlap changes; ft = S_t(δ) ξ
        let law = material(1.0).tangential(10.0);
        let n = V3::new(0.0, 0.0, 1.0);
        let mut h = V3::zeros();
        let vt = V3::new(1e-3, 0.0, 0.0);
        law.force(&mut h, &n, &vt, 1.0, &touch(1e-6), 1e-6);
        let xi = h;
        let f_deep = law.force(&mut h, &n, &V3::zeros(), 1.0, &touch(1e-6), 1e-6);
        let f_shallow = law.force(&mut h, &n, &V3::zeros(), 1.0, &touch(0.25e-6), 1e-6);
        assert_eq!(h, xi);
        // S_t ∝ √δ: a quarter of the overlap, half the force
        assert!((f_shallow.x - 0.5 * f_deep.x).abs() <= 1e-12 * f_deep.x);
        assert!(
            (law.energy(&h, &touch(1e-6)) - 0.5 * f_deep.x * xi.x).abs() <= 1e-12 * f_deep.x * xi.x
        );
    }

    #[test]
    fn sticks_below_and_slides_at_the_coulomb_threshold() {
        let law = material(0.5).tangential(0.5);
        let t = touch(1e-6);
        let n = V3::new(0.0, 0.0, 1.0);
        let vt = V3::new(1e-3, 2e-4, 0.0);
        let fn_ = 1e-4;
        let dt = 1e-6;
        let kt = law.stiffness(1e-6, &t.pair);
        let ct = 2.0 * (5.0f64 / 6.0).sqrt() * material(0.5).beta() * (kt * t.pair.meff).sqrt();
        let mut h = V3::zeros();
        // sticking: ft = S_t k vt dt + c_t vt
        for k in 1..=3 {
            let ft = law.force(&mut h, &n, &vt, fn_, &t, dt);
            let want = vt * (kt * dt * k as f64 + ct);
            assert!((ft - want).norm() <= 1e-12 * want.norm());
            assert!(ft.norm() < 0.5 * fn_);
        }
        // driven far: |ft| = μ |fn| exactly, along the trial force, and the spring is the
        // displacement that gives it with the damping
        for _ in 0..100_000 {
            law.force(&mut h, &n, &vt, fn_, &t, dt);
        }
        let before = h;
        let ft = law.force(&mut h, &n, &vt, -fn_, &t, dt);
        assert!((ft.norm() - 0.5 * fn_).abs() <= 1e-15, "{}", ft.norm());
        let trial = (before + vt * dt) * kt + vt * ct;
        assert!((ft.normalize() - trial.normalize()).norm() < 1e-12);
        assert!(((h * kt + vt * ct) - ft).norm() <= 1e-12 * ft.norm());
        // the normal part of a stale history is removed
        let mut h2 = V3::new(0.0, 0.0, 1e-4);
        let ft = law.force(&mut h2, &n, &V3::zeros(), fn_, &t, dt);
        assert_eq!(ft, V3::zeros());
        assert_eq!(h2, V3::zeros());
        // with_mu changes the cap only
        let wall = law.with_mu(0.0);
        let mut h3 = V3::zeros();
        assert_eq!(wall.force(&mut h3, &n, &vt, fn_, &t, dt), V3::zeros());
        assert_eq!(wall.mu(), 0.0);
    }
}
