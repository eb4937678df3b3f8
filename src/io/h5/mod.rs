//! HDF5 state files: written through the MPI-IO driver with collective hyperslab writes
//! (every rank writes its own rows), read back serially.
//!
//! Layout (every dataset has a `units` attribute and a `checksum`, see [`rows_checksum`]):
//! - root attributes: `schema_version` (this layout's version, [`SCHEMA_VERSION`]),
//!   `granmpi_version`, `input` (the input text), `method`, `stage`,
//!   `step`, `time`, `solid_fraction`, `box_lo`, `box_hi`, `periodic`, `units`,
//!   `converged`, `wall_id_convention`;
//! - `/particles`: `id` u64, `radius`, `density`, `position` N×3 (wrapped into the box on
//!   periodic axes), `velocity` N×3, `angular_velocity` N×3, `stress` N×3×3, `pressure`,
//!   `rank` (owner);
//! - `/contacts`: `i`, `j` (ids; `j = 2^64 − 1 − w` for wall w, walls numbered x lo, x hi,
//!   y lo, y hi, z lo, z hi), `point` M×3, `normal` M×3 (from i to j), `fn` (compressive
//!   positive), `ft` M×3 (tangential force on i), `gap` (δn < 0: overlap), `history` M×3
//!   (tangential spring), `rank`.
//! - wet scenes only (root attribute `cohesion = 1`; a dry file has `cohesion = 0` and none of
//!   these): root attributes `kappa`, `f0` (κ R_max), `p0` (f0/<d>²), `liquid_volume` (the
//!   input's amount), `liquid_bridges`, `liquid_held`, `liquid_distributed`;
//!   `/contacts/volume` (bridge volume, m³) and `/contacts/bonded` (u8), with the tensile
//!   bonds across a gap among the contact rows (gap > 0); `/particles/liquid` (held, m³).
//!
//! - polyhedra scenes only (root attribute `polyhedra = 1`; a sphere file has `polyhedra =
//!   0`, or no such attribute if older, and none of these): the shape table, the same for
//!   every rank and written once, in the body frame at a circumscribed radius of 1 (a
//!   particle is its shape scaled by its `radius` and turned by its `orientation`):
//!   `/shapes/vertices/position` V×3 and `/shapes/vertices/shape` (the shape each vertex is
//!   of, the vertices of a shape in a run, shape 0 first), `/shapes/faces/shape` and
//!   `/shapes/faces/size` (each face's shape and vertex count, the faces of a shape in a run)
//!   and `/shapes/face_vertices/vertex` (each face's vertices in turn, indices among its
//!   shape's vertices, counter-clockwise seen from outside); `/particles/orientation` N×4
//!   (the unit quaternion from the body frame to the lab frame, scalar first: w, x, y, z) and
//!   `/particles/shape` (u32, the row's shape); `/contacts/touch` (u8: 1 a vertex on a face,
//!   2 an edge on a face or two crossing edges, 3 a face on a face; every point of a pair
//!   has its pair's kind; the pair is `i`, `j`, and the paper's contact force of a pair is
//!   the sum over its rows).
//!
//! A file is written under a temporary name and renamed when complete, so a killed run
//! never leaves a partial file under the final name. It is written in the HDF5 1.8 format
//! or later (superblock version 2, checksummed superblock and object headers), with
//! fixed-length UTF-8 strings (kept in the checksummed object headers, where
//! variable-length ones would live in an unchecksummed global heap): damaged metadata is
//! refused by the library instead of crashing it. The data are covered by granmpi's own
//! checksum on every dataset. The reader refuses the earliest HDF5 format (superblock 0 or
//! 1, no checksums) before the library parses it, see [`check_format`], and checks what no
//! checksum covers (types, shapes, rows, values), see [`read_state`].

mod checksum;
mod reader;
mod schema;
mod table;
mod writer;

