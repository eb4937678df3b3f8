//! Capillary cohesion of a pendular liquid bridge (physics.md §3; the paper's Eqs. 1–8).
//!
//! With `R = √(Ri Rj)` (geometric mean), `κ = 2π γs cos θ`, the bridge volume `Vb`:
//! - `fn_c = −κ R` for `δn < 0` (in contact; independent of `Vb`, Eq. 1 and 4);
//! - `fn_c = −κ R exp(−δn / λ)` for `0 ≤ δn < δn_max` (Eq. 7);
//! - `fn_c = 0` beyond: the bridge breaks at the rupture (debonding) distance
//!   `δn_max = (1 + θ/2) Vb^{1/3}` (Eq. 3, θ in radians);
//! - decay length `λ = c h(r) √(Vb / R')`, `h(r) = r^{−1/2}`, `r = max(Ri/Rj, Rj/Ri)`,
//!   `R' = 2 Ri Rj / (Ri + Rj)`, `c ≈ 0.9` (Eq. 6), i.e.
//!   `λ = (c/√2) √(Vb (1/Ri + 1/Rj) / r)` (Eq. 8).
//!
//! The total normal force of a bonded pair is `fn = fn_r + fn_c` (fn_r: the normal slot's
//! repulsion, only while the particles overlap). **The Coulomb bound of friction uses the
//! repulsive part**: `|ft| ≤ μ fn_r` (physics.md §1), so a bonded contact pulled apart has no
//! friction beyond what its elastic repulsion carries; the kernel passes `fn_r` to the
//! tangential slot.
//!
//! Every expression is symmetric in i and j bit for bit (products and sums commute exactly in
//! IEEE arithmetic), so a pair computed on two ranks gives the same bits.
//!
//! **Liquid in quanta.** A bridge holds an integer number of quanta; the scene's whole liquid
//! volume is `2^50` quanta ([`TOTAL_QUANTA`]), so one quantum is about 10⁻¹⁵ of it and every
//! sum of liquid is an exact integer sum: the total is conserved exactly, on any number of
//! ranks and threads. The volume `q × quantum` is what the force law sees; its decay length
//! and rupture distance are cached on the bridge when its volume changes.

use super::{CohesionLaw, History, LiquidLaw};

/// The scene's whole liquid volume, in quanta.
pub const TOTAL_QUANTA: u64 = 1 << 50;

/// The capillary law's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capillary {
    /// κ = 2π γs cos θ, N/m.
    pub kappa: f64,
    /// 1 + θ/2 (θ in radians), the prefactor of the rupture distance.
    pub theta_factor: f64,
    /// The decay-length constant c (≈ 0.9).
    pub c: f64,
    /// Volume of one quantum of liquid, m³ (0 until the liquid is distributed).
    pub quantum: f64,
    /// Whether bonds form on contact (false before the liquid is distributed: the stages
    /// before it are dry).
    pub forming: bool,
}

/// A liquid bridge: its liquid (quanta), the cached `1/λ` and rupture distance, and whether
/// it is formed. A broken bridge (`bonded == false`) keeps its liquid until the liquid pass
/// of the next neighbour rebuild hands it to its two particles.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Bridge {
    /// Liquid held, quanta.
    pub q: u64,
    /// 1 / λ, 1/m (0 for an empty bridge, whose rupture distance is 0).
    pub inv_lambda: f64,
    /// Rupture distance δn_max, m.
    pub dmax: f64,
    /// Formed.
    pub bonded: bool,
}

impl History for Bridge {
    const WORDS: usize = 4;
    fn encode(&self, out: &mut Vec<u64>) {
        out.extend([
            self.q,
            self.inv_lambda.to_bits(),
            self.dmax.to_bits(),
            self.bonded as u64,
        ]);
    }
    fn decode(w: &[u64]) -> Self {
        Self {
            q: w[0],
            inv_lambda: f64::from_bits(w[1]),
            dmax: f64::from_bits(w[2]),
            bonded: w[3] != 0,
        }
    }
}

impl Capillary {
    /// From surface tension γs (N/m), contact angle θ (radians) and the constant c.
    pub fn new(surface_tension: f64, contact_angle: f64, c: f64) -> Self {
        Self {
            kappa: 2.0 * std::f64::consts::PI * surface_tension * contact_angle.cos(),
            theta_factor: 1.0 + 0.5 * contact_angle,
            c,
            quantum: 0.0,
            forming: false,
        }
    }

