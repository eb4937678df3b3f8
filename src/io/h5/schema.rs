//! The layout of a state file (its version, the attributes and datasets every file has) and
//! the checks of a state's values.

use hdf5::File;

use super::reader::read_attr;
use super::{flat3, flat9, ShapeTable, State};

/// The layout version of the state files this build writes and reads (root attribute
/// `schema_version`): 2, the first with a checksum on every dataset. Files without the
/// attribute come from earlier builds (no checksums) and are refused.
pub const SCHEMA_VERSION: u32 = 2;
/// Whether a state file is of a wet scene (root attribute `cohesion = 1`; files from before
/// the attribute are dry).
pub(super) fn is_wet(file: &File) -> Result<bool, String> {
    scene_flag(file, "cohesion", "dry", "wet")
}

/// Whether a state file is of a polyhedra scene (root attribute `polyhedra = 1`; files from
/// before the attribute are of spheres).
pub(super) fn is_polyhedra(file: &File) -> Result<bool, String> {
    scene_flag(file, "polyhedra", "spheres", "polyhedra")
}

/// Root attribute `name`, 0 (`no`) or 1 (`yes`); a file without it is `no`.
fn scene_flag(file: &File, name: &str, no: &str, yes: &str) -> Result<bool, String> {
    let names = file
        .attr_names()
        .map_err(|x| format!("the root attributes cannot be read ({x})"))?;
    if !names.iter().any(|n| n == name) {
        return Ok(false);
    }
    match read_attr::<u8>(file, name, &[])?[0] {
        0 => Ok(false),
        1 => Ok(true),
        v => Err(format!(
            "root attribute {name} is {v}; allowed: 0 ({no}) or 1 ({yes})"
        )),
    }
}

/// The datasets of a polyhedra scene's file besides [`DATASETS`].
pub const POLYHEDRA_DATASETS: [&str; 8] = [
    "particles/orientation",
    "particles/shape",
    "contacts/touch",
    "shapes/vertices/position",
    "shapes/vertices/shape",
    "shapes/faces/shape",
    "shapes/faces/size",
    "shapes/face_vertices/vertex",
];

/// Root attributes every state file has.
pub const ROOT_ATTRS: [&str; 11] = [
    "granmpi_version",
    "input",
    "method",
    "stage",
    "step",
    "time",
    "solid_fraction",
    "box_lo",
    "box_hi",
    "periodic",
    "converged",
];
/// Datasets every state file has.
pub const DATASETS: [&str; 18] = [
    "particles/id",
    "particles/radius",
    "particles/density",
    "particles/position",
    "particles/velocity",
    "particles/angular_velocity",
    "particles/stress",
    "particles/pressure",
    "particles/rank",
    "contacts/i",
    "contacts/j",
    "contacts/point",
    "contacts/normal",
    "contacts/fn",
    "contacts/ft",
    "contacts/gap",
    "contacts/history",
    "contacts/rank",
];

/// Says what a file lacks to be a granmpi state file this build reads: the schema version,
/// or its first missing attribute or dataset, by name. A group or attribute list HDF5
/// cannot read (damaged metadata) is reported as such, not as missing.
pub(super) fn check_layout(file: &File) -> Result<(), String> {
    let attrs = file
        .attr_names()
        .map_err(|x| format!("the root attributes cannot be read, the file is damaged ({x})"))?;
    if !attrs.iter().any(|a| a == "granmpi_version") {
        return Err("not a granmpi output file: it has no root attribute granmpi_version".into());
    }
    check_schema_version(file, &attrs)?;
    for a in ROOT_ATTRS {
        if !attrs.iter().any(|x| x == a) {
            return Err(format!(
                "root attribute {a} is missing (every granmpi state file has it)"
            ));
        }
    }
    let wet = is_wet(file)?;
    let polyhedra = is_polyhedra(file)?;
    let mut need: Vec<&str> = DATASETS.to_vec();
    if wet {
        need.extend(["particles/liquid", "contacts/volume", "contacts/bonded"]);
    }
    if polyhedra {
        need.extend(POLYHEDRA_DATASETS);
    }
    let why = |d: &str| {
        if d.ends_with("liquid") || d.ends_with("volume") || d.ends_with("bonded") {
            "the file is of a wet scene: cohesion = 1"
        } else if POLYHEDRA_DATASETS.contains(&d) {
            "the file is of a polyhedra scene: polyhedra = 1"
        } else {
            "every granmpi state file has it"
        }
    };
    let top = file
        .member_names()
        .map_err(|x| format!("the root group cannot be read, the file is damaged ({x})"))?;
    let mut groups = vec!["particles", "contacts"];
    if polyhedra {
        groups.extend(["shapes/vertices", "shapes/faces", "shapes/face_vertices"]);
        if !top.iter().any(|t| t == "shapes") {
            return Err(
                "group /shapes is missing (the file is of a polyhedra scene: polyhedra = 1)".into(),
            );
        }
    }
    for name in groups {
        let present = if name.contains('/') {
            file.link_exists(name)
        } else {
            top.iter().any(|t| t == name)
        };
        if !present {
            let why = if name.starts_with("shapes") {
                "the file is of a polyhedra scene: polyhedra = 1"
            } else {
                "every granmpi state file has it"
            };
            return Err(format!("group /{name} is missing ({why})"));
        }
        let g = file
            .group(name)
            .map_err(|x| format!("group /{name} cannot be opened, the file is damaged ({x})"))?;
        let members = g
            .member_names()
            .map_err(|x| format!("group /{name} cannot be read, the file is damaged ({x})"))?;
        for d in need.iter().filter(|d| d.starts_with(&format!("{name}/"))) {
            let leaf = &d[name.len() + 1..];
            if !members.iter().any(|m| m == leaf) {
                return Err(format!("dataset /{d} is missing ({})", why(d)));
            }
        }
    }
    Ok(())
}

