//! The Hertz–Mindlin model's material ([`HertzMindlin`]: E, ν, e and the reference impact) and
//! its normal law, the Hertz force with viscoelastic damping ([`Hertz`]), as LIGGGHTS's
//! default `model hertz` (doc `gran_model_hertz`, src/normal_model_hertz.h and
//! global_properties.cpp) and LAMMPS's `pair_style granular` `hertz/material` (doc
//! pair_granular). Its tangential law is [`super::mindlin::Mindlin`].
//!
//! With the overlap `δ = −δn ≥ 0`, the effective radius `R* = Ri Rj/(Ri + Rj)` and the
//! reduced mass `m*` (a wall contact: `R* = R`, `m* = m`), and `vn` the normal relative
//! velocity (< 0 approaching):
//!
//! - `fn = (4/3) E* √R* δ^{3/2} − c_n vn` (Hertz 1882; Johnson, *Contact Mechanics*, 1985,
//!   §4.2; LAMMPS `hertz/material`);
//! - `1/E* = (1 − νi²)/Ei + (1 − νj²)/Ej`; one material: `E* = E / (2(1 − ν²))`;
//! - `c_n = 2 √(5/6) |β| √(S_n m*)`, `S_n = 2 E* √(R* δ)` (= d fn/dδ, the tangent stiffness),
//!   `β = ln e / √(ln² e + π²)` (LIGGGHTS; the form `c ∝ δ^{1/4}` is Tsuji et al., Powder
//!   Technol. 71 (1992) 239).
//!
//! **The restitution is exact.** The head-on impact `m* δ̈ = −K δ^{3/2} − C δ^{1/4} δ̇`
//! (`K = (4/3) E* √R*`, `C = 2 √(5/6) |β| √(2 E* √R* m*) = √5 |β| √(K m*)`) becomes, with
//! `u = δ^{5/4}` and the time `s`, `ds = δ^{1/4} dt`, the linear damped oscillator
//! `u'' + 2ζω u' + ω² u = 0` with `ω² = 5K/(4m*)` and `ζ = C/√(5 K m*) = |β|`, the damping
//! ratio of physics.md §1; contact starts and ends at `u = 0`, and `du/ds = (5/4) δ̇` there.
//! So the rebound is `e` exactly, at any impact velocity: that is where the `√(5/6)` comes
//! from. The clamp maps too (`fn = 0` ⇔ `u'' = 0`): a clamped Hertz impact rebounds exactly as
//! a clamped linear one (e = 0.2 → 0.325, 0.5 → 0.550, 0.9 → 0.902).
//!
//! With `clamp` (`material.normal_clamp`, default true), fn is never negative; LIGGGHTS's
//! `limitForce` (off by default) does the same.
//!
//! **Characteristic quantities** (what `resolve` asks, docs/models.md): those of a head-on
//! impact at the reference velocity `v_ref` (`material.impact_velocity`, default 1 m/s),
//! undamped: the largest overlap `δ_max = (15 m* v_ref² / (16 E* √R*))^{2/5}`, the duration
//! `tc = 2.9433 δ_max / v_ref = 2.868 (m*² / (R* E*² v_ref))^{1/5}` (Johnson 1985, ch. 11, the
//! impact of elastic spheres: the constant is `2 ∫₀¹ dx / √(1 − x^{5/2})`), and the stiffness
//! and damping at `δ_max`.

use super::{NormalLaw, Pair, Touch};

/// `2 √(5/6)`, LIGGGHTS's factor of the damping coefficients.
const TWO_SQRT_5_6: f64 = 1.825_741_858_350_553_7;

/// `2 ∫₀¹ dx / √(1 − x^{5/2}) = (4/5) √π Γ(2/5) / Γ(9/10)`: the duration of an undamped Hertz
/// impact in units of `δ_max / v`.
pub const IMPACT_DURATION: f64 = 2.943_275_184_324_704_7;

/// The material of a Hertz–Mindlin scene: one material for every particle (and the walls:
/// a wall contact is that of a particle with a half-space of the same material in the limit
/// `R, m → ∞` of the other body, as LIGGGHTS and LAMMPS treat it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HertzMindlin {
    /// Young's modulus E, Pa.
    pub young: f64,
    /// Poisson's ratio ν.
    pub poisson: f64,
    /// Normal restitution coefficient e, in (0, 1].
    pub restitution: f64,
    /// Reference impact velocity v_ref, m/s: the characteristic quantities are those of a
    /// head-on impact at this speed.
    pub impact_velocity: f64,
}

