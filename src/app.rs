//! Builds a run from an input file: the one place that sets up MPI, threads and output.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::config::{self, InputError, PackingSource, Scene, StageKind, DT_STABILITY_FRACTION};
use crate::domain::{mpi_comm::MpiComm, Comm, SimBox};
use crate::io::h5;
use crate::laws::{combos, CohesionLaw, NormalLaw, Pair, TangentialLaw};
use crate::md::Md;
use crate::particles::{generate, Particles, V3};
use crate::walls::Walls;
use mpi::traits::Communicator;

pub mod cd;
pub mod restart;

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

/// Parameters derived from the scene and the packing.
#[derive(Debug, Clone)]
pub struct Resolved {
    /// Time step, s.
    pub dt: f64,
    /// Contact time of the lightest pair, s.
    pub tc: f64,
    /// Verlet skin, m.
    pub skin: f64,
    /// Largest wall speed, m/s.
    pub max_wall_speed: f64,
    /// Mean diameter, m.
    pub mean_d: f64,
    /// Wall servo gain.
    pub servo_gain: f64,
    /// The stiffness a servo wall feels per touching particle, N/m.
    pub wall_stiffness: f64,
}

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
            None => build_packing(&scene).map_err(|e| (exit::BAD_INPUT, e.to_string()))?,
        };
        let resolved = match scene.method {
            config::Method::Md => {
                Some(resolve(&scene, &particles).map_err(|e| (exit::BAD_INPUT, e.to_string()))?)
            }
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
    let Some(resolved) = resolved else {
        let code = pool.install(|| cd::run(&scene, &opts, &comm, particles, sbox, restart));
        return after_run(code, universe);
    };
    let job = Job {
        scene: &scene,
        opts: &opts,
        comm: &comm,
        particles,
        sbox,
        resolved,
        restart,
    };
    let code = pool.install(|| combos::dispatch(&scene.laws(), job));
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

/// Builds the particles and the box of a scene.
pub fn build_packing(scene: &Scene) -> Result<(Particles, SimBox), InputError> {
    let path = &scene.path;
    match &scene.packing {
        PackingSource::Generate {
            count,
            d_min,
            d_max,
            distribution,
            density,
            seed,
            solid_fraction,
            aspect,
        } => {
            let spec = generate::GenSpec {
                count: *count,
                d_min: *d_min,
                d_max: *d_max,
                distribution: *distribution,
                density: *density,
                seed: *seed,
                solid_fraction: *solid_fraction,
                aspect: *aspect,
            };
            let (p, lo, hi) = generate::generate(&spec)
                .map_err(|e| InputError::new(path, "particles.solid_fraction", e.0))?;
            Ok((
                p,
                SimBox {
                    lo,
                    hi,
                    periodic: scene.periodic,
                },
            ))
        }
        PackingSource::File { path: fp, .. } => {
            let is_h5 = fp.extension().is_some_and(|e| e == "h5");
            let (p, file_box) = if is_h5 {
                let st = h5::read_state(fp)
                    .map_err(|e| InputError::new(path, "particles.file", e.to_string()))?;
                let mut p = Particles::default();
                let q = &st.particles;
                for k in 0..q.id.len() {
                    p.push(q.id[k], q.radius[k], q.density[k], V3::from(q.position[k]));
                    p.v[k] = V3::from(q.velocity[k]);
                    p.w[k] = V3::from(q.angular_velocity[k]);
                }
                (
                    p,
                    Some((V3::from(st.meta.box_lo), V3::from(st.meta.box_hi))),
                )
            } else {
                let p = crate::io::csv::read(fp)
                    .map_err(|e| InputError::new(path, "particles.file", e))?;
                (p, None)
            };
            let (lo, hi) = match (scene.box_lo, scene.box_hi, file_box) {
                (Some(lo), Some(hi), _) => (V3::from(lo), V3::from(hi)),
                (_, _, Some(b)) => b,
                _ => {
                    // fit the walls to the particles
                    let mut lo = V3::repeat(f64::INFINITY);
                    let mut hi = V3::repeat(f64::NEG_INFINITY);
                    for i in 0..p.len() {
                        lo = lo.inf(&(p.x[i] - V3::repeat(p.radius[i])));
                        hi = hi.sup(&(p.x[i] + V3::repeat(p.radius[i])));
                    }
                    (lo, hi)
                }
            };
            let sbox = SimBox {
                lo,
                hi,
                periodic: scene.periodic,
            };
            for i in 0..p.len() {
                for k in 0..3 {
                    if !scene.periodic[k] && (p.x[i][k] < lo[k] || p.x[i][k] > hi[k]) {
                        return Err(InputError::new(
                            path,
                            "particles.file",
                            format!("particle {} at {:?} lies outside the walls of axis {k} [{}, {}] (see box.lo, box.hi)", p.id[i], p.x[i].as_slice(), lo[k], hi[k]),
                        ));
                    }
                }
            }
            Ok((p, sbox))
        }
    }
}

/// Derives dt, tc, skin, the wall speed and stiffness from the scene's laws and the
/// packing; refuses a dt above the stability limit.
pub fn resolve(scene: &Scene, p: &Particles) -> Result<Resolved, InputError> {
    struct Ask<'a> {
        scene: &'a Scene,
        p: &'a Particles,
    }
    impl combos::WithLaws for Ask<'_> {
        type Out = Result<Resolved, InputError>;
        fn call<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
            self,
            normal: N,
            tangential: T,
            _: C,
        ) -> Self::Out {
            resolve_with(self.scene, self.p, &normal, &tangential)
        }
    }
    combos::dispatch(&scene.laws(), Ask { scene, p })
}

