//! Convex polyhedra: a shape built once from points (their convex hull), in its body frame.
//!
//! A [`Shape`] is normalised: its centre of mass at the origin, its axes the principal axes of
//! inertia (the inertia tensor is diagonal in the body frame), and its circumscribed radius
//! about the centre of mass 1. A particle of a polyhedron scene is its shape scaled by its
//! `radius` column (the circumscribed radius: what the neighbour grid, the halo and the
//! packing generator already use for spheres, so that a sphere placement without overlap is
//! a polyhedron placement without overlap) and turned by its `orientation` column.
//!
//! The hull is parry3d-f64's fallible quickhull (`try_convex_hull`; the plain one panics on
//! degenerate input), its volume, centre of mass and inertia parry's exact integration over
//! the hull's tetrahedra. Coplanar triangles of the hull are merged into one face (a cube has
//! 6 faces, not 12), each face a convex polygon, counter-clockwise seen from outside. The
//! edges know their two faces and the vertices their faces: what the narrow phase
//! (`poly_poly`, `poly_wall`) walks.
//!
//! Shapes: the regular solids for tests ([`Shape::cube`], [`Shape::tetrahedron`],
//! [`Shape::octahedron`]) and random ones ([`Shape::random`]: the hull of N points drawn
//! uniformly on an ellipsoid, from a seed).

use nalgebra::{Matrix3, SymmetricEigen};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

use crate::particles::V3;

/// The most vertices, faces or edges a shape may have: feature ids (a contact's key) hold
/// each index in 8 bits.
pub const MAX_FEATURES: usize = 255;

/// An edge of a shape: its two vertices and the two faces that meet at it (the face on whose
/// boundary it runs from `a` to `b` counter-clockwise first).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Edge {
    /// First vertex.
    pub a: u32,
    /// Second vertex.
    pub b: u32,
    /// The face with the edge `a → b` on its boundary, and the face with `b → a`.
    pub faces: [u32; 2],
}

/// Why points make no shape.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ShapeError {
    /// Too few points, or points with no volume (coplanar, collinear, repeated).
    #[error("the points span no volume ({0})")]
    Degenerate(String),
    /// More features than a contact's key can name.
    #[error("the hull has {what} {n}, at most {max} are allowed")]
    TooMany {
        /// "vertices", "faces" or "edges".
        what: &'static str,
        /// How many it has.
        n: usize,
        /// [`MAX_FEATURES`].
        max: usize,
    },
}

/// A convex polyhedron in its body frame (see the module's text).
#[derive(Debug, Clone, PartialEq)]
pub struct Shape {
    /// Vertices, body frame (circumscribed radius 1).
    pub vertices: Vec<V3>,
    /// Face `k`'s vertices are `face_vertices[face_start[k]..face_start[k + 1]]`,
    /// counter-clockwise seen from outside.
    pub face_start: Vec<u32>,
    /// The faces' vertices, one face after the other.
    pub face_vertices: Vec<u32>,
    /// Outward unit normal of each face.
    pub normals: Vec<V3>,
    /// `normals[k] · v` for the vertices v of face k: its plane is `n · x = offset`.
    pub offsets: Vec<f64>,
    /// Edges, each once.
    pub edges: Vec<Edge>,
    /// The edge from `face_vertices[j]` to the face's next vertex, for each j.
    pub face_edges: Vec<u32>,
    /// Vertex `k`'s faces are `vertex_faces[vertex_face_start[k]..vertex_face_start[k + 1]]`.
    pub vertex_face_start: Vec<u32>,
    /// The faces of each vertex, one vertex after the other.
    pub vertex_faces: Vec<u32>,
    /// Volume (circumscribed radius 1).
    pub volume: f64,
    /// Principal moments of inertia at unit density (circumscribed radius 1): a particle of
    /// radius R and density ρ has `ρ R⁵ inertia`.
    pub inertia: V3,
}

