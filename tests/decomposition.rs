//! Domain decomposition under MPI (`common::mpirun`: `mpirun.mpich`, or `mpirun.openmpi` for
//! the Open MPI build): the same input on 1, 2, 3 and 4 ranks (and
//! with threads) gives the same bits; a rank may own nothing; a one-sided packing balances;
//! errors on one rank end every rank with one message; a foreign launcher is refused.
//!
//! Runs of 3 and 4 ranks oversubscribe a 2-core machine: granmpi then waits politely
//! (test and yield) instead of spinning, so they stay fast enough for the suite.

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use granmpi::io::h5;

mod common;
use common::{
    bin, granmpi, root, run_with_timeout, same_bits_for, scene, text, write_input as write,
};

#[test]
fn quick_s5_gives_the_same_bits_on_1_2_3_and_4_ranks_and_with_threads() {
    let dir = tempfile::tempdir().unwrap();
    let input = write(
        dir.path(),
        "s5.in",
        &std::fs::read_to_string(root().join("inputs/quick/s5.in")).unwrap(),
    );
    let logs = same_bits_for(
        &input,
        &[(1, 1), (2, 1), (3, 1), (4, 1), (1, 2), (2, 2)],
        &["final.h5", "stage-1.h5"],
    );
    // on several ranks the particles really are spread and exchanged
    for log in &logs[1..4] {
        assert!(
            log.contains("domains by recursive coordinate bisection"),
            "{log}"
        );
        let total = log.lines().find(|l| l.starts_with("# total")).unwrap();
        assert!(!total.contains(" 0 migrations"), "{total}");
        assert!(!total.contains(" 0 ghosts"), "{total}");
    }
}

#[test]
fn periodic_scenes_give_the_same_bits_on_any_number_of_ranks() {
    let dir = tempfile::tempdir().unwrap();
    // periodic x and y, servo walls along z (an oedometric compaction): domains cut across
    // periodic axes, or span them, depending on the rank count
    let oedo = write(
        dir.path(),
        "oedo.in",
        r#"version = 1
method = "md"
[particles]
count = 600
d_min = 1.0e-3
d_max = 2.0e-3
density = 2600.0
seed = 11
solid_fraction = 0.3
aspect = [1.5, 1.0, 1.0]
[material]
kn = 1000.0
restitution = 0.2
mu = 0.4
[box]
boundary = ["periodic", "periodic", "walls"]
[walls]
inertial_number = 2e-2
[[stage]]
kind = "compaction"
pressure = 100.0
max_steps = 12000
[[stage]]
kind = "run"
steps = 1000
walls = "fixed"
[output]
log_every = 2000
"#,
    );
    same_bits_for(&oedo, &[(1, 1), (2, 1), (3, 1), (4, 1)], &["final.h5"]);
    // fully periodic: a dense packing read from a file, sheared by nothing but its own
    // contacts across every periodic face
    let dense = root().join("tests/data/dense-800.h5");
    let full = write(
        dir.path(),
        "full.in",
        &format!(
            r#"version = 1
method = "md"
[particles]
file = "{}"
[material]
kn = 1000.0
restitution = 0.2
mu = 0.4
[box]
boundary = ["periodic", "periodic", "periodic"]
lo = [0.0015290801, 0.00085856, 0.0019734]
hi = [0.0162133, 0.0165523, 0.0137278]
[[stage]]
kind = "run"
steps = 3000
[output]
log_every = 1000
"#,
            dense.display()
        ),
    );
    same_bits_for(
        &full,
        &[(1, 1), (2, 1), (3, 1), (4, 1), (2, 2)],
        &["final.h5"],
    );
}