/// [`resolve`] with the scene's laws: their contact time and damping for the lightest pair
/// (two of the lightest particles; a wall contact, m* = m, is slower), their stiffness for
/// a wall touching the lightest particle.
fn resolve_with<N: NormalLaw, T: TangentialLaw>(
    scene: &Scene,
    p: &Particles,
    normal: &N,
    tangential: &T,
) -> Result<Resolved, InputError> {
    let m_min = p.min_mass();
    let (rmin, _) = p.radius_range();
    let meff = 0.5 * m_min;
    let pair = Pair {
        meff,
        reff: 0.5 * rmin,
    };
    let tc = normal.contact_time(&pair);
    let limit = DT_STABILITY_FRACTION * tc;
    let dt = match scene.dt {
        Some(dt) => {
            if dt > limit {
                return Err(InputError::new(
                    &scene.path,
                    "md.dt",
                    format!(
                        "{dt:e} s is above the stability limit tc/25 = {limit:e} s (tc = {tc:e} s for the {} law and the lightest pair, m* = {meff:e} kg); allowed: (0, {limit:e}]",
                        N::NAME
                    ),
                ));
            }
            dt
        }
        None => scene.dt_fraction * tc,
    };
    // damping must also be resolved by the step: c dt / m* < 1 for the lightest pair
    let c = normal.damping_coefficient(&pair) + tangential.damping_coefficient(&pair);
    if c * dt / meff > 1.0 {
        return Err(InputError::new(
            &scene.path,
            if matches!(scene.material.damping, config::Damping::Rate(_)) { "material.gamma_n" } else { "md.dt" },
            format!("the damping rate times dt is {:.3} (> 1): the explicit step cannot resolve it; lower the damping or dt", c * dt / meff),
        ));
    }
    let mean_d = 2.0 * p.radius.iter().sum::<f64>() / p.len().max(1) as f64;
    let skin = scene.skin.unwrap_or(0.2 * rmin);
    let max_wall_speed = scene.max_wall_speed.unwrap_or(0.02 * mean_d / tc);
    let servo_gain = scene.servo_gain.unwrap_or(0.5 * dt / tc);
    let wall_stiffness = normal.stiffness(&Pair {
        meff: m_min,
        reff: rmin,
    });
    Ok(Resolved {
        dt,
        tc,
        skin,
        max_wall_speed,
        mean_d,
        servo_gain,
        wall_stiffness,
    })
}

