//! Two convex polyhedra: the separating axis, then the contact points by clipping.
//!
//! **The axis.** The separation of two convex polyhedra is the largest over the candidate
//! axes (each face normal of either, and the cross product of an edge of each that makes a
//! face of their Minkowski difference: Gregorius' Gauss-map test prunes the other edge pairs)
//! of the gap between the two bodies' extents along it. Positive: apart by at least that
//! much (a lower bound of the distance, exact when a face faces a vertex or two edges cross);
//! negative: the overlap along the axis of least penetration (exact). A pair further apart
//! than the alert distance along any axis is no contact, and the search stops there.
//!
//! **The points.** When the best axis is a face normal (a face is preferred to an edge pair
//! within a tolerance, to an equal face of b a face of a), that face is the reference and
//! the other body's face most opposed to it, among the faces of its vertex deepest along the
//! normal, the incident face. The incident face is clipped by the side planes of the
//! reference face (Sutherland–Hodgman; the shadow of one face on the other, as LMGC90's
//! common-plane detection clips) and the points within the alert distance of the reference
//! plane are kept; more than 4 are reduced to 4 that span the area (the deepest, the
//! furthest from it, then the largest triangle and the largest quadrilateral), points closer
//! than a billionth of the size merged first. When the best axis is an edge pair, the contact
//! is one point, between the closest points of the two edges. Two parallel edges (whose
//! cross product vanishes) have an axis of their own, their lines' common perpendicular
//! (`parallel_axis`), preferred to the faces it ties with, and two points: the ends of the
//! stretch they share. Each point is a CD contact of
//! its own: the middle of its gap on the normal, the normal from a to b, its gap.
//!
//! **Kinds.** A manifold with 1 point on the face in contact is a vertex contact
//! (vertex–face), with 2 an edge contact (edge–face; edge–edge has its own axis, one
//! point where the edges cross, two where they are parallel), with 3 or 4 a face contact.
//!
//! **Features.** Each point's feature id (part of its contact's key, so that the warm start
//! finds it next step) names what made it: bits 31–30 the reference (0 a face of a, 1 a face
//! of b, 2 an edge pair); for a face reference, bits 29–22 the face, bits 21–20 what the
//! point is (0 a vertex of the incident body, 1 an incident edge cut by a side plane of the
//! reference face, 2 a corner of the reference face on the incident face) and bits 19–12
//! and 11–4 the vertex or the two edges; for an edge pair, bits 29–22 and 21–14 the edges
//! and, for parallel edges, bits 5–4 the end of their common stretch (1, 2).

use super::polyhedron::Shape;
use super::ContactPoint;
use crate::particles::{Quat, V3};

/// What kind of contact two bodies make: a vertex on a face (1 point), an edge (2 points on a
/// face, or 1 where two edges cross), a face on a face (3 or 4 points).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Touch {
    /// A vertex on a face (or an edge or a vertex).
    Vertex,
    /// An edge on a face, or two edges crossing.
    Edge,
    /// A face on a face.
    Face,
}

impl Touch {
    /// The kind of a manifold whose `flat` deepest points lie on the face in contact.
    pub fn of(flat: usize) -> Touch {
        match flat {
            1 => Touch::Vertex,
            2 => Touch::Edge,
            _ => Touch::Face,
        }
    }

    /// The code the contact tables store: 1 vertex, 2 edge, 3 face.
    pub fn code(self) -> u8 {
        match self {
            Touch::Vertex => 1,
            Touch::Edge => 2,
            Touch::Face => 3,
        }
    }
}

/// The most points a manifold keeps: 4 spanning the face in contact, and the points of the
/// same pair that are further than a flat face's spread but within the alert distance.
pub const MAX_POINTS: usize = 8;

/// The contact points of two bodies (at most [`MAX_POINTS`]), with their kind.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Manifold {
    /// The points; the first `len` count.
    pub points: [ContactPoint; MAX_POINTS],
    /// How many points.
    pub len: usize,
    /// The kind of contact.
    pub touch: Touch,
}

impl Manifold {
    /// The points.
    pub fn points(&self) -> &[ContactPoint] {
        &self.points[..self.len]
    }
}

/// A shape placed for a step: its vertices, face normals and face offsets in the lab frame,
/// scaled to the particle, relative to the particle's centre.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Placed {
    /// Vertices, m, from the centre.
    pub vertices: Vec<V3>,
    /// Outward unit face normals.
    pub normals: Vec<V3>,
    /// `normals[k] · x` for the points x of face k (from the centre), m.
    pub offsets: Vec<f64>,
    /// Each edge's arc on the Gauss map, from the normal of its first face to that of its
    /// second (see [`Placed::reaches`]).
    arcs: Vec<Arc>,
    /// The smallest face offset (at least 0): the radius of the ball about the centre
    /// inside the body, m.
    inscribed: f64,
}

/// An edge's arc on the Gauss map, from `n1` to `n2` (its faces' normals): the unit normal
/// `w` of the arc's plane and the inward normals `c1`, `c2` of the wedge's sides.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Arc {
    n1: V3,
    n2: V3,
    w: V3,
    c1: V3,
    c2: V3,
}

impl Placed {
    /// `shape` scaled to circumscribed radius `radius` and turned by `q`.
    pub fn new(shape: &Shape, radius: f64, q: &Quat) -> Placed {
        let mut p = Placed::default();
        p.set(shape, radius, q);
        p
    }

    /// [`Placed::new`] in place (keeps the allocations).
    pub fn set(&mut self, shape: &Shape, radius: f64, q: &Quat) {
        let r = q.to_rotation_matrix();
        self.vertices.clear();
        self.vertices
            .extend(shape.vertices.iter().map(|v| r * (v * radius)));
        self.normals.clear();
        self.normals.extend(shape.normals.iter().map(|n| r * n));
        self.offsets.clear();
        self.offsets
            .extend(shape.offsets.iter().map(|o| o * radius));
        self.inscribed = self
            .offsets
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min)
            .max(0.0);
        self.arcs.clear();
        for e in &shape.edges {
            let (n1, n2) = (
                self.normals[e.faces[0] as usize],
                self.normals[e.faces[1] as usize],
            );
            let w = n1.cross(&n2);
            self.arcs.push(Arc {
                n1,
                n2,
                w: w.try_normalize(0.0).unwrap_or_else(V3::zeros),
                c1: w.cross(&n1),
                c2: n2.cross(&w),
            });
        }
    }

    /// Whether edge `k`'s arc on the Gauss map (the shorter one between its faces' normals,
    /// less than half a turn) comes into the cone `n · t ≥ cone` around unit `t`: the arc's
    /// largest `n · t` is at an end, or, when t's projection on the arc's plane falls
    /// between the ends, that projection's length. An axis within 1e-9 of the cone's edge
    /// counts as in it.
    #[inline]
    fn reaches(&self, k: usize, t: &V3, cone: f64) -> bool {
        let a = &self.arcs[k];
        let cone = cone - 1e-9;
        if a.n1.dot(t) >= cone || a.n2.dot(t) >= cone {
            return true;
        }
        if cone <= 0.0 {
            // the ends are below a cone wider than a hemisphere: only the top can be in it
            return t.dot(&a.c1) >= 0.0 && t.dot(&a.c2) >= 0.0;
        }
        let across = a.w.dot(t);
        t.dot(&a.c1) >= 0.0 && t.dot(&a.c2) >= 0.0 && 1.0 - across * across >= cone * cone
    }

    /// The vertex furthest along `-n` (the first of equals) and its extent `n · x`.
    #[inline]
    fn lowest(&self, n: &V3, shift: &V3) -> (usize, f64) {
        let mut best = (0, f64::INFINITY);
        for (i, v) in self.vertices.iter().enumerate() {
            let s = n.dot(&(v + shift));
            if s < best.1 {
                best = (i, s);
            }
        }
        best
    }
}

/// Reused buffers of the clipping (no allocation per pair once warm).
#[derive(Debug, Clone, Default)]
pub struct Scratch {
    poly: Vec<Clip>,
    next: Vec<Clip>,
    edges_b: Vec<(V3, V3)>,
    /// The separation along each face normal of a, then of b, of the last pair.
    sep_a: Vec<f64>,
    sep_b: Vec<f64>,
    /// The edge pairs of the last pair that make a face of the Minkowski difference: the
    /// two edges, the separation, the axis.
    sep_edges: Vec<(usize, usize, f64, V3, bool)>,
    /// The reference face's side planes (a point, the inward normal, the tolerance).
    sides: Vec<(V3, V3, f64)>,
    /// The axes guarded besides the best one.
    guards: Vec<Axis>,
    /// The edges of a and of b whose Gauss arc reaches the cone of the axes that can beat
    /// the best face (`Pair::axes`).
    live_a: Vec<usize>,
    live_b: Vec<usize>,
}

