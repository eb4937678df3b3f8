//! Checkpoint and restart: a run stopped and continued from a checkpoint ends with the same
//! bits as the run that was not stopped (MD dry and wet, on other rank counts too; CD on
//! the same rank count), a signal stops a multi-rank run with a checkpoint, and the
//! checkpoint's content is checked against the input.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use common::*;
use granmpi::io::h5;

/// `granmpi` on `ranks` ranks with extra arguments (one mpirun at a time).
fn granmpi_with(ranks: usize, input: &Path, out: &Path, extra: &[&str]) -> Output {
    let _one = MPIRUN.lock().unwrap_or_else(|e| e.into_inner());
    run_with_timeout(
        mpirun_command()
            .args(["-np", &ranks.to_string(), bin(), "--out"])
            .arg(out)
            .arg(input)
            .args(extra),
        Duration::from_secs(600),
    )
}

fn ok(o: &Output, what: &str) -> String {
    assert!(
        o.status.success(),
        "{what}: exit {:?}\n{}\n{}",
        o.status,
        text(&o.stdout),
        text(&o.stderr)
    );
    text(&o.stdout)
}

/// `base` with checkpoints every `every` steps, each kept.
fn with_checkpoints(dir: &Path, name: &str, base: &Path, every: u64) -> PathBuf {
    let t = std::fs::read_to_string(base).unwrap();
    write_input(
        dir,
        name,
        &format!("{t}\n[checkpoint]\nevery_steps = {every}\nkeep = true\n"),
    )
}

/// The kept checkpoints of a run, by step.
fn kept(out: &Path) -> Vec<(u64, PathBuf)> {
    let mut v: Vec<(u64, PathBuf)> = std::fs::read_dir(out)
        .unwrap()
        .filter_map(|e| {
            let p = e.unwrap().path();
            let n = p.file_name()?.to_str()?.to_string();
            let step = n
                .strip_prefix("checkpoint-")?
                .strip_suffix(".h5")?
                .parse()
                .ok()?;
            Some((step, p))
        })
        .collect();
    v.sort();
    v
}

fn bits(f: &Path) -> Vec<Vec<u64>> {
    canonical(&h5::read_state(f).unwrap_or_else(|e| panic!("{e}")))
}

fn assert_same(a: &Path, b: &Path) {
    assert!(
        bits(a) == bits(b),
        "{} and {} differ",
        a.display(),
        b.display()
    );
}

/// The stage (0-based) a checkpoint is in, and whether in progress.
fn progress_of(ck: &Path) -> (u64, bool) {
    let t = h5::read_table(ck, "checkpoint/progress").unwrap();
    (
        t.u64s("stage", 1).unwrap()[0],
        t.u64s("start", 2).unwrap()[0] != 0,
    )
}