    /// Adhesion at contact, `κ √(Ri Rj)` (the magnitude of f0 of the pair), N.
    #[inline(always)]
    pub fn adhesion(&self, ra: f64, rb: f64) -> f64 {
        self.kappa * (ra * rb).sqrt()
    }

    /// Decay length λ of a bridge of volume `v` (m³) between radii `ra`, `rb`, m (Eq. 8).
    pub fn lambda(&self, v: f64, ra: f64, rb: f64) -> f64 {
        let r = (ra / rb).max(rb / ra);
        self.c * std::f64::consts::FRAC_1_SQRT_2 * (v * (1.0 / ra + 1.0 / rb) / r).sqrt()
    }

    /// Rupture distance `(1 + θ/2) v^{1/3}`, m (Eq. 3).
    pub fn rupture_distance(&self, v: f64) -> f64 {
        self.theta_factor * v.cbrt()
    }

    /// The capillary normal force of physics.md §3, signed (≤ 0: tensile), computed from
    /// the formulas directly (the reference the cached path is tested against).
    pub fn formula(&self, v: f64, gap: f64, ra: f64, rb: f64) -> f64 {
        let f0 = self.adhesion(ra, rb);
        if gap < 0.0 {
            -f0
        } else if gap <= self.rupture_distance(v) && v > 0.0 {
            -f0 * (-gap / self.lambda(v, ra, rb)).exp()
        } else if gap == 0.0 {
            // an empty bridge at exactly zero gap is still in contact
            -f0
        } else {
            0.0
        }
    }

    /// Weight of a pair in the distribution of liquid: its reduced diameter
    /// `2 Ri Rj / (Ri + Rj)` (R' of Eq. 6), m.
    #[inline]
    pub fn weight(ra: f64, rb: f64) -> f64 {
        2.0 * ra * rb / (ra + rb)
    }
}

impl CohesionLaw for Capillary {
    type History = Bridge;
    const ACTIVE: bool = true;
    type Liquid = Capillary;
    const NAME: &'static str = "capillary bridges";

    #[inline(always)]
    fn reach(h: &Bridge) -> f64 {
        if h.bonded {
            h.dmax
        } else {
            0.0
        }
    }

    #[inline(always)]
    fn bond(&self, h: &mut Bridge) {
        if self.forming {
            h.bonded = true;
        }
    }

    #[inline(always)]
    fn release(h: &mut Bridge) {
        h.bonded = false;
    }

    #[inline(always)]
    fn force(&self, h: &Bridge, gap: f64, ra: f64, rb: f64) -> f64 {
        if !h.bonded {
            return 0.0;
        }
        if gap <= 0.0 {
            self.adhesion(ra, rb)
        } else if gap <= h.dmax {
            self.adhesion(ra, rb) * (-gap * h.inv_lambda).exp()
        } else {
            0.0
        }
    }

    fn bonded(h: &Bridge) -> bool {
        h.bonded
    }

    fn kappa(&self) -> f64 {
        self.kappa
    }

    fn liquid(&self) -> &Capillary {
        self
    }

    fn liquid_mut(&mut self) -> &mut Capillary {
        self
    }
}

/// The bridges' liquid: its quanta, the decay length and rupture distance they set, and its
/// distribution by the reduced diameter.
impl LiquidLaw<Bridge> for Capillary {
    const ACTIVE: bool = true;

    fn quanta(h: &Bridge) -> u64 {
        h.q
    }

    fn set_quanta(&self, h: &mut Bridge, q: u64, ra: f64, rb: f64) {
        h.q = q;
        let v = q as f64 * self.quantum;
        if v > 0.0 {
            h.inv_lambda = 1.0 / self.lambda(v, ra, rb);
            h.dmax = self.rupture_distance(v);
        } else {
            h.inv_lambda = 0.0;
            h.dmax = 0.0;
        }
    }

    fn quantum(&self) -> f64 {
        self.quantum
    }

    fn start(&mut self, quantum: f64) {
        self.quantum = quantum;
        self.forming = true;
    }

    fn started(&self) -> bool {
        self.forming
    }

    fn weight(ra: f64, rb: f64) -> f64 {
        Capillary::weight(ra, rb)
    }