pub use checksum::{rows_checksum, Checksummed, CHECKSUM};
pub use reader::{
    check_format, check_type, open_dataset, read_attr, read_dataset, read_state, read_str_attr,
    read_table, RowGroup,
};
pub use schema::{
    check_finite, check_non_negative, check_positive, check_rows, check_schema_version,
    check_state, DATASETS, POLYHEDRA_DATASETS, ROOT_ATTRS, SCHEMA_VERSION,
};
pub use table::{
    bits3, fbits, from_bits3, particle_table, read_particle_table, scalar, scalar_table, Column,
    Table,
};
pub use writer::{partial_name, write_state, write_state_with};

use std::path::{Path, PathBuf};

use mpi::topology::SimpleCommunicator;

/// An I/O failure, with the file it concerns.
#[derive(Debug, Clone, PartialEq)]
pub struct IoError {
    /// The file.
    pub file: PathBuf,
    /// What went wrong.
    pub message: String,
}

impl std::fmt::Display for IoError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.file.display(), self.message)
    }
}

impl std::error::Error for IoError {}

/// Root attributes of a state file.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Meta {
    /// granmpi version.
    pub version: String,
    /// Input text.
    pub input: String,
    /// Method name.
    pub method: String,
    /// Stage name.
    pub stage: String,
    /// Step.
    pub step: u64,
    /// Time, s.
    pub time: f64,
    /// Solid fraction.
    pub solid_fraction: f64,
    /// Box lower corner.
    pub box_lo: [f64; 3],
    /// Box upper corner.
    pub box_hi: [f64; 3],
    /// Periodic axes.
    pub periodic: [bool; 3],
    /// Whether every stage so far reached its equilibrium criteria.
    pub converged: bool,
    /// The liquid of a wet scene (None: dry).
    pub wet: Option<WetMeta>,
}

/// Root attributes of a wet scene's file.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WetMeta {
    /// κ = 2π γs cos θ, N/m.
    pub kappa: f64,
    /// Reference force κ R_max, N.
    pub f0: f64,
    /// Reference pressure f0 / <d>², Pa.
    pub p0: f64,
    /// The scene's liquid volume, m³.
    pub liquid_volume: f64,
    /// Liquid on the pairs, m³.
    pub liquid_bridges: f64,
    /// Liquid held by the particles, m³.
    pub liquid_held: f64,
    /// Whether the liquid has been distributed (false in the dry stages before).
    pub distributed: bool,
}

impl WetMeta {
    /// The numbers, by their attribute names.
    pub fn named(&self) -> [(&'static str, f64); 6] {
        [
            ("kappa", self.kappa),
            ("f0", self.f0),
            ("p0", self.p0),
            ("liquid_volume", self.liquid_volume),
            ("liquid_bridges", self.liquid_bridges),
            ("liquid_held", self.liquid_held),
        ]
    }
}

/// Particle rows (this rank's).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ParticleRows {
    /// Ids.
    pub id: Vec<u64>,
    /// Radii, m.
    pub radius: Vec<f64>,
    /// Densities, kg/m³.
    pub density: Vec<f64>,
    /// Positions, m.
    pub position: Vec<[f64; 3]>,
    /// Velocities, m/s.
    pub velocity: Vec<[f64; 3]>,
    /// Angular velocities, rad/s.
    pub angular_velocity: Vec<[f64; 3]>,
    /// Particle stresses, Pa (row-major 3×3).
    pub stress: Vec<[f64; 9]>,
    /// Particle pressures, Pa.
    pub pressure: Vec<f64>,
    /// Liquid held outside bridges, m³ (wet scenes; empty otherwise).
    pub liquid: Vec<f64>,
    /// Orientations, unit quaternions (w, x, y, z) from the body frame to the lab frame
    /// (polyhedra scenes; empty otherwise).
    pub orientation: Vec<[f64; 4]>,
    /// Shape indices into the state's shape table (polyhedra scenes; empty otherwise).
    pub shape: Vec<u32>,
}

/// Fills row dataset `$row` of `$rows` from column `$name` of the first `$n` particles of
/// `$p` (`wrapped`: positions wrapped into `$sbox` on periodic axes).
macro_rules! state_row {
    ($rows:ident, $p:ident, $n:ident, $sbox:ident, $name:ident, ()) => {};
    ($rows:ident, $p:ident, $n:ident, $sbox:ident, $name:ident, ($row:ident, plain)) => {
        $rows.$row = $p.$name[..$n].iter().map(|v| (*v).into()).collect();
    };
    ($rows:ident, $p:ident, $n:ident, $sbox:ident, $name:ident, ($row:ident, wrapped)) => {
        $rows.$row = $p.$name[..$n]
            .iter()
            .map(|x| $sbox.wrap(x).into())
            .collect();
    };
}

