//! The application: MPI start-up, the output directory, the set-up of a run from an input
//! file, and the run of either method; the one place that picks MPI or the serial
//! communicator.
//!
//! - this file: `run` (MPI, threads, the input, the packing, a checkpoint to resume, then
//!   the method's run), `analyze`, and how an outcome becomes one message and an exit code;
//! - `setup`: the packing and the derived parameters of a scene;
//! - `output`: the output directory and the log;
//! - `run`: one run of a method, the same for both (log, checkpoints, the stage loop, the
//!   closing lines, exit codes), under MPI or in this process;
//! - `md`, `cd`: what each method's run builds and says;
//! - `restart`: reading and checking a checkpoint.

use std::path::PathBuf;

use crate::config::{self, Scene};
use crate::domain::{mpi_comm::MpiComm, Comm};
use mpi::traits::Communicator;

pub mod cd;
pub mod md;
pub mod output;
pub mod restart;
pub mod run;
pub mod setup;

pub use run::{run_serial, SerialRun};
pub use setup::{build_packing, resolve, Resolved};

/// What to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// Run the scene.
    Run,
    /// Validate and print the resolved parameters.
    Check,
}

/// Command-line options.
#[derive(Debug, Clone)]
pub struct Options {
    /// Run or check.
    pub command: Command,
    /// Input file.
    pub input: PathBuf,
    /// Output directory (default `results/<stem>/`).
    pub out: Option<PathBuf>,
    /// Rayon threads per rank.
    pub threads: usize,
    /// A checkpoint to continue from.
    pub restart: Option<PathBuf>,
}

pub use crate::exit;

/// Runs the command; returns the process exit code. Every rank calls it.
pub fn run(opts: Options) -> i32 {
    // MPI is called by one thread at a time: the pool thread that runs the job (`install`),
    // not the one that initialised it
    let Some((universe, _)) = mpi::initialize_with_threading(mpi::Threading::Serialized) else {
        eprintln!("granmpi: error: MPI could not be initialised");
        return 1;
    };
    let world = universe.world();
    if let Some((print, msg)) = launcher_mismatch(world.size() as usize) {
        if print {
            eprintln!("granmpi: error: {msg}");
        }
        return exit::BAD_INPUT;
    }
    let comm = MpiComm::new(world);
    if comm.size() > 1 {
        abort_all_on_panic(comm.rank());
    }
    if opts.threads == 0 {
        return report((
            exit::BAD_INPUT,
            (comm.rank() == 0).then(|| "--threads must be >= 1".to_string()),
        ));
    }
    // The whole run executes inside the pool, on one of its threads: a parallel loop then
    // starts without a hand-off from an outside thread, and a 1-thread pool runs inline.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads)
        .build()
        .map_err(|e| (1, format!("cannot start {} threads: {e}", opts.threads)));
    // Every rank reads the input and the packing; an error on any rank stops all of them,
    // reported by the lowest rank that saw one.
    let loaded = pool.and_then(|pool| {
        let scene = config::load(&opts.input).map_err(|e| (exit::BAD_INPUT, e.to_string()))?;
        let restart = match &opts.restart {
            Some(path) => Some(restart::open(path, &scene).map_err(|e| (exit::BAD_INPUT, e))?),
            None => None,
        };
        let (particles, sbox) = match &restart {
            Some(r) => restart::packing(r, &scene).map_err(|e| (exit::BAD_INPUT, e))?,
            None => setup::build_packing(&scene).map_err(|e| (exit::BAD_INPUT, e.to_string()))?,
        };
        let resolved = match scene.method {
            config::Method::Md => Some(
                setup::resolve(&scene, &particles).map_err(|e| (exit::BAD_INPUT, e.to_string()))?,
            ),
            config::Method::Cd => None,
        };
        Ok((pool, scene, particles, sbox, resolved, restart))
    });
    let (pool, scene, particles, sbox, resolved, restart) = match agree(&comm, loaded) {
        Ok(x) => x,
        Err(e) => return report(e),
    };
    if let (Some(r), Command::Check, true) = (&restart, opts.command, comm.rank() == 0) {
        let names: Vec<String> = scene.stages.iter().map(|s| s.name.clone()).collect();
        for l in restart::describe(r, &names) {
            println!("{l}");
        }
        println!(
            "input            {}: its physics is the checkpoint's (only {} may differ)",
            scene.path.display(),
            restart::FREE_KEYS.join(", ")
        );
        println!();
    }
    if opts.command == Command::Run {
        // a file that grows past the process's size limit (ulimit -f) fails its write, and
        // is reported as an output error, instead of the signal killing every rank
        // SAFETY: setting a signal's disposition to "ignore" has no other effect.
        unsafe {
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
        }
        if let Err(e) = crate::protocol::checkpoint::catch_signals() {
            return report((
                1,
                (comm.rank() == 0).then(|| format!("cannot catch signals: {e}")),
            ));
        }
    }
    let code = match resolved {
        None => pool.install(|| cd::run(&scene, &opts, &comm, particles, sbox, restart)),
        Some(resolved) => {
            pool.install(|| md::run(&scene, &opts, &comm, particles, sbox, resolved, restart))
        }
    };
    after_run(code, universe)
}

/// Ends MPI after a run, except after a failed write: HDF5 keeps a file whose close failed
/// (a full disk) and crashes when MPI's finalisation makes it close its files again, so the
/// process then exits without it (every rank knows of the failure, and exits with code 4).
fn after_run(code: i32, universe: mpi::environment::Universe) -> i32 {
    if code == exit::IO {
        std::mem::forget(universe);
    }
    code
}