impl HertzMindlin {
    /// Effective modulus of two bodies of this material, `E* = E / (2(1 − ν²))`.
    pub fn effective_modulus(&self) -> f64 {
        let nu = self.poisson;
        self.young / (2.0 * (1.0 - nu * nu))
    }

    /// Effective shear modulus of two bodies of this material,
    /// `1/G* = 2(2 − νi)(1 + νi)/Ei + 2(2 − νj)(1 + νj)/Ej`, i.e. `G* = E / (4(2 − ν)(1 + ν))`
    /// (Mindlin 1949: `1/G* = (2 − νi)/Gi + (2 − νj)/Gj`, `G = E/(2(1 + ν))`; LIGGGHTS
    /// global_properties.cpp `createGeff`, LAMMPS pair_granular `tangential mindlin`).
    pub fn effective_shear_modulus(&self) -> f64 {
        let nu = self.poisson;
        self.young / (4.0 * (2.0 - nu) * (1.0 + nu))
    }

    /// `|β| = −ln e / √(ln² e + π²)` (0 for e = 1).
    pub fn beta(&self) -> f64 {
        crate::laws::linear_dashpot::damping_ratio(self.restitution)
    }

    /// The reference impact.
    pub fn reference(&self) -> ReferenceImpact {
        ReferenceImpact::new(self.effective_modulus(), self.impact_velocity)
    }

    /// The normal law, clamped at zero or not.
    pub fn normal(&self, clamp: bool) -> Hertz {
        let e = self.effective_modulus();
        Hertz {
            k: 4.0 / 3.0 * e,
            sn: 2.0 * e,
            damp: TWO_SQRT_5_6 * self.beta(),
            reference: self.reference(),
            clamp,
        }
    }

    /// The tangential law with friction coefficient `mu`.
    pub fn tangential(&self, mu: f64) -> super::mindlin::Mindlin {
        super::mindlin::Mindlin::new(
            8.0 * self.effective_shear_modulus(),
            TWO_SQRT_5_6 * self.beta(),
            mu,
            self.reference(),
        )
    }
}

/// The reference impact of the characteristic quantities: two bodies of effective modulus
/// E* meeting head-on at `v_ref`, undamped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceImpact {
    /// `(15 v_ref² / (16 E*))^{2/5}`, so that `δ_max = a m*^{2/5} / R*^{1/5}`.
    a: f64,
    /// v_ref, m/s.
    velocity: f64,
}

impl ReferenceImpact {
    /// For an effective modulus E* (Pa) and an impact velocity (m/s).
    pub fn new(e_eff: f64, velocity: f64) -> Self {
        // factor by factor, so that no intermediate overflows
        let a = (15.0f64 / 16.0).powf(0.4) * velocity.powf(0.8) / e_eff.powf(0.4);
        Self { a, velocity }
    }

    /// The largest overlap of the impact, `δ_max = (15 m* v² / (16 E* √R*))^{2/5}`, m.
    pub fn overlap(&self, pair: &Pair) -> f64 {
        self.a * pair.meff.powf(0.4) / pair.reff.powf(0.2)
    }

    /// Its duration, `2.9433 δ_max / v = 2.868 (m*² / (R* E*² v))^{1/5}`, s.
    pub fn duration(&self, pair: &Pair) -> f64 {
        IMPACT_DURATION * self.overlap(pair) / self.velocity
    }

    /// The reference velocity, m/s.
    pub fn velocity(&self) -> f64 {
        self.velocity
    }
}

/// The Hertz normal law with LIGGGHTS's viscoelastic damping (see the module).
#[derive(Debug, Clone, Copy)]
pub struct Hertz {
    /// `(4/3) E*`: the elastic force is `k a δ`, `a = √(R* δ)` the contact radius.
    k: f64,
    /// `2 E*`: the tangent stiffness is `S_n = sn a`.
    sn: f64,
    /// `2 √(5/6) |β|`: `c_n = damp √(S_n m*)`.
    damp: f64,
    reference: ReferenceImpact,
    clamp: bool,
}

impl Hertz {
    /// Tangent stiffness `S_n = 2 E* √(R* δ)` at overlap `overlap`, N/m.
    #[inline(always)]
    pub fn tangent_stiffness(&self, overlap: f64, pair: &Pair) -> f64 {
        self.sn * (pair.reff * overlap).sqrt()
    }