/// Refuses a file of another schema version than [`SCHEMA_VERSION`] (`attrs`: the root
/// attribute names). A file without `schema_version` is of an earlier build, refused.
pub fn check_schema_version(file: &File, attrs: &[String]) -> Result<(), String> {
    if !attrs.iter().any(|a| a == "schema_version") {
        return Err(format!(
            "no root attribute schema_version: a file of an earlier granmpi build, whose data carry no checksums; this build reads schema version {SCHEMA_VERSION}: make the file again with it"
        ));
    }
    let a = file
        .attr("schema_version")
        .map_err(|x| format!("root attribute schema_version cannot be read ({x})"))?;
    let td = a
        .dtype()
        .and_then(|t| t.to_descriptor())
        .map_err(|x| format!("root attribute schema_version: {x}"))?;
    let v: i128 = match td {
        hdf5::types::TypeDescriptor::Unsigned(_) => a.read_scalar::<u64>().map(|v| v as i128),
        hdf5::types::TypeDescriptor::Integer(_) => a.read_scalar::<i64>().map(|v| v as i128),
        other => {
            return Err(format!(
                "root attribute schema_version is of type {other}; expected an integer"
            ))
        }
    }
    .map_err(|x| format!("root attribute schema_version: {x}"))?;
    if v != SCHEMA_VERSION as i128 {
        return Err(format!(
            "schema version {v} (root attribute schema_version) is not one this build of granmpi reads: it reads version {SCHEMA_VERSION}"
        ));
    }
    Ok(())
}
/// A number for a message: plain when of ordinary size, in exponent form otherwise.
fn num(v: f64) -> String {
    if v == 0.0 || !v.is_finite() || (1e-4..1e6).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// Refuses a non-finite value of column `dataset` (`width` values per row); `row` names a
/// row (e.g. "row 3, particle id 17").
pub fn check_finite(
    dataset: &str,
    v: &[f64],
    width: usize,
    row: &dyn Fn(usize) -> String,
) -> Result<(), String> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(k) => Err(format!(
            "dataset {dataset}: {} holds {}; allowed: finite numbers",
            row(k / width.max(1)),
            num(v[k])
        )),
    }
}

/// Refuses a value of column `dataset` that is not a finite number > 0.
pub fn check_positive(
    dataset: &str,
    v: &[f64],
    row: &dyn Fn(usize) -> String,
) -> Result<(), String> {
    check_where(dataset, v, row, |x| x > 0.0, "a finite number > 0")
}

/// Refuses a value of column `dataset` that is not a finite number >= 0.
pub fn check_non_negative(
    dataset: &str,
    v: &[f64],
    row: &dyn Fn(usize) -> String,
) -> Result<(), String> {
    check_where(dataset, v, row, |x| x >= 0.0, "a finite number >= 0")
}

/// Refuses a value of column `dataset` (one per row) that is not finite or not `ok`.
fn check_where(
    dataset: &str,
    v: &[f64],
    row: &dyn Fn(usize) -> String,
    ok: impl Fn(f64) -> bool,
    allowed: &str,
) -> Result<(), String> {
    match v.iter().position(|&x| !(x.is_finite() && ok(x))) {
        None => Ok(()),
        Some(k) => Err(format!(
            "dataset {dataset}: {} holds {}; allowed: {allowed}",
            row(k),
            num(v[k])
        )),
    }
}

