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
//! A file is written under a temporary name and renamed when complete, so a killed run
//! never leaves a partial file under the final name. It is written in the HDF5 1.8 format
//! or later (superblock version 2, checksummed superblock and object headers), with
//! fixed-length UTF-8 strings (kept in the checksummed object headers, where
//! variable-length ones would live in an unchecksummed global heap): damaged metadata is
//! refused by the library instead of crashing it. The data are covered by granmpi's own
//! checksum on every dataset. The reader refuses the earliest HDF5 format (superblock 0 or
//! 1, no checksums) before the library parses it, see [`check_format`], and checks what no
//! checksum covers (types, shapes, rows, values), see [`read_state`].

use std::path::{Path, PathBuf};

use hdf5::{Dataset, File, Group, H5Type};
use hdf5_sys::h5d::H5Dwrite;
use hdf5_sys::h5p::H5FD_mpio_xfer_t;
use hdf5_sys::h5p::{H5Pclose, H5Pcreate, H5Pset_dxpl_mpio};
use hdf5_sys::h5s::{
    H5S_seloper_t, H5Sclose, H5Screate_simple, H5Sselect_hyperslab, H5Sselect_none,
};
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;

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
}

impl ParticleRows {
    /// The rows of the owned particles `0..n_own` of `p`: positions wrapped into `sbox`, the
    /// given stresses (their pressures derived) and liquid (empty when dry).
    pub fn owned(
        p: &crate::particles::Particles,
        n_own: usize,
        sbox: &crate::domain::SimBox,
        stress: Vec<[f64; 9]>,
        liquid: Vec<f64>,
    ) -> Self {
        ParticleRows {
            id: p.id[..n_own].to_vec(),
            radius: p.radius[..n_own].to_vec(),
            density: p.density[..n_own].to_vec(),
            position: p.x[..n_own].iter().map(|x| sbox.wrap(x).into()).collect(),
            velocity: p.v[..n_own].iter().map(|v| (*v).into()).collect(),
            angular_velocity: p.w[..n_own].iter().map(|w| (*w).into()).collect(),
            pressure: stress
                .iter()
                .map(crate::analysis::stress::pressure)
                .collect(),
            stress,
            liquid,
        }
    }
}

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
}

/// A column of an extra table: `width` values per row, flattened.
#[derive(Debug, Clone, PartialEq)]
pub enum Column {
    /// Unsigned integers (ids, counts, or the bits of floats that must survive exactly).
    U64(Vec<u64>),
    /// Floats.
    F64(Vec<f64>),
}

impl Column {
    fn len(&self) -> usize {
        match self {
            Column::U64(v) => v.len(),
            Column::F64(v) => v.len(),
        }
    }
}

/// An extra table of a file: group `name` (a path such as `checkpoint/pairs`) with
/// one dataset per column, this rank's rows (each rank writes its own, like the particles).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Table {
    /// Group path.
    pub name: String,
    /// This rank's rows.
    pub rows: usize,
    /// (name, width, values) of each column.
    pub cols: Vec<(String, usize, Column)>,
}

impl Table {
    /// An empty table of `rows` rows.
    pub fn new(name: &str, rows: usize) -> Self {
        Table {
            name: name.to_string(),
            rows,
            cols: Vec::new(),
        }
    }

    /// Adds a column of `width` values per row.
    pub fn col(&mut self, name: &str, width: usize, data: Column) -> &mut Self {
        assert_eq!(
            data.len(),
            width * self.rows,
            "column {name} of {}",
            self.name
        );
        self.cols.push((name.to_string(), width, data));
        self
    }

    /// The column `name`, as integers, with `width` values per row.
    pub fn u64s(&self, name: &str, width: usize) -> Result<&[u64], String> {
        match self.find(name, width)? {
            Column::U64(v) => Ok(v),
            Column::F64(_) => Err(format!(
                "dataset /{}/{name} holds floats, integers expected",
                self.name
            )),
        }
    }

    /// The column `name`, as floats, with `width` values per row.
    pub fn f64s(&self, name: &str, width: usize) -> Result<&[f64], String> {
        match self.find(name, width)? {
            Column::F64(v) => Ok(v),
            Column::U64(_) => Err(format!(
                "dataset /{}/{name} holds integers, floats expected",
                self.name
            )),
        }
    }

