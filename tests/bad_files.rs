//! Bad result files are refused, never a crash and never a silently wrong state: truncated,
//! corrupted (header and data bytes), foreign HDF5 (no granmpi attributes, wrong types),
//! not HDF5 at all, a missing dataset, mismatched lengths, another schema version, NaN or
//! another impossible value inside. Each message names the file and what is wrong.
//!
//! Corrupted bytes are read in a child process (this test binary, re-run on one ignored
//! test), so that a crash of the HDF5 C library (a segfault) fails the parent test with the
//! offset that caused it instead of killing the whole test run.

mod common;

use common::no_file_locks;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use granmpi::io::h5::{self, ContactRows, Driver, Meta, ParticleRows, State, WetMeta};

const BIN: &str = env!("CARGO_BIN_EXE_granmpi");

/// A small dry state: `n` particles in a row, `m` contacts between neighbours, one wall
/// contact. Every value is distinct enough to be found in the file's bytes.
fn state(n: usize, m: usize) -> State {
    let f = |k: usize| (k as f64 + 0.5) / n as f64;
    let mut s = State {
        meta: Meta {
            version: "0.1.0".into(),
            input: "version = 1\nmethod = \"md\"\n".into(),
            method: "md".into(),
            stage: "compaction-1".into(),
            step: 10,
            time: 1e-3,
            solid_fraction: 0.6,
            box_lo: [0.0; 3],
            box_hi: [1.0; 3],
            periodic: [false, false, true],
            converged: true,
            wet: None,
        },
        particles: ParticleRows {
            id: (1..=n as u64).collect(),
            radius: (0..n).map(|k| 0.01 + 1e-4 * k as f64).collect(),
            density: vec![2600.0; n],
            position: (0..n).map(|k| [f(k), 0.5, 0.5]).collect(),
            velocity: (0..n).map(|k| [1e-3 * k as f64, 0.0, 0.0]).collect(),
            angular_velocity: vec![[0.0; 3]; n],
            stress: vec![[1.0; 9]; n],
            pressure: vec![1.0; n],
            ..Default::default()
        },
        contacts: ContactRows::default(),
        ..Default::default()
    };
    let c = &mut s.contacts;
    for k in 0..m {
        c.i.push(k as u64 % n as u64 + 1);
        c.j.push(if k + 1 == m {
            u64::MAX - 1 // wall 1, x hi
        } else {
            (k as u64 + 1) % n as u64 + 1
        });
        c.point.push([0.5; 3]);
        c.normal.push([1.0, 0.0, 0.0]);
        c.fnormal.push(1.0 + k as f64);
        c.ft.push([0.0; 3]);
        c.gap.push(-1e-6);
        c.history.push([0.0; 3]);
    }
    s
}

/// A small wet state.
fn wet_state() -> State {
    let mut s = state(5, 3);
    s.meta.wet = Some(WetMeta {
        kappa: 0.45,
        f0: 4.5e-4,
        p0: 200.0,
        liquid_volume: 1e-7,
        liquid_bridges: 0.9e-7,
        liquid_held: 0.1e-7,
        distributed: true,
    });
    s.particles.liquid = vec![1e-12; 5];
    s.contacts.volume = vec![2e-12; 3];
    s.contacts.bonded = vec![1, 0, 1];
    s
}

/// A small polyhedra state: the dry one with a tetrahedron and a cube as its shapes.
fn poly_state() -> State {
    use granmpi::geometry::polyhedron::Shape;
    let mut s = state(5, 3);
    s.shapes = Some(h5::ShapeTable::of(&[Shape::tetrahedron(), Shape::cube()]));
    s.particles.orientation = vec![[0.6, 0.0, 0.8, 0.0]; 5];
    s.particles.shape = vec![0, 1, 1, 0, 1];
    s.contacts.touch = vec![1, 2, 3];
    s
}

fn write(dir: &Path, name: &str, s: &State) -> PathBuf {
    let p = dir.join(name);
    h5::write_state(&p, s, Driver::Serial).expect("cannot write the test state");
    p
}

/// Asserts that `path` is refused, the message naming the file and containing `says`.
fn refused(path: &Path, says: &[&str]) -> String {
    let e = match h5::read_state(path) {
        Ok(_) => panic!(
            "{} was read, expected a refusal saying {says:?}",
            path.display()
        ),
        Err(e) => e,
    };
    assert_eq!(e.file, path, "{e}");
    let text = e.to_string();
    assert!(
        text.starts_with(&format!("{}: ", path.display())),
        "the message does not start with the file: {text}"
    );
    for s in says {
        assert!(text.contains(s), "expected `{s}` in: {text}");
    }
    text
}

/// Edits a written file with the HDF5 library: `f` gets it open read-write.
fn edit(path: &Path, f: impl FnOnce(&hdf5::File)) {
    let file = hdf5::File::open_rw(path).expect("cannot reopen the test file");
    f(&file);
    file.close().unwrap();
}