struct Job<'a> {
    scene: &'a Scene,
    opts: &'a Options,
    comm: &'a MpiComm,
    particles: Particles,
    sbox: SimBox,
    resolved: Resolved,
    restart: Option<restart::Restart>,
}

/// stdout plus a log file.
pub(crate) struct Tee {
    file: Option<std::fs::File>,
}

/// Creates the output directory (`--out`, or `results/<input stem>/`) and, on rank 0, its
/// log file: only once every check has passed. Collective.
pub(crate) fn open_output(
    scene: &Scene,
    opts: &Options,
    comm: &dyn Comm,
    particles: u64,
) -> Result<(PathBuf, Tee), (i32, Option<String>)> {
    let root = comm.rank() == 0;
    let out_dir = opts.out.clone().unwrap_or_else(|| {
        PathBuf::from("results").join(
            scene
                .path
                .file_stem()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_else(|| "run".into()),
        )
    });
    let made = if root {
        std::fs::create_dir_all(&out_dir).map_err(|e| {
            (
                exit::IO,
                format!(
                    "{}: cannot create the output directory: {e}",
                    out_dir.display()
                ),
            )
        })
    } else {
        Ok(())
    };
    agree(comm, made)?;
    // the log (appended to when a run is resumed), and the room the files will need
    let file = if root {
        let log = out_dir.join("log.txt");
        let opened = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .append(opts.restart.is_some())
            .truncate(opts.restart.is_none())
            .open(&log)
            .map_err(|e| {
                (
                    exit::IO,
                    format!(
                        "{}: cannot write in the output directory: {e}",
                        log.display()
                    ),
                )
            })
            .and_then(|f| {
                crate::io::room::check_room(&out_dir, particles).map_err(|m| (exit::IO, m))?;
                Ok(f)
            });
        match opened {
            Ok(f) => Ok(Some(f)),
            Err(e) => Err(e),
        }
    } else {
        Ok(None)
    };
    let file = agree(comm, file)?;
    Ok((out_dir, Tee { file }))
}

impl Write for Tee {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        std::io::stdout().write_all(buf)?;
        if let Some(f) = self.file.as_mut() {
            f.write_all(buf)?;
        }
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stdout().flush()?;
        if let Some(f) = self.file.as_mut() {
            f.flush()?;
        }
        Ok(())
    }
}