    fn find(&self, name: &str, width: usize) -> Result<&Column, String> {
        let (_, w, c) = self
            .cols
            .iter()
            .find(|c| c.0 == name)
            .ok_or_else(|| format!("dataset /{}/{name} is missing", self.name))?;
        if *w != width || c.len() != width * self.rows {
            return Err(format!(
                "dataset /{}/{name} has {} values, {} rows of {width} expected",
                self.name,
                c.len(),
                self.rows
            ));
        }
        Ok(c)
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

/// The temporary name a file is written under.
pub fn partial_name(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.partial"))
}

/// Writes a state file (collective over the driver's ranks): temporary name, then rename.
pub fn write_state(path: &Path, s: &State, driver: Driver) -> Result<(), IoError> {
    write_state_with(path, s, &[], driver)
}

/// Writes a state file with extra tables (a checkpoint's), collective: temporary name, then
/// rename; the file under `path`, if any, stays whole until the new one is complete.
pub fn write_state_with(
    path: &Path,
    s: &State,
    extra: &[Table],
    driver: Driver,
) -> Result<(), IoError> {
    let tmp = partial_name(path);
    let rank = match &driver {
        Driver::Mpi(c) => c.rank() as u32,
        Driver::Serial => 0,
    };
    // Room first: an I/O error inside parallel HDF5 (a disk that fills, a file-size limit)
    // can leave the ranks in different collective calls, so the file's size is reserved
    // before HDF5 starts, and every rank learns whether it could be.
    let mut bytes = estimated_bytes(s, extra);
    if let Driver::Mpi(c) = &driver {
        let mine = bytes;
        c.all_reduce_into(&mine, &mut bytes, mpi::collective::SystemOperation::sum());
    }
    let reserved = if rank == 0 {
        reserve(&tmp, path, bytes)
    } else {
        Ok(())
    };
    if let Driver::Mpi(c) = &driver {
        if any_rank(c, reserved.is_err()) {
            return Err(reserved
                .err()
                .unwrap_or_else(|| err(path, "rank 0 could not reserve the room for it")));
        }
    } else {
        reserved?;
    }
    let mut res = write_inner(&tmp, s, extra, &driver, rank);
    if let Driver::Mpi(c) = &driver {
        // every rank learns whether all could write (none goes on alone)
        if any_rank(c, res.is_err()) && res.is_ok() {
            res = Err(err(&tmp, "another rank could not write its part"));
        }
    }
    match res {
        Ok(()) => {
            if rank == 0 {
                std::fs::rename(&tmp, path)
                    .map_err(|e| err(path, format!("cannot rename the finished file: {e}")))?;
            }
            if let Driver::Mpi(c) = &driver {
                c.barrier();
            }
            Ok(())
        }
        Err(e) => {
            if rank == 0 {
                let _ = std::fs::remove_file(&tmp);
            }
            Err(IoError {
                file: path.to_path_buf(),
                message: e.message,
            })
        }
    }
}

/// Whether `flag` holds on any rank (collective).
fn any_rank(c: &SimpleCommunicator, flag: bool) -> bool {
    let mut any = 0u8;
    c.all_reduce_into(
        &(flag as u8),
        &mut any,
        mpi::collective::SystemOperation::max(),
    );
    any != 0
}

/// A generous size of this rank's part of a file, bytes: its values, and the file's own
/// structures (object headers, attributes, the input text).
fn estimated_bytes(s: &State, extra: &[Table]) -> u64 {
    let p = s.particles.id.len() as u64;
    let c = s.contacts.i.len() as u64;
    let mut values = p * 25 + c * 21;
    let mut datasets = 30u64;
    for t in extra {
        for (_, w, _) in &t.cols {
            values += (t.rows * w) as u64;
            datasets += 1;
        }
    }
    8 * values + values / 2 + 4096 * datasets + s.meta.input.len() as u64 + (256 << 10)
}

/// Reserves `bytes` on the file system of `file` (a scratch file beside it, allocated then
/// removed): a full disk or a file-size limit is found before the file is written.
fn reserve(tmp: &Path, file: &Path, bytes: u64) -> Result<(), IoError> {
    use std::os::unix::io::AsRawFd;
    let scratch = tmp.with_extension("reserve");
    let f = std::fs::File::create(&scratch)
        .map_err(|e| err(file, format!("cannot write in its directory: {e}")))?;
    // SAFETY: a valid open file descriptor; posix_fallocate only allocates its blocks.
    let rc = unsafe { libc::posix_fallocate(f.as_raw_fd(), 0, bytes as libc::off_t) };
    drop(f);
    let _ = std::fs::remove_file(&scratch);
    match rc {
        0 => Ok(()),
        // a file system that cannot allocate ahead: its free space says
        libc::EOPNOTSUPP | libc::EINVAL => match crate::app::restart::free_bytes(
            file.parent().unwrap_or(Path::new(".")),
        ) {
            Some(free) if free < bytes => Err(err(
                file,
                format!("not written: it needs about {:.1} MB and its file system has {:.1} MB free", bytes as f64 / 1e6, free as f64 / 1e6),
            )),
            _ => Ok(()),
        },
        e => Err(err(
            file,
            format!(
                "not written: {:.1} MB could not be reserved for it ({}); the previous file of that name, if any, is intact",
                bytes as f64 / 1e6,
                std::io::Error::from_raw_os_error(e)
            ),
        )),
    }
}

/// Offsets of this rank's rows and the total, from every rank's count.
fn layout(driver: &Driver, n: usize) -> (usize, usize) {
    match driver {
        Driver::Serial => (0, n),
        Driver::Mpi(c) => {
            let mut all = vec![0u64; c.size() as usize];
            c.all_gather_into(&(n as u64), &mut all[..]);
            let r = c.rank() as usize;
            (
                all[..r].iter().sum::<u64>() as usize,
                all.iter().sum::<u64>() as usize,
            )
        }
    }
}

fn write_inner(
    tmp: &Path,
    s: &State,
    extra: &[Table],
    driver: &Driver,
    rank: u32,
) -> Result<(), IoError> {
    let e = |x: hdf5::Error| err(tmp, x);
    let file = match driver {
        Driver::Mpi(c) => {
            let raw = c.as_raw();
            File::with_options()
                .with_fapl(|p| p.mpio(raw, None).libver_v18())
                .with_fcpl(|p| p.obj_track_times(false))
                .create(tmp)
                .map_err(e)?
        }
        // the 1.8 format at least: superblock v2 and object headers v2, whose checksums let
        // the reader refuse damaged metadata (the earliest format, without them, crashed it);
        // no object times (v2 headers would hold the second of the write: the same input
        // must give the same bytes)
        Driver::Serial => File::with_options()
            .with_fapl(|p| p.libver_v18())
            .with_fcpl(|p| p.obj_track_times(false))
            .create(tmp)
            .map_err(e)?,
    };
    let collective = matches!(driver, Driver::Mpi(_));
    let m = &s.meta;
    file.new_attr::<u32>()
        .create("schema_version")
        .and_then(|a| a.write_scalar(&SCHEMA_VERSION))
        .map_err(e)?;
    // Every rank must write the same metadata: a string of another length on one rank (a
    // fixed-length string type of another size) would make the ranks' HDF5 metadata differ,
    // and the collective close would hang. Rank 0's strings are written by all.
    let agreed = |v: &str| -> String {
        match driver {
            Driver::Mpi(c) if c.size() > 1 => {
                let root = c.process_at_rank(0);
                let mut n = v.len() as u64;
                root.broadcast_into(&mut n);
                let mut b = if c.rank() == 0 {
                    v.as_bytes().to_vec()
                } else {
                    vec![0u8; n as usize]
                };
                root.broadcast_into(&mut b[..]);
                String::from_utf8_lossy(&b).into_owned()
            }
            _ => v.to_string(),
        }
    };
    str_attr(&file, "granmpi_version", &agreed(&m.version)).map_err(e)?;
    str_attr(&file, "input", &agreed(&m.input)).map_err(e)?;
    str_attr(&file, "method", &agreed(&m.method)).map_err(e)?;
    str_attr(&file, "stage", &agreed(&m.stage)).map_err(e)?;
    str_attr(&file, "units", "SI: m, kg, s, N, Pa").map_err(e)?;
    str_attr(&file, "wall_id_convention", "contact j = 18446744073709551615 - w for wall w: 0 x lo, 1 x hi, 2 y lo, 3 y hi, 4 z lo, 5 z hi").map_err(e)?;
    file.new_attr::<u64>()
        .create("step")
        .and_then(|a| a.write_scalar(&m.step))
        .map_err(e)?;
    file.new_attr::<f64>()
        .create("time")
        .and_then(|a| a.write_scalar(&m.time))
        .map_err(e)?;
    file.new_attr::<f64>()
        .create("solid_fraction")
        .and_then(|a| a.write_scalar(&m.solid_fraction))
        .map_err(e)?;
    file.new_attr::<u8>()
        .create("converged")
        .and_then(|a| a.write_scalar(&(m.converged as u8)))
        .map_err(e)?;
    file.new_attr::<f64>()
        .shape(3)
        .create("box_lo")
        .and_then(|a| a.write(&m.box_lo[..]))
        .map_err(e)?;
    file.new_attr::<f64>()
        .shape(3)
        .create("box_hi")
        .and_then(|a| a.write(&m.box_hi[..]))
        .map_err(e)?;
    file.new_attr::<u8>()
        .create("cohesion")
        .and_then(|a| a.write_scalar(&(m.wet.is_some() as u8)))
        .map_err(e)?;
    if let Some(w) = &m.wet {
        for (name, v) in w.named() {
            file.new_attr::<f64>()
                .create(name)
                .and_then(|a| a.write_scalar(&v))
                .map_err(e)?;
        }
        file.new_attr::<u8>()
            .create("liquid_distributed")
            .and_then(|a| a.write_scalar(&(w.distributed as u8)))
            .map_err(e)?;
    }
    let per: Vec<u8> = m.periodic.iter().map(|&b| b as u8).collect();
    file.new_attr::<u8>()
        .shape(3)
        .create("periodic")
        .and_then(|a| a.write(&per[..]))
        .map_err(e)?;

    write_groups(&file, s, driver, rank, collective, tmp)?;
    write_tables(&file, extra, driver, collective, tmp)?;
    file.close().map_err(e)?;
    Ok(())
}

/// The two groups; every handle is dropped on return, before the file is closed.
fn write_groups(
    file: &File,
    s: &State,
    driver: &Driver,
    rank: u32,
    collective: bool,
    tmp: &Path,
) -> Result<(), IoError> {
    let p = &s.particles;
    let w = Rows::open(file, "particles", p.id.len(), driver, collective, tmp)?;
    w.put("id", &p.id, 1, "1")?;
    w.put("radius", &p.radius, 1, "m")?;
    w.put("density", &p.density, 1, "kg/m^3")?;
    w.put("position", flat3(&p.position), 3, "m")?;
    w.put("velocity", flat3(&p.velocity), 3, "m/s")?;
    w.put("angular_velocity", flat3(&p.angular_velocity), 3, "rad/s")?;
    w.put("stress", flat9(&p.stress), 9, "Pa")?;
    w.put("pressure", &p.pressure, 1, "Pa")?;
    let wet = s.meta.wet.is_some();
    if wet {
        w.put("liquid", &p.liquid, 1, "m^3")?;
    }
    w.put("rank", &vec![rank; p.id.len()], 1, "1")?;

    let c = &s.contacts;
    let w = Rows::open(file, "contacts", c.i.len(), driver, collective, tmp)?;
    w.put("i", &c.i, 1, "1")?;
    w.put("j", &c.j, 1, "1")?;
    w.put("point", flat3(&c.point), 3, "m")?;
    w.put("normal", flat3(&c.normal), 3, "1")?;
    w.put("fn", &c.fnormal, 1, "N")?;
    w.put("ft", flat3(&c.ft), 3, "N")?;
    w.put("gap", &c.gap, 1, "m")?;
    w.put("history", flat3(&c.history), 3, "m")?;
    if wet {
        w.put("volume", &c.volume, 1, "m^3")?;
        w.put("bonded", &c.bonded, 1, "1")?;
    }
    w.put("rank", &vec![rank; c.i.len()], 1, "1")?;
    Ok(())
}

fn flat3(v: &[[f64; 3]]) -> &[f64] {
    // SAFETY: [f64; 3] is three contiguous f64 with no padding.
    unsafe { std::slice::from_raw_parts(v.as_ptr() as *const f64, v.len() * 3) }
}

fn flat9(v: &[[f64; 9]]) -> &[f64] {
    // SAFETY: as above.
    unsafe { std::slice::from_raw_parts(v.as_ptr() as *const f64, v.len() * 9) }
}

fn str_attr(loc: &hdf5::Location, name: &str, v: &str) -> hdf5::Result<()> {
    // a fixed-length UTF-8 string (NUL-padded): it lives in the object header, which HDF5
    // checksums in the format write_inner asks for; a variable-length string would live in
    // a global heap, which HDF5 never checksums (a damaged one crashed the reader)
    let n = v.len().max(1);
    let attr = loc
        .new_attr_builder()
        .empty_as(&hdf5::types::TypeDescriptor::FixedUnicode(n))
        .create(name)?;
    let dtype = attr.dtype()?;
    let mut buf = v.as_bytes().to_vec();
    buf.resize(n, 0);
    // SAFETY: the memory type is the attribute's own string type of `n` bytes; `buf` holds
    // `n` bytes.
    let rc = hdf5::sync::sync(|| unsafe {
        hdf5_sys::h5a::H5Awrite(attr.id(), dtype.id(), buf.as_ptr().cast())
    });
    if rc < 0 {
        return Err(hdf5::Error::from("H5Awrite failed"));
    }
    Ok(())
}

/// The attribute of every dataset that holds its checksum ([`rows_checksum`] of all its
/// rows). HDF5 checksums the metadata of the files granmpi writes (superblock, object
/// headers), not the data; this covers the data.
pub const CHECKSUM: &str = "checksum";

/// The element types of granmpi's datasets, hashed by their little-endian bytes.
pub trait Checksummed: H5Type + Copy {
    /// Appends the value's little-endian bytes.
    fn push_le(self, out: &mut Vec<u8>);
}

macro_rules! checksummed {
    ($($t:ty),*) => {$(
        impl Checksummed for $t {
            fn push_le(self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
        }
    )*};
}
checksummed!(u8, u32, u64, f64);

/// The checksum of rows `first`, `first + 1`, ... of a dataset, `data` holding them
/// flattened (`width` values per row): the wrapping sum over the rows of the XXH3 hash of
/// the row's little-endian bytes, seeded by the row's index. A sum, so that every rank adds
/// the hashes of its own rows and the ranks' sums add up to the whole dataset's; the index
/// in the seed tells a moved or swapped row.
pub fn rows_checksum<T: Checksummed>(data: &[T], width: usize, first: usize) -> u64 {
    let w = width.max(1);
    let mut buf = Vec::with_capacity(w * std::mem::size_of::<T>());
    let mut sum = 0u64;
    for (r, row) in data.chunks(w).enumerate() {
        buf.clear();
        for &v in row {
            v.push_le(&mut buf);
        }
        let h = xxhash_rust::xxh3::xxh3_64_with_seed(&buf, (first + r) as u64);
        sum = sum.wrapping_add(h);
    }
    sum
}

struct Rows<'a> {
    group: Group,
    off: usize,
    tot: usize,
    collective: bool,
    file: &'a Path,
    /// The ranks that write the group (None: serial), which add up the checksums.
    comm: Option<&'a SimpleCommunicator>,
}

impl<'a> Rows<'a> {
    /// Creates group `name` for `n` rows of this rank among all ranks' rows.
    fn open(
        file: &File,
        name: &str,
        n: usize,
        driver: &Driver<'a>,
        collective: bool,
        tmp: &'a Path,
    ) -> Result<Self, IoError> {
        let group = new_group(file, name).map_err(|x| err(tmp, x))?;
        let (off, tot) = layout(driver, n);
        let comm = match driver {
            Driver::Mpi(c) => Some(*c),
            Driver::Serial => None,
        };
        Ok(Self {
            group,
            off,
            tot,
            collective,
            file: tmp,
            comm,
        })
    }

    /// Creates `name` with `tot` rows of `width` values and writes this rank's rows at `off`.
    fn put<T: Checksummed>(
        &self,
        name: &str,
        data: &[T],
        width: usize,
        units: &str,
    ) -> Result<(), IoError> {
        let shape: Vec<usize> = match width {
            1 => vec![self.tot],
            9 => vec![self.tot, 3, 3],
            w => vec![self.tot, w],
        };
        self.create_write(name, data, shape, Some(units))
    }

    /// Creates dataset `name` of `shape` (with its units) and writes this rank's rows.
    fn create_write<T: Checksummed>(
        &self,
        name: &str,
        data: &[T],
        shape: Vec<usize>,
        units: Option<&str>,
    ) -> Result<(), IoError> {
        let e = |x: hdf5::Error| err(self.file, format!("dataset {name}: {x}"));
        let ds = self
            .group
            .new_dataset::<T>()
            .shape(shape.clone())
            .create(name)
            .map_err(e)?;
        if let Some(u) = units {
            str_attr(&ds, "units", u).map_err(e)?;
        }
        collective_write(&ds, data, self.off, &shape, self.collective).map_err(e)?;
        // every rank adds its rows' hashes; all write the same attribute
        let width: usize = shape[1..].iter().product();
        let mine = rows_checksum(data, width, self.off);
        let sum = match self.comm {
            Some(c) => {
                let mut all = 0u64;
                c.all_reduce_into(&mine, &mut all, mpi::collective::SystemOperation::sum());
                all
            }
            None => mine,
        };
        ds.new_attr::<u64>()
            .create(CHECKSUM)
            .and_then(|a| a.write_scalar(&sum))
            .map_err(e)
    }

    /// As `put`, rows of `width` values (a 2-D dataset unless the width is 1), no units.
    fn put_shaped<T: Checksummed>(
        &self,
        name: &str,
        data: &[T],
        width: usize,
    ) -> Result<(), IoError> {
        let shape = if width == 1 {
            vec![self.tot]
        } else {
            vec![self.tot, width]
        };
        self.create_write(name, data, shape, None)
    }
}

/// Writes `data` (this rank's rows, flattened) at row `off` of `ds`; every rank calls it,
/// a rank with no rows selects nothing.
fn collective_write<T: H5Type>(
    ds: &Dataset,
    data: &[T],
    off: usize,
    shape: &[usize],
    collective: bool,
) -> hdf5::Result<()> {
    let width: usize = shape[1..].iter().product();
    let rows = data.len() / width.max(1);
    let dtype = hdf5::Datatype::from_type::<T>()?;
    let fspace = ds.space()?;
    // raw HDF5 calls: under the crate's library lock, as its own calls are (HDF5 is not
    // thread-safe, and tests write files from several threads of one process)
    hdf5::sync::sync(|| unsafe {
        let nd = shape.len();
        let mut start = vec![0u64; nd];
        let mut count: Vec<u64> = shape.iter().map(|&s| s as u64).collect();
        start[0] = off as u64;
        count[0] = rows as u64;
        let fid = hdf5_sys::h5s::H5Scopy(fspace.id());
        let mem_dims = [data.len().max(1) as u64];
        let mid = H5Screate_simple(1, mem_dims.as_ptr(), std::ptr::null());
        if rows == 0 {
            H5Sselect_none(fid);
            H5Sselect_none(mid);
        } else {
            H5Sselect_hyperslab(
                fid,
                H5S_seloper_t::H5S_SELECT_SET,
                start.as_ptr(),
                std::ptr::null(),
                count.as_ptr(),
                std::ptr::null(),
            );
        }
        let dxpl = H5Pcreate(*hdf5::globals::H5P_DATASET_XFER);
        if collective {
            H5Pset_dxpl_mpio(dxpl, H5FD_mpio_xfer_t::H5FD_MPIO_COLLECTIVE);
        }
        let empty: [T; 0] = [];
        let ptr = if data.is_empty() {
            empty.as_ptr()
        } else {
            data.as_ptr()
        };
        let rc = H5Dwrite(ds.id(), dtype.id(), mid, fid, dxpl, ptr.cast());
        H5Pclose(dxpl);
        H5Sclose(mid);
        H5Sclose(fid);
        if rc < 0 {
            return Err(hdf5::Error::from("H5Dwrite failed"));
        }
        Ok(())
    })
}

/// Creates group `name` without object times (the same input gives the same bytes).
fn new_group(file: &File, name: &str) -> hdf5::Result<Group> {
    file.create_group_builder()
        .obj_track_times(false)
        .create(name)
}

/// Writes the extra tables (collective: every rank lists the same tables and columns).
fn write_tables(
    file: &File,
    tables: &[Table],
    driver: &Driver,
    collective: bool,
    tmp: &Path,
) -> Result<(), IoError> {
    for t in tables {
        if let Some((parent, _)) = t.name.rsplit_once('/') {
            if !file.link_exists(parent) {
                new_group(file, parent).map_err(|x| err(tmp, x))?;
            }
        }
        let w = Rows::open(file, &t.name, t.rows, driver, collective, tmp)?;
        for (name, width, data) in &t.cols {
            match data {
                Column::U64(v) => w.put_shaped(name, v, *width)?,
                Column::F64(v) => w.put_shaped(name, v, *width)?,
            }
        }
    }
    Ok(())
}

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

/// The layout version of the state files this build writes and reads (root attribute
/// `schema_version`): 2, the first with a checksum on every dataset. Files without the
/// attribute come from earlier builds (no checksums) and are refused.
pub const SCHEMA_VERSION: u32 = 2;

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
        liquid: if wet {
            g.read("liquid", &[])?
        } else {
            Vec::new()
        },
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
        volume: if wet {
            g.read("volume", &[])?
        } else {
            Vec::new()
        },
        bonded: if wet {
            g.read("bonded", &[])?
        } else {
            Vec::new()
        },
    };
    // the rank column is read back through `particle_rank`; the contacts' is not kept
    g.read::<u32>("rank", &[])?;
    let state = State {
        meta,
        particles,
        contacts,
        particle_rank,
    };
    check_state(&state)?;
    Ok(state)
}

