//! Contact detection, one file per shape pair (as parry's `query/contact`): each returns the
//! contact points of two bodies close enough to touch, a point, the normal, the gap and a
//! feature id, in the same terms for every pair and both methods.
//!
//! - [`sphere_sphere`]: two spheres, one contact point on the line of centres;
//! - [`sphere_wall`]: a sphere and a box face (a rigid wall), one contact point along the
//!   face's normal;
//! - [`polyhedron`]: the convex shapes themselves (hull, mass properties, faces and edges);
//! - [`poly_poly`]: two convex polyhedra, up to 8 points, 4 on a face at rest (separating
//!   axis, then clipping);
//! - [`poly_wall`]: a convex polyhedron and a box face, a point per vertex near it (up to 4).
//!
//! The periodic image of a pair is the caller's (the neighbour lists carry its shift): a pair
//! function takes the vector between the two centres as the caller computed it, so that each
//! method keeps its own bits.

pub mod poly_poly;
pub mod poly_wall;
pub mod polyhedron;
pub mod sphere_sphere;
pub mod sphere_wall;

use crate::particles::V3;

/// Where two bodies touch, or are closest, and how far apart they are there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactPoint {
    /// The contact point, m: the middle of the overlap (or of the gap).
    pub point: V3,
    /// Unit normal from the first body to the second.
    pub normal: V3,
    /// Gap along the normal, m (negative: overlap).
    pub gap: f64,
    /// Which features of the two bodies touch (a pair of faces, edges or vertices of two
    /// polyhedra): 0 for the shape pairs with one contact point. Part of a contact's key, so
    /// that a pair may have several contacts, each with its own history.
    pub feature: u32,
}

/// Two unit tangents completing n into a right-handed frame (a fixed rule: the same frame
/// for the same n on every rank).
pub fn tangents(n: &V3) -> (V3, V3) {
    let helper = if n.x.abs() < 0.9 { V3::x() } else { V3::y() };
    let t1 = n.cross(&helper).normalize();
    let t2 = n.cross(&t1);
    (t1, t2)
}