/// Replaces dataset `group/name` with one of type `T`, shape `shape` and values `v`.
fn replace<T: hdf5::H5Type>(file: &hdf5::File, group: &str, name: &str, shape: &[usize], v: &[T]) {
    let g = file.group(group).unwrap();
    g.unlink(name).unwrap();
    let ds = g
        .new_dataset::<T>()
        .shape(shape.to_vec())
        .create(name)
        .unwrap();
    ds.write_raw(v).unwrap();
}

// ---- round trip, schema version, files of earlier builds ----

#[test]
fn a_written_state_reads_back_with_its_schema_version() {
    no_file_locks();
    let dir = tempfile::tempdir().unwrap();
    for (name, s) in [
        ("dry.h5", state(5, 3)),
        ("wet.h5", wet_state()),
        ("poly.h5", poly_state()),
    ] {
        let p = write(dir.path(), name, &s);
        let r = h5::read_state(&p).unwrap();
        assert_eq!(r.meta, s.meta);
        assert_eq!(r.particles, s.particles);
        assert_eq!(r.contacts, s.contacts);
        assert_eq!(r.shapes, s.shapes);
        let f = hdf5::File::open(&p).unwrap();
        let v: u32 = f.attr("schema_version").unwrap().read_scalar().unwrap();
        assert_eq!(v, h5::SCHEMA_VERSION);
    }
    // a long input text (a string attribute of more than 64 KiB) survives
    let mut s = state(5, 3);
    s.meta.input = "# a comment line of the input, repeated\n".repeat(3000);
    let p = write(dir.path(), "long.h5", &s);
    assert_eq!(h5::read_state(&p).unwrap().meta.input, s.meta.input);
}

/// A file in the earliest HDF5 format (superblock version 0, as the library writes by
/// default and earlier granmpi builds did), with granmpi's root attribute and groups.
fn earliest_format_file(p: &Path) {
    let f = hdf5::File::create(p).unwrap();
    let v: hdf5::types::VarLenUnicode = "0.1.0".parse().unwrap();
    f.new_attr::<hdf5::types::VarLenUnicode>()
        .create("granmpi_version")
        .unwrap()
        .write_scalar(&v)
        .unwrap();
    let g = f.create_group("particles").unwrap();
    g.new_dataset::<u64>()
        .shape(5)
        .create("id")
        .unwrap()
        .write_raw(&[1u64, 2, 3, 4, 5])
        .unwrap();
    f.create_group("contacts").unwrap();
}

#[test]
fn a_file_of_an_earlier_build_is_refused_naming_why() {
    no_file_locks();
    let dir = tempfile::tempdir().unwrap();
    // the earliest HDF5 format: refused before the library parses it
    let p = dir.path().join("earliest.h5");
    earliest_format_file(&p);
    refused(
        &p,
        &[
            "HDF5 superblock version 0",
            "without metadata checksums",
            "made again with this one",
        ],
    );
    // the checkpoint tables' reader too
    let e = h5::read_table(&p, "particles").unwrap_err().to_string();
    assert!(e.contains("HDF5 superblock version 0"), "{e}");
    // today's format without schema_version (no data checksums then)
    let q = write(dir.path(), "noversion.h5", &state(5, 3));
    edit(&q, |f| f.delete_attr("schema_version").unwrap());
    refused(
        &q,
        &["no root attribute schema_version", "reads schema version 2"],
    );
}

#[test]
fn another_schema_version_is_refused_with_the_versions_this_build_reads() {
    no_file_locks();
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "v3.h5", &state(5, 3));
    edit(&p, |f| {
        f.delete_attr("schema_version").unwrap();
        f.new_attr::<u32>()
            .create("schema_version")
            .unwrap()
            .write_scalar(&3u32)
            .unwrap();
    });
    refused(&p, &["schema version 3", "it reads version 2"]);
    edit(&p, |f| {
        f.delete_attr("schema_version").unwrap();
        f.new_attr::<f64>()
            .create("schema_version")
            .unwrap()
            .write_scalar(&2.0)
            .unwrap();
    });
    refused(
        &p,
        &["schema_version is of type float64; expected an integer"],
    );
    // back to 2, of another integer type: read
    edit(&p, |f| {
        f.delete_attr("schema_version").unwrap();
        f.new_attr::<i64>()
            .create("schema_version")
            .unwrap()
            .write_scalar(&2i64)
            .unwrap();
    });
    assert!(h5::read_state(&p).is_ok());
}

// ---- not HDF5, foreign HDF5 ----

