//! Reading state files and checkpoint tables, serially, with every check no checksum covers:
//! the format, the layout, types, shapes, rows and sizes (the values: `schema`).

use std::path::Path;

use hdf5::{Dataset, File, Group, H5Type};

use super::checksum::{rows_checksum, Checksummed, CHECKSUM};
use super::schema::{check_layout, check_state, is_polyhedra, is_wet};
use super::{
    err, Column, ContactRows, IoError, Meta, ParticleRows, ShapeTable, State, Table, WetMeta,
};

/// Reads the extra table `name` of a file (every row; serial): each dataset of the group is
/// a column, of u64 or f64 values.
pub fn read_table(path: &Path, name: &str) -> Result<Table, IoError> {
    read_table_checked(path, name).map_err(|m| err(path, m))
}

fn read_table_checked(path: &Path, name: &str) -> Result<Table, String> {
    let limit = check_format(path)?;
    let file = File::open(path).map_err(|x| format!("cannot be opened as an HDF5 file ({x})"))?;
    let gpath = format!("/{name}");
    let g = file.group(name).map_err(|x| {
        if file.link_exists(name) {
            format!("group {gpath} cannot be opened, the file is damaged ({x})")
        } else {
            format!("group {gpath} is missing")
        }
    })?;
    let mut t = Table::new(name, 0);
    let names = g
        .member_names()
        .map_err(|x| format!("group {gpath} cannot be read, the file is damaged ({x})"))?;
    let mut rows: Option<usize> = None;
    for n in names {
        let full = format!("{gpath}/{n}");
        let d = open_dataset(&g, &gpath, &n)?;
        let shape = d
            .space()
            .map_err(|x| format!("dataset {full}: its shape cannot be read ({x})"))?
            .shape();
        let Some(&r) = shape.first() else {
            return Err(format!(
                "dataset {full} is a scalar; a table's columns have one row per entry"
            ));
        };
        if *rows.get_or_insert(r) != r {
            return Err(format!(
                "dataset {full} has {r} rows, the other datasets of {gpath} {}; the rows do not match",
                rows.unwrap_or(0)
            ));
        }
        let width: usize = shape[1..].iter().product::<usize>().max(1);
        let dt = d
            .dtype()
            .map_err(|x| format!("dataset {full}: its type cannot be read ({x})"))?;
        let data = if dt.is::<u64>() {
            Column::U64(read_dataset::<u64>(&d, &full, &shape, limit)?)
        } else if dt.is::<f64>() {
            Column::F64(read_dataset::<f64>(&d, &full, &shape, limit)?)
        } else {
            return Err(format!("dataset {full} is neither u64 nor f64"));
        };
        t.cols.push((n, width, data));
    }
    t.rows = rows.unwrap_or(0);
    Ok(t)
}

/// The HDF5 signature, at byte 0 or 512, 1024, 2048, ... of a file.
const HDF5_SIGNATURE: [u8; 8] = *b"\x89HDF\r\n\x1a\n";

/// Refuses, before the HDF5 library parses anything, a file without the HDF5 signature or
/// with a superblock of version 0 or 1: that format has no metadata checksums, and damaged
/// bytes in it can crash or hang the library (measured on files of earlier granmpi builds:
/// 199 crashes and 27 hangs in 16,320 single-byte flips). granmpi writes version 2 or later.
/// Returns the file's size in bytes.
pub fn check_format(path: &Path) -> Result<u64, String> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = std::fs::File::open(path).map_err(|x| format!("cannot be opened ({x})"))?;
    let meta = f.metadata().map_err(|x| format!("cannot be read ({x})"))?;
    if meta.is_dir() {
        return Err("is a directory, not a file".into());
    }
    let len = meta.len();
    let mut at = 0u64;
    while at + 9 <= len {
        let mut b = [0u8; 9];
        f.seek(SeekFrom::Start(at))
            .and_then(|_| f.read_exact(&mut b))
            .map_err(|x| format!("cannot be read ({x})"))?;
        if b[..8] == HDF5_SIGNATURE {
            return match b[8] {
                v @ (0 | 1) => Err(format!(
                    "HDF5 superblock version {v}: a format without metadata checksums, which granmpi neither writes (its files have version 2 or later) nor reads (damaged bytes in it can crash the HDF5 library); a file of an earlier granmpi build must be made again with this one"
                )),
                _ => Ok(len),
            };
        }
        at = if at == 0 { 512 } else { at * 2 };
    }
    Err(
        "cannot be opened as an HDF5 file (no HDF5 signature: not an HDF5 file, or truncated)"
            .into(),
    )
}