/// The state rows' generator (see [`crate::particles::fields`]): the columns with a `row`.
macro_rules! owned_rows {
    ($(
        $(#[$doc:meta])*
        $name:ident : $ty:ty $([optional $var:ident])? {
            ghost: $ghost:literal, refresh: $refresh:literal, saved: $saved:ident,
            check: $check:ident, row: $row:tt $(,)?
        }
    ),* $(,)?) => {
        impl ParticleRows {
            /// The rows of the owned particles `0..n_own` of `p`: the columns that have a row
            /// dataset (id, radius, density, position wrapped into `sbox`, velocity, angular
            /// velocity), the given stresses (their pressures derived) and liquid (empty
            /// when dry).
            pub fn owned(
                p: &crate::particles::Particles,
                n_own: usize,
                sbox: &crate::domain::SimBox,
                stress: Vec<[f64; 9]>,
                liquid: Vec<f64>,
            ) -> Self {
                let mut rows = ParticleRows {
                    pressure: stress
                        .iter()
                        .map(crate::particles::stress::pressure)
                        .collect(),
                    stress,
                    liquid,
                    ..Default::default()
                };
                $(state_row!(rows, p, n_own, sbox, $name, $row);)*
                rows
            }
        }
    };
}

crate::particles::fields::particle_fields!(owned_rows);

/// Contact rows (this rank's; each contact on exactly one rank).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ContactRows {
    /// First id.
    pub i: Vec<u64>,
    /// Second id (or wall id).
    pub j: Vec<u64>,
    /// Contact points, m.
    pub point: Vec<[f64; 3]>,
    /// Unit normals from i to j.
    pub normal: Vec<[f64; 3]>,
    /// Compressive normal force, N.
    pub fnormal: Vec<f64>,
    /// Tangential force on i, N.
    pub ft: Vec<[f64; 3]>,
    /// Gap, m.
    pub gap: Vec<f64>,
    /// Tangential spring history, m.
    pub history: Vec<[f64; 3]>,
    /// Bridge volume, m³ (wet scenes; empty otherwise).
    pub volume: Vec<f64>,
    /// Bridge formed, 0 or 1 (wet scenes; empty otherwise).
    pub bonded: Vec<u8>,
    /// The kind of the pair's contact, 1 vertex, 2 edge, 3 face (polyhedra scenes; empty
    /// otherwise).
    pub touch: Vec<u8>,
}

impl ContactRows {
    /// Contact row `c` as the stress sums see it.
    pub fn force(&self, c: usize) -> crate::particles::stress::ContactForce {
        crate::particles::stress::ContactForce {
            normal: self.normal[c],
            fnormal: self.fnormal[c],
            ft: self.ft[c],
            gap: self.gap[c],
        }
    }

    /// Adds `−f ⊗ r_c` of row `c` to the (unscaled) stress sum `s` of its sphere on `side`, of
    /// radius `radius`.
    pub fn add_to_stress(
        &self,
        c: usize,
        s: &mut [f64; 9],
        radius: f64,
        side: crate::particles::stress::Side,
    ) {
        crate::particles::stress::add_sphere_contact(s, radius, &self.force(c), side);
    }
}

/// A whole state file's content.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct State {
    /// Root attributes.
    pub meta: Meta,
    /// Particles.
    pub particles: ParticleRows,
    /// Contacts.
    pub contacts: ContactRows,
    /// Owner rank of each particle row (read back only).
    pub particle_rank: Vec<u32>,
    /// The shapes (polyhedra scenes; None for spheres).
    pub shapes: Option<ShapeTable>,
}

/// The shapes of a polyhedra scene, in the body frame at a circumscribed radius of 1.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ShapeTable {
    /// Each shape's vertices.
    pub vertices: Vec<Vec<[f64; 3]>>,
    /// Each shape's faces: indices among its vertices, counter-clockwise seen from outside.
    pub faces: Vec<Vec<Vec<u32>>>,
}