#[test]
fn a_file_that_is_not_hdf5_is_refused() {
    no_file_locks();
    let dir = tempfile::tempdir().unwrap();
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    png.extend(std::iter::repeat_n(7u8, 600));
    for (name, bytes) in [
        ("empty.h5", Vec::new()),
        ("text.h5", b"version = 1\nmethod = \"md\"\n".to_vec()),
        ("png.h5", png),
        ("zeros.h5", vec![0u8; 4096]),
    ] {
        let p = dir.path().join(name);
        std::fs::write(&p, bytes).unwrap();
        refused(&p, &["cannot be opened as an HDF5 file"]);
    }
    refused(
        &dir.path().join("absent.h5"),
        &["cannot be opened", "No such file"],
    );
    refused(dir.path(), &["is a directory, not a file"]);
}

#[test]
fn a_foreign_hdf5_file_is_refused() {
    no_file_locks();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("foreign.h5");
    // in today's HDF5 format (another program's, h5py's default is the earliest one)
    {
        let f = hdf5::File::with_options()
            .with_fapl(|p| p.libver_v18())
            .create(&p)
            .unwrap();
        f.new_dataset::<f64>().shape(3).create("x").unwrap();
        f.create_group("particles").unwrap();
    }
    refused(&p, &["not a granmpi output file", "granmpi_version"]);
    // in the earliest format: refused for it first
    let e = dir.path().join("foreign-earliest.h5");
    {
        let f = hdf5::File::create(&e).unwrap();
        f.new_dataset::<f64>().shape(3).create("x").unwrap();
    }
    refused(&e, &["HDF5 superblock version 0"]);
    // granmpi's attributes but no groups
    let q = write(dir.path(), "nogroups.h5", &state(5, 3));
    edit(&q, |f| {
        f.unlink("particles").unwrap();
        f.unlink("contacts").unwrap();
    });
    refused(&q, &["group /particles is missing"]);
}

#[test]
fn datasets_and_attributes_of_the_wrong_type_are_refused() {
    no_file_locks();
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(&str, Box<dyn Fn(&hdf5::File)>, &str)> = vec![
        (
            "radius_int.h5",
            Box::new(|f| replace::<i32>(f, "particles", "radius", &[5], &[1; 5])),
            "dataset /particles/radius is of type int32; expected float64",
        ),
        (
            "id_float.h5",
            Box::new(|f| replace::<f64>(f, "particles", "id", &[5], &[1.0, 2.0, 3.0, 4.0, 5.0])),
            "dataset /particles/id is of type float64; expected uint64",
        ),
        (
            "rank_u64.h5",
            Box::new(|f| replace::<u64>(f, "particles", "rank", &[5], &[0; 5])),
            "dataset /particles/rank is of type uint64; expected uint32",
        ),
        (
            "fn_f32.h5",
            Box::new(|f| replace::<f32>(f, "contacts", "fn", &[3], &[1.0; 3])),
            "dataset /contacts/fn is of type float32; expected float64",
        ),
        (
            "step_float.h5",
            Box::new(|f| {
                f.delete_attr("step").unwrap();
                f.new_attr::<f64>()
                    .create("step")
                    .unwrap()
                    .write_scalar(&10.5)
                    .unwrap();
            }),
            "attribute step is of type float64; expected uint64",
        ),
        (
            "box_scalar.h5",
            Box::new(|f| {
                f.delete_attr("box_hi").unwrap();
                f.new_attr::<f64>()
                    .create("box_hi")
                    .unwrap()
                    .write_scalar(&1.0)
                    .unwrap();
            }),
            "attribute box_hi has shape []; expected [3]",
        ),
        (
            "version_int.h5",
            Box::new(|f| {
                f.delete_attr("method").unwrap();
                f.new_attr::<u8>()
                    .create("method")
                    .unwrap()
                    .write_scalar(&1u8)
                    .unwrap();
            }),
            "attribute method is of type uint8; expected a string",
        ),
    ];
    for (name, change, says) in cases {
        let p = write(dir.path(), name, &state(5, 3));
        edit(&p, change);
        refused(&p, &[says]);
    }
}

// ---- missing pieces, mismatched rows ----