/// Reads a state file (any driver wrote it; read serially). A file that is not HDF5, not a
/// granmpi state file, of another schema version, damaged (HDF5 refuses its metadata), with
/// a missing dataset or attribute, one of another type or shape, rows that do not match the
/// others', or a value that cannot be (non-finite numbers, radius or density <= 0, duplicate
/// ids, contacts of unknown particles) is refused with the file and what is wrong.
pub fn read_state(path: &Path) -> Result<State, IoError> {
    read_state_checked(path).map_err(|m| err(path, m))
}

fn read_state_checked(path: &Path) -> Result<State, String> {
    // no dataset or string can hold more bytes than the file: a damaged size is refused
    // before anything is allocated for it
    let limit = check_format(path)?;
    let file = File::open(path).map_err(|x| format!("cannot be opened as an HDF5 file ({x})"))?;
    check_layout(&file)?;
    let root: &hdf5::Location = &file;
    let wet = is_wet(&file)?;
    let polyhedra = is_polyhedra(&file)?;
    let f64s = |n: &str| read_attr::<f64>(root, n, &[]).map(|v| v[0]);
    let flag = |n: &str| -> Result<bool, String> {
        match read_attr::<u8>(root, n, &[])?[0] {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(format!("root attribute {n} is {v}; allowed: 0 or 1")),
        }
    };
    let arr3 = |n: &str| -> Result<[f64; 3], String> {
        let v = read_attr::<f64>(root, n, &[3])?;
        Ok([v[0], v[1], v[2]])
    };
    let per = read_attr::<u8>(root, "periodic", &[3])?;
    if let Some(v) = per.iter().find(|&&v| v > 1) {
        return Err(format!(
            "root attribute periodic holds {v}; allowed: 0 or 1 per axis"
        ));
    }
    let mut meta = Meta {
        version: read_str_attr(root, "granmpi_version", limit)?,
        input: read_str_attr(root, "input", limit)?,
        method: read_str_attr(root, "method", limit)?,
        stage: read_str_attr(root, "stage", limit)?,
        step: read_attr::<u64>(root, "step", &[])?[0],
        time: f64s("time")?,
        solid_fraction: f64s("solid_fraction")?,
        box_lo: arr3("box_lo")?,
        box_hi: arr3("box_hi")?,
        periodic: [per[0] == 1, per[1] == 1, per[2] == 1],
        converged: flag("converged")?,
        wet: None,
    };
    if wet {
        meta.wet = Some(WetMeta {
            kappa: f64s("kappa")?,
            f0: f64s("f0")?,
            p0: f64s("p0")?,
            liquid_volume: f64s("liquid_volume")?,
            liquid_bridges: f64s("liquid_bridges")?,
            liquid_held: f64s("liquid_held")?,
            distributed: flag("liquid_distributed")?,
        });
    }
    let g = RowGroup::open(&file, "particles", "id", limit)?;
    let particles = ParticleRows {
        id: g.read("id", &[])?,
        radius: g.read("radius", &[])?,
        density: g.read("density", &[])?,
        position: chunks3(g.read("position", &[3])?),
        velocity: chunks3(g.read("velocity", &[3])?),
        angular_velocity: chunks3(g.read("angular_velocity", &[3])?),
        stress: g
            .read::<f64>("stress", &[3, 3])?
            .chunks_exact(9)
            .map(|c| std::array::from_fn(|k| c[k]))
            .collect(),
        pressure: g.read("pressure", &[])?,
        liquid: g.read_if(wet, "liquid")?,
        orientation: if polyhedra {
            g.read::<f64>("orientation", &[4])?
                .chunks_exact(4)
                .map(|c| [c[0], c[1], c[2], c[3]])
                .collect()
        } else {
            Vec::new()
        },
        shape: g.read_if(polyhedra, "shape")?,
    };
    let particle_rank = g.read("rank", &[])?;
    let g = RowGroup::open(&file, "contacts", "i", limit)?;
    let contacts = ContactRows {
        i: g.read("i", &[])?,
        j: g.read("j", &[])?,
        point: chunks3(g.read("point", &[3])?),
        normal: chunks3(g.read("normal", &[3])?),
        fnormal: g.read("fn", &[])?,
        ft: chunks3(g.read("ft", &[3])?),
        gap: g.read("gap", &[])?,
        history: chunks3(g.read("history", &[3])?),
        volume: g.read_if(wet, "volume")?,
        bonded: g.read_if(wet, "bonded")?,
        touch: g.read_if(polyhedra, "touch")?,
    };
    // the rank column is read back through `particle_rank`; the contacts' is not kept
    g.read::<u32>("rank", &[])?;
    let shapes = if polyhedra {
        Some(read_shapes(&file, limit)?)
    } else {
        None
    };
    let state = State {
        meta,
        particles,
        contacts,
        particle_rank,
        shapes,
    };
    check_state(&state)?;
    Ok(state)
}