/// What a clipped point is (see the module's text on features).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Label {
    /// A vertex of the incident body.
    Vertex(u32),
    /// An incident edge cut by the side plane of a reference edge.
    Cut(u32, u32),
    /// Where two side planes of the reference face meet, on the incident face.
    Corner(u32, u32),
}

/// The line a clipped polygon's side lies on: an incident edge or a side plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Line {
    Edge(u32),
    Side(u32),
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Clip {
    x: V3,
    label: Label,
    /// The line from this point to the next.
    line: Line,
}

/// How much a face is preferred to an edge pair, and a face of a to one of b, as shares of
/// the smaller circumscribed radius.
const EDGE_TOLERANCE: f64 = 1e-4;
const FACE_TOLERANCE: f64 = 1e-4;

/// The contact points of polyhedron a (shape `sa` placed as `pa`, centre `xa`) with
/// polyhedron b (`sb`, `pb`) whose centre is at `xa + d` (`d` its periodic image's offset),
/// when they are closer than `alert` (m), `ra`, `rb` their circumscribed radii: the
/// manifold of the best axis, and besides it those of the other axes whose separation is
/// within `margin` of the best one's (m), the closest first, up to `MAX_GUARDS` of them that
/// add a point, into `out` (the best first; empty: no contact).
///
/// Why: a manifold constrains its own features. When the bodies move, the axis that is the
/// best at the end of the step can be another one than at its start, and its features had
/// no points: the overlap along it grows by up to what the bodies move relative to each
/// other in the step, unseen by the step's solve. For an edge pair, the crossing of two
/// edges slides off an end; for a face, a vertex of the other body just beyond a side of
/// the reference face goes round to the neighbouring face (the clipped incident face holds
/// only the points over the reference face). The axis that takes over has a separation
/// within twice that motion of the best one's, so the caller's `margin` is twice the pair's
/// relative motion over the step: the axes that can become the best within the step are
/// constrained too. Measured on random pairs (tests): of the overlaps a motion of 0.02 rad
/// and 0.04 r makes, the face alone missed 32 in 650 face pairs, the guarded axes none. A
/// pair at rest has a margin near 0 and one manifold.
#[allow(clippy::too_many_arguments)]
pub fn contact_guarded(
    sa: &Shape,
    pa: &Placed,
    xa: &V3,
    ra: f64,
    sb: &Shape,
    pb: &Placed,
    d: V3,
    rb: f64,
    alert: f64,
    margin: f64,
    scratch: &mut Scratch,
    out: &mut Vec<Manifold>,
) {
    out.clear();
    let pair = Pair {
        sa,
        pa,
        xa,
        sb,
        pb,
        d,
        r: ra.min(rb),
    };
    let Some(best) = pair.axes(alert, margin.max(0.0), scratch) else {
        return;
    };
    // a pair that moves keeps every corner of a face in contact (see `reduce`)
    let moving = margin > 0.0;
    let Some(m) = pair.manifold(best, alert, moving, scratch) else {
        return;
    };
    out.push(m);
    if margin <= 0.0 {
        return;
    }
    let floor = best.sep() - margin;
    let mut others = std::mem::take(&mut scratch.guards);
    others.clear();
    for (k, &v) in scratch.sep_a.iter().enumerate() {
        if v >= floor {
            others.push(Axis::FaceA(k, v));
        }
    }
    for (k, &v) in scratch.sep_b.iter().enumerate() {
        if v >= floor {
            others.push(Axis::FaceB(k, v));
        }
    }
    others.extend(
        scratch
            .sep_edges
            .iter()
            .filter(|e| e.2 >= floor)
            .map(|&(i, j, v, n, par)| {
                if par {
                    Axis::Parallel(i, j, v, n)
                } else {
                    Axis::Edge(i, j, v, n)
                }
            }),
    );
    others.retain(|a| !a.same(&best));
    others.sort_by(|a, b| b.sep().total_cmp(&a.sep()));
    let near = DUPLICATE * pair.r;
    // the closest axes that add a point: one whose points are all there already (the other
    // body's face under the best face, a face's own edge pairs) takes no place
    let mut guards = 0;
    for &axis in &others {
        if guards == MAX_GUARDS {
            break;
        }
        let Some(mut m) = pair.manifold(axis, alert, moving, scratch) else {
            continue;
        };
        // a point where one already is, along its normal (two faces face to face: the
        // face of b under the face of a gives the same corners) is left out
        let mut len = 0;
        for i in 0..m.len {
            let c = m.points[i];
            let twin = out
                .iter()
                .flat_map(|o| o.points())
                .any(|o| (o.point - c.point).norm() < near && o.normal.dot(&c.normal) > PARALLEL);
            if !twin {
                m.points[len] = c;
                len += 1;
            }
        }
        m.len = len;
        if len > 0 {
            m.touch = out[0].touch;
            out.push(m);
            guards += 1;
        }
    }
    scratch.guards = others;
}

/// The most axes besides the best one that [`contact_guarded`] constrains.
pub const MAX_GUARDS: usize = 3;

/// A guard's point closer than this share of the smaller radius to a point already kept,
/// with normals within about 1.1° (cosine above `PARALLEL`), is the same point: duplicated
/// points stall Gauss–Seidel (measured: a lattice of cubes face to face on 2 ranks reached
/// the sweep cap each step).
const DUPLICATE: f64 = 1e-3;
const PARALLEL: f64 = 0.9998;

/// A candidate axis and its separation.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Axis {
    /// Face k of a.
    FaceA(usize, f64),
    /// Face k of b.
    FaceB(usize, f64),
    /// An edge of a, an edge of b, the axis (from a to b).
    Edge(usize, usize, f64, V3),
    /// Two parallel edges, as `Edge`.
    Parallel(usize, usize, f64, V3),
}

impl Axis {
    fn sep(&self) -> f64 {
        match *self {
            Axis::FaceA(_, s)
            | Axis::FaceB(_, s)
            | Axis::Edge(_, _, s, _)
            | Axis::Parallel(_, _, s, _) => s,
        }
    }

    fn same(&self, o: &Axis) -> bool {
        match (*self, *o) {
            (Axis::FaceA(i, _), Axis::FaceA(j, _)) | (Axis::FaceB(i, _), Axis::FaceB(j, _)) => {
                i == j
            }
            (Axis::Edge(i, j, _, _), Axis::Edge(k, l, _, _))
            | (Axis::Parallel(i, j, _, _), Axis::Parallel(k, l, _, _)) => i == k && j == l,
            _ => false,
        }
    }
}

/// Two placed polyhedra, b's centre at `xa + d`.
struct Pair<'a> {
    sa: &'a Shape,
    pa: &'a Placed,
    xa: &'a V3,
    sb: &'a Shape,
    pb: &'a Placed,
    d: V3,
    /// The smaller circumscribed radius.
    r: f64,
}