#[test]
fn a_missing_dataset_or_attribute_is_named() {
    no_file_locks();
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "novel.h5", &state(5, 3));
    edit(&p, |f| {
        f.group("particles").unwrap().unlink("velocity").unwrap()
    });
    refused(
        &p,
        &["dataset /particles/velocity is missing (every granmpi state file has it)"],
    );
    let p = write(dir.path(), "norank.h5", &state(5, 3));
    edit(&p, |f| f.group("contacts").unwrap().unlink("rank").unwrap());
    refused(&p, &["dataset /contacts/rank is missing"]);
    let p = write(dir.path(), "notime.h5", &state(5, 3));
    edit(&p, |f| f.delete_attr("time").unwrap());
    refused(&p, &["root attribute time is missing"]);
    let p = write(dir.path(), "noliquid.h5", &wet_state());
    edit(&p, |f| {
        f.group("particles").unwrap().unlink("liquid").unwrap()
    });
    refused(&p, &["dataset /particles/liquid is missing", "wet scene"]);
    let p = write(dir.path(), "nokappa.h5", &wet_state());
    edit(&p, |f| f.delete_attr("kappa").unwrap());
    refused(&p, &["attribute kappa"]);
    for d in h5::POLYHEDRA_DATASETS {
        let p = write(dir.path(), "nopoly.h5", &poly_state());
        let (group, leaf) = d.rsplit_once('/').unwrap();
        edit(&p, |f| f.group(group).unwrap().unlink(leaf).unwrap());
        refused(
            &p,
            &[
                &format!("dataset /{d} is missing"),
                "polyhedra scene: polyhedra = 1",
            ],
        );
    }
    let p = write(dir.path(), "noshapes.h5", &poly_state());
    edit(&p, |f| f.unlink("shapes").unwrap());
    refused(&p, &["group /shapes is missing", "polyhedra = 1"]);
    // the shape table's sizes and runs must agree (the edits with their checksums, so that
    // the content is what is refused)
    let rewrite = |name: &str, f: &dyn Fn(&mut Vec<u64>)| {
        let p = write(dir.path(), name, &poly_state());
        edit(&p, |file| {
            let d = file.dataset(name_of(name)).unwrap();
            let mut v: Vec<u64> = d.read_raw().unwrap();
            f(&mut v);
            d.write_raw(&v).unwrap();
            let sum = h5::rows_checksum(&v, 1, 0);
            d.attr(h5::CHECKSUM).unwrap().write_scalar(&sum).unwrap();
        });
        p
    };
    fn name_of(file: &str) -> &'static str {
        if file.starts_with("size") {
            "shapes/faces/size"
        } else {
            "shapes/vertices/shape"
        }
    }
    let p = rewrite("sizes.h5", &|v| v[0] += 1);
    refused(
        &p,
        &[
            "dataset /shapes/faces/size adds up to 37 vertices",
            "holds 36",
        ],
    );
    let p = rewrite("shapes.h5", &|v| v[1] = 1);
    refused(
        &p,
        &["dataset /shapes/vertices/shape: row 2 is of shape 0 after shape 1"],
    );
}

#[test]
fn datasets_whose_rows_do_not_match_are_refused() {
    no_file_locks();
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(&str, Box<dyn Fn(&hdf5::File)>, &str)> = vec![
        (
            "radius4.h5",
            Box::new(|f| replace::<f64>(f, "particles", "radius", &[4], &[0.01; 4])),
            "dataset /particles/radius has 4 rows, the other datasets of its group 5",
        ),
        (
            "pressure6.h5",
            Box::new(|f| replace::<f64>(f, "particles", "pressure", &[6], &[1.0; 6])),
            "dataset /particles/pressure has 6 rows",
        ),
        (
            "gap2.h5",
            Box::new(|f| replace::<f64>(f, "contacts", "gap", &[2], &[0.0; 2])),
            "dataset /contacts/gap has 2 rows, the other datasets of its group 3",
        ),
        (
            "position2.h5",
            Box::new(|f| replace::<f64>(f, "particles", "position", &[5, 2], &[0.5; 10])),
            "dataset /particles/position has shape [5, 2]; expected [5, 3]",
        ),
        (
            "position_flat.h5",
            Box::new(|f| replace::<f64>(f, "particles", "position", &[15], &[0.5; 15])),
            "dataset /particles/position has shape [15]; expected [5, 3]",
        ),
        (
            "stress9.h5",
            Box::new(|f| replace::<f64>(f, "particles", "stress", &[5, 9], &[1.0; 45])),
            "dataset /particles/stress has shape [5, 9]; expected [5, 3, 3]",
        ),
        (
            "id2d.h5",
            Box::new(|f| replace::<u64>(f, "particles", "id", &[5, 1], &[1, 2, 3, 4, 5])),
            "dataset /particles/id has shape [5, 1]; expected one dimension",
        ),
        (
            "bonded4.h5",
            Box::new(|f| replace::<u8>(f, "contacts", "bonded", &[4], &[0; 4])),
            "dataset /contacts/bonded has 4 rows",
        ),
    ];
    for (name, change, says) in cases {
        let s = if name.starts_with("bonded") {
            wet_state()
        } else {
            state(5, 3)
        };
        let p = write(dir.path(), name, &s);
        edit(&p, change);
        refused(&p, &[says]);
    }
}

#[test]
fn a_dataset_larger_than_its_file_is_refused_before_it_is_read() {
    no_file_locks();
    // a dataset whose extent claims 800 GB (its storage never written): refused from its
    // shape, nothing allocated for it
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "huge.h5", &state(5, 3));
    edit(&p, |f| {
        let g = f.group("particles").unwrap();
        g.unlink("id").unwrap();
        g.new_dataset::<u64>()
            .shape(100_000_000_000usize)
            .create("id")
            .unwrap();
    });
    refused(
        &p,
        &["dataset /particles/id claims", "more than the file holds"],
    );
}

