//! A sphere and a wall (a face of the box, a rigid plane): one contact point along the
//! face's outward normal.
//!
//! With `s` the distance from the sphere's centre to the face, the gap is `δn = s − R`, the
//! normal the face's outward normal (from the sphere to the wall), the contact point the
//! middle of the overlap (or of the gap), `x + (R + δn/2) n`.

use super::sphere_sphere::lever;
use super::ContactPoint;
use crate::domain::SimBox;
use crate::particles::V3;
use crate::walls::Walls;

/// The contact of the sphere at `x` of radius `r` with wall `w` of the box.
#[inline(always)]
pub fn contact(x: &V3, r: f64, sbox: &SimBox, w: usize) -> ContactPoint {
    let normal = Walls::normal(w);
    let gap = gap(x, r, sbox, w);
    ContactPoint {
        point: x + normal * lever(r, gap),
        normal,
        gap,
        feature: 0,
    }
}

/// The gap of the sphere at `x` of radius `r` to wall `w`, m (negative: overlap).
#[inline(always)]
pub fn gap(x: &V3, r: f64, sbox: &SimBox, w: usize) -> f64 {
    Walls::distance(sbox, w, x) - r
}

/// The overlap `R − s` of the sphere at `x` of radius `r` with wall `w` (MD's kernel: its
/// sign tells a contact).
#[inline(always)]
pub fn overlap(x: &V3, r: f64, sbox: &SimBox, w: usize) -> f64 {
    r - Walls::distance(sbox, w, x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sphere_on_each_wall() {
        let sbox = SimBox {
            lo: V3::zeros(),
            hi: V3::new(1.0, 2.0, 3.0),
            periodic: [false; 3],
        };
        let x = V3::new(0.05, 1.0, 2.9);
        // x lo: 0.05 from the face, radius 0.1: overlap 0.05, from −0.05 to the face at 0
        let c = contact(&x, 0.1, &sbox, 0);
        assert_eq!(c.normal, V3::new(-1.0, 0.0, 0.0));
        assert!((c.gap + 0.05).abs() < 1e-15);
        assert!((c.point - V3::new(-0.025, 1.0, 2.9)).norm() < 1e-15);
        assert!((overlap(&x, 0.1, &sbox, 0) + c.gap).abs() < 1e-15);
        // z hi: 0.1 from the face, radius 0.05: a gap of 0.05
        let c = contact(&x, 0.05, &sbox, 5);
        assert_eq!(c.normal, V3::new(0.0, 0.0, 1.0));
        assert!((c.gap - 0.05).abs() < 1e-15);
    }
}