/// Whether a state file is of a wet scene (root attribute `cohesion = 1`; files from before
/// the attribute are dry).
fn is_wet(file: &File) -> Result<bool, String> {
    let names = file
        .attr_names()
        .map_err(|x| format!("the root attributes cannot be read ({x})"))?;
    if !names.iter().any(|n| n == "cohesion") {
        return Ok(false);
    }
    match read_attr::<u8>(file, "cohesion", &[])?[0] {
        0 => Ok(false),
        1 => Ok(true),
        v => Err(format!(
            "root attribute cohesion is {v}; allowed: 0 (dry) or 1 (wet)"
        )),
    }
}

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
fn check_layout(file: &File) -> Result<(), String> {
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
    let mut need: Vec<&str> = DATASETS.to_vec();
    if wet {
        need.extend(["particles/liquid", "contacts/volume", "contacts/bonded"]);
    }
    let why = |d: &str| {
        if d.ends_with("liquid") || d.ends_with("volume") || d.ends_with("bonded") {
            "the file is of a wet scene: cohesion = 1"
        } else {
            "every granmpi state file has it"
        }
    };
    let top = file
        .member_names()
        .map_err(|x| format!("the root group cannot be read, the file is damaged ({x})"))?;
    for name in ["particles", "contacts"] {
        if !top.iter().any(|t| t == name) {
            return Err(format!(
                "group /{name} is missing (every granmpi state file has it)"
            ));
        }
        let g = file
            .group(name)
            .map_err(|x| format!("group /{name} cannot be opened, the file is damaged ({x})"))?;
        let members = g
            .member_names()
            .map_err(|x| format!("group /{name} cannot be read, the file is damaged ({x})"))?;
        for d in need.iter().filter(|d| d.starts_with(name)) {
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
    Ok(())
}

fn chunks3(v: Vec<f64>) -> Vec<[f64; 3]> {
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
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
            liquid: Vec::new(),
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
            volume: Vec::new(),
            bonded: Vec::new(),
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
    }
}