impl combos::WithLaws for Job<'_> {
    type Out = i32;
    fn call<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
        self,
        normal: N,
        tangential: T,
        cohesion: C,
    ) -> i32 {
        let Job {
            scene,
            opts,
            comm,
            particles,
            sbox,
            resolved,
            restart,
        } = self;
        let root = comm.rank() == 0;
        // a failure every rank knows of: the root reports it
        let fail = |code: i32, msg: &str| {
            if root {
                eprintln!("granmpi: error: {msg}");
            }
            code
        };
        let resume = match restart
            .as_ref()
            .map(|r| restart::md_resume::<T, C>(r, scene))
        {
            None => None,
            Some(Ok(x)) => Some(x),
            Some(Err(e)) => return report((exit::BAD_INPUT, root.then_some(e))),
        };
        let (resume_md, progress) = match resume {
            Some((a, b)) => (Some(a), Some(b)),
            None => (None, None),
        };
        let (mut md, relax_steps) = match prepare(
            scene,
            &resolved,
            particles,
            sbox,
            (normal, tangential, cohesion),
            comm,
            resume_md,
        ) {
            Ok(x) => x,
            Err(e) => return report(e),
        };
        let n = comm_sum(comm, md.n_own() as u64);
        if opts.command == Command::Check {
            let info = global_info(&md, comm);
            if root {
                print_resolved(scene, &resolved, &md, n, &info);
            }
            return exit::OK;
        }
        let (out_dir, mut tee) = match open_output(scene, opts, comm, n) {
            Ok(x) => x,
            Err(e) => return report(e),
        };
        let mut log = crate::protocol::Log {
            out: if root { Some(&mut tee) } else { None },
        };
        log.head(scene);
        if let Some(r) = &restart {
            log.line(&format!(
                "# resumed from the checkpoint {} at step {} (written on {} rank(s) of this run or an earlier one)",
                r.path.display(),
                md.step,
                r.state.particle_rank.iter().max().map_or(1, |&m| m + 1)
            ));
        }
        log.line(&format!(
            "# {n} particles, {} rank(s) x {} thread(s), laws: linear spring-dashpot normal{}, dt {:.4e} s = tc/{:.1}, skin {:.3e} m",
            comm.size(),
            opts.threads,
            format!(
                "{}{}",
                if T::ACTIVE { " + tangential spring with Coulomb cap" } else { ", frictionless" },
                if C::ACTIVE { " + capillary bridges" } else { "" }
            ),
            resolved.dt,
            resolved.tc / resolved.dt,
            resolved.skin
        ));
        if comm.size() > 1 {
            log.line(&format!(
                "# {} domains by recursive coordinate bisection, re-balanced when the imbalance exceeds {} (work: {}); imbalance now {:.3}",
                comm.size(),
                md.balance.threshold,
                if md.balance.by_pairs { "1 + pair candidates per particle" } else { "particles" },
                md.imbalance
            ));
        }
        if let Some(k) = relax_steps {
            log.line(&format!(
                "# relaxed the deep overlaps of the read packing in {k} quench steps"
            ));
        }
        let world = &comm.world;
        let write = h5::Driver::Mpi(world).state_writer();
        let write_ck = h5::Driver::Mpi(world).checkpoint_writer();
        let mut ck = crate::protocol::checkpoint::Checkpointer::new(
            scene.checkpoint.clone(),
            &out_dir,
            &write_ck,
            10,
        );
        let t0 = std::time::Instant::now();
        let result = crate::protocol::run(
            &mut md, scene, comm, &out_dir, &write, &mut log, &mut ck, progress,
        );
        let total = t0.elapsed().as_secs_f64();
        match result {
            Ok(reports) => {
                crate::protocol::log_stage_times(&mut log, &reports);
                let rows = md.timers.rows();
                let mut secs: Vec<f64> = rows.iter().map(|r| r.1).collect();
                comm.max_f64s(&mut secs);
                log.line(&format!(
                    "# time per stage of the step (largest over the {} rank(s)):",
                    comm.size()
                ));
                for ((name, _), s) in rows.iter().zip(&secs) {
                    log.line(&format!(
                        "#   {name:<12} {s:>10.3} s {:>6.1} %",
                        100.0 * s / total.max(1e-12)
                    ));
                }
                let n_own = md.n_own();
                let mut counts = [
                    md.migrated,
                    md.halo.ghosts as u64,
                    md.pairs.a.len() as u64,
                    md.pairs.a.iter().filter(|&&a| (a as usize) < n_own).count() as u64,
                ];
                comm.sum_u64(&mut counts);
                log.line(&format!(
                    "# total {total:.3} s, {} neighbour rebuilds, {} load balances, {} migrations, {} ghosts now, {:.1}% of the pair candidates computed on two ranks, imbalance {:.3}; final state {}",
                    md.rebuilds,
                    md.balances,
                    counts[0],
                    counts[1],
                    100.0 * (counts[2] as f64 / counts[3].max(1) as f64 - 1.0),
                    md.imbalance,
                    out_dir.join("final.h5").display()
                ));
                log.line(&ck.summary());
                if reports.iter().any(|r| !r.converged) {
                    log.line("# WARNING: at least one stage did not converge (see above); the files say converged = 0");
                }
                exit::OK
            }
            Err(crate::protocol::RunError::Io(m)) => fail(exit::IO, &m),
            Err(e @ crate::protocol::RunError::Stopped { .. }) => {
                if root {
                    eprintln!("granmpi: {}", stopped_message(&e, scene));
                }
                exit::STOPPED
            }
            // the rank that saw the failure reports it
            Err(crate::protocol::RunError::Step(crate::md::StepError::Remote, _)) => {
                exit::RUN_FAILED
            }
            Err(e) => report((exit::RUN_FAILED, Some(e.to_string()))),
        }
    }
}