impl ShapeTable {
    /// The volume of shape `k` (at a circumscribed radius of 1): the divergence theorem
    /// over its faces, each fanned into triangles from its first vertex.
    pub fn volume(&self, k: usize) -> f64 {
        let v = &self.vertices[k];
        let at = |i: u32| nalgebra::Vector3::from(v[i as usize]);
        let mut six = 0.0;
        for f in &self.faces[k] {
            for w in 2..f.len() {
                six += at(f[0]).dot(&at(f[w - 1]).cross(&at(f[w])));
            }
        }
        six / 6.0
    }
}

/// Which driver writes the file.
#[derive(Clone, Copy)]
pub enum Driver<'a> {
    /// MPI-IO with collective writes on this communicator.
    Mpi(&'a SimpleCommunicator),
    /// The default serial driver (unit tests without MPI).
    Serial,
}

impl<'a> Driver<'a> {
    /// Writes state files through this driver, errors as text (the protocol's writer).
    pub fn state_writer(self) -> impl Fn(&Path, &State) -> Result<(), String> + 'a {
        move |path: &Path, st: &State| write_state(path, st, self).map_err(|e| e.to_string())
    }

    /// Writes checkpoints (a state and its tables) through this driver, errors as text.
    pub fn checkpoint_writer(self) -> impl Fn(&Path, &State, &[Table]) -> Result<(), String> + 'a {
        move |path: &Path, st: &State, t: &[Table]| {
            write_state_with(path, st, t, self).map_err(|e| e.to_string())
        }
    }
}

fn err(file: &Path, e: impl std::fmt::Display) -> IoError {
    IoError {
        file: file.to_path_buf(),
        message: e.to_string(),
    }
}

/// The rows of an N×3 table as one slice.
pub(crate) fn flat3(v: &[[f64; 3]]) -> &[f64] {
    // SAFETY: [f64; 3] is three contiguous f64 with no padding.
    unsafe { std::slice::from_raw_parts(v.as_ptr() as *const f64, v.len() * 3) }
}

