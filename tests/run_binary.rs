//! The `granmpi` binary end to end: a sample run under MPI (`common::mpirun`) with its HDF5 output
//! read back, and the hard cases that must end
//! a run with a clear message and keep the last good state.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use granmpi::io::h5::{self, partial_name};

mod common;
use common::{bin, input_files, mpirun_command, root, run_with_timeout, scene, stderr, stdout};

#[test]
fn quick_s5_runs_under_mpirun_and_writes_a_complete_hdf5_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = run_with_timeout(
        mpirun_command()
            .args(["-np", "1", bin(), "--out"])
            .arg(&out)
            .arg(root().join("inputs/quick/s5.in")),
        Duration::from_secs(600),
    );
    assert!(
        o.status.success(),
        "exit {:?}\n{}\n{}",
        o.status,
        stdout(&o),
        stderr(&o)
    );
    let log = std::fs::read_to_string(out.join("log.txt")).unwrap();
    assert_eq!(log, stdout(&o), "the log file holds what rank 0 printed");
    for col in [
        "step",
        "time",
        "solid_frac",
        "p_wall(Pa)",
        "z",
        "ke(J)",
        "unbalanced",
        "Mpart-steps/s",
    ] {
        assert!(log.contains(col), "log column {col} missing");
    }
    assert!(log.contains("converged after"), "{log}");
    assert!(log.contains("# time per stage of the protocol:") && log.contains("pair forces"));
    let final_h5 = out.join("final.h5");
    assert!(final_h5.exists() && out.join("stage-1.h5").exists());
    assert!(!partial_name(&final_h5).exists());
    let st = h5::read_state(&final_h5).unwrap();
    assert!(st.meta.converged);
    assert_eq!(st.meta.method, "md");
    assert_eq!(st.meta.version, env!("CARGO_PKG_VERSION"));
    assert!(
        st.meta.input.contains("S5 quick"),
        "the input text is stored"
    );
    let mut ids = st.particles.id.clone();
    ids.sort_unstable();
    assert_eq!(ids, (1..=800).collect::<Vec<u64>>());
    assert!(st.particle_rank.iter().all(|&r| r == 0));
    // each contact once, walls marked by 2^64 - 1 - w
    let mut keys: Vec<(u64, u64)> = st
        .contacts
        .i
        .iter()
        .copied()
        .zip(st.contacts.j.iter().copied())
        .collect();
    let n = keys.len();
    keys.sort_unstable();
    keys.dedup();
    assert_eq!(keys.len(), n, "a contact appears twice");
    assert!(
        st.contacts.j.iter().any(|&j| j > u64::MAX - 6),
        "wall contacts present"
    );
    assert!(st.contacts.gap.iter().all(|&g| g < 0.0));
    // every dataset carries units
    let file = hdf5::File::open(&final_h5).unwrap();
    for g in ["particles", "contacts"] {
        let grp = file.group(g).unwrap();
        for name in grp.member_names().unwrap() {
            let u = h5::read_str_attr(&grp.dataset(&name).unwrap(), "units", u64::MAX).unwrap();
            assert!(!u.is_empty(), "{g}/{name} has empty units");
        }
    }
    assert_eq!(
        file.group("particles")
            .unwrap()
            .dataset("stress")
            .unwrap()
            .shape(),
        vec![800, 3, 3]
    );
}

#[test]
fn version_and_help() {
    let o = Command::new(bin()).arg("--version").output().unwrap();
    assert!(o.status.success());
    assert!(stdout(&o).contains(env!("CARGO_PKG_VERSION")));
    let o = Command::new(bin()).arg("--help").output().unwrap();
    let h = stdout(&o);
    for s in ["check", "--out", "--threads", "Examples", "Exit codes"] {
        assert!(h.contains(s), "--help lacks {s}");
    }
}

/// Every shipped input, the paper-size samples and their quick variants, passes `granmpi
/// check` (exit 0), and each paper-size sample has a quick variant of the same method.
#[test]
fn every_shipped_input_passes_check_and_each_sample_has_a_quick_variant() {
    let (full, quick) = (input_files("inputs"), input_files("inputs/quick"));
    assert!(full.len() >= 7, "{full:?}");
    for f in full.iter().chain(&quick) {
        let o = Command::new(bin()).arg("check").arg(f).output().unwrap();
        assert!(o.status.success(), "{}: {}", f.display(), stderr(&o));
    }
    let method = |p: &Path| {
        let text = std::fs::read_to_string(p).unwrap();
        let line = text
            .lines()
            .find(|l| l.starts_with("method"))
            .map(str::to_string);
        line.unwrap_or_else(|| panic!("{}: no method", p.display()))
    };
    for f in &full {
        let twin = root().join("inputs/quick").join(f.file_name().unwrap());
        assert!(twin.is_file(), "{} has no quick variant", f.display());
        assert_eq!(method(f), method(&twin), "{}", f.display());
    }
}

/// Runs a scene that must fail at run time: exit 3, the last good state kept, no final
/// state. Returns stderr and the output directory.
fn fails_keeping_the_last_good_state(dir: &Path, input: &Path) -> (String, PathBuf) {
    let out = dir.join("out");
    let o = run_with_timeout(
        Command::new(bin()).arg("--out").arg(&out).arg(input),
        Duration::from_secs(120),
    );
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(out.join("last_good.h5").exists());
    assert!(!out.join("final.h5").exists());
    (stderr(&o), out)
}

const WALLED: &str =
    "boundary = [\"walls\", \"walls\", \"walls\"]\nlo = [0.0, 0.0, 0.0]\nhi = [0.01, 0.01, 0.01]";

