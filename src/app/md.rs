//! An MD run: the system of a scene with its laws as types, `granmpi check`'s report of it,
//! the deep overlaps of a read packing, and what the log says of the run.

use std::path::Path;

use super::restart::{self, Restart};
use super::run::{self, Report, SerialRun};
use super::setup::{self, comm_sum, resolve, Resolved};
use super::{exit, report, Command, Options};
use crate::config::{self, InputError, PackingSource, Scene, StageKind};
use crate::domain::{mpi_comm::MpiComm, Comm, SimBox};
use crate::laws::{combos, CohesionLaw, NormalLaw, TangentialLaw};
use crate::md::Md;
use crate::particles::{Particles, V3};
use crate::walls::Walls;

/// An MD run (or check) of a scene on every rank: its laws as types, then [`run_md`].
#[allow(clippy::too_many_arguments)]
pub fn run(
    scene: &Scene,
    opts: &Options,
    comm: &MpiComm,
    particles: Particles,
    sbox: SimBox,
    resolved: Resolved,
    restart: Option<Restart>,
) -> i32 {
    let job = Job {
        scene,
        opts,
        comm,
        particles,
        sbox,
        resolved,
        restart,
    };
    combos::dispatch(&scene.laws(), job)
}

struct Job<'a> {
    scene: &'a Scene,
    opts: &'a Options,
    comm: &'a MpiComm,
    particles: Particles,
    sbox: SimBox,
    resolved: Resolved,
    restart: Option<Restart>,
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
        let mut intro = Vec::new();
        if let Some(r) = &restart {
            intro.push(format!(
                "# resumed from the checkpoint {} at step {} (written on {} rank(s) of this run or an earlier one)",
                r.path.display(),
                md.step,
                r.state.particle_rank.iter().max().map_or(1, |&m| m + 1)
            ));
        }
        intro.push(format!(
            "# {n} particles, {} rank(s) x {} thread(s), laws: {} normal{}, dt {:.4e} s = tc/{:.1}, skin {:.3e} m",
            comm.size(),
            opts.threads,
            N::NAME,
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
            intro.push(format!(
                "# {} domains by recursive coordinate bisection, re-balanced when the imbalance exceeds {} (work: {}); imbalance now {:.3}",
                comm.size(),
                md.balance.threshold,
                if md.balance.by_pairs { "1 + pair candidates per particle" } else { "particles" },
                md.imbalance
            ));
        }
        if let Some(k) = relax_steps {
            intro.push(format!(
                "# relaxed the deep overlaps of the read packing in {k} quench steps"
            ));
        }
        run::run_method(&mut md, scene, opts, comm, n, &intro, progress)
    }
}

impl<N: NormalLaw, T: TangentialLaw, C: CohesionLaw> Report for Md<N, T, C> {
    /// Where the time of the steps went, largest over the ranks, and the totals of the
    /// decomposition.
    fn closing(&self, comm: &dyn Comm, total: f64, out_dir: &Path) -> Vec<String> {
        let rows = self.timers.rows();
        let mut secs: Vec<f64> = rows.iter().map(|r| r.1).collect();
        comm.max_f64s(&mut secs);
        let mut lines = vec![format!(
            "# time per stage of the step (largest over the {} rank(s)):",
            comm.size()
        )];
        for ((name, _), s) in rows.iter().zip(&secs) {
            lines.push(format!(
                "#   {name:<12} {s:>10.3} s {:>6.1} %",
                100.0 * s / total.max(1e-12)
            ));
        }
        let n_own = self.n_own();
        let mut counts = [
            self.migrated,
            self.halo.ghosts as u64,
            self.pairs.a.len() as u64,
            self.pairs
                .a
                .iter()
                .filter(|&&a| (a as usize) < n_own)
                .count() as u64,
        ];
        comm.sum_u64(&mut counts);
        lines.push(format!(
            "# total {total:.3} s, {} neighbour rebuilds, {} load balances, {} migrations, {} ghosts now, {:.1}% of the pair candidates computed on two ranks, imbalance {:.3}; final state {}",
            self.rebuilds,
            self.balances,
            counts[0],
            counts[1],
            100.0 * (counts[2] as f64 / counts[3].max(1) as f64 - 1.0),
            self.imbalance,
            out_dir.join("final.h5").display()
        ));
        lines
    }
}

/// The MD system of a scene in this process (the `Serial` communicator), for
/// [`run_serial`](super::run_serial).
pub(crate) fn serial(
    scene: &Scene,
    out_dir: &Path,
    particles: Particles,
    sbox: SimBox,
) -> Result<SerialRun, String> {
    struct Serial<'a> {
        scene: &'a Scene,
        out_dir: &'a Path,
        particles: Particles,
        sbox: SimBox,
    }
    impl combos::WithLaws for Serial<'_> {
        type Out = Result<SerialRun, String>;
        fn call<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
            self,
            normal: N,
            tangential: T,
            cohesion: C,
        ) -> Self::Out {
            let resolved = resolve(self.scene, &self.particles).map_err(|e| e.to_string())?;
            let (mut md, _) = prepare(
                self.scene,
                &resolved,
                self.particles,
                self.sbox,
                (normal, tangential, cohesion),
                &crate::domain::Serial,
                None,
            )
            .map_err(|e| e.1.unwrap_or_default())?;
            run::run_in_process(&mut md, self.scene, self.out_dir)
        }
    }
    combos::dispatch(
        &scene.laws(),
        Serial {
            scene,
            out_dir,
            particles,
            sbox,
        },
    )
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
        let key = setup::box_key(scene);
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
fn step_message(e: crate::system::StepError) -> Option<String> {
    (e != crate::system::StepError::Remote).then(|| e.to_string())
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

fn print_resolved<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    scene: &Scene,
    r: &Resolved,
    md: &Md<N, T, C>,
    n: u64,
    info: &GlobalInfo,
) {
    let (rmin, rmax) = (info.rmin, info.rmax);
    setup::print_check_head(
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