/// Builds the MD system of a scene, computes the initial forces and deals with deep
/// overlaps of a read packing (refused, or relaxed when the input asks for it). Returns the
/// system and the number of relaxation steps taken, or an exit code and a message.
#[allow(clippy::type_complexity)]
pub fn prepare<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    scene: &Scene,
    r: &Resolved,
    particles: Particles,
    sbox: SimBox,
    laws: (N, T, C),
    comm: &dyn Comm,
    resume: Option<restart::MdResume<T, C>>,
) -> Result<(Md<N, T, C>, Option<u64>), (i32, Option<String>)> {
    let (normal, tangential, cohesion) = laws;
    let mass: f64 = particles.mass.iter().sum();
    let rho = mass / particles.solid_volume();
    let rate_scale = scene.inertial_number / (rho.sqrt() * r.mean_d);
    let walls = Walls::new(
        &sbox,
        r.servo_gain,
        r.max_wall_speed,
        rate_scale,
        r.wall_stiffness,
    );
    let gravity = scene.gravity.map(V3::from);
    let mut md = Md::with_cohesion(
        particles, sbox, walls, normal, tangential, cohesion, gravity, r.dt, r.skin,
    );
    md.wall_tangential = tangential.with_mu(scene.wall_friction);
    md.balance = crate::md::Balance {
        threshold: scene.balance_threshold,
        by_pairs: scene.balance_by_pairs,
    };
    if let Some((scalars, restore)) = resume {
        // a checkpoint: its lists, histories and forces, no overlap check (it was done)
        return match md.resume(&scalars, restore, comm) {
            Ok(()) => Ok((md, None)),
            Err(e) => Err((
                exit::BAD_INPUT,
                (comm.rank() == 0).then(|| format!("cannot resume the checkpoint: {e}")),
            )),
        };
    }
    if let Err(e) = md.setup(comm) {
        // only the cell grid can fail before the first step: a periodic box too small
        let key = match (&scene.packing, scene.box_hi) {
            (_, Some(_)) => "box.hi",
            (PackingSource::File { .. }, None) => "particles.file",
            (PackingSource::Generate { .. }, None) => "particles.count",
        };
        return Err((
            exit::BAD_INPUT,
            (comm.rank() == 0)
                .then(|| InputError::new(&scene.path, key, e.to_string()).to_string()),
        ));
    }
    // Deep overlaps in a read packing: refuse, or relax before the first stage.
    let mut relax_steps = None;
    if let PackingSource::File {
        relax, max_overlap, ..
    } = &scene.packing
    {
        if let Some((a, b, frac)) = deepest_overlap(&md, comm) {
            if frac > *max_overlap {
                if !*relax {
                    return Err((
                            exit::BAD_INPUT,
                            (comm.rank() == 0).then(|| InputError::new(
                                &scene.path,
                                "particles.file",
                                format!(
                                    "particles {a} and {b} overlap by {frac:.3} of the smaller radius, above particles.max_overlap = {max_overlap}; allowed: fix the packing, raise max_overlap, or set particles.overlap = \"relax\""
                                ),
                            )
                            .to_string()),
                        ));
                }
                match relax_overlaps(&mut md, comm, *max_overlap) {
                    Ok(n) => relax_steps = Some(n),
                    Err(e) => return Err((exit::RUN_FAILED, e)),
                }
            }
        }
    }
    Ok((md, relax_steps))
}

fn comm_sum(comm: &dyn Comm, x: u64) -> u64 {
    let mut v = [x];
    comm.sum_u64(&mut v);
    v[0]
}