/// The shape table of a polyhedra file (see the layout in `io::h5`): the vertices and the
/// faces of each shape, in turn.
fn read_shapes(file: &File, limit: u64) -> Result<ShapeTable, String> {
    let g = RowGroup::open(file, "shapes/vertices", "shape", limit)?;
    let pos = chunks3(g.read("position", &[3])?);
    let vshape: Vec<u64> = g.read("shape", &[])?;
    let g = RowGroup::open(file, "shapes/faces", "shape", limit)?;
    let fshape: Vec<u64> = g.read("shape", &[])?;
    let size: Vec<u64> = g.read("size", &[])?;
    let g = RowGroup::open(file, "shapes/face_vertices", "vertex", limit)?;
    let fv: Vec<u64> = g.read("vertex", &[])?;
    // each shape's rows in a run, shape 0 first, with no shape skipped
    let runs = |col: &[u64], what: &str| -> Result<usize, String> {
        let mut k = 0u64;
        for (r, &s) in col.iter().enumerate() {
            if s != k && s != k + 1 || (r == 0 && s != 0) {
                return Err(format!(
                    "dataset /shapes/{what}/shape: row {r} is of shape {s} after shape {k}; allowed: each shape's rows in a run, shapes 0, 1, 2, ... in turn"
                ));
            }
            k = s;
        }
        Ok(if col.is_empty() { 0 } else { k as usize + 1 })
    };
    let n = runs(&vshape, "vertices")?;
    if runs(&fshape, "faces")? != n {
        return Err(format!(
            "group /shapes: {n} shapes have vertices but {} have faces; allowed: the same shapes",
            fshape.last().map_or(0, |&k| k + 1)
        ));
    }
    let total: u64 = size
        .iter()
        .try_fold(0u64, |a, &s| a.checked_add(s))
        .unwrap_or(u64::MAX);
    if total != fv.len() as u64 {
        return Err(format!(
            "dataset /shapes/faces/size adds up to {total} vertices, /shapes/face_vertices holds {}; allowed: the same",
            fv.len()
        ));
    }
    let mut t = ShapeTable {
        vertices: vec![Vec::new(); n],
        faces: vec![Vec::new(); n],
    };
    for (x, &k) in pos.into_iter().zip(&vshape) {
        t.vertices[k as usize].push(x);
    }
    let mut at = 0usize;
    for (&k, &m) in fshape.iter().zip(&size) {
        let face = fv[at..at + m as usize]
            .iter()
            .map(|&i| u32::try_from(i).unwrap_or(u32::MAX))
            .collect();
        at += m as usize;
        t.faces[k as usize].push(face);
    }
    Ok(t)
}

/// Reads attribute `name` of `loc`, checked to be of type `T` with the given shape (`[]`: a
/// scalar); returns its values, flattened.
pub fn read_attr<T: H5Type>(
    loc: &hdf5::Location,
    name: &str,
    shape: &[usize],
) -> Result<Vec<T>, String> {
    let what = |m: String| format!("attribute {name}: {m}");
    let a = loc
        .attr(name)
        .map_err(|x| what(format!("cannot be read ({x})")))?;
    check_type::<T>(&a, &format!("attribute {name}"))?;
    let space = a.space().map_err(|x| what(x.to_string()))?;
    if space.shape() != shape {
        return Err(format!(
            "attribute {name} has shape {:?}; expected {}",
            space.shape(),
            shape_text(shape)
        ));
    }
    let v = a.read_raw::<T>().map_err(|x| what(x.to_string()))?;
    if v.len() != shape.iter().product::<usize>() {
        return Err(what(format!("holds {} values", v.len())));
    }
    Ok(v)
}

