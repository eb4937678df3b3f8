//! A state file read for analysis: particles, the force-carrying particle–particle
//! contacts and bonds (as network edges with their periodic image shifts), wall contacts.

use std::path::{Path, PathBuf};

use crate::io::h5::{self, ContactRows, Meta, State};

use super::network::Edge;

/// First wall id (`j = 2^64 − 1 − w`, w < 6, marks a wall contact).
const WALL_IDS: u64 = u64::MAX - 5;

/// An error of the analysis: the file (or option) and what is wrong.
#[derive(Debug, Clone, PartialEq)]
pub struct AnalysisError {
    /// The file, or the option, at fault.
    pub what: String,
    /// What is wrong, and what is allowed.
    pub message: String,
    /// Exit code: 2 bad input, 4 output not written.
    pub code: i32,
}

impl std::fmt::Display for AnalysisError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.what, self.message)
    }
}

impl std::error::Error for AnalysisError {}

impl AnalysisError {
    /// A bad input file or option.
    pub fn input(what: impl std::fmt::Display, message: impl Into<String>) -> Self {
        AnalysisError {
            what: what.to_string(),
            message: message.into(),
            code: crate::exit::BAD_INPUT,
        }
    }
    /// An output that could not be written.
    pub fn output(what: &Path, e: impl std::fmt::Display) -> Self {
        AnalysisError {
            what: what.display().to_string(),
            message: format!("cannot write: {e}"),
            code: crate::exit::IO,
        }
    }
}

/// One result file, ready for the statistics.
#[derive(Debug, Clone)]
pub struct Sample {
    /// Label in tables and legends.
    pub label: String,
    /// The file.
    pub path: PathBuf,
    /// Its root attributes.
    pub meta: Meta,
    /// Particle radii.
    pub radius: Vec<f64>,
    /// Particle centres (wrapped into the box on periodic axes).
    pub position: Vec<[f64; 3]>,
    /// Particle stresses from the file (row-major, compression positive).
    pub stress: Vec<[f64; 9]>,
    /// Particle pressures from the file.
    pub pressure: Vec<f64>,
    /// The force-carrying particle–particle contacts and bonds.
    pub edges: Vec<Edge>,
    /// Their normal forces (compressive positive).
    pub fnormal: Vec<f64>,
    /// Their unit normals (from a to b).
    pub normal: Vec<[f64; 3]>,
    /// Their tangential forces (on a).
    pub ft: Vec<[f64; 3]>,
    /// Their gaps (negative: overlap).
    pub gap: Vec<f64>,
    /// Particle index of each force-carrying wall contact.
    pub wall_particle: Vec<usize>,
    /// Wall number (0 x lo, 1 x hi, ..., 5 z hi) of each.
    pub wall: Vec<usize>,
    /// Normal force of each (on the wall, compressive positive).
    pub wall_fn: Vec<f64>,
    /// Whether the file is of polyhedra (a contact is then a pair of bodies, summed over
    /// its points: [`pair_sums`]).
    pub polyhedra: bool,
    /// The kind of each force-carrying particle–particle contact, 1 vertex, 2 edge, 3 face
    /// (polyhedra; empty for spheres).
    pub touch: Vec<u8>,
    /// Each particle's volume, m³ (a polyhedron's from the shape table, a sphere's from its
    /// radius).
    pub volume_of: Vec<f64>,
    /// The contact rows as stored (for the particle-stress check).
    pub rows: ContactRows,
    /// Particle ids.
    pub id: Vec<u64>,
}