impl Pair<'_> {
    /// The separating-axis test: the best axis (None: apart by more than `alert` along
    /// some axis); the separations along the face normals and along the edge pairs that
    /// can come within `margin` of the best face stay in `scratch`.
    ///
    /// **Which edge pairs are tried.** Along any unit axis n from a to b the separation is
    /// `n · d − h_a(n) − h_b(−n)`, the h the bodies' support functions about their
    /// centres, each at least the body's inscribed radius ρ (its smallest face offset: the
    /// centre of mass is inside). An edge pair's axis lies on both edges' arcs of the Gauss
    /// map (on a's, and its opposite on b's), so it can only reach `s_face − margin` (what
    /// an edge pair needs to be the best axis or a guard) if it lies in the cone
    /// `n · d̂ ≥ (s_face − margin + ρ_a + ρ_b) / |d|`: an edge of a whose arc stays out of
    /// that cone around d̂, or of b out of the cone around −d̂, is in no such pair. The
    /// cut keeps every pair that can matter (the same axis, points and bits). On the
    /// random pairs of the tests (from 0.05 r apart to 0.01 r overlapping) 0.29 of the
    /// edges are left, so the loop over the edge pairs is about 12 times shorter.
    fn axes(&self, alert: f64, margin: f64, scratch: &mut Scratch) -> Option<Axis> {
        let (sa, pa, sb, pb, d) = (self.sa, self.pa, self.sb, self.pb, self.d);
        // faces of a: b's lowest extent along each normal over the face's plane
        let mut face_a = (0usize, f64::NEG_INFINITY);
        scratch.sep_a.clear();
        for (k, n) in pa.normals.iter().enumerate() {
            let (_, lo) = pb.lowest(n, &d);
            let s = lo - pa.offsets[k];
            if s > alert {
                return None;
            }
            scratch.sep_a.push(s);
            if s > face_a.1 {
                face_a = (k, s);
            }
        }
        // faces of b (planes m · x = o + m · d from a's centre)
        let mut face_b = (0usize, f64::NEG_INFINITY);
        let zero = V3::zeros();
        scratch.sep_b.clear();
        for (k, m) in pb.normals.iter().enumerate() {
            let (_, lo) = pa.lowest(m, &zero);
            let s = lo - pb.offsets[k] - m.dot(&d);
            if s > alert {
                return None;
            }
            scratch.sep_b.push(s);
            if s > face_b.1 {
                face_b = (k, s);
            }
        }
        // edge pairs making a face of the Minkowski difference, among the edges whose arcs
        // reach the cone of the axes that can come within `margin` of the best face
        let s_face = face_a.1.max(face_b.1);
        let dist = d.norm();
        let cone = (s_face - margin + pa.inscribed + pb.inscribed) / dist;
        let all = !(dist > 0.0) || cone <= -1.0;
        let (dir, back) = (d / dist, -d / dist);
        scratch.live_a.clear();
        for ia in 0..sa.edges.len() {
            if all || pa.reaches(ia, &dir, cone) {
                scratch.live_a.push(ia);
            }
        }
        scratch.live_b.clear();
        scratch.edges_b.clear();
        for (ib, e) in sb.edges.iter().enumerate() {
            if all || pb.reaches(ib, &back, cone) {
                let (m1, m2) = (pb.arcs[ib].n1, pb.arcs[ib].n2);
                scratch.live_b.push(ib);
                let u = pb.vertices[e.b as usize] - pb.vertices[e.a as usize];
                scratch.edges_b.push((u, m2.cross(&m1)));
            }
        }
        scratch.sep_edges.clear();
        let r = self.r;
        let mut edge = (0usize, 0usize, f64::NEG_INFINITY, V3::zeros());
        let mut par = edge;
        for &ia in &scratch.live_a {
            let e = &sa.edges[ia];
            let (n1, n2) = (
                pa.normals[e.faces[0] as usize],
                pa.normals[e.faces[1] as usize],
            );
            let bxa = n2.cross(&n1);
            let ua = pa.vertices[e.b as usize] - pa.vertices[e.a as usize];
            let pa0 = pa.vertices[e.a as usize];
            for (jb, &ib) in scratch.live_b.iter().enumerate() {
                let f = &sb.edges[ib];
                let (ub, dxc) = scratch.edges_b[jb];
                let (m1, m2) = (
                    pb.normals[f.faces[0] as usize],
                    pb.normals[f.faces[1] as usize],
                );
                // c = −m1, d = −m2 on the Gauss map of −b
                let cba = -m1.dot(&bxa);
                let dba = -m2.dot(&bxa);
                // parallel edges (both of b's normals square to a's edge): the arcs lie on
                // one great circle, and the axis is their common perpendicular
                let tiny = PARALLEL_EDGES * bxa.norm();
                if cba.abs() <= tiny && dba.abs() <= tiny {
                    let pb0 = pb.vertices[f.a as usize] + d;
                    if let Some((s, axis)) = parallel_axis([n1, n2], [m1, m2], pa0, ua, pb0, ub, r)
                    {
                        if s > alert {
                            return None;
                        }
                        scratch.sep_edges.push((ia, ib, s, axis, true));
                        if s > par.2 {
                            par = (ia, ib, s, axis);
                        }
                    }
                    continue;
                }
                if cba * dba >= 0.0 {
                    continue;
                }
                let adc = n1.dot(&dxc);
                let bdc = n2.dot(&dxc);
                if adc * bdc >= 0.0 || cba * bdc <= 0.0 {
                    continue;
                }
                let mut axis = ua.cross(&ub);
                let l = axis.norm();
                if l < PARALLEL_EDGES * ua.norm() * ub.norm() {
                    continue; // (nearly) parallel, and not both ways: not a pair
                }
                axis /= l;
                if axis.dot(&pa0) < 0.0 {
                    axis = -axis;
                }
                let s = axis.dot(&(pb.vertices[f.a as usize] + d - pa0));
                if s > alert {
                    return None;
                }
                scratch.sep_edges.push((ia, ib, s, axis, false));
                if s > edge.2 {
                    edge = (ia, ib, s, axis);
                }
            }
        }
        Some(if par.2 > edge.2.max(s_face) - EDGE_TOLERANCE * r {
            // two parallel edges whose common perpendicular lies in both normal cones are
            // the closest features (their separation is the distance, no face's is more), and
            // where the lines meet, every face of the cones' common arc ties with them: the
            // faces would give the contact one of their normals, up to 45° off for two cubes
            // turned edge to edge, and a normal friction cannot hold
            Axis::Parallel(par.0, par.1, par.2, par.3)
        } else if edge.2 > s_face + EDGE_TOLERANCE * r {
            Axis::Edge(edge.0, edge.1, edge.2, edge.3)
        } else if face_b.1 > face_a.1 + FACE_TOLERANCE * r {
            Axis::FaceB(face_b.0, face_b.1)
        } else {
            Axis::FaceA(face_a.0, face_a.1)
        })
    }

    /// The contact points of `axis` (None: none within `alert`); `all_flat`: every corner of
    /// a face in contact, not 4 of them (see [`reduce`]).
    fn manifold(
        &self,
        axis: Axis,
        alert: f64,
        all_flat: bool,
        scratch: &mut Scratch,
    ) -> Option<Manifold> {
        let (sa, pa, sb, pb, d, xa, r) =
            (self.sa, self.pa, self.sb, self.pb, self.d, self.xa, self.r);
        let mut m = Manifold {
            points: [ContactPoint {
                point: V3::zeros(),
                normal: V3::zeros(),
                gap: 0.0,
                feature: 0,
            }; MAX_POINTS],
            len: 0,
            touch: Touch::Vertex,
        };
        let zero = V3::zeros();
        let (b_ref, k) = match axis {
            Axis::Parallel(ia, ib, s, n) => {
                // the two ends of the stretch the edges share, each a point (one where the
                // stretch is a point)
                let (ea, eb) = (sa.edges[ia], sb.edges[ib]);
                let ends = common_span(
                    pa.vertices[ea.a as usize],
                    pa.vertices[ea.b as usize],
                    pb.vertices[eb.a as usize] + d,
                    pb.vertices[eb.b as usize] + d,
                    r,
                )?;
                let feature = (2 << 30) | ((ia as u32) << 22) | ((ib as u32) << 14);
                for (k, e) in ends.iter().enumerate() {
                    m.points[k] = ContactPoint {
                        point: xa + e,
                        normal: n,
                        gap: s,
                        feature: feature | ((k as u32 + 1) << 4),
                    };
                }
                m.len = if (ends[1] - ends[0]).norm() > DUPLICATE * r {
                    2
                } else {
                    1
                };
                m.touch = Touch::Edge;
                return Some(m);
            }
            Axis::Edge(ia, ib, s, n) => {
                let (ea, eb) = (sa.edges[ia], sb.edges[ib]);
                let (p, q) = closest_on_segments(
                    pa.vertices[ea.a as usize],
                    pa.vertices[ea.b as usize],
                    pb.vertices[eb.a as usize] + d,
                    pb.vertices[eb.b as usize] + d,
                );
                m.points[0] = ContactPoint {
                    point: xa + (p + q) * 0.5,
                    normal: n,
                    gap: s,
                    feature: (2 << 30) | ((ia as u32) << 22) | ((ib as u32) << 14),
                };
                m.len = 1;
                m.touch = Touch::Edge;
                return Some(m);
            }
            Axis::FaceA(k, _) => (false, k),
            Axis::FaceB(k, _) => (true, k),
        };
        // the reference face and the incident body, in a's-centre coordinates
        let (rs, rp, rshift, is, ip, ishift, flag) = if b_ref {
            (sb, pb, d, sa, pa, zero, 1u32)
        } else {
            (sa, pa, zero, sb, pb, d, 0u32)
        };
        let n = rp.normals[k];
        let plane = rp.offsets[k] + n.dot(&rshift);
        let (deep, _) = ip.lowest(&n, &ishift);
        let inc = *is
            .faces_of(deep)
            .iter()
            .min_by(|&&f, &&g| {
                n.dot(&ip.normals[f as usize])
                    .total_cmp(&n.dot(&ip.normals[g as usize]))
            })
            .expect("a vertex has faces") as usize;
        // the incident face as a polygon, then clipped by each side plane of the reference face
        scratch.poly.clear();
        for (j, &v) in is.face(inc).iter().enumerate() {
            scratch.poly.push(Clip {
                x: ip.vertices[v as usize] + ishift,
                label: Label::Vertex(v),
                line: Line::Edge(is.face_edge_ids(inc)[j]),
            });
        }
        let rf = rs.face(k);
        let rfe = rs.face_edge_ids(k);
        // the reference face's side planes: a point, the inward normal (for a
        // counter-clockwise face), the tolerance
        scratch.sides.clear();
        for j in 0..rf.len() {
            let p0 = rp.vertices[rf[j] as usize] + rshift;
            let p1 = rp.vertices[rf[(j + 1) % rf.len()] as usize] + rshift;
            let side = n.cross(&(p1 - p0));
            scratch.sides.push((p0, side, 1e-12 * side.norm() * r));
        }
        for (j, &(p0, side, eps)) in scratch.sides.iter().enumerate() {
            clip(&scratch.poly, &mut scratch.next, &side, &p0, eps, rfe[j]);
            std::mem::swap(&mut scratch.poly, &mut scratch.next);
            if scratch.poly.is_empty() {
                break;
            }
        }
        // every other vertex of the incident body within the alert distance over the
        // reference face: where two vertices on different faces are nearly as deep, the
        // incident face holds only one, and the other sank unseen (measured: a pair whose
        // deepest vertex alternated between two crept 2e-5 d_min deeper per step). "Over
        // the face" reaches the alert distance beyond its sides: a vertex pointing at the
        // face's edge from just outside it is what the pair closes by, and the clipped
        // incident face does not hold it (measured: a spinning body's vertex 6e-4 d_min
        // outside a face, 2.2e-3 d_min from the other body, while the manifold's points were
        // 0.35 d_min away: the pair was no contact, and overlapped by 1.6e-2 d_min the next
        // step). The face's plane bounds the other body, so holding such a vertex above it
        // never lets the bodies overlap; for a step it may hold up a vertex that would have
        // passed round the edge.
        for (v, x) in ip.vertices.iter().enumerate() {
            let x = x + ishift;
            if n.dot(&x) - plane > alert
                || scratch
                    .poly
                    .iter()
                    .any(|c| c.label == Label::Vertex(v as u32))
            {
                continue;
            }
            let inside = scratch
                .sides
                .iter()
                .all(|(p0, side, eps)| side.dot(&(x - p0)) >= -eps);
            if inside {
                scratch.poly.push(Clip {
                    x,
                    label: Label::Vertex(v as u32),
                    line: Line::Edge(0),
                });
            }
        }
        // the points within the alert distance, near-duplicates merged
        let mut kept: [(V3, f64, u32); 16] = [(V3::zeros(), 0.0, 0); 16];
        let mut nk = 0;
        let merge = (1e-9 * r) * (1e-9 * r);
        for c in &scratch.poly {
            let s = n.dot(&c.x) - plane;
            if s > alert
                || kept[..nk]
                    .iter()
                    .any(|q| (q.0 - c.x).norm_squared() < merge)
            {
                continue;
            }
            if nk == kept.len() {
                break;
            }
            let id = match c.label {
                Label::Vertex(v) => v << 12,
                Label::Cut(e, j) => (1 << 20) | (e << 12) | (j << 4),
                Label::Corner(i, j) => (2 << 20) | (i << 12) | (j << 4),
            };
            kept[nk] = (c.x, s, (flag << 30) | ((k as u32) << 22) | id);
            nk += 1;
        }
        // the incident body's deepest vertex, when the points above lost it: outside the
        // reference face's sides (a vertex pointing at the face's edge from just beyond it)
        // it is in neither the clipped face nor the vertices over the face, and the pair
        // then looks further apart than its separation says (measured in quick S3's
        // collapse: a spinning body's vertex 6e-4 d_min beyond a face, 2.2e-3 d_min from
        // the other body, with the manifold's points 0.35 d_min away: the pair was no
        // contact, and overlapped by 1.6e-2 d_min the next step). The face's plane bounds
        // the other body, so holding that vertex above it never lets the bodies overlap.
        // Only that vertex, and only then: every vertex within the alert distance beyond
        // the sides held up vertices that pass round an edge (measured: a lattice of cubes
        // carried its layers through diagonal neighbours, and quick S3's overlaps after
        // jamming rose from 2e-4 to 1.5e-2 d_min on one rank)
        let xd = ip.vertices[deep] + ishift;
        let sd = n.dot(&xd) - plane;
        let shallowest = kept[..nk].iter().map(|q| q.1).fold(f64::INFINITY, f64::min);
        if sd <= alert && shallowest > sd + FLAT * r && nk < kept.len() {
            kept[nk] = (
                xd,
                sd,
                (flag << 30) | ((k as u32) << 22) | ((deep as u32) << 12),
            );
            nk += 1;
        }
        if nk == 0 {
            return None;
        }
        let (pick, flat) = reduce(&kept[..nk], &n, FLAT * r, all_flat);
        let normal = if b_ref { -n } else { n };
        for (slot, &i) in pick.iter().enumerate() {
            let (x, s, feature) = kept[i];
            m.points[slot] = ContactPoint {
                point: xa + x - n * (0.5 * s),
                normal,
                gap: s,
                feature,
            };
        }
        m.len = pick.len();
        m.touch = Touch::of(flat);
        Some(m)
    }
}