#[test]
fn md_dry_restarts_give_the_same_bits_on_other_rank_counts() {
    let dir = tempfile::tempdir().unwrap();
    let base = small(dir.path(), "s5", 150);
    let input = with_checkpoints(dir.path(), "s5ck.in", &base, 4000);
    // the run that is not stopped, on one rank (checkpoints change nothing: the same run
    // without them is the reference)
    let a = dir.path().join("a");
    ok(&granmpi_with(1, &input, &a, &[]), "uninterrupted");
    let plain = dir.path().join("plain");
    ok(&granmpi_with(1, &base, &plain, &[]), "without checkpoints");
    assert_same(&a.join("final.h5"), &plain.join("final.h5"));
    // checkpoints by the clock (every 12 ms) change nothing either
    let timed = write_input(
        dir.path(),
        "s5t.in",
        &format!(
            "{}\n[checkpoint]\nevery_minutes = 0.0002\nkeep = true\nat_stage_end = false\n",
            std::fs::read_to_string(&base).unwrap()
        ),
    );
    let t = dir.path().join("t");
    ok(&granmpi_with(1, &timed, &t, &[]), "timed checkpoints");
    assert_same(&t.join("final.h5"), &plain.join("final.h5"));
    assert!(kept(&t).len() >= 2, "checkpoints by time: {:?}", kept(&t));
    let ks = kept(&a);
    assert!(ks.len() >= 3, "too few checkpoints: {ks:?}");
    // 1 -> 2: from the first checkpoint of the 1-rank run
    let b = dir.path().join("b");
    let log = ok(
        &granmpi_with(2, &input, &b, &["--restart", ks[0].1.to_str().unwrap()]),
        "1 -> 2",
    );
    assert!(log.contains("resumed from the checkpoint"), "{log}");
    assert_same(&a.join("final.h5"), &b.join("final.h5"));
    assert_same(&a.join("stage-1.h5"), &b.join("stage-1.h5"));
    // 2 -> 3: from a checkpoint the 2-rank run wrote (its last one inside the stage: three
    // ranks on two cores crawl, so few steps are left)
    let kb = kept(&b);
    let (_, from) = kb
        .iter()
        .rev()
        .find(|(s, p)| *s > ks[0].0 && progress_of(p).1)
        .expect("a checkpoint written by the 2-rank run");
    let c = dir.path().join("c");
    ok(
        &granmpi_with(3, &input, &c, &["--restart", from.to_str().unwrap()]),
        "2 -> 3",
    );
    assert_same(&a.join("final.h5"), &c.join("final.h5"));
    // the checkpoint of the stage's end: a restart only writes the final state again
    let d = dir.path().join("d");
    let end = a.join("checkpoint.h5");
    assert_eq!(progress_of(&end), (1, false));
    ok(
        &granmpi_with(2, &input, &d, &["--restart", end.to_str().unwrap()]),
        "from the end",
    );
    assert_same(&a.join("final.h5"), &d.join("final.h5"));
}

#[test]
fn md_wet_restarts_give_the_same_bits_with_their_bridges() {
    let dir = tempfile::tempdir().unwrap();
    let base = small(dir.path(), "s7", 200);
    let input = with_checkpoints(dir.path(), "s7ck.in", &base, 5000);
    let a = dir.path().join("a");
    ok(&granmpi_with(2, &input, &a, &[]), "uninterrupted");
    let ks = kept(&a);
    // checkpoints inside the wet stages (after the wetting stage, index 1), with bridges:
    // the first (2 -> 1) and the last (2 -> 3: three ranks on two cores crawl)
    let wet: Vec<(u64, PathBuf)> = ks
        .iter()
        .filter(|(_, p)| {
            let (s, running) = progress_of(p);
            s >= 2 && running
        })
        .cloned()
        .collect();
    assert!(wet.len() >= 2, "checkpoints in the wet stages: {wet:?}");
    for (step, ck) in [&wet[0], wet.last().unwrap()] {
        let held = h5::read_table(ck, "checkpoint/md_pairs").unwrap();
        let w = held.u64s("history_touch", 3 + 4 + 1).unwrap();
        assert!(
            w.chunks(8).any(|h| h[3] > 0 && h[6] != 0),
            "no bridge with liquid in the checkpoint of step {step}"
        );
    }
    for (ranks, (_, wet)) in [(1, &wet[0]), (3, wet.last().unwrap())] {
        let b = dir.path().join(format!("b{ranks}"));
        ok(
            &granmpi_with(ranks, &input, &b, &["--restart", wet.to_str().unwrap()]),
            &format!("2 -> {ranks}"),
        );
        assert_same(&a.join("final.h5"), &b.join("final.h5"));
        for k in 1..=4 {
            let f = format!("stage-{k}.h5");
            if b.join(&f).exists() {
                assert_same(&a.join(&f), &b.join(&f));
            }
        }
    }
}