/// Reads a string attribute `name` of `loc`: fixed-length (UTF-8 or ASCII) of at most
/// `limit` bytes. A variable-length string is refused unread: granmpi does not write them,
/// and they live in a global heap, which HDF5 does not checksum.
pub fn read_str_attr(loc: &hdf5::Location, name: &str, limit: u64) -> Result<String, String> {
    use hdf5::types::TypeDescriptor as TD;
    let what = |m: String| format!("attribute {name}: {m}");
    let a = loc
        .attr(name)
        .map_err(|x| what(format!("cannot be read ({x})")))?;
    let dtype = a.dtype().map_err(|x| what(x.to_string()))?;
    let td = dtype.to_descriptor().map_err(|x| what(x.to_string()))?;
    if !a.is_scalar() {
        return Err(what("must be a single string".into()));
    }
    match td {
        TD::VarLenUnicode | TD::VarLenAscii => Err(what(
            "is a variable-length string; granmpi writes fixed-length ones (a file of an earlier build, or foreign)".into(),
        )),
        TD::FixedUnicode(n) | TD::FixedAscii(n) => {
            if n as u64 > limit {
                return Err(what(format!(
                    "claims {n} bytes, more than the file holds ({limit})"
                )));
            }
            let mut buf = vec![0u8; n];
            // SAFETY: the memory type is the attribute's own fixed-size string type of `n`
            // bytes, and `buf` holds `n` bytes.
            let rc = hdf5::sync::sync(|| unsafe {
                hdf5_sys::h5a::H5Aread(a.id(), dtype.id(), buf.as_mut_ptr().cast())
            });
            if rc < 0 {
                return Err(what("cannot be read (H5Aread failed)".into()));
            }
            while buf.last() == Some(&0) {
                buf.pop();
            }
            String::from_utf8(buf).map_err(|_| what("is not UTF-8 text".into()))
        }
        other => Err(format!(
            "attribute {name} is of type {other}; expected a string"
        )),
    }
}

/// Refuses a dataset or attribute whose type is not exactly `T` (HDF5 would convert, e.g.
/// floats into integers, without a word).
pub fn check_type<T: H5Type>(obj: &hdf5::Container, what: &str) -> Result<(), String> {
    let want = T::type_descriptor();
    let got = obj
        .dtype()
        .and_then(|t| t.to_descriptor())
        .map_err(|x| format!("{what}: its type cannot be read ({x})"))?;
    if got != want {
        return Err(format!("{what} is of type {got}; expected {want}"));
    }
    Ok(())
}

fn shape_text(shape: &[usize]) -> String {
    if shape.is_empty() {
        "a scalar".into()
    } else {
        format!("{shape:?}")
    }
}

/// A group of row datasets of a state file (`/particles`, `/contacts`, or an extra table):
/// every dataset read through it is checked to have the group's row count (that of its key
/// dataset), the expected type and shape, and no more bytes than the file holds.
pub struct RowGroup {
    group: Group,
    /// The group's path, e.g. `/particles`.
    pub path: String,
    /// Rows of every dataset of the group.
    pub rows: usize,
    limit: u64,
}

impl RowGroup {
    /// Opens group `name` of `file`, whose row count is the length of its 1-D dataset `key`;
    /// `limit` is the file's size in bytes.
    pub fn open(file: &File, name: &str, key: &str, limit: u64) -> Result<Self, String> {
        let path = format!("/{name}");
        let group = file
            .group(name)
            .map_err(|x| format!("group {path} cannot be opened ({x})"))?;
        let ds = open_dataset(&group, &path, key)?;
        let space = ds
            .space()
            .map_err(|x| format!("dataset {path}/{key}: {x}"))?;
        let shape = space.shape();
        if shape.len() != 1 {
            return Err(format!(
                "dataset {path}/{key} has shape {shape:?}; expected one dimension (one value per row)"
            ));
        }
        Ok(Self {
            group,
            path,
            rows: shape[0],
            limit,
        })
    }