/// Refuses columns of one group with different row counts (`cols`: name, values, values per
/// row; the first one sets the rows).
pub fn check_rows(group: &str, cols: &[(&str, usize, usize)]) -> Result<(), String> {
    let Some(&(first, n0, w0)) = cols.first() else {
        return Ok(());
    };
    let rows = n0 / w0.max(1);
    for &(name, n, w) in cols {
        if n != rows * w {
            return Err(format!(
                "{group}/{name} has {} rows, {group}/{first} {rows}: the rows do not match",
                n as f64 / w.max(1) as f64
            ));
        }
    }
    Ok(())
}

/// Checks the content of a state: every column of a group with the same rows, every number
/// finite, radii and densities > 0, liquid and bridge volumes >= 0, `bonded` 0 or 1, unique
/// particle ids, contacts between known particles (or a particle and a wall), a box with
/// hi > lo. The first problem is named with its dataset and row.
pub fn check_state(s: &State) -> Result<(), String> {
    let m = &s.meta;
    for (name, v) in [("time", m.time), ("solid_fraction", m.solid_fraction)] {
        if !v.is_finite() {
            return Err(format!(
                "root attribute {name} is {v}; allowed: a finite number"
            ));
        }
    }
    for k in 0..3 {
        let (lo, hi) = (m.box_lo[k], m.box_hi[k]);
        if !(hi > lo && (hi - lo).is_finite()) {
            return Err(format!(
                "root attributes box_lo, box_hi: axis {k} spans [{}, {}]; allowed: box_hi > box_lo, a finite length",
                num(lo),
                num(hi)
            ));
        }
    }
    if let Some(w) = &m.wet {
        for (name, v) in w.named() {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!(
                    "root attribute {name} is {}; allowed: a finite number >= 0",
                    num(v)
                ));
            }
        }
    }
    let p = &s.particles;
    let wet = m.wet.is_some();
    let mut cols = vec![
        ("id", p.id.len(), 1),
        ("radius", p.radius.len(), 1),
        ("density", p.density.len(), 1),
        ("position", p.position.len() * 3, 3),
        ("velocity", p.velocity.len() * 3, 3),
        ("angular_velocity", p.angular_velocity.len() * 3, 3),
        ("stress", p.stress.len() * 9, 9),
        ("pressure", p.pressure.len(), 1),
        ("rank", s.particle_rank.len(), 1),
    ];
    if wet {
        cols.push(("liquid", p.liquid.len(), 1));
    }
    let polyhedra = s.shapes.is_some();
    if polyhedra {
        cols.push(("orientation", p.orientation.len() * 4, 4));
        cols.push(("shape", p.shape.len(), 1));
    }
    check_rows("/particles", &cols)?;
    let n = p.id.len();
    if n == 0 {
        return Err("the file holds no particles (/particles/id is empty)".into());
    }
    let prow = |r: usize| format!("row {r} (particle id {})", p.id[r]);
    let mut seen = std::collections::HashMap::with_capacity(n);
    for (r, &id) in p.id.iter().enumerate() {
        if let Some(first) = seen.insert(id, r) {
            return Err(format!(
                "dataset /particles/id: particle id {id} is in rows {first} and {r}; allowed: each id once"
            ));
        }
    }
    check_positive("/particles/radius", &p.radius, &prow)?;
    check_positive("/particles/density", &p.density, &prow)?;
    check_finite("/particles/position", flat3(&p.position), 3, &prow)?;
    check_finite("/particles/velocity", flat3(&p.velocity), 3, &prow)?;
    check_finite(
        "/particles/angular_velocity",
        flat3(&p.angular_velocity),
        3,
        &prow,
    )?;
    check_finite("/particles/stress", flat9(&p.stress), 9, &prow)?;
    check_finite("/particles/pressure", &p.pressure, 1, &prow)?;
    if wet {
        check_non_negative("/particles/liquid", &p.liquid, &prow)?;
    }
    if let Some(t) = &s.shapes {
        check_shapes(t)?;
        let flat: Vec<f64> = p.orientation.iter().flatten().copied().collect();
        check_finite("/particles/orientation", &flat, 4, &prow)?;
        for (r, q) in p.orientation.iter().enumerate() {
            let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
            if (norm - 1.0).abs() > 1e-9 {
                return Err(format!(
                    "dataset /particles/orientation: {} has norm {norm}; allowed: a unit quaternion (to 1e-9)",
                    prow(r)
                ));
            }
        }
        if let Some(r) = p.shape.iter().position(|&k| k as usize >= t.vertices.len()) {
            return Err(format!(
                "dataset /particles/shape: {} is shape {}; allowed: 0 to {} (the shapes of /shapes)",
                prow(r),
                p.shape[r],
                t.vertices.len() - 1
            ));
        }
    }
    let c = &s.contacts;
    let mut cols = vec![
        ("i", c.i.len(), 1),
        ("j", c.j.len(), 1),
        ("point", c.point.len() * 3, 3),
        ("normal", c.normal.len() * 3, 3),
        ("fn", c.fnormal.len(), 1),
        ("ft", c.ft.len() * 3, 3),
        ("gap", c.gap.len(), 1),
        ("history", c.history.len() * 3, 3),
    ];
    if wet {
        cols.push(("volume", c.volume.len(), 1));
        cols.push(("bonded", c.bonded.len(), 1));
    }
    if polyhedra {
        cols.push(("touch", c.touch.len(), 1));
    }
    check_rows("/contacts", &cols)?;
    let crow = |r: usize| format!("row {r} (contact {} - {})", c.i[r], c.j[r]);
    let wall0 = crate::domain::wall_id(5);
    for r in 0..c.i.len() {
        if !seen.contains_key(&c.i[r]) {
            return Err(format!(
                "dataset /contacts/i: {} names particle id {}, which is not in /particles/id",
                crow(r),
                c.i[r]
            ));
        }
        if c.j[r] < wall0 && !seen.contains_key(&c.j[r]) {
            return Err(format!(
                "dataset /contacts/j: {} names particle id {}, which is not in /particles/id (nor a wall id, {wall0} and above)",
                crow(r),
                c.j[r]
            ));
        }
    }
    check_finite("/contacts/point", flat3(&c.point), 3, &crow)?;
    check_finite("/contacts/normal", flat3(&c.normal), 3, &crow)?;
    check_finite("/contacts/fn", &c.fnormal, 1, &crow)?;
    check_finite("/contacts/ft", flat3(&c.ft), 3, &crow)?;
    check_finite("/contacts/gap", &c.gap, 1, &crow)?;
    check_finite("/contacts/history", flat3(&c.history), 3, &crow)?;
    if wet {
        check_non_negative("/contacts/volume", &c.volume, &crow)?;
        if let Some(r) = c.bonded.iter().position(|&b| b > 1) {
            return Err(format!(
                "dataset /contacts/bonded: {} holds {}; allowed: 0 or 1",
                crow(r),
                c.bonded[r]
            ));
        }
    }
    if let Some(r) = c.touch.iter().position(|&k| !(1..=3).contains(&k)) {
        return Err(format!(
            "dataset /contacts/touch: {} holds {}; allowed: 1 (vertex), 2 (edge) or 3 (face)",
            crow(r),
            c.touch[r]
        ));
    }
    Ok(())
}