// ---- impossible values ----

#[test]
fn nan_and_other_impossible_values_are_refused_with_dataset_and_row() {
    no_file_locks();
    let dir = tempfile::tempdir().unwrap();
    type Change = Box<dyn Fn(&mut State)>;
    let cases: Vec<(&str, Change, &[&str])> = vec![
        (
            "pos_nan.h5",
            Box::new(|s| s.particles.position[2][1] = f64::NAN),
            &["dataset /particles/position: row 2 (particle id 3) holds NaN", "allowed: finite numbers"],
        ),
        (
            "vel_inf.h5",
            Box::new(|s| s.particles.velocity[4][0] = f64::INFINITY),
            &["dataset /particles/velocity: row 4 (particle id 5) holds inf"],
        ),
        (
            "w_nan.h5",
            Box::new(|s| s.particles.angular_velocity[0][2] = f64::NAN),
            &["dataset /particles/angular_velocity: row 0 (particle id 1) holds NaN"],
        ),
        (
            "radius_zero.h5",
            Box::new(|s| s.particles.radius[1] = 0.0),
            &["dataset /particles/radius: row 1 (particle id 2) holds 0; allowed: a finite number > 0"],
        ),
        (
            "radius_negative.h5",
            Box::new(|s| s.particles.radius[3] = -0.01),
            &["dataset /particles/radius: row 3 (particle id 4) holds -0.01"],
        ),
        (
            "radius_nan.h5",
            Box::new(|s| s.particles.radius[0] = f64::NAN),
            &["dataset /particles/radius: row 0 (particle id 1) holds NaN"],
        ),
        (
            "density_zero.h5",
            Box::new(|s| s.particles.density[2] = 0.0),
            &["dataset /particles/density: row 2 (particle id 3) holds 0"],
        ),
        (
            "stress_nan.h5",
            Box::new(|s| s.particles.stress[1][8] = f64::NAN),
            &["dataset /particles/stress: row 1 (particle id 2) holds NaN"],
        ),
        (
            "fn_nan.h5",
            Box::new(|s| s.contacts.fnormal[1] = f64::NAN),
            &["dataset /contacts/fn: row 1 (contact 2 - 3) holds NaN"],
        ),
        (
            "normal_inf.h5",
            Box::new(|s| s.contacts.normal[0][0] = f64::NEG_INFINITY),
            &["dataset /contacts/normal: row 0 (contact 1 - 2) holds -inf"],
        ),
        (
            "dup_id.h5",
            Box::new(|s| s.particles.id[3] = 2),
            &["dataset /particles/id: particle id 2 is in rows 1 and 3"],
        ),
        (
            "unknown_i.h5",
            Box::new(|s| s.contacts.i[1] = 99),
            &["dataset /contacts/i: row 1 (contact 99 - 3) names particle id 99, which is not in /particles/id"],
        ),
        (
            "unknown_j.h5",
            Box::new(|s| s.contacts.j[0] = 77),
            &["dataset /contacts/j: row 0 (contact 1 - 77) names particle id 77"],
        ),
        (
            "box_flat.h5",
            Box::new(|s| s.meta.box_hi[1] = 0.0),
            &["box_lo, box_hi: axis 1 spans [0, 0]"],
        ),
        (
            "box_nan.h5",
            Box::new(|s| s.meta.box_lo[2] = f64::NAN),
            &["axis 2 spans [NaN, 1]"],
        ),
        (
            "time_nan.h5",
            Box::new(|s| s.meta.time = f64::NAN),
            &["root attribute time is NaN"],
        ),
        (
            "empty.h5",
            Box::new(|s| {
                *s = State {
                    meta: s.meta.clone(),
                    ..State::default()
                }
            }),
            &["holds no particles"],
        ),
    ];
    for (name, change, says) in cases {
        let mut s = state(5, 3);
        change(&mut s);
        let p = write(dir.path(), name, &s);
        refused(&p, says);
    }
    let wet: Vec<(&str, Change, &[&str])> = vec![
        (
            "liquid_negative.h5",
            Box::new(|s| s.particles.liquid[2] = -1e-12),
            &["dataset /particles/liquid: row 2 (particle id 3) holds -1e-12; allowed: a finite number >= 0"],
        ),
        (
            "volume_nan.h5",
            Box::new(|s| s.contacts.volume[0] = f64::NAN),
            &["dataset /contacts/volume: row 0 (contact 1 - 2) holds NaN"],
        ),
        (
            "bonded_2.h5",
            Box::new(|s| s.contacts.bonded[2] = 2),
            &["dataset /contacts/bonded: row 2", "holds 2; allowed: 0 or 1"],
        ),
        (
            "kappa_nan.h5",
            Box::new(|s| s.meta.wet.as_mut().unwrap().kappa = f64::NAN),
            &["root attribute kappa is NaN"],
        ),
    ];
    for (name, change, says) in wet {
        let mut s = wet_state();
        change(&mut s);
        let p = write(dir.path(), name, &s);
        refused(&p, says);
    }
    // a flag attribute with another value than 0 or 1
    let p = write(dir.path(), "periodic3.h5", &state(5, 3));
    edit(&p, |f| {
        f.delete_attr("periodic").unwrap();
        f.new_attr::<u8>()
            .shape(3)
            .create("periodic")
            .unwrap()
            .write_raw(&[0u8, 3, 1])
            .unwrap();
    });
    refused(&p, &["root attribute periodic holds 3; allowed: 0 or 1"]);
}