    /// Reads dataset `name` of one value per row when `present` (a column of some scenes
    /// only), else nothing.
    pub fn read_if<T: Checksummed>(&self, present: bool, name: &str) -> Result<Vec<T>, String> {
        if present {
            self.read(name, &[])
        } else {
            Ok(Vec::new())
        }
    }

    /// Reads dataset `name` with `tail` values per row (`[]`: one, `[3]`: N×3, `[3, 3]`:
    /// N×3×3), checked.
    pub fn read<T: Checksummed>(&self, name: &str, tail: &[usize]) -> Result<Vec<T>, String> {
        let ds = open_dataset(&self.group, &self.path, name)?;
        let full = format!("{}/{name}", self.path);
        let mut want = vec![self.rows];
        want.extend_from_slice(tail);
        read_dataset::<T>(&ds, &full, &want, self.limit)
    }
}

/// Opens dataset `name` of `group` (at `path`): missing and unreadable are told apart.
pub fn open_dataset(group: &Group, path: &str, name: &str) -> Result<Dataset, String> {
    group.dataset(name).map_err(|x| {
        if group.link_exists(name) {
            format!("dataset {path}/{name} cannot be opened, the file is damaged ({x})")
        } else {
            format!("dataset {path}/{name} is missing")
        }
    })
}

/// Reads dataset `ds` (named `path` in messages) after checking its type is `T`, its shape
/// is `shape` (the first entry the rows, which must agree with its group's other datasets)
/// and its size fits in `limit` bytes.
pub fn read_dataset<T: Checksummed>(
    ds: &Dataset,
    path: &str,
    shape: &[usize],
    limit: u64,
) -> Result<Vec<T>, String> {
    check_type::<T>(ds, &format!("dataset {path}"))?;
    let got = ds
        .space()
        .map_err(|x| format!("dataset {path}: its shape cannot be read ({x})"))?
        .shape();
    if got.len() != shape.len() {
        return Err(format!(
            "dataset {path} has shape {got:?}; expected {shape:?} ({} row(s) of {:?})",
            shape[0],
            &shape[1..]
        ));
    }
    if got[0] != shape[0] {
        return Err(format!(
            "dataset {path} has {} rows, the other datasets of its group {} (one row each); the rows do not match",
            got[0], shape[0]
        ));
    }
    if got != shape {
        return Err(format!(
            "dataset {path} has shape {got:?}; expected {shape:?}"
        ));
    }
    let bytes = shape
        .iter()
        .try_fold(std::mem::size_of::<T>() as u64, |a, &d| {
            a.checked_mul(d as u64)
        });
    match bytes {
        Some(b) if b <= limit => {}
        _ => {
            return Err(format!(
                "dataset {path} claims {shape:?} values, more than the file holds ({limit} bytes); the file is damaged"
            ))
        }
    }
    let v = ds
        .read_raw::<T>()
        .map_err(|x| format!("dataset {path} cannot be read ({x})"))?;
    if v.len() != shape.iter().product::<usize>() {
        return Err(format!(
            "dataset {path} gave {} values; expected {}",
            v.len(),
            shape.iter().product::<usize>()
        ));
    }
    check_checksum(ds, path, &v, shape[1..].iter().product())?;
    Ok(v)
}

/// Refuses data `v` of dataset `ds` (`width` values per row) that does not match the
/// dataset's checksum attribute, or a dataset without one.
fn check_checksum<T: Checksummed>(
    ds: &Dataset,
    path: &str,
    v: &[T],
    width: usize,
) -> Result<(), String> {
    let names = ds
        .attr_names()
        .map_err(|x| format!("dataset {path}: its attributes cannot be read ({x})"))?;
    if !names.iter().any(|n| n == CHECKSUM) {
        return Err(format!(
            "dataset {path} has no attribute {CHECKSUM} (granmpi writes one on every dataset, the checksum of its data)"
        ));
    }
    let stored =
        read_attr::<u64>(ds, CHECKSUM, &[]).map_err(|m| format!("dataset {path}: {m}"))?[0];
    let got = rows_checksum(v, width, 0);
    if got != stored {
        return Err(format!(
            "dataset {path}: its data do not match their checksum (attribute {CHECKSUM} {stored:016x}, the data's {got:016x}); the file is damaged"
        ));
    }
    Ok(())
}

fn chunks3(v: Vec<f64>) -> Vec<[f64; 3]> {
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}