/// The deepest overlap of the current contact lists over all ranks: (id, id or wall id,
/// overlap / smaller radius); ties go to the lowest ids. Collective.
pub fn deepest_overlap<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    md: &Md<N, T, C>,
    comm: &dyn Comm,
) -> Option<(u64, u64, f64)> {
    let mut best: Option<(u64, u64, f64)> = None;
    let better = |x: (u64, u64, f64), b: Option<(u64, u64, f64)>| {
        b.is_none_or(|b| x.2 > b.2 || (x.2 == b.2 && (x.0, x.1) < (b.0, b.1)))
    };
    for k in 0..md.pairs.a.len() {
        let (_, _, gap) = md.pair_geometry(k);
        if gap < 0.0 {
            let (a, b) = (md.pairs.a[k] as usize, md.pairs.b[k] as usize);
            let f = -gap / md.p.radius[a].min(md.p.radius[b]);
            let x = (md.p.id[a], md.p.id[b], f);
            if better(x, best) {
                best = Some(x);
            }
        }
    }
    for k in 0..md.wl.p.len() {
        let gap = md.wall_gap(k);
        if gap < 0.0 {
            let i = md.wl.p[k] as usize;
            let f = -gap / md.p.radius[i];
            let x = (
                md.p.id[i],
                crate::domain::wall_id(md.wl.wall[k] as usize),
                f,
            );
            if better(x, best) {
                best = Some(x);
            }
        }
    }
    let mine = best.map_or([0, 0, 0, 0], |b| [1, b.0, b.1, b.2.to_bits()]);
    comm.all_gather(&mine)
        .into_iter()
        .filter(|v| v[0] == 1)
        .map(|v| (v[1], v[2], f64::from_bits(v[3])))
        .fold(None, |acc, x| if better(x, acc) { Some(x) } else { acc })
}

/// Relaxes deep overlaps by quenched steps (collective; the error message only on the rank
/// that reports it) (velocities zeroed before each step, walls fixed):
/// a gradient descent on the elastic energy with step (ω dt)²/2 < 1, stable for any overlap.
pub fn relax_overlaps<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    md: &mut Md<N, T, C>,
    comm: &dyn Comm,
    max_overlap: f64,
) -> Result<u64, Option<String>> {
    let target = md.walls.target.take();
    let cap = 2_000_000u64;
    let mut k = 0;
    while deepest_overlap(md, comm).is_some_and(|x| x.2 > max_overlap) {
        if k >= cap {
            return Err((comm.rank() == 0).then(|| {
                format!("the overlaps could not be relaxed below {max_overlap} in {cap} steps")
            }));
        }
        for i in 0..md.n_own() {
            md.p.v[i] = V3::zeros();
            md.p.w[i] = V3::zeros();
        }
        md.step(comm).map_err(step_message)?;
        k += 1;
    }
    for i in 0..md.n_own() {
        md.p.v[i] = V3::zeros();
        md.p.w[i] = V3::zeros();
    }
    md.step = 0;
    md.time = 0.0;
    md.walls.target = target;
    md.setup(comm).map_err(step_message)?;
    Ok(k)
}

/// The message of a failed step on the rank that saw the failure (None elsewhere).
fn step_message(e: crate::md::StepError) -> Option<String> {
    (e != crate::md::StepError::Remote).then(|| e.to_string())
}

/// Global figures for `granmpi check`.
struct GlobalInfo {
    rmin: f64,
    rmax: f64,
    solid_volume: f64,
    pairs: u64,
    walls: u64,
}

fn global_info<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    md: &Md<N, T, C>,
    comm: &dyn Comm,
) -> GlobalInfo {
    let n = md.n_own();
    let mut acc = vec![crate::exact::ExactSum::new()];
    let mut ext = [f64::NEG_INFINITY; 2];
    for &r in &md.p.radius[..n] {
        acc[0].add(4.0 / 3.0 * std::f64::consts::PI * r * r * r);
        ext[0] = ext[0].max(-r);
        ext[1] = ext[1].max(r);
    }
    comm.sum_exact(&mut acc);
    comm.max_f64s(&mut ext);
    let mut counts = [
        md.pairs.a.iter().filter(|&&a| (a as usize) < n).count() as u64,
        md.wl.p.len() as u64,
    ];
    comm.sum_u64(&mut counts);
    GlobalInfo {
        rmin: -ext[0],
        rmax: ext[1],
        solid_volume: acc[0].value(),
        pairs: counts[0],
        walls: counts[1],
    }
}