/// What a run stopped by a signal says: where the checkpoint is, how to continue.
pub(crate) fn stopped_message(e: &crate::protocol::RunError, scene: &Scene) -> String {
    match e {
        crate::protocol::RunError::Stopped { file, .. } => format!(
            "{e}; continue with: granmpi {} --restart {file} (exit status {})",
            scene.path.display(),
            exit::STOPPED
        ),
        _ => e.to_string(),
    }
}

/// Prints an agreed failure's message (on the rank that carries it); returns its exit code.
/// `granmpi analyze`: the lowest rank analyses (a serial pass, see `analysis`), the other
/// ranks of an `mpirun` wait for its exit code. Prints the output directory and the
/// headline numbers.
pub fn analyze(req: crate::analysis::report::Request) -> i32 {
    let Some(universe) = mpi::initialize() else {
        eprintln!("granmpi: error: MPI could not be initialised");
        return 1;
    };
    let comm = MpiComm::new(universe.world());
    let code = if comm.rank() == 0 {
        let t = std::time::Instant::now();
        match crate::analysis::report::run(&req) {
            Ok((out, lines)) => {
                for l in lines {
                    println!("{l}");
                }
                println!(
                    "granmpi analyze: wrote {}/ (report.md, summary.json, CSV tables, SVG and PNG figures) in {:.2} s",
                    out.display(),
                    t.elapsed().as_secs_f64()
                );
                exit::OK
            }
            Err(e) => {
                eprintln!("granmpi: error: {e}");
                e.code
            }
        }
    } else {
        0
    };
    comm.all_gather(&[code as u64])[0][0] as i32
}

pub(crate) fn report(e: (i32, Option<String>)) -> i32 {
    if let Some(m) = e.1 {
        eprintln!("granmpi: error: {m}");
    }
    e.0
}

/// Makes a per-rank outcome collective: when any rank failed, every rank returns the exit
/// code of the lowest failing rank, and only that rank carries the message.
pub fn agree<T>(comm: &dyn Comm, r: Result<T, (i32, String)>) -> Result<T, (i32, Option<String>)> {
    let code = r.as_ref().err().map_or(0, |e| e.0);
    let all = comm.all_gather(&[r.is_err() as u64, code as u64]);
    match all.iter().position(|v| v[0] == 1) {
        None => r.map_err(|e| (e.0, Some(e.1))),
        Some(first) => Err((
            all[first][1] as i32,
            if first == comm.rank() {
                r.err().map(|e| e.1)
            } else {
                None
            },
        )),
    }
}

/// A launcher that does not belong to the MPI library granmpi was built with starts every
/// process as a rank 0 of 1 (Debian switches `mpirun` to Open MPI when both are installed):
/// detected from the launcher's environment. Returns whether this process should print
/// (the launcher's rank 0) and the message.
pub fn launcher_mismatch(size: usize) -> Option<(bool, String)> {
    if size != 1 {
        return None;
    }
    let launchers = [
        (
            "OMPI_COMM_WORLD_SIZE",
            "OMPI_COMM_WORLD_RANK",
            "Open MPI's mpirun",
        ),
        ("PMI_SIZE", "PMI_RANK", "a PMI launcher (MPICH, Intel MPI)"),
        ("SLURM_STEP_NUM_TASKS", "SLURM_PROCID", "srun"),
    ];
    let var = |k: &str| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.trim().parse::<u64>().ok())
    };
    for (size_var, rank_var, who) in launchers {
        if let Some(n) = var(size_var).filter(|&n| n > 1) {
            let rank = var(rank_var).unwrap_or(0);
            let lib = mpi::environment::library_version()
                .map(|v| v.lines().next().unwrap_or("").trim().to_string())
                .unwrap_or_else(|_| "unknown".into());
            // Debian's launcher of that library, and the other MPI its `mpirun` may be
            let own = if lib.contains("Open MPI") {
                format!("`mpirun.openmpi -np {n} granmpi ...` for Open MPI (Debian's `mpirun` may point to MPICH), or on a cluster the `mpirun`/`srun --mpi=pmix`")
            } else if lib.contains("MPICH") {
                format!("`mpirun.mpich -np {n} granmpi ...` for MPICH (Debian's `mpirun` may point to Open MPI), or on a cluster the `mpirun`/`srun --mpi=pmi2`")
            } else {
                "on a cluster the `mpirun`/`srun`".to_string()
            };
            return Some((
                rank == 0,
                format!(
                    "started by {who} as one of {n} processes ({size_var}={n}), but the MPI library granmpi was built with ({lib}) sees every process alone, as rank 0 of 1: the launcher does not belong to that library, and the {n} copies would each run the whole scene and write the same files. Start it with the launcher of that library: {own} of the MPI module granmpi was built with"
                ),
            ));
        }
    }
    None
}

/// A panic on one rank must not leave the others waiting in a collective: print it, then
/// abort the whole job.
pub(crate) fn abort_all_on_panic(rank: usize) {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        eprintln!("granmpi: internal error on rank {rank}; aborting every rank");
        default(info);
        // SAFETY: MPI is initialised (this hook is installed after MPI_Init); MPI_Abort
        // ends every process of the job and does not return.
        unsafe {
            mpi::ffi::MPI_Abort(mpi::ffi::RSMPI_COMM_WORLD, 101);
        }
    }));
}