    fn rupture_distance(&self, v: f64) -> f64 {
        Capillary::rupture_distance(self, v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Water, θ = 0, c = 0.9; 1 quantum = 1e-25 m³.
    fn law() -> Capillary {
        let mut c = Capillary::new(0.0728, 0.0, 0.9);
        c.quantum = 1e-25;
        c.forming = true;
        c
    }

    fn bridge(law: &Capillary, v: f64, ra: f64, rb: f64) -> Bridge {
        let mut b = Bridge::default();
        law.bond(&mut b);
        law.set_quanta(&mut b, (v / law.quantum).round() as u64, ra, rb);
        b
    }

    #[test]
    fn formulas_at_chosen_points() {
        let c = law();
        let (ra, rb) = (1e-3, 0.5e-3);
        let v = 1e-11;
        // κ = 2π γs, R = √(Ri Rj)
        let kappa = 2.0 * std::f64::consts::PI * 0.0728;
        let f0 = kappa * (ra * rb as f64).sqrt();
        assert!((c.adhesion(ra, rb) - f0).abs() <= 1e-15 * f0);
        // λ = c r^{-1/2} √(V / R'), R' = 2 Ri Rj/(Ri + Rj), r = 2
        let rp = 2.0 * ra * rb / (ra + rb);
        let lam = 0.9 * 2f64.powf(-0.5) * (v / rp).sqrt();
        assert!((c.lambda(v, ra, rb) - lam).abs() <= 1e-14 * lam);
        // δn_max = V^{1/3} at θ = 0
        assert!((c.rupture_distance(v) - v.cbrt()).abs() <= 1e-15 * v.cbrt());
        // the force at gap λ is f0/e, at −1 µm it is f0
        assert!((c.formula(v, lam, ra, rb) + f0 / std::f64::consts::E).abs() <= 1e-13 * f0);
        assert_eq!(c.formula(v, -1e-6, ra, rb), -f0);
        assert_eq!(c.formula(v, 1.01 * v.cbrt(), ra, rb), 0.0);
        // the cached path gives the formula's value (volume rounded to a quantum)
        let b = bridge(&c, v, ra, rb);
        for gap in [-1e-6, 0.0, 1e-6, 0.3 * lam, lam, 2.0 * lam, 0.99 * b.dmax] {
            let want = -c.formula(b.q as f64 * c.quantum, gap, ra, rb);
            let got = c.force(&b, gap, ra, rb);
            assert!(
                (got - want).abs() <= 1e-12 * f0,
                "gap {gap}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn theta_enters_kappa_and_the_rupture_distance() {
        let th = 30f64.to_radians();
        let mut c = Capillary::new(0.0728, th, 0.9);
        c.quantum = 1e-25;
        let kappa = 2.0 * std::f64::consts::PI * 0.0728 * th.cos();
        assert!((c.kappa - kappa).abs() < 1e-15);
        let v: f64 = 1e-11;
        let want = (1.0 + th / 2.0) * v.cbrt();
        assert!((c.rupture_distance(v) - want).abs() < 1e-15 * want);
        // beyond the θ = 0 distance but inside the θ = 30° one, the bridge still holds
        let gap = 1.1 * v.cbrt();
        assert!(c.formula(v, gap, 1e-3, 1e-3) < 0.0);
    }

    #[test]
    fn continuous_at_contact_and_cut_at_rupture() {
        let c = law();
        for (ra, rb) in [(1e-3, 1e-3), (1e-3, 0.3e-3), (0.2e-3, 2e-3)] {
            let b = bridge(&c, 2e-12, ra, rb);
            let f0 = c.adhesion(ra, rb);
            // δn = 0⁻ and 0⁺ give the same force
            let below = c.force(&b, -1e-300, ra, rb);
            let above = c.force(&b, 1e-300, ra, rb);
            assert_eq!(below, f0);
            assert!((above - f0).abs() <= 1e-15 * f0);
            // just inside the rupture distance the force is the law's, just outside it is 0
            let inside = c.force(&b, b.dmax, ra, rb);
            let want = f0 * (-b.dmax * b.inv_lambda).exp();
            assert!((inside - want).abs() <= 1e-15 * f0 && inside > 0.0);
            assert_eq!(c.force(&b, b.dmax * (1.0 + 1e-12), ra, rb), 0.0);
            // the force decreases with the gap
            let mut last = f64::INFINITY;
            for k in 0..=100 {
                let f = c.force(&b, b.dmax * k as f64 / 100.0, ra, rb);
                assert!(f <= last);
                last = f;
            }
        }
    }

    #[test]
    fn symmetric_in_i_and_j_for_size_ratios_1_to_10() {
        let c = law();
        for ratio in [1.0, 1.5, 2.0, 3.7, 10.0] {
            let (ra, rb) = (1e-3, 1e-3 / ratio);
            let v = 1e-12;
            assert_eq!(c.lambda(v, ra, rb), c.lambda(v, rb, ra));
            assert_eq!(c.adhesion(ra, rb), c.adhesion(rb, ra));
            assert_eq!(Capillary::weight(ra, rb), Capillary::weight(rb, ra));
            let (b1, b2) = (bridge(&c, v, ra, rb), bridge(&c, v, rb, ra));
            assert_eq!(b1, b2);
            for gap in [-1e-7, 0.0, 1e-6, 5e-6, 1e-5] {
                let f = c.force(&b1, gap, ra, rb);
                assert!(f.is_finite() && f >= 0.0);
                assert_eq!(f, c.force(&b2, gap, rb, ra));
            }
            // λ shrinks as the size ratio grows (h(r) = r^{-1/2}) at fixed R'
            let lam = c.lambda(v, ra, rb);
            let rp = 2.0 * ra * rb / (ra + rb);
            assert!((lam - 0.9 / ratio.sqrt() * (v / rp).sqrt()).abs() < 1e-14 * lam);
        }
    }

    #[test]
    fn tiny_and_zero_volumes_give_no_nan() {
        let c = law();
        let (ra, rb) = (1e-3, 1e-4);
        // zero volume: adhesion in contact, nothing across any gap
        let b0 = bridge(&c, 0.0, ra, rb);
        assert_eq!((b0.q, b0.dmax, b0.inv_lambda), (0, 0.0, 0.0));
        assert_eq!(c.force(&b0, -1e-9, ra, rb), c.adhesion(ra, rb));
        assert_eq!(c.force(&b0, 0.0, ra, rb), c.adhesion(ra, rb));
        assert_eq!(c.force(&b0, 1e-300, ra, rb), 0.0);
        assert_eq!(Capillary::reach(&b0), 0.0);
        assert_eq!(c.formula(0.0, 1e-9, ra, rb), 0.0);
        assert_eq!(c.formula(0.0, 0.0, ra, rb), -c.adhesion(ra, rb));
        // one quantum: finite and decaying over a tiny length
        let mut b1 = Bridge::default();
        c.bond(&mut b1);
        c.set_quanta(&mut b1, 1, ra, rb);
        assert!(b1.inv_lambda.is_finite() && b1.inv_lambda > 0.0 && b1.dmax > 0.0);
        for gap in [0.0, 1e-12, 1e-10, b1.dmax] {
            let f = c.force(&b1, gap, ra, rb);
            assert!(f.is_finite() && (0.0..=c.adhesion(ra, rb)).contains(&f));
        }
        // a scene without liquid (quantum 0): every bridge is empty
        let mut dry = c;
        dry.quantum = 0.0;
        let mut b = Bridge::default();
        dry.set_quanta(&mut b, 12345, ra, rb);
        assert_eq!((b.dmax, b.inv_lambda), (0.0, 0.0));
    }

    #[test]
    fn bonds_form_only_when_allowed_and_break_keeping_the_liquid() {
        let mut c = law();
        c.forming = false;
        let mut b = Bridge::default();
        c.bond(&mut b);
        assert!(!b.bonded);
        assert_eq!(c.force(&b, -1e-9, 1e-3, 1e-3), 0.0);
        c.forming = true;
        c.bond(&mut b);
        c.set_quanta(&mut b, 1000, 1e-3, 1e-3);
        assert!(b.bonded && Capillary::reach(&b) == b.dmax);
        Capillary::release(&mut b);
        assert!(!b.bonded && b.q == 1000 && Capillary::reach(&b) == 0.0);
        let mut w = Vec::new();
        b.encode(&mut w);
        assert_eq!(w.len(), Bridge::WORDS);
        assert_eq!(Bridge::decode(&w), b);
    }
}