impl Shape {
    /// The shape of the convex hull of `points` (any frame, any size).
    pub fn hull(points: &[V3]) -> Result<Shape, ShapeError> {
        if points.len() < 4 {
            return Err(ShapeError::Degenerate(format!(
                "{} points, a polyhedron needs 4",
                points.len()
            )));
        }
        if points.iter().any(|p| p.iter().any(|c| !c.is_finite())) {
            return Err(ShapeError::Degenerate("a non-finite point".into()));
        }
        let scale = points.iter().map(|p| p.amax()).fold(0.0, f64::max);
        if !(scale.is_finite() && scale > 0.0) {
            return Err(ShapeError::Degenerate("no finite nonzero point".into()));
        }
        let pts: Vec<parry3d_f64::math::Vector> = points
            .iter()
            .map(|p| parry3d_f64::math::Vector::new(p.x, p.y, p.z))
            .collect();
        let (hv, tris) = parry3d_f64::transformation::try_convex_hull(&pts)
            .map_err(|e| ShapeError::Degenerate(format!("{e:?}")))?;
        if tris.len() < 4 {
            return Err(ShapeError::Degenerate("a flat hull".into()));
        }
        let mp =
            parry3d_f64::mass_properties::MassProperties::from_convex_polyhedron(1.0, &hv, &tris);
        let volume = mp.mass();
        if volume.is_nan() || volume <= 1e-12 * scale.powi(3) {
            return Err(ShapeError::Degenerate(format!("volume {volume:e}")));
        }
        let com = V3::new(mp.local_com.x, mp.local_com.y, mp.local_com.z);
        let j = mp.reconstruct_inertia_matrix();
        let j = Matrix3::new(
            j.x_axis.x, j.y_axis.x, j.z_axis.x, j.x_axis.y, j.y_axis.y, j.z_axis.y, j.x_axis.z,
            j.y_axis.z, j.z_axis.z,
        );
        let rot = principal_axes(&j);
        let v: Vec<V3> = hv
            .iter()
            .map(|p| rot.transpose() * (V3::new(p.x, p.y, p.z) - com))
            .collect();
        let r = v.iter().map(|p| p.norm()).fold(0.0, f64::max);
        let v: Vec<V3> = v.iter().map(|p| p / r).collect();
        let jb = rot.transpose() * j * rot;
        let inertia = V3::new(jb[(0, 0)], jb[(1, 1)], jb[(2, 2)]) / r.powi(5);
        Shape::from_triangles(v, &tris, volume / r.powi(3), inertia)
    }