/// The rows of an N×3×3 table as one slice.
pub(crate) fn flat9(v: &[[f64; 9]]) -> &[f64] {
    // SAFETY: as above.
    unsafe { std::slice::from_raw_parts(v.as_ptr() as *const f64, v.len() * 9) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_serial_driver() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.h5");
        let mut s = State::default();
        s.meta = Meta {
            version: "x".into(),
            input: "a = 1\n".into(),
            method: "md".into(),
            stage: "st".into(),
            step: 7,
            time: 1.5,
            solid_fraction: 0.6,
            box_lo: [0.0; 3],
            box_hi: [1.0, 2.0, 3.0],
            periodic: [true, false, true],
            converged: true,
            wet: None,
        };
        s.particles = ParticleRows {
            id: vec![3, 1],
            radius: vec![0.1, 0.2],
            density: vec![1.0, 2.0],
            position: vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]],
            velocity: vec![[0.5; 3], [0.25; 3]],
            angular_velocity: vec![[0.0; 3], [1.0; 3]],
            stress: vec![[1.0; 9], [2.0; 9]],
            pressure: vec![1.0, 2.0],
            ..Default::default()
        };
        s.contacts = ContactRows {
            i: vec![1],
            j: vec![u64::MAX],
            point: vec![[0.0; 3]],
            normal: vec![[1.0, 0.0, 0.0]],
            fnormal: vec![2.0],
            ft: vec![[0.0, 0.1, 0.0]],
            gap: vec![-1e-6],
            history: vec![[0.0; 3]],
            ..Default::default()
        };
        write_state(&path, &s, Driver::Serial).unwrap();
        assert!(!partial_name(&path).exists());
        let r = read_state(&path).unwrap();
        assert_eq!(r.meta, s.meta);
        assert_eq!(r.particles, s.particles);
        assert_eq!(r.contacts, s.contacts);
        assert_eq!(r.particle_rank, vec![0, 0]);
        // empty contact table
        let mut e = s.clone();
        e.contacts = ContactRows::default();
        write_state(&path, &e, Driver::Serial).unwrap();
        assert_eq!(read_state(&path).unwrap().contacts, ContactRows::default());
        // a wet file carries the liquid
        let mut w = s.clone();
        w.meta.wet = Some(WetMeta {
            kappa: 0.45,
            f0: 4.5e-4,
            p0: 200.0,
            liquid_volume: 1e-7,
            liquid_bridges: 0.9e-7,
            liquid_held: 0.1e-7,
            distributed: true,
        });
        w.particles.liquid = vec![0.0, 1e-12];
        w.contacts.volume = vec![2e-12];
        w.contacts.bonded = vec![1];
        write_state(&path, &w, Driver::Serial).unwrap();
        assert_eq!(
            read_state(&path).unwrap(),
            State {
                particle_rank: vec![0, 0],
                ..w
            }
        );
        // a polyhedra file carries its shapes, orientations and kinds of contact
        use crate::geometry::polyhedron::Shape;
        let mut p = s.clone();
        let shapes = [
            Shape::cube(),
            Shape::random(12, [1.0, 0.7, 0.5], 3).unwrap(),
        ];
        p.shapes = Some(ShapeTable::of(&shapes));
        let h = std::f64::consts::FRAC_1_SQRT_2;
        p.particles.orientation = vec![[1.0, 0.0, 0.0, 0.0], [h, 0.0, h, 0.0]];
        p.particles.shape = vec![1, 0];
        p.contacts.touch = vec![3];
        write_state(&path, &p, Driver::Serial).unwrap();
        let back = read_state(&path).unwrap();
        assert_eq!(
            back,
            State {
                particle_rank: vec![0, 0],
                ..p.clone()
            }
        );
        let t = back.shapes.unwrap();
        assert_eq!(t.vertices[0].len(), 8);
        assert_eq!(t.faces[0].len(), 6);
        assert!(t.faces[0].iter().all(|f| f.len() == 4));
        // a sphere file says so
        write_state(&path, &s, Driver::Serial).unwrap();
        assert_eq!(read_state(&path).unwrap().shapes, None);
    }

    #[test]
    fn a_polyhedra_file_with_a_wrong_shape_table_or_orientation_is_refused() {
        use crate::geometry::polyhedron::Shape;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.h5");
        let mut s = State::default();
        s.meta.box_hi = [1.0; 3];
        s.particles = ParticleRows {
            id: vec![0],
            radius: vec![0.1],
            density: vec![1.0],
            position: vec![[0.5; 3]],
            velocity: vec![[0.0; 3]],
            angular_velocity: vec![[0.0; 3]],
            stress: vec![[0.0; 9]],
            pressure: vec![0.0],
            orientation: vec![[1.0, 0.0, 0.0, 0.0]],
            shape: vec![0],
            ..Default::default()
        };
        s.shapes = Some(ShapeTable::of(&[Shape::tetrahedron()]));
        write_state(&path, &s, Driver::Serial).unwrap();
        read_state(&path).unwrap();
        let refused = |st: &State, want: &str| {
            write_state(&path, st, Driver::Serial).unwrap();
            let e = read_state(&path).unwrap_err().to_string();
            assert!(e.contains(want), "{e}");
        };
        let mut b = s.clone();
        b.particles.orientation = vec![[1.0, 0.1, 0.0, 0.0]];
        refused(&b, "/particles/orientation: row 0 (particle id 0) has norm");
        let mut b = s.clone();
        b.particles.shape = vec![1];
        refused(
            &b,
            "/particles/shape: row 0 (particle id 0) is shape 1; allowed: 0 to 0",
        );
        let mut b = s.clone();
        b.shapes.as_mut().unwrap().faces[0][1] = vec![0, 1, 9];
        refused(&b, "shape 0 has a face with vertex 9; allowed: 0 to 3");
        let mut b = s.clone();
        b.shapes.as_mut().unwrap().vertices[0][2] = [2.0, 0.0, 0.0];
        refused(&b, "shape 0 has a vertex at distance 2 from its centre");
    }
}
