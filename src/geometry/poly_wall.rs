//! A convex polyhedron and a wall (a face of the box, a rigid plane): a point at each vertex
//! closer to the wall than the alert distance (at most 8).
//!
//! A vertex at distance s from the wall is a contact of gap s at the middle of its gap,
//! `x_v + (s/2) n` (n the wall's outward normal, from the body to the wall), its feature the
//! vertex's index. More than 4 vertices on the wall (a face of more than 4) are reduced as
//! `poly_poly` reduces a face pair's points, the vertices further up kept; 1 vertex on the
//! wall is a vertex contact, 2 an edge, 3 or 4 a face.

use super::poly_poly::{Manifold, Placed, Touch};
use super::ContactPoint;
use crate::domain::SimBox;
use crate::particles::V3;
use crate::walls::Walls;

/// The contact points of the polyhedron placed as `p` at centre `x` with wall `w` of the
/// box, when closer than `alert` (m); `r` its circumscribed radius.
pub fn contact(
    p: &Placed,
    x: &V3,
    r: f64,
    sbox: &SimBox,
    w: usize,
    alert: f64,
) -> Option<Manifold> {
    let centre = Walls::distance(sbox, w, x);
    if centre - r > alert {
        return None;
    }
    let n = Walls::normal(w);
    let mut kept = [(V3::zeros(), 0.0, 0u32); 16];
    let mut nk = 0;
    let mut deepest = (f64::INFINITY, 0usize);
    for (i, v) in p.vertices.iter().enumerate() {
        // the distance of x + v to the wall: the centre's less v's part along n
        let s = centre - n.dot(v);
        if s < deepest.0 {
            deepest = (s, i);
        }
        if s <= alert {
            if nk < kept.len() {
                kept[nk] = (x + v, s, i as u32);
                nk += 1;
            } else {
                // more vertices than the buffer: the shallowest kept gives way
                let (j, far) = kept
                    .iter()
                    .enumerate()
                    .fold(
                        (0, f64::NEG_INFINITY),
                        |b, (j, q)| {
                            if q.1 > b.1 {
                                (j, q.1)
                            } else {
                                b
                            }
                        },
                    );
                if s < far {
                    kept[j] = (x + v, s, i as u32);
                }
            }
        }
    }
    if nk == 0 {
        return None;
    }
    let (pick, flat) = super::poly_poly::reduce(&kept[..nk], &n, super::poly_poly::FLAT * r, false);
    let mut m = Manifold {
        points: [ContactPoint {
            point: V3::zeros(),
            normal: n,
            gap: 0.0,
            feature: 0,
        }; super::poly_poly::MAX_POINTS],
        len: pick.len(),
        touch: Touch::of(flat),
    };
    for (slot, &i) in pick.iter().enumerate() {
        let (xv, s, f) = kept[i];
        m.points[slot] = ContactPoint {
            point: xv + n * (0.5 * s),
            normal: n,
            gap: s,
            feature: f,
        };
    }
    debug_assert!(m.points().iter().any(|q| q.feature == deepest.1 as u32));
    Some(m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::polyhedron::Shape;
    use crate::particles::Quat;

    fn sbox() -> SimBox {
        SimBox {
            lo: V3::zeros(),
            hi: V3::new(10.0, 10.0, 10.0),
            periodic: [false; 3],
        }
    }

    #[test]
    fn a_cube_on_the_floor_touches_at_its_four_corners_and_a_tilted_one_at_an_edge() {
        let c = Shape::cube();
        let h = 1.0 / 3f64.sqrt();
        let p = Placed::new(&c, 1.0, &Quat::identity());
        // wall 4: z lo, outward normal −z
        let m = contact(&p, &V3::new(5.0, 5.0, h + 1e-4), 1.0, &sbox(), 4, 1e-3).unwrap();
        assert_eq!((m.len, m.touch), (4, Touch::Face));
        for q in m.points() {
            assert!((q.gap - 1e-4).abs() < 1e-15);
            assert!((q.point.z - 5e-5).abs() < 1e-15);
            assert_eq!(q.normal, -V3::z());
        }
        assert!(contact(&p, &V3::new(5.0, 5.0, h + 2e-3), 1.0, &sbox(), 4, 1e-3).is_none());
        // turned about x: an edge on the floor
        let q = Quat::from_axis_angle(&V3::x_axis(), 0.3);
        let p = Placed::new(&c, 1.0, &q);
        let low = p.vertices.iter().map(|v| v.z).fold(f64::INFINITY, f64::min);
        let m = contact(&p, &V3::new(5.0, 5.0, -low), 1.0, &sbox(), 4, 1e-3).unwrap();
        assert_eq!((m.len, m.touch), (2, Touch::Edge));
        // a vertex down
        let q = Quat::rotation_between(&V3::new(1.0, 1.0, 1.0), &-V3::z()).unwrap();
        let p = Placed::new(&c, 2.0, &q);
        let m = contact(&p, &V3::new(5.0, 5.0, 2.0 - 3e-4), 2.0, &sbox(), 4, 1e-3).unwrap();
        assert_eq!((m.len, m.touch), (1, Touch::Vertex));
        assert!((m.points[0].gap + 3e-4).abs() < 1e-12);
    }

    #[test]
    fn a_face_of_many_vertices_on_a_wall_is_reduced_to_four_spanning_points() {
        // a prism on a 12-gon: its base on wall 1 (x hi)
        let mut pts = Vec::new();
        for k in 0..12 {
            let a = k as f64 * std::f64::consts::TAU / 12.0;
            for x in [-0.3, 0.3] {
                pts.push(V3::new(x, a.cos(), a.sin()));
            }
        }
        let s = Shape::hull(&pts).unwrap();
        let p = Placed::new(&s, 1.0, &Quat::identity());
        let reach = p
            .vertices
            .iter()
            .map(|v| v.x)
            .fold(f64::NEG_INFINITY, f64::max);
        let m = contact(&p, &V3::new(10.0 - reach, 5.0, 5.0), 1.0, &sbox(), 1, 1e-6).unwrap();
        assert_eq!((m.len, m.touch), (4, Touch::Face));
        // the 4 span the 12-gon: two near-diameters
        let y: Vec<f64> = m.points().iter().map(|q| q.point.y - 5.0).collect();
        let z: Vec<f64> = m.points().iter().map(|q| q.point.z - 5.0).collect();
        let span = |v: &[f64]| {
            v.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
                - v.iter().cloned().fold(f64::INFINITY, f64::min)
        };
        // the 12-gon's diameter is 1.92 (circumscribed radius 1 with the prism's half length)
        assert!(span(&y) > 1.5 && span(&z) > 1.5, "{y:?} {z:?}");
    }
}