    /// Faces, edges and adjacency from the hull's triangles (vertices already in the body
    /// frame): coplanar neighbouring triangles merged, unused vertices dropped.
    fn from_triangles(
        v: Vec<V3>,
        tris: &[[u32; 3]],
        volume: f64,
        inertia: V3,
    ) -> Result<Shape, ShapeError> {
        const COPLANAR: f64 = 1e-9;
        let plane = |t: &[u32; 3]| {
            let (a, b, c) = (v[t[0] as usize], v[t[1] as usize], v[t[2] as usize]);
            let n = (b - a).cross(&(c - a)).normalize();
            (n, n.dot(&a))
        };
        // union of triangles sharing an edge and a plane
        let mut parent: Vec<usize> = (0..tris.len()).collect();
        fn root(p: &mut [usize], mut i: usize) -> usize {
            while p[i] != i {
                p[i] = p[p[i]];
                i = p[i];
            }
            i
        }
        let mut by_edge = std::collections::BTreeMap::new();
        for (k, t) in tris.iter().enumerate() {
            for e in 0..3 {
                let (a, b) = (t[e], t[(e + 1) % 3]);
                by_edge.insert((a, b), k);
            }
        }
        for (k, t) in tris.iter().enumerate() {
            let (nk, dk) = plane(t);
            for e in 0..3 {
                let (a, b) = (t[e], t[(e + 1) % 3]);
                let Some(&j) = by_edge.get(&(b, a)) else {
                    return Err(ShapeError::Degenerate("an open hull".into()));
                };
                let (nj, dj) = plane(&tris[j]);
                if nk.dot(&nj) > 1.0 - COPLANAR && (dk - dj).abs() < COPLANAR {
                    let (rk, rj) = (root(&mut parent, k), root(&mut parent, j));
                    parent[rk.max(rj)] = rk.min(rj);
                }
            }
        }
        let mut groups: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
        for k in 0..tris.len() {
            let r = root(&mut parent, k);
            groups.entry(r).or_default().push(k);
        }
        // each face: its points' 2-D hull in the face plane, counter-clockwise from outside
        let mut faces: Vec<(V3, Vec<u32>)> = Vec::new();
        for ks in groups.values() {
            let mut n = V3::zeros();
            let mut ids: Vec<u32> = Vec::new();
            for &k in ks {
                let t = &tris[k];
                let (a, b, c) = (v[t[0] as usize], v[t[1] as usize], v[t[2] as usize]);
                n += (b - a).cross(&(c - a));
                ids.extend_from_slice(t);
            }
            let n = n.normalize();
            ids.sort_unstable();
            ids.dedup();
            faces.push((n, polygon(&v, &ids, &n)));
        }
        // vertices some face keeps, renumbered in their order
        let mut used = vec![u32::MAX; v.len()];
        let mut vertices = Vec::new();
        for (_, f) in &faces {
            for &i in f {
                if used[i as usize] == u32::MAX {
                    used[i as usize] = vertices.len() as u32;
                    vertices.push(v[i as usize]);
                }
            }
        }
        let mut face_start = vec![0u32];
        let mut face_vertices = Vec::new();
        let mut normals = Vec::new();
        let mut offsets = Vec::new();
        for (n, f) in &faces {
            face_vertices.extend(f.iter().map(|&i| used[i as usize]));
            face_start.push(face_vertices.len() as u32);
            normals.push(*n);
            let o = f.iter().map(|&i| n.dot(&v[i as usize])).sum::<f64>() / f.len() as f64;
            offsets.push(o);
        }
        // edges: each directed boundary edge of a face, paired with its reverse
        let mut directed = std::collections::BTreeMap::new();
        for k in 0..normals.len() {
            let f = &face_vertices[face_start[k] as usize..face_start[k + 1] as usize];
            for e in 0..f.len() {
                directed.insert((f[e], f[(e + 1) % f.len()]), k as u32);
            }
        }
        let mut edges = Vec::new();
        for (&(a, b), &fa) in &directed {
            if a < b {
                let Some(&fb) = directed.get(&(b, a)) else {
                    return Err(ShapeError::Degenerate("faces that do not close".into()));
                };
                edges.push(Edge {
                    a,
                    b,
                    faces: [fa, fb],
                });
            }
        }
        let edge_of = |a: u32, b: u32| {
            edges
                .iter()
                .position(|e| (e.a, e.b) == (a.min(b), a.max(b)))
                .expect("every boundary edge is an edge") as u32
        };
        let mut face_edges = Vec::with_capacity(face_vertices.len());
        for k in 0..normals.len() {
            let f = &face_vertices[face_start[k] as usize..face_start[k + 1] as usize];
            for e in 0..f.len() {
                face_edges.push(edge_of(f[e], f[(e + 1) % f.len()]));
            }
        }
        let (nv, nf, ne) = (vertices.len(), normals.len(), edges.len());
        if nv + nf != ne + 2 {
            return Err(ShapeError::Degenerate(format!(
                "{nv} vertices, {nf} faces and {ne} edges break Euler's formula"
            )));
        }
        for (what, n) in [("vertices", nv), ("faces", nf), ("edges", ne)] {
            if n > MAX_FEATURES {
                return Err(ShapeError::TooMany {
                    what,
                    n,
                    max: MAX_FEATURES,
                });
            }
        }
        let mut vertex_face_start = vec![0u32];
        let mut vertex_faces = Vec::new();
        for i in 0..nv as u32 {
            for k in 0..nf {
                if face_vertices[face_start[k] as usize..face_start[k + 1] as usize].contains(&i) {
                    vertex_faces.push(k as u32);
                }
            }
            vertex_face_start.push(vertex_faces.len() as u32);
        }
        Ok(Shape {
            vertices,
            face_start,
            face_vertices,
            normals,
            offsets,
            edges,
            face_edges,
            vertex_face_start,
            vertex_faces,
            volume,
            inertia,
        })
    }

    /// A cube (its faces along the body axes).
    pub fn cube() -> Shape {
        let mut p = Vec::new();
        for i in 0..8 {
            let s = |b: i32| if i & b != 0 { 1.0 } else { -1.0 };
            p.push(V3::new(s(1), s(2), s(4)));
        }
        Shape::hull(&p).expect("a cube")
    }

    /// A regular tetrahedron.
    pub fn tetrahedron() -> Shape {
        let p = [
            V3::new(1.0, 1.0, 1.0),
            V3::new(1.0, -1.0, -1.0),
            V3::new(-1.0, 1.0, -1.0),
            V3::new(-1.0, -1.0, 1.0),
        ];
        Shape::hull(&p).expect("a tetrahedron")
    }