#[test]
fn a_rank_may_own_nothing() {
    let dir = tempfile::tempdir().unwrap();
    // three spheres falling on the floor, four ranks
    std::fs::write(
        dir.path().join("p.csv"),
        "id,radius,density,x,y,z\n1,0.001,2600,0.003,0.003,0.002\n2,0.001,2600,0.0045,0.003,0.005\n3,0.001,2600,0.003,0.0042,0.008\n",
    )
    .unwrap();
    let input = write(
        dir.path(),
        "tiny.in",
        r#"version = 1
method = "md"
[particles]
file = "p.csv"
[material]
kn = 1000.0
restitution = 0.5
mu = 0.4
[effects]
gravity = [0.0, 0.0, -9.81]
[box]
boundary = ["walls", "walls", "walls"]
lo = [0.0, 0.0, 0.0]
hi = [0.01, 0.01, 0.01]
[[stage]]
kind = "run"
steps = 4000
[output]
log_every = 1000
"#,
    );
    same_bits_for(&input, &[(1, 1), (4, 1)], &["final.h5"]);
    let st = h5::read_state(&dir.path().join("runs-tiny/r4t1/final.h5")).unwrap();
    let mut owners = st.particle_rank.clone();
    owners.sort_unstable();
    owners.dedup();
    assert!(owners.len() < 4, "some rank owns nothing: {owners:?}");
}

#[test]
fn a_packing_in_one_half_of_the_box_is_balanced() {
    let dir = tempfile::tempdir().unwrap();
    // a jittered lattice filling x < L/2 only, falling under gravity along z
    let mut csv = String::from("id,radius,density,x,y,z\n");
    let mut id = 0;
    for i in 0..6 {
        for j in 0..13 {
            for k in 0..13 {
                id += 1;
                // a jitter of up to ±0.2 mm: no two particles on one plane
                let jit = |s: u64| ((id * 7919 + s * 104_729) % 401) as f64 * 1e-6 - 0.0002;
                let (x, y, z) = (
                    0.00075 + 0.0015 * i as f64 + jit(1),
                    0.00075 + 0.0015 * j as f64 + jit(2),
                    0.00075 + 0.0015 * k as f64 + jit(3),
                );
                csv.push_str(&format!("{id},0.0005,2600,{x},{y},{z}\n"));
            }
        }
    }
    std::fs::write(dir.path().join("half.csv"), csv).unwrap();
    let input = write(
        dir.path(),
        "half.in",
        r#"version = 1
method = "md"
[particles]
file = "half.csv"
[material]
kn = 1000.0
restitution = 0.3
mu = 0.3
[effects]
gravity = [0.0, 0.0, -9.81]
[box]
boundary = ["walls", "walls", "walls"]
lo = [0.0, 0.0, 0.0]
hi = [0.0195, 0.0195, 0.0195]
[balance]
weight = "particles"
threshold = 1.1
[[stage]]
kind = "run"
steps = 4000
[output]
log_every = 500
"#,
    );
    let logs = same_bits_for(&input, &[(1, 1), (2, 1), (3, 1)], &["final.h5"]);
    for log in &logs[1..] {
        let mut rows = 0;
        let data = |l: &&str| {
            l.split_whitespace()
                .next()
                .is_some_and(|w| w.parse::<u64>().is_ok())
        };
        for l in log.lines().filter(data) {
            let imb: f64 = l.split_whitespace().last().unwrap().parse().unwrap();
            assert!(imb <= 1.1, "imbalance {imb} above the threshold: {l}");
            rows += 1;
        }
        assert!(rows >= 8, "{log}");
    }
    // the two domains of the 2-rank run share the occupied half
    let st = h5::read_state(&dir.path().join("runs-half/r2t1/final.h5")).unwrap();
    let on0 = st.particle_rank.iter().filter(|&&r| r == 0).count();
    let n = st.particle_rank.len();
    assert!(
        (on0 as f64 / n as f64 - 0.5).abs() < 0.05,
        "{on0} of {n} on rank 0"
    );
}

#[test]
fn a_bad_input_under_two_ranks_gives_one_message_and_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = granmpi(
        2,
        1,
        &root().join("tests/bad_inputs/dt_above_limit.in"),
        &out,
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    let e = text(&o.stderr);
    assert_eq!(e.matches("granmpi: error:").count(), 1, "{e}");
    assert!(
        e.contains("dt_above_limit.in:") && e.contains("md.dt"),
        "{e}"
    );
    assert!(!out.exists());
}