/// The first lines of `granmpi check`, the same for both methods.
pub(crate) fn print_check_head(
    scene: &Scene,
    method: &str,
    n: u64,
    diameters: &str,
    sbox: &SimBox,
    solid_volume: f64,
) {
    let l = sbox.len();
    println!("input            {}", scene.path.display());
    println!("method           {method}");
    println!("particles        {n}");
    println!("diameters        {diameters}");
    println!(
        "box              [{:.4e}, {:.4e}, {:.4e}] m, boundaries {:?}",
        l.x,
        l.y,
        l.z,
        scene.periodic.map(|p| if p { "periodic" } else { "walls" })
    );
    println!("solid fraction   {:.5}", solid_volume / sbox.volume());
}

fn print_resolved<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    scene: &Scene,
    r: &Resolved,
    md: &Md<N, T, C>,
    n: u64,
    info: &GlobalInfo,
) {
    let (rmin, rmax) = (info.rmin, info.rmax);
    print_check_head(
        scene,
        "md",
        n,
        &format!(
            "{:.4e} .. {:.4e} m, mean {:.4e} m",
            2.0 * rmin,
            2.0 * rmax,
            r.mean_d
        ),
        &md.sbox,
        info.solid_volume,
    );
    match scene.material.normal {
        config::Normal::Linear => {
            println!(
                "laws             linear spring-dashpot normal{}",
                if T::ACTIVE {
                    " + tangential spring with Coulomb cap"
                } else {
                    " (frictionless)"
                }
            );
            println!(
                "kn, kt           {:.6e} N/m, {:.6e} N/m",
                scene.material.kn, scene.material.kt
            );
        }
        config::Normal::Hertz(h) => {
            println!(
                "laws             Hertz normal with viscoelastic damping (LIGGGHTS hertz){}",
                if T::ACTIVE {
                    " + Mindlin tangential spring with Coulomb cap"
                } else {
                    " (frictionless)"
                }
            );
            println!(
                "E, nu, e, v_ref  {:.6e} Pa, {}, {}, {:.4e} m/s: E* = {:.6e} Pa, G* = {:.6e} Pa, tc = {:.6e} s (undamped impact at v_ref, lightest pair)",
                h.young,
                h.poisson,
                h.restitution,
                h.impact_velocity,
                h.effective_modulus(),
                h.effective_shear_modulus(),
                r.tc
            );
        }
    }
    if let (true, Some(w)) = (C::ACTIVE, &scene.cohesion) {
        println!(
            "cohesion         capillary bridges (physics.md §3): kappa {:.6e} N/m, f0 = kappa R_max {:.6e} N, water content {}, liquid density {} kg/m3, contact angle {:.2} deg, c {}",
            md.cohesion.kappa(),
            md.cohesion.kappa() * rmax,
            w.water_content,
            w.density,
            w.contact_angle.to_degrees(),
            w.lambda_c
        );
    }
    println!("contact time tc  {:.6e} s (lightest pair, undamped)", r.tc);
    println!(
        "dt               {:.6e} s = tc/{:.2} (stability limit tc/25 = {:.6e} s)",
        r.dt,
        r.tc / r.dt,
        r.tc / 25.0
    );
    println!("skin             {:.4e} m", r.skin);
    println!(
        "wall servo       gain {:.4e}, max speed {:.4e} m/s, inertial number {:.1e}",
        r.servo_gain, r.max_wall_speed, scene.inertial_number
    );
    for (k, s) in scene.stages.iter().enumerate() {
        let extra = match &s.kind {
            StageKind::Compaction { pressure, .. } => match scene.material.normal {
                config::Normal::Linear => format!(
                    ", stiffness level kn/(p<d>) = {:.4e}",
                    scene.material.kn / (pressure * r.mean_d)
                ),
                config::Normal::Hertz(h) => format!(
                    ", stiffness level (E/((1-nu^2) p))^(2/3) = {:.4e}",
                    (h.young / ((1.0 - h.poisson * h.poisson) * pressure)).powf(2.0 / 3.0)
                ),
            },
            _ => String::new(),
        };
        println!(
            "stage {:<2}         {} ({:?}){extra}",
            k + 1,
            s.name,
            s.kind
        );
    }
    println!(
        "contacts now     {} pair candidates, {} wall candidates",
        info.pairs, info.walls
    );
}

