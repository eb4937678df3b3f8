//! Writing state files and checkpoints: collective hyperslab writes through the MPI-IO
//! driver, under a temporary name renamed when complete, after reserving the room.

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

use super::checksum::{rows_checksum, Checksummed, CHECKSUM};
use super::schema::SCHEMA_VERSION;
use super::{err, flat3, flat9, Column, Driver, IoError, ShapeTable, State, Table};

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
        libc::EOPNOTSUPP | libc::EINVAL => match crate::io::room::free_bytes(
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
    file.new_attr::<u8>()
        .create("polyhedra")
        .and_then(|a| a.write_scalar(&(s.shapes.is_some() as u8)))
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
    if let Some(t) = &s.shapes {
        // the same table on every rank: rank 0 writes its rows
        write_tables(&file, &shape_tables(t, rank == 0), driver, collective, tmp)?;
    }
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
    let polyhedra = s.shapes.is_some();
    if polyhedra {
        let q: Vec<f64> = p.orientation.iter().flatten().copied().collect();
        w.put("orientation", &q, 4, "1")?;
        w.put("shape", &p.shape, 1, "1")?;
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
    if polyhedra {
        w.put("touch", &c.touch, 1, "1")?;
    }
    w.put("rank", &vec![rank; c.i.len()], 1, "1")?;
    Ok(())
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
/// The shape table as the file's three tables (`shapes/vertices`, `shapes/faces`,
/// `shapes/face_vertices`; see the module's layout), with rows only when `mine`.
pub(super) fn shape_tables(t: &ShapeTable, mine: bool) -> [Table; 3] {
    let (mut pos, mut vshape) = (Vec::new(), Vec::new());
    let (mut fshape, mut size, mut fv) = (Vec::new(), Vec::new(), Vec::new());
    if mine {
        for (k, (v, f)) in t.vertices.iter().zip(&t.faces).enumerate() {
            pos.extend(v.iter().flatten());
            vshape.extend(std::iter::repeat_n(k as u64, v.len()));
            for face in f {
                fshape.push(k as u64);
                size.push(face.len() as u64);
                fv.extend(face.iter().map(|&i| i as u64));
            }
        }
    }
    let mut v = Table::new("shapes/vertices", vshape.len());
    v.col("position", 3, Column::F64(pos))
        .col("shape", 1, Column::U64(vshape));
    let mut f = Table::new("shapes/faces", fshape.len());
    f.col("shape", 1, Column::U64(fshape))
        .col("size", 1, Column::U64(size));
    let mut c = Table::new("shapes/face_vertices", fv.len());
    c.col("vertex", 1, Column::U64(fv));
    [v, f, c]
}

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