#[test]
fn cd_restart_on_the_same_rank_count_gives_the_same_bits() {
    let dir = tempfile::tempdir().unwrap();
    // S2 with 200 spheres, loaded to 1% (a test's size)
    let s2 = std::fs::read_to_string(small(dir.path(), "s2", 200)).unwrap();
    assert!(s2.contains("strain = 0.05\n"));
    let base = write_input(
        dir.path(),
        "s2s.in",
        &s2.replace("strain = 0.05\n", "strain = 0.01\n"),
    );
    let input = with_checkpoints(dir.path(), "s2ck.in", &base, 100);
    let a = dir.path().join("a");
    ok(&granmpi_with(2, &input, &a, &[]), "uninterrupted");
    let ks = kept(&a);
    // the last in the compaction, the last in the triaxial stage
    let compaction = ks
        .iter()
        .rev()
        .find(|(_, p)| progress_of(p) == (0, true))
        .cloned();
    let triaxial = ks
        .iter()
        .rev()
        .find(|(_, p)| progress_of(p) == (1, true))
        .cloned();
    for (what, ck, first) in [("compaction", compaction, 1), ("triaxial", triaxial, 2)] {
        let (_, ck) = ck.unwrap_or_else(|| panic!("no checkpoint in the {what}: {ks:?}"));
        let b = dir.path().join(format!("b-{what}"));
        let log = ok(
            &granmpi_with(2, &input, &b, &["--restart", ck.to_str().unwrap()]),
            what,
        );
        assert!(log.contains("on its number of ranks"), "{log}");
        assert_same(&a.join("final.h5"), &b.join("final.h5"));
        // the tables of the stages the restarted run ran (the resumed one included)
        for (stage, f) in [
            (1, "cd-steps-1.csv"),
            (2, "cd-steps-2.csv"),
            (2, "triaxial-2.csv"),
        ] {
            if stage < first {
                continue;
            }
            assert_eq!(
                std::fs::read_to_string(a.join(f)).unwrap(),
                std::fs::read_to_string(b.join(f)).unwrap(),
                "{what}: {f} differs"
            );
        }
    }
}

#[test]
fn cd_polyhedra_restart_on_the_same_rank_count_gives_the_same_bits() {
    let dir = tempfile::tempdir().unwrap();
    // quick S3 with 120 polyhedra, 90 steps of its collapse (moving, turning, in contact)
    let s3 = std::fs::read_to_string(root().join("inputs/quick/s3.in")).unwrap();
    assert!(s3.contains("count = 500\n") && s3.contains("max_steps = 20000\n"));
    let base = write_input(
        dir.path(),
        "s3s.in",
        &s3.replace("count = 500\n", "count = 120\n")
            .replace("max_steps = 20000\n", "max_steps = 90\n"),
    );
    let input = with_checkpoints(dir.path(), "s3ck.in", &base, 30);
    let a = dir.path().join("a");
    ok(&granmpi_with(2, &input, &a, &[]), "uninterrupted");
    let ks = kept(&a);
    let (step, ck) = ks
        .iter()
        .find(|(s, _)| *s == 60)
        .cloned()
        .unwrap_or_else(|| panic!("no checkpoint at step 60: {ks:?}"));
    // the checkpoint holds the orientations and shape indices, and they turned
    let t = h5::read_table(&ck, granmpi::cd::checkpoint::PARTICLES).unwrap();
    let q = t.u64s("orientation", 4).unwrap();
    assert_eq!(t.u64s("shape", 1).unwrap().len(), 120);
    let first = h5::read_table(&ks[0].1, granmpi::cd::checkpoint::PARTICLES).unwrap();
    assert_ne!(q, first.u64s("orientation", 4).unwrap(), "nothing turned");
    let b = dir.path().join("b");
    let log = ok(
        &granmpi_with(2, &input, &b, &["--restart", ck.to_str().unwrap()]),
        "restarted",
    );
    assert!(log.contains(&format!("at step {step}")), "{log}");
    assert!(log.contains("on its number of ranks"), "{log}");
    assert_same(&a.join("final.h5"), &b.join("final.h5"));
    assert_eq!(
        std::fs::read_to_string(a.join("cd-steps-1.csv")).unwrap(),
        std::fs::read_to_string(b.join("cd-steps-1.csv")).unwrap(),
        "cd-steps-1.csv differs"
    );
}