/// One Sutherland–Hodgman pass: the part of polygon `poly` on the inner side of the plane
/// through `p0` with normal `side` (`side · (x − p0) ≥ −eps`), into `out`; `edge` names the
/// plane's reference edge in the new points' labels.
fn clip(poly: &[Clip], out: &mut Vec<Clip>, side: &V3, p0: &V3, eps: f64, edge: u32) {
    out.clear();
    let n = poly.len();
    if n == 0 {
        return;
    }
    let dist = |c: &Clip| side.dot(&(c.x - p0));
    for i in 0..n {
        let prev = &poly[(i + n - 1) % n];
        let cur = &poly[i];
        let (dp, dc) = (dist(prev), dist(cur));
        let cut = |line: Line| {
            let t = dp / (dp - dc);
            let label = match prev.line {
                Line::Edge(e) => Label::Cut(e, edge),
                Line::Side(s) => Label::Corner(s, edge),
            };
            Clip {
                x: prev.x + (cur.x - prev.x) * t,
                label,
                line,
            }
        };
        if dc >= -eps {
            if dp < -eps {
                out.push(cut(prev.line));
            }
            out.push(*cur);
        } else if dp >= -eps {
            out.push(cut(Line::Side(edge)));
        }
    }
}

/// How far above the deepest point a point still lies on the face in contact, as a share of
/// the smaller circumscribed radius (a face tilted by less than about a thousandth of a
/// radian is flat).
pub(crate) const FLAT: f64 = 1e-3;

/// The points of `p` (position, gap, feature) a manifold keeps, and how many of them lie on
/// the face in contact (within `flat` of the deepest gap). Those are reduced to 4 that span
/// their area, in the plane of normal `n`: the deepest, the furthest from it, the one making
/// the largest triangle with those two, and the one beyond the first two's line making the
/// largest quadrilateral (more points on one face constrain nothing more at rest). With
/// `all_flat` (a pair that moves), the other corners follow them, up to [`MAX_POINTS`]: a
/// corner outside the 4's quadrilateral dips by the turn times its distance from it, which
/// the 4 points' first-order gaps do not see (measured on faces face to face turned by
/// 2e-3 rad: overlaps of up to 1.5e-4 r unforeseen with 4, 2e-5 r with every corner). The
/// points further up are all kept, deepest first, up to [`MAX_POINTS`] in all: each may
/// close within the step (a turning body), and a dropped one would pass through unseen.
pub(crate) fn reduce(
    p: &[(V3, f64, u32)],
    n: &V3,
    flat: f64,
    all_flat: bool,
) -> (Vec<usize>, usize) {
    let deepest = p.iter().map(|q| q.1).fold(f64::INFINITY, f64::min);
    let on: Vec<usize> = (0..p.len()).filter(|&i| p[i].1 <= deepest + flat).collect();
    let mut pick = span4(p, &on, n);
    if all_flat {
        for &i in &on {
            if pick.len() == MAX_POINTS {
                break;
            }
            if !pick.contains(&i) {
                pick.push(i);
            }
        }
    }
    let nflat = pick.len();
    let mut up: Vec<usize> = (0..p.len()).filter(|i| !on.contains(i)).collect();
    up.sort_by(|&a, &b| p[a].1.total_cmp(&p[b].1).then(a.cmp(&b)));
    pick.extend(up.into_iter().take(MAX_POINTS - nflat));
    (pick, nflat)
}

/// At most 4 of the points `on` of `p` that span their area (see [`reduce`]).
fn span4(p: &[(V3, f64, u32)], on: &[usize], n: &V3) -> Vec<usize> {
    if on.len() <= 4 {
        return on.to_vec();
    }
    let first = |f: &dyn Fn(usize) -> f64, skip: &[usize]| {
        let mut best: Option<(usize, f64)> = None;
        for &i in on {
            if skip.contains(&i) {
                continue;
            }
            let v = f(i);
            if best.is_none_or(|b| v > b.1) {
                best = Some((i, v));
            }
        }
        best
    };
    let flat = |v: V3| v - n * n.dot(&v);
    let a = first(&|i| -p[i].1, &[]).expect("points").0;
    let b = first(&|i| flat(p[i].0 - p[a].0).norm_squared(), &[a])
        .expect("points")
        .0;
    let area = |i: usize| n.dot(&(p[b].0 - p[a].0).cross(&(p[i].0 - p[a].0)));
    let c = first(&|i| area(i).abs(), &[a, b]).expect("points").0;
    let side = area(c).signum();
    let mut pick = vec![a, b, c];
    if let Some((e, v)) = first(&|i| -side * area(i), &[a, b, c]) {
        if v > 0.0 {
            pick.push(e);
        }
    }
    pick
}