/// The rows of a polyhedra file summed per pair (the same `i` and `j`, in the order of their
/// first row): the normal force the sum of the points' normal forces, the normal the
/// direction of the sum of their normal force vectors (the first point's when that is 0),
/// the tangential force the sum of theirs, the gap the smallest, the kind the first's (a
/// pair's points share it). Wall rows are summed per particle and wall alike.
pub fn pair_sums(c: &ContactRows) -> ContactRows {
    let mut out = ContactRows::default();
    let mut at: std::collections::HashMap<(u64, u64), usize> = std::collections::HashMap::new();
    let mut vec_n: Vec<[f64; 3]> = Vec::new();
    for r in 0..c.i.len() {
        let k = *at.entry((c.i[r], c.j[r])).or_insert_with(|| {
            out.i.push(c.i[r]);
            out.j.push(c.j[r]);
            out.point.push(c.point[r]);
            out.normal.push(c.normal[r]);
            out.fnormal.push(0.0);
            out.ft.push([0.0; 3]);
            out.gap.push(f64::INFINITY);
            out.history.push([0.0; 3]);
            out.touch.push(c.touch[r]);
            vec_n.push([0.0; 3]);
            out.i.len() - 1
        });
        out.fnormal[k] += c.fnormal[r];
        for a in 0..3 {
            out.ft[k][a] += c.ft[r][a];
            vec_n[k][a] += c.fnormal[r] * c.normal[r][a];
        }
        out.gap[k] = out.gap[k].min(c.gap[r]);
    }
    for (k, v) in vec_n.iter().enumerate() {
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if l > 0.0 {
            out.normal[k] = [v[0] / l, v[1] / l, v[2] / l];
        }
    }
    out
}

impl Sample {
    /// Reads and checks a granmpi state file.
    pub fn read(path: &Path, label: &str) -> Result<Sample, AnalysisError> {
        let state = h5::read_state(path).map_err(|e| AnalysisError {
            what: e.file.display().to_string(),
            message: e.message,
            code: crate::exit::BAD_INPUT,
        })?;
        Sample::from_state(state, path, label)
    }