/// A scene that fails at run time on one rank: every rank stops, one message, exit 3,
/// the last good state written by all ranks together.
/// Runs a scene that fails on one of two ranks; returns its `last_good.h5` (in the
/// returned directory).
fn fails_on_one_rank(
    csv: &str,
    boundary: &str,
    extra: &str,
    expect: &str,
) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let box_ = format!("boundary = {boundary}\nlo = [0.0, 0.0, 0.0]\nhi = [0.01, 0.01, 0.01]");
    let input = scene(dir.path(), csv, extra, &box_, 5000);
    let out = dir.path().join("out");
    let o = granmpi(2, 1, &input, &out);
    let e = text(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{e}");
    assert_eq!(e.matches("granmpi: error:").count(), 1, "one message: {e}");
    assert!(e.contains(expect), "{e}");
    assert!(!out.join("final.h5").exists());
    // the last good state, whole, with every particle
    let good = out.join("last_good.h5");
    let f = hdf5::File::open(&good).unwrap();
    let ids = f
        .dataset("particles/id")
        .unwrap()
        .read_raw::<u64>()
        .unwrap();
    assert_eq!(ids.len(), csv.lines().count() - 1);
    drop(f);
    (dir, good)
}

#[test]
fn a_particle_escaping_on_one_rank_stops_every_rank() {
    // ten resting spheres spread along x, and particle 11 flying into the x-hi wall: it
    // lives on the rank of the upper half
    let mut csv = String::from("id,radius,density,x,y,z,vx,vy,vz,wx,wy,wz\n");
    for k in 0..10 {
        csv.push_str(&format!(
            "{},0.0004,2600,{},0.002,0.005,0,0,0,0,0,0\n",
            k + 1,
            0.0005 + 0.0009 * k as f64
        ));
    }
    csv.push_str("11,0.0004,2600,0.009,0.008,0.005,50,0,0,0,0,0\n");
    let (_dir, good) = fails_on_one_rank(
        &csv,
        r#"["walls", "walls", "walls"]"#,
        "",
        "particle 11 escaped through wall 1 (x hi)",
    );
    let s = h5::read_state(&good).unwrap();
    assert_eq!(s.particles.id.len(), 11);
    assert!(
        s.meta.stage.contains("particle 11 escaped"),
        "{}",
        s.meta.stage
    );
}

#[test]
fn a_non_finite_force_on_one_rank_stops_every_rank() {
    let csv =
        "id,radius,density,x,y,z\n1,0.001,2600,0.005,0.005,0.005\n2,0.001,2600,0.005,0.005,0.005\n";
    let (_dir, good) = fails_on_one_rank(
        csv,
        r#"["periodic", "periodic", "periodic"]"#,
        "max_overlap = 10.0",
        "non-finite force or velocity at step",
    );
    // the two centres coincide: the state before the step has no contact normal, and its
    // stresses are NaN; the reader says so (the file is whole: h5dump shows it)
    let e = h5::read_state(&good).unwrap_err().to_string();
    assert!(
        e.contains("dataset /particles/stress") && e.contains("holds NaN"),
        "{e}"
    );
}

#[test]
fn a_foreign_launcher_is_detected_and_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let input = root().join("inputs/quick/s5.in");
    // what the other MPI's launcher sets for the first of two processes, which the library
    // granmpi is built with sees as a singleton: Open MPI's mpirun for an MPICH build,
    // MPICH's (a PMI launcher) for an Open MPI build; and the launcher the message names
    let (size, rank, foreign, own) = if common::open_mpi() {
        ("PMI_SIZE", "PMI_RANK", "a PMI launcher", "mpirun.openmpi")
    } else {
        (
            "OMPI_COMM_WORLD_SIZE",
            "OMPI_COMM_WORLD_RANK",
            "Open MPI",
            "mpirun.mpich",
        )
    };
    let o = run_with_timeout(
        Command::new(bin())
            .env(size, "2")
            .env(rank, "0")
            .arg("--out")
            .arg(&out)
            .arg(&input),
        Duration::from_secs(60),
    );
    assert_eq!(o.status.code(), Some(2));
    let e = text(&o.stderr);
    assert!(e.contains(foreign) && e.contains(own), "{e}");
    assert!(!out.exists());
    // the second process is silent
    let o = run_with_timeout(
        Command::new(bin())
            .env(size, "2")
            .env(rank, "1")
            .arg("--out")
            .arg(&out)
            .arg(&input),
        Duration::from_secs(60),
    );
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(text(&o.stderr), "");
}