    /// Damping coefficient `c_n = 2 √(5/6) |β| √(S_n m*)` at overlap `overlap`, N·s/m.
    #[inline(always)]
    pub fn damping_at(&self, overlap: f64, pair: &Pair) -> f64 {
        self.damp * (self.tangent_stiffness(overlap, pair) * pair.meff).sqrt()
    }

    /// The reference impact of the characteristic quantities.
    pub fn reference(&self) -> &ReferenceImpact {
        &self.reference
    }
}

impl NormalLaw for Hertz {
    const USES_RADIUS: bool = true;
    const NAME: &'static str = "Hertz";

    #[inline(always)]
    fn force(&self, t: &Touch, vn: f64) -> f64 {
        let a = (t.pair.reff * t.overlap).sqrt();
        let c = self.damp * (self.sn * a * t.pair.meff).sqrt();
        let f = self.k * a * t.overlap - c * vn;
        if self.clamp {
            f.max(0.0)
        } else {
            f
        }
    }

    /// Zero: the dashpot vanishes with the overlap (`c_n ∝ δ^{1/4}`), so it has nothing to give
    /// a bond across a gap (this is why the Hertz law is not compiled with capillary cohesion,
    /// whose viscous bridge is the normal law's dashpot across the gap: docs/models.md).
    #[inline(always)]
    fn damping_force(&self, _: f64, _: &Pair) -> f64 {
        0.0
    }

    /// `∫₀^δ fn dδ = (2/5) (4/3) E* √R* δ^{5/2}`.
    fn energy(&self, t: &Touch) -> f64 {
        0.4 * self.k * (t.pair.reff * t.overlap).sqrt() * t.overlap * t.overlap
    }

    /// The undamped impact at v_ref: `2.868 (m*² / (R* E*² v_ref))^{1/5}`.
    fn contact_time(&self, pair: &Pair) -> f64 {
        self.reference.duration(pair)
    }

    /// `c_n` at the largest overlap of the reference impact.
    fn damping_coefficient(&self, pair: &Pair) -> f64 {
        self.damping_at(self.reference.overlap(pair), pair)
    }

