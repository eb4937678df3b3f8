//! The cluster job scripts' time-limit logic (jobs/lib.sh: the signal ahead of the limit,
//! `--restart` from the checkpoint, the requeue on exit 5 only, the cap), through
//! `scripts/test-jobs`: the real scripts of jobs/ run under bash with fake `srun`,
//! `mpiexec`, `scontrol`, `qsub`, `qstat` and granmpi first on PATH, the script playing the
//! scheduler. Needs bash and coreutils only: no MPI, no scheduler, no granmpi binary. A few
//! seconds.

use std::io::Read;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn job_scripts_continue_from_the_checkpoint_and_requeue_only_on_exit_5_within_the_cap() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut child = Command::new("bash")
        .arg(root.join("scripts/test-jobs"))
        .current_dir(root)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .expect("cannot run bash scripts/test-jobs");
    // read both pipes while it runs (failing cases print their logs: more than a pipe holds)
    let mut so = child.stdout.take().unwrap();
    let mut se = child.stderr.take().unwrap();
    let out = std::thread::spawn(move || {
        let mut s = String::new();
        so.read_to_string(&mut s).map(|_| s)
    });
    let err = std::thread::spawn(move || {
        let mut s = String::new();
        se.read_to_string(&mut s).map(|_| s)
    });
    let limit = Duration::from_secs(120);
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        if start.elapsed() > limit {
            // the whole process group: the harness and any job script it runs
            kill_group(child.id());
            let _ = child.wait();
            panic!("scripts/test-jobs did not end in {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let out = out.join().unwrap().unwrap_or_default();
    let err = err.join().unwrap().unwrap_or_default();
    assert!(
        status.success(),
        "scripts/test-jobs failed ({status}):\n{out}\n{err}"
    );
    assert!(
        out.contains(" checks, 0 failed"),
        "no summary line:\n{out}\n{err}"
    );
}

/// SIGKILL to the process group `pgid` (the harness was started as its leader), through
/// `kill(1)`, so that this test needs no libc binding.
fn kill_group(pgid: u32) {
    let _ = Command::new("kill")
        .args(["-KILL", "--", &format!("-{pgid}")])
        .status();
}