    /// A regular octahedron (its vertices on the body axes).
    pub fn octahedron() -> Shape {
        let mut p = Vec::new();
        for k in 0..3 {
            for s in [1.0, -1.0] {
                let mut e = V3::zeros();
                e[k] = s;
                p.push(e);
            }
        }
        Shape::hull(&p).expect("an octahedron")
    }

    /// The hull of `n` points drawn uniformly on the unit sphere and stretched to the
    /// ellipsoid of semi-axes `axes`, from `seed` (the same shape on every rank).
    pub fn random(n: usize, axes: [f64; 3], seed: u64) -> Result<Shape, ShapeError> {
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut p = Vec::with_capacity(n);
        while p.len() < n {
            let u: f64 = 2.0 * rng.random::<f64>() - 1.0;
            let phi: f64 = std::f64::consts::TAU * rng.random::<f64>();
            let s = (1.0 - u * u).sqrt();
            p.push(V3::new(
                axes[0] * s * phi.cos(),
                axes[1] * s * phi.sin(),
                axes[2] * u,
            ));
        }
        Shape::hull(&p)
    }

    /// The number of faces.
    pub fn n_faces(&self) -> usize {
        self.normals.len()
    }

    /// Face `k`'s vertex indices.
    pub fn face(&self, k: usize) -> &[u32] {
        &self.face_vertices[self.face_start[k] as usize..self.face_start[k + 1] as usize]
    }

    /// The edges of face `k`, in the order of its vertices (edge j from vertex j to j + 1).
    pub fn face_edge_ids(&self, k: usize) -> &[u32] {
        &self.face_edges[self.face_start[k] as usize..self.face_start[k + 1] as usize]
    }

    /// Vertex `i`'s faces.
    pub fn faces_of(&self, i: usize) -> &[u32] {
        &self.vertex_faces
            [self.vertex_face_start[i] as usize..self.vertex_face_start[i + 1] as usize]
    }

    /// The volume-equivalent diameter over the circumscribed one: `(6 V / π)^(1/3) / 2`.
    pub fn equivalent_diameter_ratio(&self) -> f64 {
        (6.0 * self.volume / std::f64::consts::PI).cbrt() / 2.0
    }
}

/// A rotation whose columns are principal axes of the symmetric `j` (right-handed, in a fixed
/// order): the identity when `j` is diagonal already (a cube keeps its axes).
fn principal_axes(j: &Matrix3<f64>) -> Matrix3<f64> {
    let tr = j.trace().abs();
    let off = j[(0, 1)].abs() + j[(0, 2)].abs() + j[(1, 2)].abs();
    if off <= 1e-12 * tr {
        return Matrix3::identity();
    }
    let e = SymmetricEigen::new(*j);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| e.eigenvalues[a].total_cmp(&e.eigenvalues[b]));
    let mut r = Matrix3::zeros();
    for (c, &k) in order.iter().enumerate() {
        let mut col = e.eigenvectors.column(k).into_owned();
        // a fixed sign: the largest component positive
        let m = col.iamax();
        if col[m] < 0.0 {
            col = -col;
        }
        r.set_column(c, &col);
    }
    if r.determinant() < 0.0 {
        let c = -r.column(2).into_owned();
        r.set_column(2, &c);
    }
    r
}

/// The points `ids` of one face (normal `n`) as a convex polygon, counter-clockwise seen from
/// outside (along −n), points inside or on an edge of it dropped.
fn polygon(v: &[V3], ids: &[u32], n: &V3) -> Vec<u32> {
    let (t1, t2) = super::tangents(n);
    let mut p: Vec<(f64, f64, u32)> = ids
        .iter()
        .map(|&i| {
            let x = v[i as usize];
            (x.dot(&t1), x.dot(&t2), i)
        })
        .collect();
    p.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    // Andrew's monotone chain; (t1, t2, n) is right-handed, so counter-clockwise in (t1, t2)
    // is counter-clockwise seen from outside
    let cross = |o: &(f64, f64, u32), a: &(f64, f64, u32), b: &(f64, f64, u32)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let scale = p
        .iter()
        .map(|q| q.0.abs().max(q.1.abs()))
        .fold(0.0, f64::max);
    let eps = 1e-12 * scale * scale;
    let mut hull: Vec<(f64, f64, u32)> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &(f64, f64, u32)>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for q in iter {
            while hull.len() >= start + 2
                && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], q) <= eps
            {
                hull.pop();
            }
            hull.push(*q);
        }
        hull.pop();
    }
    hull.iter().map(|q| q.2).collect()
}