#[test]
fn a_signal_stops_a_two_rank_run_with_a_checkpoint_and_the_restart_ends_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let input = small(dir.path(), "s5", 300);
    let a = dir.path().join("a");
    ok(&granmpi_with(2, &input, &a, &[]), "uninterrupted");
    let b = dir.path().join("b");
    let _one = MPIRUN.lock().unwrap_or_else(|e| e.into_inner());
    // the launcher alone gets the signal, as from a batch system or a terminal
    let child = no_inherited_fds(&mut mpirun_command())
        .args(["-np", "2", bin(), "--out"])
        .arg(&b)
        .arg(&input)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // wait until the run is stepping (its log has a row past step 0)
    let log = b.join("log.txt");
    let t0 = std::time::Instant::now();
    while !std::fs::read_to_string(&log)
        .map(|l| l.lines().any(|r| r.trim_start().starts_with("5000 ")))
        .unwrap_or(false)
    {
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "the run did not start"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let pid = child.id().to_string();
    assert!(Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap()
        .success());
    let o = child.wait_with_output().unwrap();
    drop(_one);
    // every rank exits with 5 (granmpi's message says so, checked below); the launchers do not
    // always pass it on after forwarding a signal: MPICH's (4.0) reports 5 or sometimes 0,
    // Open MPI's (4.1) 1 (the job scripts read granmpi's last log line instead)
    assert!(
        matches!(o.status.code(), Some(5) | Some(0) | Some(1)),
        "{:?}\n{}\n{}",
        o.status,
        text(&o.stdout),
        text(&o.stderr)
    );
    assert!(
        text(&o.stderr).contains("(exit status 5)"),
        "{}",
        text(&o.stderr)
    );
    let err = text(&o.stderr);
    assert!(
        err.contains("stopped by SIGTERM")
            && err.contains("--restart")
            && err.contains("checkpoint.h5"),
        "{err}"
    );
    assert!(!b.join("final.h5").exists());
    let ck = b.join("checkpoint.h5");
    assert_eq!(progress_of(&ck), (0, true));
    ok(
        &granmpi_with(2, &input, &b, &["--restart", ck.to_str().unwrap()]),
        "restart",
    );
    assert_same(&a.join("final.h5"), &b.join("final.h5"));
    let l = std::fs::read_to_string(&log).unwrap();
    assert!(
        l.contains("stopped by SIGTERM") && l.contains("resumed from"),
        "{l}"
    );
}

#[test]
fn check_restart_says_what_a_checkpoint_holds_and_a_differing_input_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let input = small(dir.path(), "s7", 150);
    let a = dir.path().join("a");
    ok(&granmpi_with(1, &input, &a, &[]), "run");
    let ck = a.join("checkpoint.h5");
    let _one = MPIRUN.lock().unwrap_or_else(|e| e.into_inner());
    let check = check_restart;
    let o = check(&input, &ck);
    let s = ok(&o, "check --restart");
    for want in [
        "checkpoint",
        "every stage done (4 stages)",
        "pairs (tangential springs, liquid bridges)",
        "its physics is the checkpoint's",
    ] {
        assert!(s.contains(want), "{want:?} missing:\n{s}");
    }
    // output keys may differ
    let t = std::fs::read_to_string(&input).unwrap();
    let out_only = write_input(
        dir.path(),
        "out.in",
        &t.replace("log_every = 5000", "log_every = 777"),
    );
    ok(&check(&out_only, &ck), "an output key differs");
    // physics keys may not: both are named
    let phys = write_input(
        dir.path(),
        "phys.in",
        &t.replace("mu = 0.4", "mu = 0.3")
            .replace("water_content = 0.007", "water_content = 0.01"),
    );
    let o = check(&phys, &ck);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains("material.mu (0.4 → 0.3)")
            && e.contains("liquid.water_content")
            && e.contains("phys.in"),
        "{e}"
    );
    // a state file is not a checkpoint
    let o = check(&input, &a.join("final.h5"));
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("not a checkpoint"), "{}", stderr(&o));
}