// ---- truncated and corrupted bytes ----

#[test]
fn a_truncated_file_is_refused_at_any_size() {
    no_file_locks();
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "whole.h5", &state(5, 3));
    let bytes = std::fs::read(&p).unwrap();
    let n = bytes.len();
    for cut in [0, 1, 8, 100, 512, n / 4, n / 2, 3 * n / 4, n - 100, n - 1] {
        let q = dir.path().join(format!("cut-{cut}.h5"));
        std::fs::write(&q, &bytes[..cut]).unwrap();
        refused(&q, &["cannot be opened as an HDF5 file"]);
    }
}

/// The bytes of `v` in the file (little-endian, as written on x86-64 and ARM).
fn find(bytes: &[u8], v: f64) -> usize {
    let b = v.to_le_bytes();
    let at: Vec<usize> = (0..bytes.len() - 8)
        .filter(|&k| bytes[k..k + 8] == b)
        .collect();
    assert_eq!(at.len(), 1, "{v} is found {} times in the file", at.len());
    at[0]
}

#[test]
fn corrupted_header_and_data_bytes_are_refused() {
    no_file_locks();
    let dir = tempfile::tempdir().unwrap();
    let mut s = state(5, 3);
    // distinct values to find in the data
    s.particles.radius[2] = 0.012345678;
    s.particles.position[3][1] = 0.3456789;
    s.contacts.fnormal[1] = 7.654321;
    let p = write(dir.path(), "good.h5", &s);
    let bytes = std::fs::read(&p).unwrap();
    let corrupt = |name: &str, f: &dyn Fn(&mut Vec<u8>)| {
        let mut b = bytes.clone();
        f(&mut b);
        let q = dir.path().join(name);
        std::fs::write(&q, b).unwrap();
        q
    };
    // the signature
    refused(
        &corrupt("sig.h5", &|b| b[0] ^= 0xff),
        &["cannot be opened as an HDF5 file"],
    );
    // the superblock (checksummed): its version, an address, its checksum
    for k in [8, 20, 40, 44, 47] {
        refused(
            &corrupt(&format!("sb{k}.h5"), &|b| b[k] ^= 0x5a),
            &["cannot be opened as an HDF5 file"],
        );
    }
    // every object header (checksummed): reported as damage
    let oh: Vec<usize> = (0..bytes.len() - 4)
        .filter(|&k| &bytes[k..k + 4] == b"OHDR")
        .collect();
    assert!(oh.len() > 10, "{} object headers", oh.len());
    for (n, &k) in oh.iter().enumerate() {
        refused(
            &corrupt(&format!("oh{n}.h5"), &|b| b[k + 9] ^= 0x01),
            &["the file is damaged", "checksum"],
        );
    }
    // data (granmpi's checksum): a radius made negative, a position NaN, a force infinite,
    // and a position changed in its last bit, still a plausible value
    let damaged = "its data do not match their checksum";
    let r = find(&bytes, 0.012345678);
    refused(
        &corrupt("radius.h5", &|b| b[r + 7] ^= 0x80),
        &[
            "dataset /particles/radius: ",
            damaged,
            "the file is damaged",
        ],
    );
    let x = find(&bytes, 0.3456789);
    refused(
        &corrupt("position.h5", &|b| {
            b[x..x + 8].copy_from_slice(&f64::NAN.to_le_bytes())
        }),
        &["dataset /particles/position: ", damaged],
    );
    refused(
        &corrupt("position-ulp.h5", &|b| b[x] ^= 0x01),
        &["dataset /particles/position: ", damaged],
    );
    let c = find(&bytes, 7.654321);
    refused(
        &corrupt("fn.h5", &|b| {
            b[c..c + 8].copy_from_slice(&f64::INFINITY.to_le_bytes())
        }),
        &["dataset /contacts/fn: ", damaged],
    );
    // a particle id changed to another particle's; two ids swapped (the row index is in
    // each row's hash)
    let ids = (0..bytes.len() - 40)
        .find(|&k| (0..5).all(|i| bytes[k + 8 * i..k + 8 * i + 8] == (i as u64 + 1).to_le_bytes()))
        .unwrap();
    refused(
        &corrupt("id.h5", &|b| b[ids + 8] = 1),
        &["dataset /particles/id: ", damaged],
    );
    refused(
        &corrupt("swap.h5", &|b| {
            b[ids] = 2;
            b[ids + 8] = 1;
        }),
        &["dataset /particles/id: ", damaged],
    );
    // the checksum attribute removed
    let q = dir.path().join("nosum.h5");
    std::fs::write(&q, &bytes).unwrap();
    edit(&q, |f| {
        f.dataset("particles/radius")
            .unwrap()
            .delete_attr("checksum")
            .unwrap()
    });
    refused(&q, &["dataset /particles/radius has no attribute checksum"]);
}

