//! Two spheres: one contact point, on the line of centres.
//!
//! With `d` the vector from a's centre to b's (its periodic image), `|d|` the distance: the
//! normal `n = d / |d|`, the gap `δn = |d| − Ra − Rb` (negative: overlap), the contact point
//! the middle of the overlap, `x_a + (Ra + δn/2) n`; its lever arm from a's centre is
//! `(Ra + δn/2) n`, from b's `−(Rb + δn/2) n`.

use super::ContactPoint;
use crate::particles::V3;

/// The contact of sphere a (centre `xa`, radius `ra`) with sphere b (radius `rb`) at the
/// centre-to-centre vector `d`.
#[inline(always)]
pub fn contact(xa: &V3, ra: f64, d: V3, rb: f64) -> ContactPoint {
    contact_at(xa, ra, d, d.norm(), rb)
}

/// [`contact`] when the distance `dist = |d|` is known.
#[inline(always)]
pub fn contact_at(xa: &V3, ra: f64, d: V3, dist: f64, rb: f64) -> ContactPoint {
    let normal = d / dist;
    let gap = dist - ra - rb;
    ContactPoint {
        point: xa + normal * lever(ra, gap),
        normal,
        gap,
        feature: 0,
    }
}

/// The distance from a sphere's centre (radius `r`) to the contact point along the normal,
/// at gap `gap`: the middle of the overlap, `R + δn/2`.
#[inline(always)]
pub fn lever(r: f64, gap: f64) -> f64 {
    r + 0.5 * gap
}

/// Whether two spheres whose radii add up to `rs` (plus any reach beyond contact) touch at
/// the centre-to-centre vector `d` (no square root).
#[inline(always)]
pub fn touching(d: &V3, rs: f64) -> bool {
    d.norm_squared() < rs * rs
}

/// The fast path of MD's force kernel, for a pair known to touch: the normal and the
/// overlap `−δn` of the same contact, with one reciprocal instead of three divisions
/// (`rs = Ra + Rb`). Its last bits may differ from [`contact`]'s normal, which the state files
/// and statistics use.
#[inline(always)]
pub fn normal_and_overlap(d: &V3, rs: f64) -> (V3, f64) {
    let r = d.norm_squared().sqrt();
    (d * (1.0 / r), rs - r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_spheres_overlapping_and_apart() {
        let xa = V3::new(1.0, 2.0, 3.0);
        // along x, 1.9 apart, radii 1 and 1: overlap 0.1, the point halfway into it
        let c = contact(&xa, 1.0, V3::new(1.9, 0.0, 0.0), 1.0);
        assert!((c.normal - V3::x()).norm() < 1e-15);
        assert!((c.gap + 0.1).abs() < 1e-15);
        assert!((c.point - V3::new(1.95, 2.0, 3.0)).norm() < 1e-15);
        assert_eq!(c.feature, 0);
        let (n, ov) = normal_and_overlap(&V3::new(1.9, 0.0, 0.0), 2.0);
        assert!((n - c.normal).norm() < 1e-15);
        assert!((ov + c.gap).abs() < 1e-15);
        assert!(touching(&V3::new(1.9, 0.0, 0.0), 2.0));
        // apart: positive gap, the point in the middle of the gap
        let c = contact(&xa, 0.5, V3::new(0.0, 0.0, 2.0), 1.0);
        assert!((c.gap - 0.5).abs() < 1e-15);
        assert!((c.point - V3::new(1.0, 2.0, 3.75)).norm() < 1e-15);
        assert!(!touching(&V3::new(0.0, 0.0, 2.0), 1.5));
    }
}
