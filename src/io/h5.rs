//! HDF5 state files: written through the MPI-IO driver with collective hyperslab writes
//! (every rank writes its own rows), read back serially.
//!
//! Layout (every dataset has a `units` attribute):
//! - root attributes: `granmpi_version`, `input` (the input text), `method`, `stage`,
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
//! never leaves a partial file under the final name.

use std::path::{Path, PathBuf};

use hdf5::types::VarLenUnicode;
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
pub enum Driver<'a> {
    /// MPI-IO with collective writes on this communicator.
    Mpi(&'a SimpleCommunicator),
    /// The default serial driver (unit tests without MPI).
    Serial,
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
                .with_fapl(|p| p.mpio(raw, None))
                .create(tmp)
                .map_err(e)?
        }
        Driver::Serial => File::create(tmp).map_err(e)?,
    };
    let collective = matches!(driver, Driver::Mpi(_));
    let m = &s.meta;
    str_attr(&file, "granmpi_version", &m.version).map_err(e)?;
    str_attr(&file, "input", &m.input).map_err(e)?;
    str_attr(&file, "method", &m.method).map_err(e)?;
    str_attr(&file, "stage", &m.stage).map_err(e)?;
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
        for (name, v) in [
            ("kappa", w.kappa),
            ("f0", w.f0),
            ("p0", w.p0),
            ("liquid_volume", w.liquid_volume),
            ("liquid_bridges", w.liquid_bridges),
            ("liquid_held", w.liquid_held),
        ] {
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
    let s: VarLenUnicode = v
        .parse()
        .map_err(|e: hdf5::types::StringError| hdf5::Error::from(e.to_string().as_str()))?;
    loc.new_attr::<VarLenUnicode>()
        .create(name)?
        .write_scalar(&s)
}

struct Rows<'a> {
    group: Group,
    off: usize,
    tot: usize,
    collective: bool,
    file: &'a Path,
}

impl<'a> Rows<'a> {
    /// Creates group `name` for `n` rows of this rank among all ranks' rows.
    fn open(
        file: &File,
        name: &str,
        n: usize,
        driver: &Driver,
        collective: bool,
        tmp: &'a Path,
    ) -> Result<Self, IoError> {
        let group = file.create_group(name).map_err(|x| err(tmp, x))?;
        let (off, tot) = layout(driver, n);
        Ok(Self {
            group,
            off,
            tot,
            collective,
            file: tmp,
        })
    }