/// The outcome of a run in this process.
#[derive(Debug)]
pub struct SerialRun {
    /// How each stage ended.
    pub reports: Vec<crate::protocol::StageReport>,
    /// The final state, as written to `final.h5`.
    pub final_state: h5::State,
    /// Statistics of the final state.
    pub stats: crate::stats::Stats,
}

/// Runs a scene in this process without MPI (the `Serial` communicator and the serial HDF5
/// driver), in the current rayon pool, writing into `out_dir`. For tests and scripted
/// studies; `granmpi` itself always goes through MPI.
pub fn run_serial(path: &Path, out_dir: &Path) -> Result<SerialRun, String> {
    let scene = config::load(path).map_err(|e| e.to_string())?;
    let (particles, sbox) = build_packing(&scene).map_err(|e| e.to_string())?;
    std::fs::create_dir_all(out_dir).map_err(|e| format!("{}: {e}", out_dir.display()))?;
    if scene.method == config::Method::Cd {
        let comm = crate::domain::Serial;
        let (mut cd, wall_mass) = cd::prepare(&scene, particles, sbox);
        let write = h5::Driver::Serial.state_writer();
        let write_ck = h5::Driver::Serial.checkpoint_writer();
        let mut ck = crate::protocol::checkpoint::Checkpointer::new(
            scene.checkpoint.clone(),
            out_dir,
            &write_ck,
            1,
        );
        let mut log = crate::protocol::Log { out: None };
        let reports = crate::protocol::cd::run(
            &mut cd, &scene, &comm, out_dir, &write, &mut log, wall_mass, &mut ck, None,
        )
        .map_err(|e| e.to_string())?;
        let final_state = h5::read_state(&out_dir.join("final.h5")).map_err(|e| e.to_string())?;
        return Ok(SerialRun {
            reports,
            final_state,
            stats: cd.stats(&comm),
        });
    }
    let resolved = resolve(&scene, &particles).map_err(|e| e.to_string())?;
    combos::dispatch(
        &scene.laws(),
        SerialJob {
            scene: &scene,
            out_dir,
            particles,
            sbox,
            resolved,
        },
    )
}

struct SerialJob<'a> {
    scene: &'a Scene,
    out_dir: &'a Path,
    particles: Particles,
    sbox: SimBox,
    resolved: Resolved,
}

impl combos::WithLaws for SerialJob<'_> {
    type Out = Result<SerialRun, String>;
    fn call<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
        self,
        normal: N,
        tangential: T,
        cohesion: C,
    ) -> Self::Out {
        let comm = crate::domain::Serial;
        let (mut md, _) = prepare(
            self.scene,
            &self.resolved,
            self.particles,
            self.sbox,
            (normal, tangential, cohesion),
            &comm,
            None,
        )
        .map_err(|e| e.1.unwrap_or_default())?;
        let write = h5::Driver::Serial.state_writer();
        let write_ck = h5::Driver::Serial.checkpoint_writer();
        let mut ck = crate::protocol::checkpoint::Checkpointer::new(
            self.scene.checkpoint.clone(),
            self.out_dir,
            &write_ck,
            10,
        );
        let mut log = crate::protocol::Log { out: None };
        let reports = crate::protocol::run(
            &mut md,
            self.scene,
            &comm,
            self.out_dir,
            &write,
            &mut log,
            &mut ck,
            None,
        )
        .map_err(|e| e.to_string())?;
        let final_state =
            h5::read_state(&self.out_dir.join("final.h5")).map_err(|e| e.to_string())?;
        let stats = md.stats(&comm);
        Ok(SerialRun {
            reports,
            final_state,
            stats,
        })
    }
}