// ---- every byte corrupted, in a child process ----

const SWEEP_ENV: &str = "GRANMPI_TEST_CORRUPT_SWEEP";

/// Runs `corrupt_sweep_child` on `file` in a child process: each byte `k` with
/// `k % stride == phase` flipped in turn (by a mask that changes with k), then each
/// truncation at a multiple of `cut_every`. Returns (read, refused); fails on a crash or a
/// hang, naming the byte.
fn sweep(file: &Path, stride: usize, cut_every: usize, limit: Duration) -> (usize, usize) {
    let me = std::env::current_exe().unwrap();
    let spec = format!("{}\n{stride}\n{cut_every}", file.display());
    let mut child = common::no_inherited_fds(&mut Command::new(me))
        .args([
            "--exact",
            "corrupt_sweep_child",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(SWEEP_ENV, spec)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut out = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut out, &mut s).unwrap();
        s
    });
    let t0 = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break Some(st);
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let out = reader.join().unwrap();
    let last = out.lines().rev().find(|l| l.starts_with("sweep start "));
    match status {
        Some(st) if st.success() && out.contains("sweep done") => {}
        Some(st) => panic!(
            "the reader crashed ({st}) on {}: last case {last:?}",
            file.display()
        ),
        None => panic!(
            "the reader hung (> {limit:?}) on {}: last case {last:?}",
            file.display()
        ),
    }
    let read = out.lines().filter(|l| l.starts_with("sweep ok ")).count();
    let refused = out.lines().filter(|l| l.starts_with("sweep err ")).count();
    if let Some(l) = out.lines().find(|l| l.starts_with("sweep panic ")) {
        panic!("read_state panicked: {l}");
    }
    if let Some(l) = out.lines().find(|l| l.starts_with("sweep wrong ")) {
        panic!("read_state read a damaged file without complaint, and not as it was: {l}");
    }
    (read, refused)
}

/// Run by the sweeps above in a child process, on the file their variable names. Run by
/// hand (`--ignored`, without the variable), it sweeps a small state of its own.
#[test]
#[ignore = "the child of the corrupted-bytes tests, which run it in a process of its own"]
fn corrupt_sweep_child() {
    no_file_locks();
    use std::io::Write;
    // in memory when the system has a tmpfs there (thousands of small writes)
    let shm = Path::new("/dev/shm");
    let dir = if shm.is_dir() {
        tempfile::tempdir_in(shm).unwrap()
    } else {
        tempfile::tempdir().unwrap()
    };
    let spec = std::env::var(SWEEP_ENV).unwrap_or_else(|_| {
        let p = write(dir.path(), "own.h5", &state(5, 3));
        format!("{}\n11\n97", p.display())
    });
    let mut it = spec.lines();
    let src = PathBuf::from(it.next().unwrap());
    let stride: usize = it.next().unwrap().parse().unwrap();
    let cut_every: usize = it.next().unwrap().parse().unwrap();
    let bytes = std::fs::read(&src).unwrap();
    // what the undamaged file holds: a damaged one read without complaint must hold it too
    let whole = h5::read_state(&src).ok();
    let p = dir.path().join("corrupt.h5");
    let mut out = std::io::stdout().lock();
    let mut case = |name: String, b: &[u8]| {
        std::fs::write(&p, b).unwrap();
        writeln!(out, "sweep start {name}").unwrap();
        out.flush().unwrap();
        match std::panic::catch_unwind(|| h5::read_state(&p)) {
            Ok(Ok(s)) if Some(&s) == whole.as_ref() => writeln!(out, "sweep ok {name}").unwrap(),
            Ok(Ok(_)) => writeln!(out, "sweep wrong {name}").unwrap(),
            Ok(Err(e)) => {
                assert_eq!(e.file, p);
                writeln!(out, "sweep err {name}").unwrap()
            }
            Err(_) => writeln!(out, "sweep panic {name}").unwrap(),
        }
    };
    let masks = [0xffu8, 0x01, 0x80, 0x5a, 0x10];
    let mut b = bytes.clone();
    for k in (0..bytes.len()).step_by(stride) {
        let m = masks[(k / stride) % masks.len()];
        b[k] ^= m;
        case(format!("byte {k} ^ {m:#04x}"), &b);
        b[k] ^= m;
    }
    for cut in (0..bytes.len()).step_by(cut_every) {
        case(format!("cut at {cut}"), &bytes[..cut]);
    }
    writeln!(out, "sweep done").unwrap();
}