/// `granmpi check INPUT --restart FILE` (no MPI launcher).
fn check_restart(input: &Path, file: &Path) -> Output {
    run_with_timeout(
        Command::new(bin())
            .arg("check")
            .arg(input)
            .arg("--restart")
            .arg(file),
        Duration::from_secs(60),
    )
}

/// Overwrites value `k` of dataset `name` (u64 words) in a copy of `src`; with `resum`, the
/// dataset's checksum is made again (as if a faulty writer had written the value),
/// otherwise the data no longer match it (as if damaged on disk).
fn patched(src: &Path, dst: &Path, name: &str, k: usize, value: u64, resum: bool) {
    std::fs::copy(src, dst).unwrap();
    let f = hdf5::File::open_rw(dst).unwrap();
    let d = f.dataset(name).unwrap();
    let mut v = d.read_raw::<u64>().unwrap();
    v[k] = value;
    let shape = d.shape();
    d.write_raw(&v).unwrap();
    assert_eq!(d.shape(), shape);
    if resum {
        let width = shape[1..].iter().product();
        let sum = h5::rows_checksum(&v, width, 0);
        d.attr(h5::CHECKSUM).unwrap().write_scalar(&sum).unwrap();
    }
}

#[test]
fn a_damaged_or_foreign_checkpoint_is_refused_with_the_file_and_what_is_wrong() {
    // the damaged copies are made here, with HDF5, while other tests start runs
    no_file_locks();
    let dir = tempfile::tempdir().unwrap();
    let input = with_checkpoints(dir.path(), "s5ck.in", &small(dir.path(), "s5", 150), 2000);
    let a = dir.path().join("a");
    ok(&granmpi_with(1, &input, &a, &[]), "run");
    let good = kept(&a)[0].1.clone();
    ok(&check_restart(&input, &good), "the good checkpoint");
    let refused = |file: &Path, want: &[&str]| {
        let o = check_restart(&input, file);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{}: {e}", file.display());
        assert!(
            e.contains(&*file.to_string_lossy()),
            "the file is not named: {e}"
        );
        for w in want {
            assert!(e.contains(w), "{w:?} missing: {e}");
        }
        assert!(!e.contains("panicked"), "{e}");
    };
    let d = dir.path();
    // NaN inside: a velocity, written so (its checksum matches) or damaged on disk
    let nan = d.join("nan.h5");
    let v = "checkpoint/md_particles/v";
    patched(&good, &nan, v, 4, f64::NAN.to_bits(), true);
    refused(&nan, &["non-finite", "md_particles"]);
    patched(&good, &nan, v, 4, f64::NAN.to_bits(), false);
    refused(&nan, &[v, "do not match their checksum"]);
    // a history word changed by one bit: still a plausible value, refused by the checksum
    let bit = d.join("bit.h5");
    let h = "checkpoint/md_pairs/history_touch";
    let f = hdf5::File::open(&good).unwrap();
    let w = f.dataset(h).unwrap().read_raw::<u64>().unwrap()[0];
    drop(f);
    patched(&good, &bit, h, 0, w ^ 1, false);
    refused(&bit, &[h, "do not match their checksum"]);
    // another format version
    let ver = d.join("version.h5");
    patched(&good, &ver, "checkpoint/progress/format", 0, 99, true);
    let reads = format!("reads format {}", granmpi::protocol::checkpoint::FORMAT);
    refused(&ver, &["checkpoint format 99", &reads]);
    // a dataset missing
    let miss = d.join("missing.h5");
    std::fs::copy(&good, &miss).unwrap();
    hdf5::File::open_rw(&miss)
        .unwrap()
        .unlink("checkpoint/md_pairs/history_touch")
        .unwrap();
    refused(&miss, &["/checkpoint/md_pairs/history_touch is missing"]);
    // a table with rows missing
    let short = d.join("short.h5");
    std::fs::copy(&good, &short).unwrap();
    {
        let f = hdf5::File::open_rw(&short).unwrap();
        // (a column of one word per particle; a dry checkpoint has no film column)
        f.unlink("checkpoint/md_particles/radius").unwrap();
        let g = f.group("checkpoint/md_particles").unwrap();
        g.new_dataset::<u64>().shape(3).create("radius").unwrap();
    }
    refused(&short, &["radius", "rows"]);
    // truncated at several lengths
    let bytes = std::fs::read(&good).unwrap();
    for frac in [0.1, 0.5, 0.9, 0.999] {
        let t = d.join(format!("truncated-{frac}.h5"));
        std::fs::write(&t, &bytes[..(bytes.len() as f64 * frac) as usize]).unwrap();
        refused(&t, &[]);
    }
    // a state file, a foreign HDF5 file, a text file
    refused(&a.join("final.h5"), &["not a checkpoint"]);
    let foreign = d.join("foreign.h5");
    hdf5::File::create(&foreign)
        .unwrap()
        .new_dataset::<f64>()
        .shape(4)
        .create("x")
        .unwrap();
    refused(&foreign, &["HDF5 superblock version 0"]);
    let txt = d.join("text.h5");
    std::fs::write(&txt, "not hdf5\n").unwrap();
    refused(&txt, &[]);
}

