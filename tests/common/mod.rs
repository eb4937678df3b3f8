//! What the end-to-end tests share: the binary, the repository root, and running a command
//! with a time limit.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use granmpi::io::h5::{self, State};

/// The granmpi binary under test.
pub fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_granmpi")
}

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Whether granmpi is built against Open MPI (else MPICH): asked of the MPI library this
/// test binary is linked with, which is granmpi's own (same build, same target directory).
pub fn open_mpi() -> bool {
    static OPEN_MPI: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    // MPI_Get_library_version may be called before MPI_Init
    *OPEN_MPI
        .get_or_init(|| mpi::environment::library_version().is_ok_and(|v| v.contains("Open MPI")))
}

/// The launcher of the MPI library granmpi is built against: `GRANMPI_MPIRUN` when set
/// (scripts/env.sh sets it with the flavour; e.g. a cluster's `mpirun`), else Debian's
/// launcher of that library, `mpirun.openmpi` or `mpirun.mpich`. A Debian launcher of the
/// other MPI in `GRANMPI_MPIRUN` is refused here, before any run.
pub fn mpirun() -> &'static str {
    static LAUNCHER: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    LAUNCHER.get_or_init(|| {
        let own = if open_mpi() { "mpirun.openmpi" } else { "mpirun.mpich" };
        let other = if open_mpi() { "mpirun.mpich" } else { "mpirun.openmpi" };
        match std::env::var("GRANMPI_MPIRUN") {
            Ok(l) if !l.trim().is_empty() => {
                assert!(
                    !l.ends_with(other),
                    "GRANMPI_MPIRUN={l}, but granmpi is built against {}: source scripts/env.sh with the matching GRANMPI_MPI (openmpi builds in target/openmpi)",
                    if open_mpi() { "Open MPI" } else { "MPICH" }
                );
                l
            }
            _ => own.to_string(),
        }
    })
}

/// A command starting the launcher, with what Open MPI's needs on a small machine: more
/// ranks than cores (the tests run 3 and 4 ranks on 2 cores) and, for root (CI), its consent.
/// MPICH's needs nothing.
pub fn mpirun_command() -> Command {
    let mut cmd = Command::new(mpirun());
    if open_mpi() {
        cmd.env("OMPI_MCA_rmaps_base_oversubscribe", "1")
            .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
            .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1");
    }
    cmd
}

/// Makes a command's process start with no descriptor of this one but its standard streams.
///
/// The tests start processes while other threads have HDF5 files open, and HDF5 opens its
/// files without close-on-exec: a child would inherit the descriptor, and with it HDF5's lock
/// on the file, for as long as it runs (a launcher and its ranks: a minute), and a checker
/// started on that file meanwhile is refused with "unable to lock file" (errno 11). Every
/// descriptor above standard error is marked close-on-exec in the child, between fork and
/// exec (the standard library's own are already), so nothing leaks and the locks stay on.
pub fn no_inherited_fds(cmd: &mut Command) -> &mut Command {
    use std::os::unix::process::CommandExt;
    // SAFETY: the closure only makes system calls (async-signal-safe), allocates nothing
    unsafe {
        cmd.pre_exec(|| {
            if libc::close_range(
                3,
                libc::c_uint::MAX,
                libc::CLOSE_RANGE_CLOEXEC as libc::c_int,
            ) != 0
            {
                // a kernel before 5.11: one descriptor at a time
                for fd in 3..65_536 {
                    libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC);
                }
            }
            Ok(())
        })
    }
}

/// Turns HDF5's file locks off in this process and the processes it starts, once, before
/// any file is opened: for the tests that open HDF5 files here in loops while other threads
/// start processes. [`no_inherited_fds`] closes a child's copy of a descriptor at its exec,
/// but between its fork and its exec the child still holds the lock, and an opening of that
/// file here in that moment fails with "unable to lock file".
pub fn no_file_locks() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| std::env::set_var("HDF5_USE_FILE_LOCKING", "FALSE"));
}

/// Runs a command with a time limit (a hang is a failure, not a stuck CI).
pub fn run_with_timeout(cmd: &mut Command, limit: Duration) -> Output {
    use std::os::unix::process::CommandExt;
    // its own process group, so that a hang kills the launcher and every rank it started
    let child = no_inherited_fds(cmd)
        .process_group(0)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("cannot start the command");
    let id = child.id();
    let start = Instant::now();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(limit) {
        Ok(out) => out.expect("wait failed"),
        Err(_) => {
            let _ = Command::new("kill")
                .args(["-9", "--", &format!("-{id}")])
                .status();
            panic!("command hung for {:?}: {cmd:?}", start.elapsed());
        }
    }
}

/// A command's standard error as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// A command's standard output as text.
pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).to_string()
}

/// The input files (`*.in`) of the repository's directory `dir`, sorted.
pub fn input_files(dir: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(root().join(dir))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "in"))
        .collect();
    v.sort();
    v
}

/// Writes `text` to `dir/name`; returns the path.
pub fn write_input(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Writes a CSV packing `p.csv` and a one-stage run input `scene.in` around it (`box_`: the
/// `[box]` lines); returns the input path.
pub fn scene(dir: &Path, csv: &str, extra_particles: &str, box_: &str, steps: u64) -> PathBuf {
    std::fs::write(dir.join("p.csv"), csv).unwrap();
    let text = format!(
        r#"version = 1
method = "md"
[particles]
file = "p.csv"
{extra_particles}
[material]
kn = 1000.0
restitution = 0.5
mu = 0.4
[box]
{box_}
[md]
dt_fraction = 0.02
[[stage]]
kind = "run"
steps = {steps}
[output]
log_every = 100
"#
    );
    write_input(dir, "scene.in", &text)
}

/// The quick input of a sample (`inputs/quick/<name>.in`, 800 particles) with fewer
/// particles, the protocol unchanged; written as `dir/<name>.in`.
pub fn small(dir: &Path, name: &str, count: usize) -> PathBuf {
    let text = std::fs::read_to_string(root().join(format!("inputs/quick/{name}.in"))).unwrap();
    assert!(
        text.contains("count = 800\n"),
        "inputs/quick/{name}.in: count = 800 expected"
    );
    write_input(
        dir,
        &format!("{name}.in"),
        &text.replace("count = 800\n", &format!("count = {count}\n")),
    )
}

pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).to_string()
}