/// Measured with this sweep at stride 1 on the 12 kB file of `state(5, 3)`: every byte of
/// HDF5 metadata is covered by a checksum in the format granmpi writes (superblock v2,
/// object headers v2, fixed-length strings), every byte of data by granmpi's checksum: a
/// damaged byte is refused, never a crash, and a file read without complaint holds exactly
/// what it held before (the bytes HDF5 does not read: free space, padding).
#[test]
fn a_corrupted_byte_anywhere_is_refused_or_harmless_never_a_crash() {
    no_file_locks();
    let dir = tempfile::tempdir().unwrap();
    for (name, s, stride) in [("dry.h5", state(5, 3), 3), ("wet.h5", wet_state(), 7)] {
        let p = write(dir.path(), name, &s);
        let (read, refused) = sweep(&p, stride, 97, Duration::from_secs(240));
        assert!(refused > 4 * read, "{name}: {refused} refused, {read} read");
    }
}

/// The same sweep, every byte, on a file in the earliest HDF5 format (superblock v0,
/// variable-length strings in a global heap, no checksums), in which damaged bytes made
/// HDF5 1.10 segfault or hang (measured on a file of an earlier granmpi build: 199 crashes
/// and 27 hangs in 16,320 flips): refused before the library parses it, every time.
#[test]
fn a_corrupted_file_in_the_earliest_format_never_crashes() {
    no_file_locks();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("earliest.h5");
    earliest_format_file(&p);
    let (read, refused) = sweep(&p, 1, 64, Duration::from_secs(240));
    assert_eq!(read, 0, "{refused} refused");
    assert!(refused > 1000, "{refused} refused");
}

// ---- through the binary ----

/// Runs the binary from `cwd`.
fn granmpi(cwd: &Path, args: &[&str]) -> std::process::Output {
    common::no_inherited_fds(&mut Command::new(BIN))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("cannot start the granmpi binary")
}

#[test]
fn a_bad_packing_file_stops_check_and_run_with_exit_code_2() {
    no_file_locks();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut nan = state(5, 3);
    nan.particles.position[1][0] = f64::NAN;
    write(d, "nan.h5", &nan);
    let good = write(d, "good.h5", &state(5, 3));
    let bytes = std::fs::read(good).unwrap();
    std::fs::write(d.join("cut.h5"), &bytes[..bytes.len() / 2]).unwrap();
    std::fs::write(d.join("text.h5"), "not an HDF5 file\n").unwrap();
    let cases = [
        (
            "nan.h5",
            "dataset /particles/position: row 1 (particle id 2) holds NaN",
        ),
        ("cut.h5", "cannot be opened as an HDF5 file"),
        ("text.h5", "cannot be opened as an HDF5 file"),
    ];
    for (file, says) in cases {
        let input = d.join(format!("in-{file}.in"));
        std::fs::write(
            &input,
            format!(
                "version = 1\nmethod = \"md\"\n\n[particles]\nfile = \"{file}\"\n\n[material]\nkn = 1000.0\nrestitution = 0.5\nmu = 0.4\n\n[[stage]]\nkind = \"run\"\nsteps = 10\n"
            ),
        )
        .unwrap();
        let input_s = input.to_str().unwrap();
        let out = d.join("out");
        for args in [
            vec!["check", input_s],
            vec!["--out", out.to_str().unwrap(), input_s],
        ] {
            let o = granmpi(d, &args);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
            assert!(
                err.contains(&format!("{input_s}:5: key `particles.file`: ")),
                "{args:?}: input, line and key: {err}"
            );
            assert!(
                err.contains(&format!("{}: ", d.join(file).display())),
                "{args:?}: the packing file: {err}"
            );
            assert!(err.contains(says), "{args:?}: expected `{says}` in: {err}");
            assert!(!out.exists(), "{args:?}: an output directory was created");
        }
    }
}

#[test]
fn analyze_refuses_a_bad_file_with_exit_code_2() {
    no_file_locks();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut s = state(5, 3);
    s.contacts.gap[0] = f64::NAN;
    let nan = write(d, "nan.h5", &s);
    let cut = d.join("cut.h5");
    let bytes = std::fs::read(&nan).unwrap();
    std::fs::write(&cut, &bytes[..1000]).unwrap();
    for (p, says) in [
        (
            &nan,
            "dataset /contacts/gap: row 0 (contact 1 - 2) holds NaN",
        ),
        (&cut, "cannot be opened as an HDF5 file"),
    ] {
        let out = d.join("analysis");
        let o = granmpi(
            d,
            &[
                "analyze",
                p.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(
            err.contains(&format!("granmpi: error: {}: ", p.display())),
            "{err}"
        );
        assert!(err.contains(says), "expected `{says}` in: {err}");
        assert!(!out.exists());
    }
}