#[test]
fn a_full_disk_at_a_checkpoint_keeps_the_previous_one_and_an_unwritable_output_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let input = with_checkpoints(dir.path(), "s5ck.in", &small(dir.path(), "s5", 150), 1000);
    // an output directory that cannot be made: refused before the run, exit 4
    let o = granmpi_with(1, &input, Path::new("/proc/granmpi-out"), &[]);
    assert_eq!(o.status.code(), Some(4), "{}", stderr(&o));
    assert!(stderr(&o).contains("/proc/granmpi-out"), "{}", stderr(&o));
    // a file-size limit, set once the first checkpoint is written: the next write does not
    // fit, the run stops with exit 4, the last checkpoint that fit stays whole under its name
    let a = dir.path().join("a");
    ok(&granmpi_with(1, &input, &a, &[]), "run");
    let limit = std::fs::metadata(&kept(&a)[0].1).unwrap().len();
    let b = dir.path().join("b");
    // one process (MPI's own start-up files are not limited): the limit is set on it once
    // it has written its first checkpoint (`ulimit -f` before the start would stop MPI's
    // initialisation instead)
    let o = {
        let _one = MPIRUN.lock().unwrap_or_else(|e| e.into_inner());
        let mut child = no_inherited_fds(&mut Command::new(bin()))
            .arg("--out")
            .arg(&b)
            .arg(&input)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let t0 = std::time::Instant::now();
        while !b.join("checkpoint.h5").exists() {
            assert!(
                t0.elapsed() < Duration::from_secs(120),
                "no first checkpoint"
            );
            assert!(child.try_wait().unwrap().is_none(), "the run ended early");
            std::thread::sleep(Duration::from_millis(2));
        }
        let set = Command::new("prlimit")
            .arg(format!("--pid={}", child.id()))
            .arg(format!("--fsize={limit}:{limit}"))
            .status()
            .unwrap();
        assert!(set.success(), "prlimit failed");
        child.wait_with_output().unwrap()
    };
    assert_eq!(
        o.status.code(),
        Some(4),
        "{}\n{}",
        text(&o.stdout),
        stderr(&o)
    );
    let e = stderr(&o);
    assert!(e.contains("checkpoint-") && e.contains(".h5"), "{e}");
    let left = kept(&b);
    assert!(!left.is_empty(), "no checkpoint left");
    assert!(
        std::fs::read_dir(&b).unwrap().all(|f| {
            let n = f.unwrap().file_name().to_string_lossy().to_string();
            !n.ends_with(".partial") && !n.ends_with(".reserve")
        }),
        "a partial file was left"
    );
    // the last one that fit is whole, and the run continues from it to the same end
    let last = &left.last().unwrap().1;
    ok(&check_restart(&input, last), "the last checkpoint");
    let c = dir.path().join("c");
    ok(
        &granmpi_with(1, &input, &c, &["--restart", last.to_str().unwrap()]),
        "restart",
    );
    assert_same(&a.join("final.h5"), &c.join("final.h5"));
}