/// One `mpirun` at a time: the tests of this file run in parallel threads, and several
/// multi-rank jobs at once would oversubscribe the machine many times over.
pub static MPIRUN: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Runs `input` on `ranks` ranks of `threads` threads each into `out`.
pub fn granmpi(ranks: usize, threads: usize, input: &Path, out: &Path) -> Output {
    let _one = MPIRUN.lock().unwrap_or_else(|e| e.into_inner());
    run_with_timeout(
        mpirun_command()
            .args([
                "-np",
                &ranks.to_string(),
                bin(),
                "--threads",
                &threads.to_string(),
                "--out",
            ])
            .arg(out)
            .arg(input),
        Duration::from_secs(600),
    )
}

pub fn run_ok(ranks: usize, threads: usize, input: &Path, out: &Path) -> String {
    let o = granmpi(ranks, threads, input, out);
    assert!(
        o.status.success(),
        "{ranks} ranks x {threads} threads: exit {:?}\n{}\n{}",
        o.status,
        text(&o.stdout),
        text(&o.stderr)
    );
    text(&o.stdout)
}

fn bits3(v: &[[f64; 3]], k: usize) -> [u64; 3] {
    v[k].map(f64::to_bits)
}

/// A state file as bits, particles sorted by id and contacts by (i, j): everything but the
/// owner ranks, which differ by design.
pub fn canonical(st: &State) -> Vec<Vec<u64>> {
    let p = &st.particles;
    let mut rows: Vec<Vec<u64>> = (0..p.id.len())
        .map(|k| {
            let mut r = vec![0, p.id[k], p.radius[k].to_bits(), p.density[k].to_bits()];
            r.extend(bits3(&p.position, k));
            r.extend(bits3(&p.velocity, k));
            r.extend(bits3(&p.angular_velocity, k));
            r.extend(p.stress[k].map(f64::to_bits));
            r.push(p.pressure[k].to_bits());
            r
        })
        .collect();
    let c = &st.contacts;
    rows.extend((0..c.i.len()).map(|k| {
        let mut r = vec![1, c.i[k], c.j[k]];
        r.extend(bits3(&c.point, k));
        r.extend(bits3(&c.normal, k));
        r.push(c.fnormal[k].to_bits());
        r.extend(bits3(&c.ft, k));
        r.push(c.gap[k].to_bits());
        r.extend(bits3(&c.history, k));
        if let (Some(v), Some(b)) = (c.volume.get(k), c.bonded.get(k)) {
            r.extend([v.to_bits(), *b as u64]);
        }
        r
    }));
    rows.sort();
    let m = &st.meta;
    let mut head = vec![
        2,
        m.step,
        m.time.to_bits(),
        m.solid_fraction.to_bits(),
        m.converged as u64,
    ];
    head.extend(m.box_lo.map(f64::to_bits));
    head.extend(m.box_hi.map(f64::to_bits));
    if let Some(w) = &m.wet {
        head.extend([
            w.liquid_volume.to_bits(),
            w.liquid_bridges.to_bits(),
            w.liquid_held.to_bits(),
            w.distributed as u64,
        ]);
    }
    rows.push(head);
    rows
}

/// Runs `input` with each (ranks, threads) layout (into `runs-<stem>/r<ranks>t<threads>`
/// beside it) and checks that `files` are the same bits
/// in all of them; returns the logs.
pub fn same_bits_for(input: &Path, layouts: &[(usize, usize)], files: &[&str]) -> Vec<String> {
    let dir = input.parent().unwrap().join(format!(
        "runs-{}",
        input.file_stem().unwrap().to_string_lossy()
    ));
    let mut reference: Option<Vec<Vec<Vec<u64>>>> = None;
    let mut logs = Vec::new();
    for &(ranks, threads) in layouts {
        let out = dir.join(format!("r{ranks}t{threads}"));
        logs.push(run_ok(ranks, threads, input, &out));
        let states: Vec<Vec<Vec<u64>>> = files
            .iter()
            .map(|f| {
                let st = h5::read_state(&out.join(f)).unwrap();
                // every particle once, every contact once, owners are real ranks
                let mut ids = st.particles.id.clone();
                ids.sort_unstable();
                ids.dedup();
                assert_eq!(ids.len(), st.particles.id.len(), "{f}: a particle twice");
                let mut cs: Vec<(u64, u64)> = (0..st.contacts.i.len())
                    .map(|k| (st.contacts.i[k], st.contacts.j[k]))
                    .collect();
                cs.sort_unstable();
                cs.dedup();
                assert_eq!(cs.len(), st.contacts.i.len(), "{f}: a contact twice");
                assert!(st.particle_rank.iter().all(|&r| (r as usize) < ranks));
                canonical(&st)
            })
            .collect();
        match &reference {
            None => reference = Some(states),
            Some(r) => {
                for (k, f) in files.iter().enumerate() {
                    assert!(
                        r[k] == states[k],
                        "{f} differs on {ranks} ranks x {threads} threads from {:?}",
                        layouts[0]
                    );
                }
            }
        }
    }
    logs
}