/// Parallel edges' lines closer than this share of the smaller radius meet: the axis is
/// then the middle of the normal cones' common arc, not the direction between the lines,
/// which a solve's rounding turns at will (measured: a cube balanced edge on edge on
/// another, its lines 1e-12 r apart after a step, lost the vertical axis to a face 45° off).
const MEET: f64 = 1e-6;

/// Edges this much off parallel (about the sine of their angle) are parallel.
const PARALLEL_EDGES: f64 = 1e-6;

/// The axis of two parallel edges, a's p0 + t·u between its faces' normals `na`, b's from
/// q0 along ±u between `nb` (each pair less than half a turn apart), `r` the smaller radius:
/// their common perpendicular from a to b and the separation along it, when it lies in a's
/// normal cone and its opposite in b's, the cones share an arc wider than a millionth of a
/// radian (narrower: the arc is one face's normal, and that face's axis is the contact) and
/// the edges share a stretch along u (end to end, they are no edge pair). Where the lines
/// meet (closer than [`MEET`] r), the middle of the cones' common arc; where they cross (b's
/// edge past a's), the perpendicular's opposite, the separation negative.
fn parallel_axis(
    na: [V3; 2],
    nb: [V3; 2],
    p0: V3,
    u: V3,
    q0: V3,
    v: V3,
    r: f64,
) -> Option<(f64, V3)> {
    common_span(p0, p0 + u, q0, q0 + v, r)?;
    let uh = u.normalize();
    // angles about u, from a's first normal
    let (e1, e2) = (na[0], uh.cross(&na[0]));
    let angle = |x: &V3| x.dot(&e2).atan2(x.dot(&e1));
    let ordered = |a: f64, b: f64| {
        let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
        if hi - lo > std::f64::consts::PI {
            (hi, lo + std::f64::consts::TAU)
        } else {
            (lo, hi)
        }
    };
    let (a0, a1) = ordered(0.0, angle(&na[1]));
    let (b0, b1) = ordered(angle(&-nb[0]), angle(&-nb[1]));
    let tau = std::f64::consts::TAU;
    let (lo, hi) = [-tau, 0.0, tau]
        .iter()
        .map(|k| (a0.max(b0 + k), a1.min(b1 + k)))
        .max_by(|x, y| (x.1 - x.0).total_cmp(&(y.1 - y.0)))?;
    if hi - lo < 1e-6 {
        return None;
    }
    let w = q0 - p0;
    let perp = w - uh * uh.dot(&w);
    let len = perp.norm();
    let within = |t: f64| (lo..=hi).contains(&t) || (lo..=hi).contains(&(t + tau));
    let at = |t: f64| e1 * t.cos() + e2 * t.sin();
    let axis = if len <= MEET * r {
        at(0.5 * (lo + hi))
    } else {
        let t = perp / len;
        if within(angle(&t)) {
            t
        } else if within(angle(&-t)) {
            -t
        } else {
            return None;
        }
    };
    Some((axis.dot(&w), axis))
}

/// Where parallel segments p0–p1 and q0–q1 share a stretch along their line (longer than a
/// billionth of `r`): its two ends on the first, each moved half way to the second's line
/// (the middle between the lines); None otherwise.
fn common_span(p0: V3, p1: V3, q0: V3, q1: V3, r: f64) -> Option<[V3; 2]> {
    let u = p1 - p0;
    let lu = u.norm();
    let uh = u / lu;
    let (s0, s1) = (uh.dot(&(q0 - p0)), uh.dot(&(q1 - p0)));
    let (lo, hi) = (s0.min(s1).max(0.0), s0.max(s1).min(lu));
    if hi - lo <= 1e-9 * r {
        return None;
    }
    let w = q0 - p0;
    let perp = w - uh * uh.dot(&w);
    Some([p0 + uh * lo + perp * 0.5, p0 + uh * hi + perp * 0.5])
}

