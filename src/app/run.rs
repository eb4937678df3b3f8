//! One run of a method, the same for MD and CD: the output directory and the log, the
//! checkpoints, the stage loop, the closing lines and the exit code; under MPI
//! ([`run_method`]) or in this process ([`run_serial`]).

use std::path::Path;

use super::output::open_output;
use super::{exit, report, stopped_message, Options};
use crate::config::{self, Scene};
use crate::domain::mpi_comm::MpiComm;
use crate::domain::{Comm, Serial};
use crate::io::h5;
use crate::protocol::checkpoint::{Checkpointer, Progress};
use crate::protocol::{self, Log, Method, RunError, StageReport};
use crate::system::Stats;

/// What the application says of a method's run after the stage loop.
pub trait Report: Method {
    /// The closing lines: where the time of the steps went, the totals (collective).
    fn closing(&self, comm: &dyn Comm, total: f64, out_dir: &Path) -> Vec<String>;
}

/// Runs the stages of `scene` with `m` on every rank (`n` particles in all), after the log's
/// head and the method's `intro` lines; `resume`: the progress of a checkpoint. Returns the
/// exit code.
pub fn run_method<M: Report>(
    m: &mut M,
    scene: &Scene,
    opts: &Options,
    comm: &MpiComm,
    n: u64,
    intro: &[String],
    resume: Option<Progress<M::Record>>,
) -> i32 {
    let root = comm.rank() == 0;
    let (out_dir, mut tee) = match open_output(scene, opts, comm, n) {
        Ok(x) => x,
        Err(e) => return report(e),
    };
    let mut log = Log {
        out: if root { Some(&mut tee) } else { None },
    };
    log.head(scene);
    for l in intro {
        log.line(l);
    }
    let world = &comm.world;
    let write = h5::Driver::Mpi(world).state_writer();
    let write_ck = h5::Driver::Mpi(world).checkpoint_writer();
    let mut ck = Checkpointer::new(scene.checkpoint.clone(), &out_dir, &write_ck, M::POLL);
    let t0 = std::time::Instant::now();
    let result = protocol::run(m, scene, comm, &out_dir, &write, &mut log, &mut ck, resume);
    let total = t0.elapsed().as_secs_f64();
    match result {
        Ok(reports) => {
            protocol::log_stage_times(&mut log, &reports);
            for l in m.closing(comm, total, &out_dir) {
                log.line(&l);
            }
            log.line(&ck.summary());
            if reports.iter().any(|r| !r.converged) {
                log.line("# WARNING: at least one stage did not converge (see above); the files say converged = 0");
            }
            exit::OK
        }
        // a failure every rank knows of: the root reports it
        Err(RunError::Io(msg)) => report((exit::IO, root.then_some(msg))),
        Err(e @ RunError::Stopped { .. }) => {
            if root {
                eprintln!("granmpi: {}", stopped_message(&e, scene));
            }
            exit::STOPPED
        }
        // the lowest rank that saw the failure reports it
        Err(ref e @ RunError::Step(_, _, reporter)) => {
            report((exit::RUN_FAILED, reporter.then(|| e.to_string())))
        }
    }
}

/// The outcome of a run in this process.
#[derive(Debug)]
pub struct SerialRun {
    /// How each stage ended.
    pub reports: Vec<StageReport>,
    /// The final state, as written to `final.h5`.
    pub final_state: h5::State,
    /// Statistics of the final state.
    pub stats: Stats,
}

/// Runs a scene in this process without MPI (the `Serial` communicator and the serial HDF5
/// driver), in the current rayon pool, writing into `out_dir`. For tests and scripted
/// studies; `granmpi` itself always goes through MPI.
pub fn run_serial(path: &Path, out_dir: &Path) -> Result<SerialRun, String> {
    let scene = config::load(path).map_err(|e| e.to_string())?;
    let (particles, sbox) = super::build_packing(&scene).map_err(|e| e.to_string())?;
    std::fs::create_dir_all(out_dir).map_err(|e| format!("{}: {e}", out_dir.display()))?;
    match scene.method {
        config::Method::Cd => super::cd::serial(&scene, out_dir, particles, sbox),
        config::Method::Md => super::md::serial(&scene, out_dir, particles, sbox),
    }
}

/// The stages of `scene` with `m` in this process, silent, into `out_dir`.
pub(crate) fn run_in_process<M: Method>(
    m: &mut M,
    scene: &Scene,
    out_dir: &Path,
) -> Result<SerialRun, String> {
    let write = h5::Driver::Serial.state_writer();
    let write_ck = h5::Driver::Serial.checkpoint_writer();
    let mut ck = Checkpointer::new(scene.checkpoint.clone(), out_dir, &write_ck, M::POLL);
    let mut log = Log { out: None };
    let reports = protocol::run(m, scene, &Serial, out_dir, &write, &mut log, &mut ck, None)
        .map_err(|e| e.to_string())?;
    let final_state = h5::read_state(&out_dir.join("final.h5")).map_err(|e| e.to_string())?;
    Ok(SerialRun {
        reports,
        final_state,
        stats: m.stats(&Serial),
    })
}