    /// Builds a sample from a state already in memory.
    pub fn from_state(state: State, path: &Path, label: &str) -> Result<Sample, AnalysisError> {
        let State {
            meta,
            particles,
            contacts,
            shapes,
            ..
        } = state;
        let polyhedra = shapes.is_some();
        let bad = |m: String| AnalysisError::input(path.display(), m);
        let n = particles.id.len();
        if n == 0 {
            return Err(bad(
                "the file holds no particles (/particles/id is empty)".into()
            ));
        }
        if particles.stress.len() != n || particles.pressure.len() != n {
            return Err(bad(format!(
                "/particles/stress and /particles/pressure must have one row per particle ({n}); they have {} and {}",
                particles.stress.len(),
                particles.pressure.len()
            )));
        }
        let m = contacts.i.len();
        let lens = [
            ("j", contacts.j.len()),
            ("normal", contacts.normal.len()),
            ("fn", contacts.fnormal.len()),
            ("ft", contacts.ft.len()),
            ("gap", contacts.gap.len()),
        ];
        if let Some((name, l)) = lens.iter().find(|(_, l)| *l != m) {
            return Err(bad(format!(
                "/contacts/{name} has {l} rows, /contacts/i has {m}: the contact datasets must have the same length"
            )));
        }
        let wet = meta.wet.is_some();
        if wet && (contacts.bonded.len() != m) {
            return Err(bad(format!(
                "/contacts/bonded has {} rows, /contacts/i has {m}",
                contacts.bonded.len()
            )));
        }
        let index: std::collections::HashMap<u64, usize> = particles
            .id
            .iter()
            .enumerate()
            .map(|(k, &id)| (id, k))
            .collect();
        let len: [f64; 3] = std::array::from_fn(|a| meta.box_hi[a] - meta.box_lo[a]);
        let volume_of = match &shapes {
            Some(t) => {
                let unit: Vec<f64> = (0..t.vertices.len()).map(|k| t.volume(k)).collect();
                particles
                    .shape
                    .iter()
                    .zip(&particles.radius)
                    .map(|(&k, r)| unit.get(k as usize).copied().unwrap_or(f64::NAN) * r.powi(3))
                    .collect()
            }
            None => particles
                .radius
                .iter()
                .map(|&r| crate::particles::stress::sphere_volume(r))
                .collect(),
        };
        let mut s = Sample {
            label: label.to_string(),
            path: path.to_path_buf(),
            meta,
            radius: particles.radius,
            position: particles.position,
            stress: particles.stress,
            pressure: particles.pressure,
            edges: Vec::new(),
            fnormal: Vec::new(),
            normal: Vec::new(),
            ft: Vec::new(),
            gap: Vec::new(),
            wall_particle: Vec::new(),
            wall: Vec::new(),
            wall_fn: Vec::new(),
            polyhedra,
            touch: Vec::new(),
            volume_of,
            rows: ContactRows::default(),
            id: particles.id,
        };
        // polyhedra: a contact is a pair, its rows its points (the paper counts the pair)
        let pairs = if polyhedra {
            if contacts.touch.len() != m {
                return Err(bad(format!(
                    "/contacts/touch has {} rows, /contacts/i has {m}",
                    contacts.touch.len()
                )));
            }
            Some(pair_sums(&contacts))
        } else {
            None
        };
        let all = contacts;
        let contacts = pairs.as_ref().unwrap_or(&all);
        for c in 0..contacts.i.len() {
            // a force-carrying row: an overlap (MD), a non-zero force (CD contacts close at a
            // gap of rounding size), or a liquid bond across a gap
            let carries = contacts.gap[c] < 0.0
                || contacts.fnormal[c] != 0.0
                || (wet && contacts.bonded[c] != 0);
            if !carries {
                continue;
            }
            let Some(&a) = index.get(&contacts.i[c]) else {
                return Err(bad(format!(
                    "contact row {c}: particle id {} of /contacts/i is not in /particles/id",
                    contacts.i[c]
                )));
            };
            let j = contacts.j[c];
            if j >= WALL_IDS {
                s.wall_particle.push(a);
                s.wall.push((u64::MAX - j) as usize);
                s.wall_fn.push(contacts.fnormal[c]);
                continue;
            }
            let Some(&b) = index.get(&j) else {
                return Err(bad(format!(
                    "contact row {c}: particle id {j} of /contacts/j is not in /particles/id"
                )));
            };
            let nrm = contacts.normal[c];
            // the image of b a touches: along the normal from a's centre for spheres; the
            // nearest image for polyhedra (their points are off the line of centres, and the
            // box holds three cut-offs)
            let l = if polyhedra {
                0.0
            } else {
                s.radius[a] + s.radius[b] + contacts.gap[c]
            };
            let mf: [f64; 3] = std::array::from_fn(|ax| {
                if s.meta.periodic[ax] && len[ax] > 0.0 {
                    ((s.position[a][ax] + l * nrm[ax] - s.position[b][ax]) / len[ax]).round()
                } else {
                    0.0
                }
            });
            // a contact joins neighbouring images (the box holds three cut-offs): a file
            // where it spans more is not a state granmpi wrote
            if let Some(ax) = (0..3).find(|&ax| !(mf[ax].abs() <= 1.0)) {
                return Err(bad(format!(
                    "contact row {c} (particles {} and {j}) spans {:e} box lengths along axis {ax}; a contact joins neighbouring periodic images (at most 1)",
                    contacts.i[c], mf[ax]
                )));
            }
            let mshift = mf.map(|m| m as i32);
            s.edges.push(Edge { a, b, m: mshift });
            s.fnormal.push(contacts.fnormal[c]);
            s.normal.push(nrm);
            s.ft.push(contacts.ft[c]);
            s.gap.push(contacts.gap[c]);
            if polyhedra {
                s.touch.push(contacts.touch[c]);
            }
        }
        s.rows = all;
        Ok(s)
    }

    /// Number of particles.
    pub fn n(&self) -> usize {
        self.radius.len()
    }

    /// Mean diameter.
    pub fn mean_diameter(&self) -> f64 {
        2.0 * self.radius.iter().sum::<f64>() / self.n() as f64
    }

    /// Largest radius.
    pub fn r_max(&self) -> f64 {
        self.radius.iter().fold(0.0, |a, &b| a.max(b))
    }

    /// Box volume.
    pub fn volume(&self) -> f64 {
        (0..3)
            .map(|a| self.meta.box_hi[a] - self.meta.box_lo[a])
            .product()
    }

    /// The sample's extent (faces of the bounding box of the particles) per axis.
    pub fn extent(&self) -> ([f64; 3], [f64; 3]) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for (x, r) in self.position.iter().zip(&self.radius) {
            for a in 0..3 {
                lo[a] = lo[a].min(x[a] - r);
                hi[a] = hi[a].max(x[a] + r);
            }
        }
        for a in 0..3 {
            if self.meta.periodic[a] {
                lo[a] = self.meta.box_lo[a];
                hi[a] = self.meta.box_hi[a];
            }
        }
        (lo, hi)
    }

    /// Whether the file is of a wet scene.
    pub fn wet(&self) -> bool {
        self.meta.wet.is_some()
    }
}