/// The closest points of the segments p0–p1 and q0–q1.
fn closest_on_segments(p0: V3, p1: V3, q0: V3, q1: V3) -> (V3, V3) {
    let (u, v, w) = (p1 - p0, q1 - q0, p0 - q0);
    let (a, b, c, dd, e) = (u.dot(&u), u.dot(&v), v.dot(&v), u.dot(&w), v.dot(&w));
    let den = a * c - b * b;
    let mut s = if den > 1e-14 * a * c {
        ((b * e - c * dd) / den).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let t = ((b * s + e) / c).clamp(0.0, 1.0);
    s = ((b * t - dd) / a).clamp(0.0, 1.0);
    (p0 + u * s, q0 + v * t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_4, PI};

    fn placed(s: &Shape, r: f64, q: Quat) -> Placed {
        Placed::new(s, r, &q)
    }

    fn pair(sa: &Shape, qa: Quat, sb: &Shape, qb: Quat, d: V3, alert: f64) -> Option<Manifold> {
        let (pa, pb) = (placed(sa, 1.0, qa), placed(sb, 1.0, qb));
        let mut out = Vec::new();
        let z = V3::zeros();
        let mut scratch = Scratch::default();
        contact_guarded(
            sa,
            &pa,
            &z,
            1.0,
            sb,
            &pb,
            d,
            1.0,
            alert,
            0.0,
            &mut scratch,
            &mut out,
        );
        out.first().copied()
    }

    /// The half side of the cube of circumscribed radius 1.
    fn h() -> f64 {
        1.0 / 3f64.sqrt()
    }

    fn id() -> Quat {
        Quat::identity()
    }

    #[test]
    fn cubes_face_to_face_touch_at_four_corners() {
        let c = Shape::cube();
        for gap in [-1e-3, 0.0, 1e-3] {
            let m = pair(&c, id(), &c, id(), V3::new(0.0, 0.0, 2.0 * h() + gap), 2e-3).unwrap();
            assert_eq!((m.len, m.touch), (4, Touch::Face));
            let mut corners: Vec<(i64, i64)> = m
                .points()
                .iter()
                .map(|p| {
                    assert!((p.normal - V3::z()).norm() < 1e-15);
                    assert!((p.gap - gap).abs() < 1e-14, "{}", p.gap);
                    assert!((p.point.z - (h() + gap / 2.0)).abs() < 1e-14);
                    (
                        (p.point.x / h()).round() as i64,
                        (p.point.y / h()).round() as i64,
                    )
                })
                .collect();
            corners.sort();
            assert_eq!(corners, vec![(-1, -1), (-1, 1), (1, -1), (1, 1)]);
            let mut f: Vec<u32> = m.points().iter().map(|p| p.feature).collect();
            f.sort();
            f.dedup();
            assert_eq!(f.len(), 4, "distinct features");
        }
        // beyond the alert distance: none
        assert!(pair(
            &c,
            id(),
            &c,
            id(),
            V3::new(0.0, 0.0, 2.0 * h() + 3e-3),
            2e-3
        )
        .is_none());
    }

    #[test]
    fn offset_and_turned_faces_are_clipped_to_their_common_area() {
        let c = Shape::cube();
        // b shifted by half a side along x: the overlap is a rectangle of half the area
        let m = pair(&c, id(), &c, id(), V3::new(h(), 0.3 * h(), 2.0 * h()), 1e-3).unwrap();
        assert_eq!((m.len, m.touch), (4, Touch::Face));
        let xs: Vec<f64> = m.points().iter().map(|p| p.point.x).collect();
        let ys: Vec<f64> = m.points().iter().map(|p| p.point.y).collect();
        let (x0, x1) = (
            xs.iter().cloned().fold(f64::INFINITY, f64::min),
            xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
        );
        let (y0, y1) = (
            ys.iter().cloned().fold(f64::INFINITY, f64::min),
            ys.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
        );
        assert!(
            (x0 - 0.0).abs() < 1e-14 && (x1 - h()).abs() < 1e-14,
            "{x0} {x1}"
        );
        assert!(
            (y0 + 0.7 * h()).abs() < 1e-14 && (y1 - h()).abs() < 1e-14,
            "{y0} {y1}"
        );
        // b turned by 45° about z: an octagon, reduced to 4 points spanning it
        let q = Quat::from_axis_angle(&V3::z_axis(), FRAC_PI_4);
        let m = pair(&c, id(), &c, q, V3::new(0.0, 0.0, 2.0 * h()), 1e-3).unwrap();
        assert_eq!((m.len, m.touch), (4, Touch::Face));
        for p in m.points() {
            assert!(p.point.x.abs() <= h() + 1e-14 && p.point.y.abs() <= h() + 1e-14);
            assert!(p.gap.abs() < 1e-14);
        }
        // the 4 kept span most of the octagon (area 8 (√2 − 1) h² ≈ 3.31 h²)
        let p: Vec<V3> = m.points().iter().map(|p| p.point).collect();
        let area = quad_area(&p);
        assert!(area > 2.0 * h() * h(), "{area}");
    }

    fn quad_area(p: &[V3]) -> f64 {
        // the convex hull's area of 4 points in a z plane
        let c = p.iter().sum::<V3>() / p.len() as f64;
        let mut q: Vec<V3> = p.to_vec();
        q.sort_by(|a, b| {
            (a.y - c.y)
                .atan2(a.x - c.x)
                .total_cmp(&(b.y - c.y).atan2(b.x - c.x))
        });
        let mut s = 0.0;
        for i in 0..q.len() {
            let (a, b) = (q[i] - c, q[(i + 1) % q.len()] - c);
            s += 0.5 * (a.x * b.y - a.y * b.x);
        }
        s
    }

    #[test]
    fn a_vertex_an_edge_and_two_crossing_edges() {
        let c = Shape::cube();
        // b's vertex (−1, −1, −1) h pointing down at a's top face
        let q = Quat::rotation_between(&V3::new(-1.0, -1.0, -1.0), &-V3::z()).unwrap();
        let zv = h() + 1.0 + 1e-4; // b's centre: its vertex 1e-4 above
        let m = pair(&c, id(), &c, q, V3::new(0.1, 0.05, zv), 1e-3).unwrap();
        assert_eq!((m.len, m.touch), (1, Touch::Vertex));
        assert!((m.points[0].gap - 1e-4).abs() < 1e-12);
        assert!((m.points[0].point - V3::new(0.1, 0.05, h() + 5e-5)).norm() < 1e-12);
        assert!((m.points[0].normal - V3::z()).norm() < 1e-15);
        // b turned by 45° about x: its lowest edge along x lies on a's top face, 2 points
        let q = Quat::from_axis_angle(&V3::x_axis(), FRAC_PI_4);
        let zc = h() + 2f64.sqrt() * h();
        let m = pair(&c, id(), &c, q, V3::new(0.2 * h(), 0.0, zc), 1e-3).unwrap();
        assert_eq!((m.len, m.touch), (2, Touch::Edge));
        let mut xs: Vec<f64> = m.points().iter().map(|p| p.point.x).collect();
        xs.sort_by(f64::total_cmp);
        assert!(
            (xs[0] + 0.8 * h()).abs() < 1e-12 && (xs[1] - h()).abs() < 1e-12,
            "{xs:?}"
        );
        for p in m.points() {
            assert!(p.gap.abs() < 1e-12 && p.point.y.abs() < 1e-12);
        }
        // a's top edge along x (turned about x), b's bottom edge along y (turned about y):
        // they cross at one point
        let qa = Quat::from_axis_angle(&V3::x_axis(), FRAC_PI_4);
        let qb = Quat::from_axis_angle(&V3::y_axis(), FRAC_PI_4);
        let top = 2f64.sqrt() * h();
        for gap in [-2e-4, 3e-4] {
            let m = pair(&c, qa, &c, qb, V3::new(0.1, -0.2, 2.0 * top + gap), 1e-3).unwrap();
            assert_eq!((m.len, m.touch), (1, Touch::Edge));
            let p = m.points[0];
            assert!((p.gap - gap).abs() < 1e-12, "{}", p.gap);
            assert!((p.normal - V3::z()).norm() < 1e-12, "{}", p.normal);
            assert!(
                (p.point - V3::new(0.1, 0.0, top + gap / 2.0)).norm() < 1e-12,
                "{}",
                p.point
            );
            assert_eq!(p.feature >> 30, 2);
        }
    }

    #[test]
    fn parallel_edges_on_each_other_give_a_finite_manifold() {
        // both turned by 45° about x: their edges along x touch along a line
        let c = Shape::cube();
        let q = Quat::from_axis_angle(&V3::x_axis(), FRAC_PI_4);
        let top = 2f64.sqrt() * h();
        let m = pair(&c, q, &c, q, V3::new(0.3 * h(), 0.0, 2.0 * top), 1e-3).unwrap();
        assert!(m.len >= 1 && m.len <= 4);
        for p in m.points() {
            assert!(p.gap.abs() < 1e-12);
            assert!(p.point.iter().all(|x| x.is_finite()));
            assert!((p.normal.norm() - 1.0).abs() < 1e-12);
            // the edges' common perpendicular, not one of the tied faces' normals, 45° off
            assert!((p.normal - V3::z()).norm() < 1e-12, "{}", p.normal);
            // the points on the common edge, between the two edges' ends
            assert!(p.point.y.abs() < 1e-12 && (p.point.z - top).abs() < 1e-12);
            assert!(p.point.x > -0.7 * h() - 1e-12 && p.point.x < h() + 1e-12);
        }
    }

    #[test]
    fn parallel_edges_apart_or_crossing_keep_their_perpendicular_and_beside_give_the_face() {
        // the two cubes of the test above, b moved up (apart), down (its edge past a's) and
        // sideways, with parry's distance as the oracle where they are apart
        let c = Shape::cube();
        let q = Quat::from_axis_angle(&V3::x_axis(), FRAC_PI_4);
        let top = 2f64.sqrt() * h();
        for dz in [1e-4, 1e-7, -1e-7, -1e-5] {
            let d = V3::new(0.3 * h(), 0.0, 2.0 * top + dz);
            let m = pair(&c, q, &c, q, d, 1e-3).unwrap();
            assert_eq!(m.len, 2, "{dz}");
            assert_eq!(m.touch, Touch::Edge);
            for p in m.points() {
                assert!((p.normal - V3::z()).norm() < 1e-9, "{dz}: {}", p.normal);
                assert!((p.gap - dz).abs() < 1e-12, "{dz}: {}", p.gap);
                assert!((p.point.z - (top + 0.5 * dz)).abs() < 1e-12);
            }
            if dz > 0.0 {
                assert!((parry_gap(&c, &q, &c, &q, d) - dz).abs() < 1e-9);
            }
        }
        // beside: b's edge 0.01 r off a's line sideways, no longer over it: the closest
        // features are b's edge and a's face, and the face's axis is the distance
        let d = V3::new(0.3 * h(), 0.01, 2.0 * top);
        let m = pair(&c, q, &c, q, d, 1e-2).unwrap();
        let n = V3::new(0.0, 1.0, 1.0).normalize();
        for p in m.points() {
            assert!((p.normal - n).norm() < 1e-12, "{}", p.normal);
            assert!((p.gap - 0.01 * n.y).abs() < 1e-12, "{}", p.gap);
        }
        assert!((parry_gap(&c, &q, &c, &q, d) - 0.01 * n.y).abs() < 1e-9);
    }

    /// parry's distance (GJK) or penetration (EPA) of two placed shapes: the oracle.
    fn parry_gap(sa: &Shape, qa: &Quat, sb: &Shape, qb: &Quat, d: V3) -> f64 {
        use parry3d_f64::math::{Pose3, Rot3, Vector};
        let poly = |s: &Shape| {
            let p: Vec<Vector> = s
                .vertices
                .iter()
                .map(|v| Vector::new(v.x, v.y, v.z))
                .collect();
            parry3d_f64::shape::ConvexPolyhedron::from_convex_hull(&p).unwrap()
        };
        let pose = |q: &Quat, t: V3| {
            let c = q.quaternion().coords;
            Pose3::from_parts(
                Vector::new(t.x, t.y, t.z),
                Rot3::from_xyzw(c.x, c.y, c.z, c.w),
            )
        };
        let c = parry3d_f64::query::contact(
            &pose(qa, V3::zeros()),
            &poly(sa),
            &pose(qb, d),
            &poly(sb),
            10.0,
        )
        .unwrap()
        .unwrap();
        c.dist
    }

    /// Six random hulls of 12 to 32 points on ellipsoids (the oracle tests' shapes).
    fn six_shapes() -> Vec<Shape> {
        (0..6)
            .map(|k| Shape::random(12 + 4 * k, [1.0, 0.8 - 0.1 * k as f64, 0.6], k as u64).unwrap())
            .collect()
    }

    /// How far along `dir` b's centre is when b just touches a (parry's gap 0, bisection).
    fn touching(sa: &Shape, qa: &Quat, sb: &Shape, qb: &Quat, dir: &V3) -> f64 {
        let (mut lo, mut hi) = (0.0, 2.0);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if parry_gap(sa, qa, sb, qb, dir * mid) < 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        hi
    }

    /// Two of `shapes` at random, turned at random, and a random direction with how far
    /// along it b's centre is when they touch: `(i, j, qa, qb, dir, that distance)`.
    fn near_touch(
        rng: &mut rand_pcg::Pcg64,
        shapes: &[Shape],
    ) -> (usize, usize, Quat, Quat, V3, f64) {
        use rand::RngExt;
        let n = shapes.len();
        let (i, j) = (rng.random_range(0..n), rng.random_range(0..n));
        let qa = Quat::from_scaled_axis(centred(rng).normalize() * 3.0 * rng.random::<f64>());
        let qb = Quat::from_scaled_axis(centred(rng).normalize() * 3.0 * rng.random::<f64>());
        let dir = centred(rng).normalize();
        let hi = touching(&shapes[i], &qa, &shapes[j], &qb, &dir);
        (i, j, qa, qb, dir, hi)
    }

    /// A random vector of the cube [−1/2, 1/2]³.
    fn centred(rng: &mut rand_pcg::Pcg64) -> V3 {
        use rand::RngExt;
        V3::new(
            rng.random::<f64>() - 0.5,
            rng.random::<f64>() - 0.5,
            rng.random::<f64>() - 0.5,
        )
    }

    #[test]
    fn the_cone_cut_keeps_every_edge_pair_that_can_matter() {
        // random pairs from apart by 0.05 to overlapping by 0.01 (radius 1), with margins
        // from 0 to 0.1: the cut search gives the same best axis and the same edge pairs
        // within the margin of the best face as the search over all edge pairs (a margin
        // so large that the cone is the whole sphere), and it leaves few of the edges
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
        let shapes = six_shapes();
        let (mut cut, mut all) = (Scratch::default(), Scratch::default());
        let (mut live, mut edges) = (0usize, 0usize);
        let mut edge_best = 0;
        for _ in 0..1500 {
            let (i, j, qa, qb, dir, hi) = near_touch(&mut rng, &shapes);
            let d = dir * (hi + 0.05 - 0.06 * rng.random::<f64>());
            let margin = 0.1 * rng.random::<f64>();
            let (pa, pb) = (placed(&shapes[i], 1.0, qa), placed(&shapes[j], 1.0, qb));
            let pair = Pair {
                sa: &shapes[i],
                pa: &pa,
                xa: &V3::zeros(),
                sb: &shapes[j],
                pb: &pb,
                d,
                r: 1.0,
            };
            let alert = 0.1;
            let best = pair.axes(alert, margin, &mut cut);
            let whole = pair.axes(alert, 1e9, &mut all);
            assert_eq!(best, whole);
            let Some(best) = best else { continue };
            if matches!(best, Axis::Edge(..)) {
                edge_best += 1;
            }
            let floor = cut
                .sep_a
                .iter()
                .chain(&cut.sep_b)
                .fold(f64::MIN, |m, &v| m.max(v))
                - margin;
            let within = |s: &Scratch| -> Vec<(usize, usize, u64)> {
                s.sep_edges
                    .iter()
                    .filter(|e| e.2 >= floor)
                    .map(|e| (e.0, e.1, e.2.to_bits()))
                    .collect()
            };
            assert_eq!(within(&cut), within(&all));
            live += cut.live_a.len() + cut.live_b.len();
            edges += shapes[i].edges.len() + shapes[j].edges.len();
        }
        assert!(
            edge_best > 50,
            "{edge_best} pairs with an edge pair as the best axis"
        );
        // measured: 0.29 of the edges are left
        let share = live as f64 / edges as f64;
        assert!(share < 0.5, "{share} of the edges left by the cut");
    }

    /// A pair of `shapes` at random near touch, `(i, j, qa, qb, d)`: b's centre at `d`.
    type PairAt = (usize, usize, Quat, Quat, V3);

    /// Random pairs near touch, along a random direction, overlapping by up to 0.005.
    fn along_a_direction(rng: &mut rand_pcg::Pcg64, shapes: &[Shape]) -> PairAt {
        use rand::RngExt;
        let (i, j, qa, qb, dir, hi) = near_touch(rng, shapes);
        (i, j, qa, qb, dir * (hi - 0.005 * rng.random::<f64>()))
    }

    /// Random pairs face to face: a face of b on a face of a, their planes within 0.005 of
    /// each other (overlapping), b spun at random about the common normal, the faces'
    /// centroids on one normal. The two faces, their sides' edge pairs and the other body's
    /// face are near-ties of the same contact.
    fn face_to_face(rng: &mut rand_pcg::Pcg64, shapes: &[Shape]) -> PairAt {
        use rand::RngExt;
        let n = shapes.len();
        let (i, j) = (rng.random_range(0..n), rng.random_range(0..n));
        let (sa, sb) = (&shapes[i], &shapes[j]);
        let (fa, fb) = (
            rng.random_range(0..sa.normals.len()),
            rng.random_range(0..sb.normals.len()),
        );
        let centroid = |s: &Shape, f: usize| -> V3 {
            let vs = &s.face_vertices[s.face_start[f] as usize..s.face_start[f + 1] as usize];
            vs.iter().map(|&v| s.vertices[v as usize]).sum::<V3>() / vs.len() as f64
        };
        let qa = Quat::from_scaled_axis(centred(rng).normalize() * 3.0 * rng.random::<f64>());
        let na = qa * sa.normals[fa];
        let turn_b = Quat::rotation_between(&sb.normals[fb], &(-na))
            .unwrap_or_else(|| Quat::from_scaled_axis(na.cross(&V3::x()).normalize() * PI));
        let spin = Quat::from_scaled_axis(na * (2.0 * PI * rng.random::<f64>()));
        let qb = spin * turn_b;
        let d = qa * centroid(sa, fa) - qb * centroid(sb, fb) - na * 0.005 * rng.random::<f64>();
        (i, j, qa, qb, d)
    }

    /// 1,500 pairs from `pairs` (from `seed`), then b turned by `turn` rad and moved by
    /// `shift` (radius 1): how many pairs were counted (with `faces_only`, those whose best
    /// axis is a face), and for the best axis alone and with the guards of twice the motion,
    /// how many overlaps after the motion (parry's) are deeper than every point's first-order
    /// prediction (with b's material velocity at the point) beyond the second-order
    /// tolerance, and the deepest of them.
    fn unforeseen_overlaps(
        seed: u64,
        pairs: fn(&mut rand_pcg::Pcg64, &[Shape]) -> PairAt,
        turn: f64,
        shift: f64,
        alert: f64,
        faces_only: bool,
    ) -> (usize, [usize; 2], [f64; 2]) {
        use rand::SeedableRng;
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let shapes = six_shapes();
        let margin = 2.0 * (turn + shift);
        let (mut counted, mut unforeseen) = (0usize, [0usize; 2]);
        let mut deeper = [0.0f64; 2];
        let mut scratch = Scratch::default();
        let mut out = Vec::new();
        for _ in 0..1500 {
            let (i, j, qa, qb, d) = pairs(&mut rng, &shapes);
            let (w, t) = (
                centred(&mut rng).normalize() * turn,
                centred(&mut rng).normalize() * shift,
            );
            let (qb2, d2) = (Quat::from_scaled_axis(w) * qb, d + t);
            let (pa, pb) = (placed(&shapes[i], 1.0, qa), placed(&shapes[j], 1.0, qb));
            let mut after = None;
            for (k, m) in [0.0, margin].into_iter().enumerate() {
                contact_guarded(
                    &shapes[i],
                    &pa,
                    &V3::zeros(),
                    1.0,
                    &shapes[j],
                    &pb,
                    d,
                    1.0,
                    alert,
                    m,
                    &mut scratch,
                    &mut out,
                );
                if faces_only && (out.is_empty() || out[0].points[0].feature >> 30 == 2) {
                    break;
                }
                let after = *after.get_or_insert_with(|| {
                    counted += 1;
                    parry_gap(&shapes[i], &qa, &shapes[j], &qb2, d2)
                });
                let predicted = out
                    .iter()
                    .flat_map(|m| m.points().iter())
                    .map(|p| p.gap + (t + w.cross(&(p.point - d))).dot(&p.normal))
                    .fold(f64::INFINITY, f64::min);
                let miss = predicted.min(0.0) - after;
                if after < 0.0 && miss > turn * turn {
                    unforeseen[k] += 1;
                    deeper[k] = deeper[k].max(miss);
                }
            }
        }
        (counted, unforeseen, deeper)
    }

    #[test]
    fn the_guarded_axes_foresee_the_overlap_a_small_motion_makes() {
        // random pairs near touch, then b turned by 0.02 rad and moved by 0.005 (radius 1):
        // the overlap after the motion (parry's) deeper than every point's first-order
        // prediction (with b's material velocity at the point) beyond the second-order
        // tolerance is unforeseen; the guarded axes (twice the motion) foresee most of what
        // the best axis alone does not
        let (turn, shift) = (0.02, 0.005);
        let (_, unforeseen, deeper) =
            unforeseen_overlaps(11, along_a_direction, turn, shift, 0.2, false);
        eprintln!(
            "unforeseen overlaps: best axis {} (deepest {:.2e}), guarded {} (deepest {:.2e})",
            unforeseen[0], deeper[0], unforeseen[1], deeper[1]
        );
        assert!(
            unforeseen[0] >= 20,
            "the test makes overlaps the best axis misses"
        );
        assert!(4 * unforeseen[1] < unforeseen[0], "{unforeseen:?}");
        // cubes face to face: the face of b under the face of a is within any margin, and
        // its corners are a's; they are not repeated
        let c = Shape::cube();
        let p = placed(&c, 1.0, id());
        let d = V3::new(0.1, 0.0, 2.0 * h() - 1e-4);
        let (mut scratch, mut out) = (Scratch::default(), Vec::new());
        contact_guarded(
            &c,
            &p,
            &V3::zeros(),
            1.0,
            &c,
            &p,
            d,
            1.0,
            0.01,
            0.5,
            &mut scratch,
            &mut out,
        );
        let n: usize = out.iter().map(|m| m.len).sum();
        assert_eq!((out[0].len, n), (4, 4));
    }

    #[test]
    fn a_face_axis_is_guarded_too() {
        // random pairs near touch whose best axis is a face, then b turned by 0.02 rad and
        // moved by 0.04 (radius 1: quick S3's collapse, 0.1 m/s and 100 rad/s over a step
        // of 2e-4 s at r = 5e-4 m): a vertex of b beyond a side of the reference face can
        // go round to the neighbouring face, and the clipped points of the reference face
        // do not foresee it; the guards of the face axes within twice the motion do
        let (faces, unforeseen, deeper) =
            unforeseen_overlaps(12, along_a_direction, 0.02, 0.04, 0.4, true);
        eprintln!(
            "{faces} face pairs; unforeseen overlaps: the face alone {} (deepest {:.2e}), guarded {} (deepest {:.2e})",
            unforeseen[0], deeper[0], unforeseen[1], deeper[1]
        );
        assert!(faces > 300, "{faces} pairs with a face as the best axis");
        assert!(
            unforeseen[0] >= 10,
            "the test makes overlaps the face alone misses: {unforeseen:?}"
        );
        assert_eq!(unforeseen[1], 0, "{unforeseen:?}");
    }

    #[test]
    fn faces_face_to_face_sliding_and_turning_are_guarded() {
        // quick S3's seed 3 near jamming (docs/accuracy.md): two faces face to face, turning
        // 2e-3 rad and sliding 5e-3 r a step. With 4 of a face's corners, a dropped corner
        // dips by the turn times its distance from them, unseen: a first-order miss. The
        // guards of a moving pair keep every corner, and the near-ties of the same contact
        // (the other body's face, the edge pairs of the faces' sides), whose points the best
        // face has, take no guard's place. What is left is second order: a point sliding on
        // a turning face, within twice the rotation check's estimate φ s + φ² l / 2 for a
        // lever l of 1 sliding s = shift + turn
        let (turn, shift) = (0.002, 0.005);
        let (pairs, unforeseen, deeper) =
            unforeseen_overlaps(13, face_to_face, turn, shift, 0.05, false);
        eprintln!(
            "{pairs} face-to-face pairs; unforeseen overlaps: the best axis alone {} (deepest {:.2e}), guarded {} (deepest {:.2e})",
            unforeseen[0], deeper[0], unforeseen[1], deeper[1]
        );
        let second = 2.0 * (turn * (turn + shift) + 0.5 * turn * turn);
        assert!(
            deeper[0] > 10.0 * second,
            "the test makes first-order overlaps the 4 points miss: {deeper:?}"
        );
        assert!(deeper[1] < second, "{deeper:?} against {second:e}");
    }

    #[test]
    fn random_pairs_agree_with_parrys_distance_and_overlap() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let shapes = six_shapes();
        let rq = |rng: &mut rand_pcg::Pcg64| Quat::from_scaled_axis(centred(rng) * 6.0);
        let (mut n_over, mut n_apart, mut n_exact) = (0, 0, 0);
        for _ in 0..400 {
            let (i, j) = (rng.random_range(0..6), rng.random_range(0..6));
            let (qa, qb) = (rq(&mut rng), rq(&mut rng));
            let dir = centred(&mut rng).normalize();
            // bring b along dir until parry says it touches within ±0.01
            let hi = touching(&shapes[i], &qa, &shapes[j], &qb, &dir);
            let t = hi + (rng.random::<f64>() - 0.5) * 0.02;
            let d = dir * t;
            let want = parry_gap(&shapes[i], &qa, &shapes[j], &qb, d);
            let m = pair(&shapes[i], qa, &shapes[j], qb, d, 0.05);
            let Some(m) = m else {
                assert!(want > -1e-9, "parry says {want}, no contact found");
                continue;
            };
            let got = m
                .points()
                .iter()
                .map(|p| p.gap)
                .fold(f64::INFINITY, f64::min);
            for p in m.points() {
                assert!(p.point.iter().all(|x| x.is_finite()));
                assert!((p.normal.norm() - 1.0).abs() < 1e-12);
            }
            if want < 0.0 {
                n_over += 1;
            } else {
                n_apart += 1;
            }
            // the best axis's separation: a lower bound of the distance, the overlap exact;
            // the closest point is among the manifold's, so its gap is that separation (the
            // incident face's points alone, clipped to the reference face, were no closer than
            // the bodies but could be much further: a vertex just outside the face was lost)
            let kind = if m.points[0].feature >> 30 == 2 {
                "edge"
            } else {
                "face"
            };
            assert!(
                got <= want.max(0.0) + 1e-9,
                "{kind}: ours {got}, parry {want}"
            );
            if want < 0.0 {
                assert!(got >= want - 1e-9, "{kind}: ours {got}, parry {want}");
            }
            if (got - want).abs() < 1e-9 {
                n_exact += 1;
            }
        }
        assert!(n_over > 100 && n_apart > 100, "{n_over} {n_apart}");
        assert!(
            n_exact * 10 > 9 * (n_over + n_apart),
            "{n_exact} exact of {}",
            n_over + n_apart
        );
    }

    #[test]
    fn a_vertex_just_beyond_the_reference_face_is_a_point() {
        // a cube (circumscribed radius 1, half side h) under an octahedron whose lowest
        // vertex is ε over the cube's top plane and δ beyond its edge: the best axis is the
        // top face's normal, the bodies are √(ε² + δ²) apart (vertex to edge), and the
        // octahedron's face clipped to the top face is ε + δ above it at the edge. The vertex
        // itself is a point: the pair's gap is ε, no more than the distance
        let h = 1.0 / 3f64.sqrt();
        let (eps, delta) = (0.01, 0.003);
        let d = V3::new(h + delta, 0.0, h + eps + 1.0);
        let (cube, octa) = (Shape::cube(), Shape::octahedron());
        let m = pair(&cube, id(), &octa, id(), d, 0.05).expect("a contact");
        assert_eq!(
            m.points[0].feature >> 30,
            0,
            "the cube's face is the reference"
        );
        let got = m
            .points()
            .iter()
            .map(|p| p.gap)
            .fold(f64::INFINITY, f64::min);
        let dist = parry_gap(&cube, &id(), &octa, &id(), d);
        assert!(
            (dist - (eps * eps + delta * delta).sqrt()).abs() < 1e-9,
            "{dist}"
        );
        assert!(
            (got - eps).abs() < 1e-12,
            "the pair's gap {got}, the distance {dist}"
        );
    }

    #[test]
    fn the_pair_either_way_round_sees_the_same_contact() {
        let s1 = Shape::random(16, [1.0, 0.7, 0.5], 11).unwrap();
        let s2 = Shape::random(24, [1.0, 1.0, 0.8], 12).unwrap();
        let qa = Quat::from_scaled_axis(V3::new(0.3, -1.2, 0.4));
        let qb = Quat::from_scaled_axis(V3::new(-0.7, 0.2, 2.1));
        let mut hits = 0;
        for k in 0..40 {
            let d = V3::new(1.1 + 0.01 * k as f64, 0.3, -0.2);
            let ab = pair(&s1, qa, &s2, qb, d, 0.05);
            let ba = pair(&s2, qb, &s1, qa, -d, 0.05);
            assert_eq!(ab.is_some(), ba.is_some(), "{k}");
            if let (Some(ab), Some(ba)) = (ab, ba) {
                hits += 1;
                let g = |m: &Manifold| {
                    m.points()
                        .iter()
                        .map(|p| p.gap)
                        .fold(f64::INFINITY, f64::min)
                };
                assert!((g(&ab) - g(&ba)).abs() < 1e-9, "{} {}", g(&ab), g(&ba));
                assert!((ab.points[0].normal + ba.points[0].normal).norm() < 1e-9);
            }
        }
        assert!(hits > 5, "{hits}");
    }
}