    /// `S_n` at the largest overlap of the reference impact.
    fn stiffness(&self, pair: &Pair) -> f64 {
        self.tangent_stiffness(self.reference.overlap(pair), pair)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn glass() -> HertzMindlin {
        HertzMindlin {
            young: 7e10,
            poisson: 0.25,
            restitution: 0.5,
            impact_velocity: 1.0,
        }
    }

    fn touch(overlap: f64) -> Touch {
        Touch {
            overlap,
            pair: Pair {
                meff: 3.4e-6,
                reff: 2.5e-4,
            },
        }
    }

    #[test]
    fn effective_moduli_of_one_material() {
        let m = glass();
        // 1/E* = 2 (1 − ν²)/E, 1/G* = 2 × 2(2 − ν)(1 + ν)/E (the two bodies' terms)
        let e = 1.0 / (2.0 * (1.0 - 0.25f64.powi(2)) / 7e10);
        let g = 1.0 / (2.0 * (2.0 * (2.0 - 0.25) * (1.0 + 0.25)) / 7e10);
        assert!((m.effective_modulus() - e).abs() <= 1e-15 * e);
        assert!((m.effective_shear_modulus() - g).abs() <= 1e-15 * g);
        // Mindlin's 8 G* for one material is 4 G/(2 − ν), G = E/(2(1 + ν)) (LAMMPS's doc)
        let shear = 7e10 / (2.0 * 1.25);
        assert!((8.0 * g - 4.0 * shear / 1.75).abs() <= 1e-15 * 8.0 * g);
    }

    #[test]
    fn force_matches_the_formula_at_chosen_overlaps() {
        let m = glass();
        let law = m.normal(false);
        // E* = E/(2(1 − ν²)); β = ln e / √(ln² e + π²) < 0 (LIGGGHTS)
        let e = 7e10 / (2.0 * (1.0 - 0.25 * 0.25));
        let l = 0.5f64.ln();
        let beta = l / (l * l + std::f64::consts::PI.powi(2)).sqrt();
        for d in [1e-9, 3e-7, 2e-6, 1e-5] {
            let t = touch(d);
            let (r, ms) = (t.pair.reff, t.pair.meff);
            let elastic = 4.0 / 3.0 * e * r.sqrt() * d.powf(1.5);
            assert!(
                (law.force(&t, 0.0) - elastic).abs() <= 1e-12 * elastic,
                "δ = {d}"
            );
            let sn = 2.0 * e * (r * d).sqrt();
            let c = -2.0 * (5.0f64 / 6.0).sqrt() * beta * (sn * ms).sqrt();
            let vn = -0.3;
            let f = law.force(&t, vn);
            assert!((f - (elastic - c * vn)).abs() <= 1e-12 * f, "δ = {d}");
            assert!((law.damping_at(d, &t.pair) - c).abs() <= 1e-12 * c);
        }
        // no overlap, no force; and the clamp holds a separating contact at zero
        assert_eq!(law.force(&touch(0.0), -1.0), 0.0);
        let clamped = m.normal(true);
        assert!(law.force(&touch(1e-9), 10.0) < 0.0);
        assert_eq!(clamped.force(&touch(1e-9), 10.0), 0.0);
    }

    #[test]
    fn energy_is_the_integral_of_the_force() {
        let law = glass().normal(false);
        let d = 4e-6;
        // Simpson on δ^{3/2} with 2000 intervals
        let n = 2000;
        let h = d / n as f64;
        let mut s = 0.0;
        for k in 0..=n {
            let w = if k == 0 || k == n {
                1.0
            } else if k % 2 == 1 {
                4.0
            } else {
                2.0
            };
            s += w * law.force(&touch(k as f64 * h), 0.0);
        }
        let integral = s * h / 3.0;
        let e = law.energy(&touch(d));
        assert!((integral - e).abs() < 1e-6 * e, "{integral} vs {e}");
    }

    #[test]
    fn force_and_energy_are_symmetric_in_the_two_radii_bit_for_bit() {
        let law = glass().normal(false);
        let (ra, rb, ma, mb) = (4.1e-4, 7.3e-4, 2.0e-6, 9.1e-6);
        let pair = |ra: f64, rb: f64, ma: f64, mb: f64| Touch {
            overlap: 1.3e-6,
            pair: Pair {
                meff: ma * mb / (ma + mb),
                reff: ra * rb / (ra + rb),
            },
        };
        let (ab, ba) = (pair(ra, rb, ma, mb), pair(rb, ra, mb, ma));
        assert_eq!(
            law.force(&ab, -0.1).to_bits(),
            law.force(&ba, -0.1).to_bits()
        );
        assert_eq!(law.energy(&ab).to_bits(), law.energy(&ba).to_bits());
    }

    #[test]
    fn characteristic_quantities_are_those_of_the_reference_impact() {
        let m = glass();
        let law = m.normal(false);
        let p = touch(0.0).pair;
        let e = m.effective_modulus();
        let v = m.impact_velocity;
        // δ_max from the energy balance ½ m* v² = (2/5)(4/3) E* √R* δ^{5/2}
        let dmax = (15.0 * p.meff * v * v / (16.0 * e * p.reff.sqrt())).powf(0.4);
        assert!((law.reference().overlap(&p) - dmax).abs() <= 1e-12 * dmax);
        let half_mv2 = 0.5 * p.meff * v * v;
        let stored = law.energy(&Touch {
            overlap: dmax,
            pair: p,
        });
        assert!((stored - half_mv2).abs() <= 1e-12 * half_mv2);
        // Johnson's 2.87 (m*²/(R* E*² v))^{1/5}
        let tc = 2.868_265_699 * (p.meff * p.meff / (p.reff * e * e * v)).powf(0.2);
        assert!((law.contact_time(&p) - tc).abs() <= 1e-9 * tc);
        let sn = 2.0 * e * (p.reff * dmax).sqrt();
        assert!((law.stiffness(&p) - sn).abs() <= 1e-12 * sn);
        let c = law.damping_at(dmax, &p);
        assert_eq!(law.damping_coefficient(&p), c);
        // the constant: 2 ∫₀¹ dx/√(1 − x^{5/2}), by the midpoint rule after x = 1 − y²
        // (dx = 2y dy removes the end singularity)
        let n = 200_000;
        let mut s = 0.0;
        for k in 0..n {
            let y = (k as f64 + 0.5) / n as f64;
            let x: f64 = 1.0 - y * y;
            s += 2.0 * y / (1.0 - x.powf(2.5)).sqrt();
        }
        let integral = 2.0 * s / n as f64;
        assert!((integral - IMPACT_DURATION).abs() < 1e-8, "{integral}");
    }
}
