//! What the end-to-end tests share: the binary, the repository root, and running a command
//! with a time limit.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

/// The granmpi binary under test.
pub fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_granmpi")
}

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The launcher of the MPI library granmpi is built against (Debian: MPICH).
pub fn mpirun() -> &'static str {
    "mpirun.mpich"
}

/// Runs a command with a time limit (a hang is a failure, not a stuck CI).
pub fn run_with_timeout(cmd: &mut Command, limit: Duration) -> Output {
    use std::os::unix::process::CommandExt;
    // its own process group, so that a hang kills the launcher and every rank it started
    let child = cmd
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