/// Checks a shape table: at least one shape, each with at least 4 finite vertices within
/// the unit sphere (to 1e-9: the circumscribed radius is 1) and at least 4 faces of at least
/// 3 of its vertices each.
fn check_shapes(t: &ShapeTable) -> Result<(), String> {
    if t.vertices.is_empty() || t.vertices.len() != t.faces.len() {
        return Err(format!(
            "group /shapes holds {} shapes by their vertices and {} by their faces; allowed: the same number, at least 1",
            t.vertices.len(),
            t.faces.len()
        ));
    }
    for (k, (v, f)) in t.vertices.iter().zip(&t.faces).enumerate() {
        if v.len() < 4 || f.len() < 4 {
            return Err(format!(
                "group /shapes: shape {k} has {} vertices and {} faces; allowed: at least 4 of each (a polyhedron)",
                v.len(),
                f.len()
            ));
        }
        for x in v {
            let r = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
            if !(r <= 1.0 + 1e-9) {
                return Err(format!(
                    "dataset /shapes/vertices/position: shape {k} has a vertex at distance {} from its centre; allowed: finite, at most 1 (the circumscribed radius)",
                    num(r)
                ));
            }
        }
        for face in f {
            if face.len() < 3 {
                return Err(format!(
                    "dataset /shapes/faces/size: shape {k} has a face of {} vertices; allowed: at least 3",
                    face.len()
                ));
            }
            if let Some(&i) = face.iter().find(|&&i| i as usize >= v.len()) {
                return Err(format!(
                    "dataset /shapes/face_vertices/vertex: shape {k} has a face with vertex {i}; allowed: 0 to {} (its vertices)",
                    v.len() - 1
                ));
            }
        }
    }
    Ok(())
}