#[test]
fn a_particle_escaping_through_a_wall_ends_the_run_with_its_id_step_and_position() {
    let dir = tempfile::tempdir().unwrap();
    // particle 2 flies at 50 m/s into the x-hi wall: soft contacts cannot stop it
    let csv = "id,radius,density,x,y,z,vx,vy,vz,wx,wy,wz\n1,0.001,2600,0.005,0.005,0.005,0,0,0,0,0,0\n2,0.001,2600,0.008,0.005,0.005,50,0,0,0,0,0\n";
    let input = scene(dir.path(), csv, "", WALLED, 5000);
    let text = std::fs::read_to_string(&input)
        .unwrap()
        .replace("log_every = 100", "log_every = 2\nsave_every = 2");
    std::fs::write(&input, text).unwrap();
    let (e, out) = fails_keeping_the_last_good_state(dir.path(), &input);
    assert!(
        e.contains("particle 2 escaped through wall 1 (x hi) at step"),
        "{e}"
    );
    assert!(e.contains("position ["), "{e}");
    assert!(e.contains("last_good.h5"), "{e}");
    let good = h5::read_state(&out.join("last_good.h5")).unwrap();
    assert_eq!(good.particles.id.len(), 2);
    assert!(
        good.particles.position.iter().all(|x| x[0] <= 0.01),
        "the kept state is a good one"
    );
    // the snapshot is the state of the last log row: the same particles, contacts and
    // clock as the state file written at that step
    let step = good.meta.step;
    assert!(step > 0 && step % 2 == 0, "last good at step {step}");
    let same = h5::read_state(&out.join(format!("state-{step:010}.h5"))).unwrap();
    assert_eq!(good.meta.time.to_bits(), same.meta.time.to_bits());
    assert_eq!(good.particles, same.particles);
    assert_eq!(good.contacts, same.contacts);
}

#[test]
fn a_non_finite_force_ends_the_run_with_the_particle_and_step() {
    let dir = tempfile::tempdir().unwrap();
    // two spheres at the same centre: the contact normal is undefined (0/0)
    let csv =
        "id,radius,density,x,y,z\n1,0.001,2600,0.005,0.005,0.005\n2,0.001,2600,0.005,0.005,0.005\n";
    let input = scene(dir.path(), csv, "max_overlap = 10.0", "boundary = [\"periodic\", \"periodic\", \"periodic\"]\nlo = [0.0, 0.0, 0.0]\nhi = [0.01, 0.01, 0.01]", 100);
    let (e, _) = fails_keeping_the_last_good_state(dir.path(), &input);
    assert!(e.contains("non-finite force or velocity at step"), "{e}");
    assert!(e.contains("particle 1") || e.contains("particle 2"), "{e}");
}

#[test]
fn deep_overlaps_are_relaxed_when_asked_and_the_run_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    // overlap of half a radius, far above max_overlap = 0.05
    let csv = "id,radius,density,x,y,z\n1,0.001,2600,0.00475,0.005,0.005\n2,0.001,2600,0.00625,0.005,0.005\n";
    let input = scene(dir.path(), csv, "overlap = \"relax\"", WALLED, 200);
    let out = dir.path().join("out");
    let o = run_with_timeout(
        Command::new(bin()).arg("--out").arg(&out).arg(&input),
        Duration::from_secs(120),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("relaxed the deep overlaps"),
        "{}",
        stdout(&o)
    );
    let st = h5::read_state(&out.join("final.h5")).unwrap();
    for g in &st.contacts.gap {
        assert!(*g > -0.05 * 0.001, "overlap {g} left");
    }
    assert!(st
        .particles
        .velocity
        .iter()
        .all(|v| v.iter().all(|c| c.is_finite())));
}

#[test]
fn the_same_input_twice_gives_byte_identical_files_and_periodic_states_are_written() {
    let dir = tempfile::tempdir().unwrap();
    let csv = "id,radius,density,x,y,z,vx,vy,vz,wx,wy,wz\n1,0.001,2600,0.004,0.005,0.005,0.01,0.002,0,0,0,3\n2,0.001,2600,0.0062,0.0052,0.005,-0.01,0,0,1,0,0\n";
    let input = scene(dir.path(), csv, "", WALLED, 3000);
    let mut files = Vec::new();
    for k in 0..2 {
        if k > 0 {
            // in another second of the clock: nothing of the time of writing is in the file
            // (HDF5's object times are off)
            std::thread::sleep(Duration::from_millis(1100));
        }
        let out = dir.path().join(format!("out{k}"));
        let o = run_with_timeout(
            Command::new(bin()).arg("--out").arg(&out).arg(&input),
            Duration::from_secs(120),
        );
        assert!(o.status.success(), "{}", stderr(&o));
        files.push(std::fs::read(out.join("final.h5")).unwrap());
    }
    assert!(files[0].len() > 1000);
    // periodic state files, complete and readable
    let out = dir.path().join("periodic");
    let text = std::fs::read_to_string(&input)
        .unwrap()
        .replace("log_every = 100", "log_every = 100\nsave_every = 1000");
    let every = dir.path().join("every.in");
    std::fs::write(&every, text).unwrap();
    let o = run_with_timeout(
        Command::new(bin()).arg("--out").arg(&out).arg(&every),
        Duration::from_secs(120),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    for step in [1000u64, 2000, 3000] {
        let st = h5::read_state(&out.join(format!("state-{step:010}.h5"))).unwrap();
        assert_eq!(st.meta.step, step);
        assert_eq!(st.particles.id.len(), 2);
    }
    assert!(
        files[0] == files[1],
        "final.h5 differs between two runs of the same input"
    );
}