    /// Creates `name` with `tot` rows of `width` values and writes this rank's rows at `off`.
    fn put<T: H5Type>(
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
    fn create_write<T: H5Type>(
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
        collective_write(&ds, data, self.off, &shape, self.collective).map_err(e)
    }

    /// As `put`, rows of `width` values (a 2-D dataset unless the width is 1), no units.
    fn put_shaped<T: H5Type>(&self, name: &str, data: &[T], width: usize) -> Result<(), IoError> {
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
                file.create_group(parent).map_err(|x| err(tmp, x))?;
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
    let file = File::open(path)
        .map_err(|x| err(path, format!("cannot be opened as an HDF5 file ({x})")))?;
    let g = file
        .group(name)
        .map_err(|_| err(path, format!("group /{name} is missing")))?;
    let mut t = Table::new(name, 0);
    let names = g.member_names().map_err(|x| err(path, x))?;
    let mut rows: Option<usize> = None;
    for n in names {
        let d = g
            .dataset(&n)
            .map_err(|x| err(path, format!("/{name}/{n}: {x}")))?;
        let shape = d.shape();
        let r = shape.first().copied().unwrap_or(0);
        let width: usize = shape[1..].iter().product::<usize>().max(1);
        if *rows.get_or_insert(r) != r {
            return Err(err(
                path,
                format!(
                    "/{name}/{n} has {r} rows, the group's other datasets {}",
                    rows.unwrap()
                ),
            ));
        }
        let e = |x: hdf5::Error| err(path, format!("dataset /{name}/{n}: {x}"));
        let dt = d.dtype().map_err(e)?;
        let data = if dt.is::<u64>() {
            Column::U64(d.read_raw::<u64>().map_err(e)?)
        } else if dt.is::<f64>() {
            Column::F64(d.read_raw::<f64>().map_err(e)?)
        } else {
            return Err(err(
                path,
                format!("dataset /{name}/{n} is neither u64 nor f64"),
            ));
        };
        t.cols.push((n, width, data));
    }
    t.rows = rows.unwrap_or(0);
    Ok(t)
}

/// Reads a state file (any driver wrote it; read serially).
pub fn read_state(path: &Path) -> Result<State, IoError> {
    let e = |x: hdf5::Error| err(path, x);
    let file = File::open(path)
        .map_err(|x| err(path, format!("cannot be opened as an HDF5 file ({x})")))?;
    check_layout(&file).map_err(|m| err(path, m))?;
    let sattr = |n: &str| -> Result<String, IoError> {
        Ok(file
            .attr(n)
            .and_then(|a| a.read_scalar::<VarLenUnicode>())
            .map_err(|x| err(path, format!("attribute {n}: {x}")))?
            .to_string())
    };
    let arr3 = |n: &str| -> Result<[f64; 3], IoError> {
        let v = file
            .attr(n)
            .and_then(|a| a.read_raw::<f64>())
            .map_err(|x| err(path, format!("attribute {n}: {x}")))?;
        v.try_into()
            .map_err(|_| err(path, format!("attribute {n} must hold 3 values")))
    };
    let per = file
        .attr("periodic")
        .and_then(|a| a.read_raw::<u8>())
        .map_err(e)?;
    let meta = Meta {
        version: sattr("granmpi_version")?,
        input: sattr("input")?,
        method: sattr("method")?,
        stage: sattr("stage")?,
        step: file.attr("step").and_then(|a| a.read_scalar()).map_err(e)?,
        time: file.attr("time").and_then(|a| a.read_scalar()).map_err(e)?,
        solid_fraction: file
            .attr("solid_fraction")
            .and_then(|a| a.read_scalar())
            .map_err(e)?,
        box_lo: arr3("box_lo")?,
        box_hi: arr3("box_hi")?,
        periodic: [
            per.first() == Some(&1),
            per.get(1) == Some(&1),
            per.get(2) == Some(&1),
        ],
        converged: file
            .attr("converged")
            .and_then(|a| a.read_scalar::<u8>())
            .map_err(e)?
            != 0,
        wet: None,
    };
    let mut meta = meta;
    let wet = is_wet(&file);
    if wet {
        let f = |n: &str| -> Result<f64, IoError> {
            file.attr(n)
                .and_then(|a| a.read_scalar::<f64>())
                .map_err(|x| err(path, format!("attribute {n} (a wet file has it): {x}")))
        };
        meta.wet = Some(WetMeta {
            kappa: f("kappa")?,
            f0: f("f0")?,
            p0: f("p0")?,
            liquid_volume: f("liquid_volume")?,
            liquid_bridges: f("liquid_bridges")?,
            liquid_held: f("liquid_held")?,
            distributed: file
                .attr("liquid_distributed")
                .and_then(|a| a.read_scalar::<u8>())
                .map_err(e)?
                != 0,
        });
    }
    let g = file.group("particles").map_err(e)?;
    let rd = |g: &Group, n: &str| -> Result<Vec<f64>, IoError> {
        g.dataset(n)
            .and_then(|d| d.read_raw::<f64>())
            .map_err(|x| err(path, format!("dataset {n}: {x}")))
    };
    let rdu = |g: &Group, n: &str| -> Result<Vec<u64>, IoError> {
        g.dataset(n)
            .and_then(|d| d.read_raw::<u64>())
            .map_err(|x| err(path, format!("dataset {n}: {x}")))
    };
    let particles = ParticleRows {
        id: rdu(&g, "id")?,
        radius: rd(&g, "radius")?,
        density: rd(&g, "density")?,
        position: chunks3(rd(&g, "position")?),
        velocity: chunks3(rd(&g, "velocity")?),
        angular_velocity: chunks3(rd(&g, "angular_velocity")?),
        stress: rd(&g, "stress")?
            .chunks_exact(9)
            .map(|c| c.try_into().unwrap())
            .collect(),
        pressure: rd(&g, "pressure")?,
        liquid: if wet { rd(&g, "liquid")? } else { Vec::new() },
    };
    let particle_rank = g
        .dataset("rank")
        .and_then(|d| d.read_raw::<u32>())
        .map_err(e)?;
    let g = file.group("contacts").map_err(e)?;
    let contacts = ContactRows {
        i: rdu(&g, "i")?,
        j: rdu(&g, "j")?,
        point: chunks3(rd(&g, "point")?),
        normal: chunks3(rd(&g, "normal")?),
        fnormal: rd(&g, "fn")?,
        ft: chunks3(rd(&g, "ft")?),
        gap: rd(&g, "gap")?,
        history: chunks3(rd(&g, "history")?),
        volume: if wet { rd(&g, "volume")? } else { Vec::new() },
        bonded: if wet {
            g.dataset("bonded")
                .and_then(|d| d.read_raw::<u8>())
                .map_err(|x| err(path, format!("dataset bonded: {x}")))?
        } else {
            Vec::new()
        },
    };
    let n = particles.id.len();
    if [
        particles.radius.len(),
        particles.position.len(),
        particles.velocity.len(),
        particles.density.len(),
    ]
    .iter()
    .any(|&l| l != n)
    {
        return Err(err(path, "the /particles datasets have different lengths"));
    }
    Ok(State {
        meta,
        particles,
        contacts,
        particle_rank,
    })
}

/// Whether a state file is of a wet scene (root attribute `cohesion = 1`).
fn is_wet(file: &File) -> bool {
    file.attr("cohesion")
        .and_then(|a| a.read_scalar::<u8>())
        .unwrap_or(0)
        != 0
}

/// Root attributes every state file has.
const ROOT_ATTRS: [&str; 11] = [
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
const DATASETS: [&str; 17] = [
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
];

/// Says what a file lacks to be a granmpi state file: its first missing attribute or
/// dataset, by name.
fn check_layout(file: &File) -> Result<(), String> {
    let attrs = file.attr_names().map_err(|x| x.to_string())?;
    if !attrs.iter().any(|a| a == "granmpi_version") {
        return Err("not a granmpi output file: it has no root attribute granmpi_version".into());
    }
    for a in ROOT_ATTRS {
        if !attrs.iter().any(|x| x == a) {
            return Err(format!(
                "root attribute {a} is missing (every granmpi state file has it)"
            ));
        }
    }
    let has = |path: &str| {
        let (g, _) = path.split_once('/').unwrap_or((path, ""));
        file.link_exists(g) && file.link_exists(path)
    };
    for d in DATASETS {
        if !has(d) {
            return Err(format!(
                "dataset /{d} is missing (every granmpi state file has it)"
            ));
        }
    }
    let wet = is_wet(file);
    if wet {
        for d in ["contacts/volume", "contacts/bonded", "particles/liquid"] {
            if !has(d) {
                return Err(format!(
                    "dataset /{d} is missing (the file is of a wet scene: cohesion = 1)"
                ));
            }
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