/// The state files' shape table (`io::h5`) of `shapes` (here: the files' layer sits below the
/// geometry's).
impl crate::io::h5::ShapeTable {
    /// The table of `shapes`.
    pub fn of(shapes: &[Shape]) -> crate::io::h5::ShapeTable {
        crate::io::h5::ShapeTable {
            vertices: shapes
                .iter()
                .map(|s| s.vertices.iter().map(|&v| v.into()).collect())
                .collect(),
            faces: shapes
                .iter()
                .map(|s| (0..s.n_faces()).map(|k| s.face(k).to_vec()).collect())
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_closed(s: &Shape) {
        // every face planar and outward, every vertex inside every face's plane
        for k in 0..s.n_faces() {
            for &i in s.face(k) {
                assert!((s.normals[k].dot(&s.vertices[i as usize]) - s.offsets[k]).abs() < 1e-12);
            }
            for v in &s.vertices {
                assert!(s.normals[k].dot(v) <= s.offsets[k] + 1e-12);
            }
            assert!(s.offsets[k] > 0.0, "the centre of mass is inside");
            // counter-clockwise seen from outside: the polygon's area vector along the normal
            let f = s.face(k);
            let mut a = V3::zeros();
            for e in 0..f.len() {
                a += s.vertices[f[e] as usize].cross(&s.vertices[f[(e + 1) % f.len()] as usize]);
            }
            assert!(a.dot(&s.normals[k]) > 0.0);
        }
        let r = s.vertices.iter().map(|v| v.norm()).fold(0.0, f64::max);
        assert!((r - 1.0).abs() < 1e-14);
        // the centre of mass at the origin: the mean of the tetrahedra's centroids
        let mut m = V3::zeros();
        let mut vol = 0.0;
        for k in 0..s.n_faces() {
            let f = s.face(k);
            for e in 1..f.len() - 1 {
                let (a, b, c) = (
                    s.vertices[f[0] as usize],
                    s.vertices[f[e] as usize],
                    s.vertices[f[e + 1] as usize],
                );
                let dv = a.dot(&b.cross(&c)) / 6.0;
                vol += dv;
                m += (a + b + c) / 4.0 * dv;
            }
        }
        assert!((vol - s.volume).abs() < 1e-12 * s.volume);
        assert!(m.norm() < 1e-12, "centre of mass {m}");
        for e in &s.edges {
            assert!(s.face(e.faces[0] as usize).contains(&e.a));
            assert!(s.face(e.faces[1] as usize).contains(&e.b));
        }
        for k in 0..s.n_faces() {
            let (f, fe) = (s.face(k), s.face_edge_ids(k));
            for j in 0..f.len() {
                let e = s.edges[fe[j] as usize];
                let (a, b) = (f[j], f[(j + 1) % f.len()]);
                assert_eq!((e.a, e.b), (a.min(b), a.max(b)));
                assert!(e.faces.contains(&(k as u32)));
            }
        }
    }

    #[test]
    fn the_regular_solids_have_their_exact_volume_and_inertia() {
        let c = Shape::cube();
        assert_eq!((c.vertices.len(), c.n_faces(), c.edges.len()), (8, 6, 12));
        check_closed(&c);
        // side a = 2/√3 (circumscribed radius 1): V = a³, I = V a²/6
        let a = 2.0 / 3f64.sqrt();
        assert!((c.volume - a.powi(3)).abs() < 1e-14);
        for k in 0..3 {
            assert!((c.inertia[k] - a.powi(5) / 6.0).abs() < 1e-14);
        }
        // the faces along the axes: the cube keeps its body axes
        for k in 0..6 {
            assert!((c.normals[k].amax() - 1.0).abs() < 1e-15);
        }
        let t = Shape::tetrahedron();
        assert_eq!((t.vertices.len(), t.n_faces(), t.edges.len()), (4, 4, 6));
        check_closed(&t);
        // edge a = 4/√6 (circumscribed radius 1): V = a³/(6√2), I = V a²/20
        let a = 4.0 / 6f64.sqrt();
        let v = a.powi(3) / (6.0 * 2f64.sqrt());
        assert!((t.volume - v).abs() < 1e-14);
        for k in 0..3 {
            assert!((t.inertia[k] - v * a * a / 20.0).abs() < 1e-14);
        }
        let o = Shape::octahedron();
        assert_eq!((o.vertices.len(), o.n_faces(), o.edges.len()), (6, 8, 12));
        check_closed(&o);
        // V = 4/3, I = V/5 ·... (vertices at distance 1: I = 2/5 · V · 1/2 = V/5)
        assert!((o.volume - 4.0 / 3.0).abs() < 1e-14);
        for k in 0..3 {
            assert!((o.inertia[k] - 0.2 * 4.0 / 3.0).abs() < 1e-14);
        }
    }

    #[test]
    fn random_shapes_are_closed_convex_and_in_their_principal_frame() {
        for seed in 0..20 {
            let axes = if seed % 2 == 0 {
                [1.0, 1.0, 1.0]
            } else {
                [1.0, 0.6, 0.3]
            };
            let s = Shape::random(20, axes, seed).unwrap();
            check_closed(&s);
            assert!(s.vertices.len() >= 4 && s.vertices.len() <= 20);
            // the inertia tensor is diagonal in the body frame: recompute it from the
            // tetrahedra and compare
            let mut j = Matrix3::<f64>::zeros();
            for k in 0..s.n_faces() {
                let f = s.face(k);
                for e in 1..f.len() - 1 {
                    let p = [
                        s.vertices[f[0] as usize],
                        s.vertices[f[e] as usize],
                        s.vertices[f[e + 1] as usize],
                    ];
                    let dv = p[0].dot(&p[1].cross(&p[2])) / 6.0;
                    // second moments of a tetrahedron with a vertex at the origin
                    let mut c = Matrix3::<f64>::zeros();
                    let sum = p[0] + p[1] + p[2];
                    for a in 0..3 {
                        for b in 0..3 {
                            let mut m = sum[a] * sum[b];
                            for q in &p {
                                m += q[a] * q[b];
                            }
                            c[(a, b)] = dv * m / 20.0;
                        }
                    }
                    j += Matrix3::identity() * c.trace() - c;
                }
            }
            let scale = j.trace();
            for a in 0..3 {
                assert!((j[(a, a)] - s.inertia[a]).abs() < 1e-10 * scale);
                for b in 0..3 {
                    if a != b {
                        assert!(j[(a, b)].abs() < 1e-10 * scale, "{j}");
                    }
                }
            }
            assert_eq!(
                Shape::random(20, axes, seed).unwrap(),
                s,
                "the same seed, the same bits"
            );
        }
        // an elongated, flat shape: its inertia sorted, the long axis last
        let s = Shape::random(30, [1.0, 0.3, 0.1], 7).unwrap();
        assert!(s.inertia[0] < s.inertia[1] && s.inertia[1] < s.inertia[2]);
    }

    #[test]
    fn degenerate_points_are_refused_not_a_panic() {
        let flat: Vec<V3> = (0..10)
            .map(|i| V3::new(i as f64, (i * i % 7) as f64, 0.0))
            .collect();
        assert!(matches!(Shape::hull(&flat), Err(ShapeError::Degenerate(_))));
        let line: Vec<V3> = (0..10).map(|i| V3::new(i as f64, 0.0, 0.0)).collect();
        assert!(Shape::hull(&line).is_err());
        assert!(Shape::hull(&[V3::zeros(); 6]).is_err());
        assert!(Shape::hull(&[V3::new(f64::NAN, 0.0, 0.0); 6]).is_err());
        assert!(Shape::hull(&[V3::x(), V3::y(), V3::z()]).is_err());
        // points inside the hull, and on its faces, are dropped
        let mut p = vec![V3::new(0.1, 0.2, 0.0), V3::new(1.0, 0.0, 0.0)];
        for i in 0..8 {
            let s = |b: i32| if i & b != 0 { 1.0 } else { -1.0 };
            p.push(V3::new(s(1), s(2), s(4)));
        }
        let c = Shape::hull(&p).unwrap();
        assert_eq!((c.vertices.len(), c.n_faces()), (8, 6));
    }
}
