//! A contact-dynamics run (method = "cd"): the CD system of a scene, `granmpi check`'s
//! report of it, and what the log says of the run.

use std::path::Path;

use super::restart::Restart;
use super::run::{self, Report, SerialRun};
use super::setup::{self, comm_sum};
use super::{agree, exit, report, Command, Options};
use crate::cd::step::{Cd, Params};
use crate::config::{Scene, ShapeSpec, StageKind};
use crate::domain::{mpi_comm::MpiComm, Comm, SimBox};
use crate::particles::{Particles, V3};

/// The CD system of a scene (every rank holds the whole packing; the first step
/// distributes it), its stress-controlled walls of the scene's mass.
pub fn prepare(scene: &Scene, particles: Particles, sbox: SimBox) -> Cd {
    let s = scene
        .cd
        .expect("a CD scene has CD settings (config refuses one without)");
    let (rmin, _) = particles.radius_range();
    let d_min = 2.0 * rmin;
    let params = Params {
        dt: s.dt,
        theta: s.theta,
        alert: s.alert.unwrap_or(2e-3 * rmin),
        push_out: s.push_out,
        // the correction of overlaps, from the bound on them (docs/accuracy.md)
        recovery: s
            .recovery
            .unwrap_or(s.max_interpenetration * d_min / (50.0 * s.dt)),
        slop: s.slop.unwrap_or(0.2 * s.max_interpenetration * d_min),
        mu: if scene.friction {
            scene.material.mu
        } else {
            0.0
        },
        mu_wall: if scene.friction {
            scene.wall_friction
        } else {
            0.0
        },
        gravity: scene.gravity.map(V3::from).unwrap_or_else(V3::zeros),
        solver: s.solver,
    };
    let mut cd = Cd::new(particles, sbox, params);
    if let ShapeSpec::Polyhedra { seed, solid, .. } = scene.shape {
        let shapes = scene.shape.shapes();
        polyhedra(&mut cd.p, shapes.len(), seed, solid.is_some());
        cd.set_shapes(shapes);
    }
    // a layer of particles one mean diameter thick in the initial box (docs/models.md):
    // the same share of the sample's mass at every size, where the sample's mass itself
    // made a paper-size wall three times heavier, per layer of particles, than a quick one's
    let wall_mass = s.wall_mass.unwrap_or_else(|| {
        let p = &cd.p;
        let n = p.len().max(1) as f64;
        let mean_d = 2.0 * p.radius.iter().sum::<f64>() / n;
        p.mass.iter().sum::<f64>() * mean_d / sbox.volume().cbrt()
    });
    cd.balance_threshold = scene.balance_threshold;
    cd.wall_mass = wall_mass;
    cd.max_interpenetration = s.max_interpenetration;
    cd.wall_max_speed = scene.max_wall_speed.unwrap_or(f64::INFINITY);
    cd.wall_overshoot = s.wall_overshoot;
    cd.max_halvings = s.max_halvings;
    cd.max_redetections = s.max_redetections;
    // the checks on what a polyhedron's linearised contact misses (docs/models.md, "Convex
    // polyhedra"): spheres' gaps do not turn, and their overlaps stay bounded without a
    // check on each contact (docs/accuracy.md)
    let poly = matches!(scene.shape, ShapeSpec::Polyhedra { .. });
    let bound = s.max_interpenetration;
    let per_d = |x: Option<f64>, default: f64| x.or(poly.then_some(default)).map(|v| v * d_min);
    cd.max_violation = per_d(s.max_violation, bound / 50.0).unwrap_or(f64::INFINITY);
    cd.max_turn = per_d(s.max_turn_error, bound / 5.0).unwrap_or(f64::INFINITY);
    cd
}

/// Each particle's shape (one of `n` at random) and orientation (uniform on the rotations,
/// Shoemake's three uniforms; `aligned`: the body axes along the box's, a regular solid's
/// lattice), from `seed`: the same on every rank, which holds the whole packing here.
fn polyhedra(p: &mut Particles, n: usize, seed: u64, aligned: bool) {
    use crate::particles::{Optional, Quat};
    use rand::{RngExt, SeedableRng};
    use std::f64::consts::TAU;
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed ^ 0x5eed_0f_5ba9e);
    p.enable(Optional::Shape);
    p.enable(Optional::Orientation);
    for i in 0..p.len() {
        p.shape[i] = rng.random_range(0..n) as u32;
        if aligned {
            continue;
        }
        let (u1, u2, u3): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
        let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
        p.orientation[i] = Quat::new_normalize(nalgebra::Quaternion::new(
            b * (TAU * u3).cos(),
            a * (TAU * u2).sin(),
            a * (TAU * u2).cos(),
            b * (TAU * u3).sin(),
        ));
    }
}

fn print_check(scene: &Scene, cd: &Cd) {
    let p = &cd.p;
    let (rmin, rmax) = p.radius_range();
    let pr = &cd.params;
    let s = &pr.solver;
    setup::print_check_head(
        scene,
        if scene.shape.is_polyhedra() {
            "cd (rigid convex polyhedra, Moreau–Jean, nonlinear Gauss–Seidel)"
        } else {
            "cd (rigid spheres, Moreau–Jean, nonlinear Gauss–Seidel)"
        },
        p.len() as u64,
        &format!("{:.4e} .. {:.4e} m", 2.0 * rmin, 2.0 * rmax),
        &cd.sbox,
        p.solid_volume(),
    );
    if let Some(shapes) = cd.shapes() {
        let (v, f): (Vec<usize>, Vec<usize>) = shapes
            .iter()
            .map(|s| (s.vertices.len(), s.n_faces()))
            .unzip();
        let ratio = shapes
            .iter()
            .map(|s| s.equivalent_diameter_ratio())
            .sum::<f64>()
            / shapes.len() as f64;
        println!(
            "shapes           {} convex polyhedra, {}..{} vertices, {}..{} faces; diameters are circumscribed (volume-equivalent {:.3} of it on average)",
            shapes.len(),
            v.iter().min().unwrap_or(&0),
            v.iter().max().unwrap_or(&0),
            f.iter().min().unwrap_or(&0),
            f.iter().max().unwrap_or(&0),
            ratio
        );
    }
    println!("friction         mu {} (walls {})", pr.mu, pr.mu_wall);
    println!("dt, theta        {:.6e} s, {}", pr.dt, pr.theta);
    println!(
        "alert distance   {:.4e} m (+ 2 v_max dt each step); overlaps beyond {:.4e} m pushed out at {} per step, at most at {:.4e} m/s; a stage fails beyond {:.1e} d_min",
        pr.alert, pr.slop, pr.push_out, pr.recovery, cd.max_interpenetration
    );
    println!(
        "solver           {:?} <= {:.1e}, at most {} sweeps, checked every {}, halo exchange every {} sweep(s), {:?} order",
        s.criterion, s.tolerance, s.max_sweeps, s.check_every, s.exchange_every, s.order
    );
    println!(
        "wall mass        {:.6e} kg, largest speed under the pressure {:.4e} m/s and {} steps of its push p A dt / M; a step whose solve reaches the sweep cap is halved up to {} time(s); one whose solve moves a body faster than its detection allowed for is detected again up to {} time(s)",
        cd.wall_mass, cd.wall_max_speed, cd.wall_overshoot, cd.max_halvings, cd.max_redetections
    );
    println!(
        "contact checks   a solve sweeps on while a contact gains more than {:.4e} m beyond its anticipated gap; a step whose rotations leave more than {:.4e} m out of a contact's gap is halved (inf: no check)",
        cd.max_violation, cd.max_turn
    );
    for (k, st) in scene.stages.iter().enumerate() {
        let extra = match &st.kind {
            StageKind::Compaction { pressure, .. } => {
                let rho = p.mass.iter().sum::<f64>() / p.solid_volume();
                format!(
                    ", inertial time <d> sqrt(rho/p) = {:.4e} s = {:.1} dt",
                    (rmin + rmax) * (rho / pressure).sqrt(),
                    (rmin + rmax) * (rho / pressure).sqrt() / pr.dt
                )
            }
            _ => String::new(),
        };
        println!(
            "stage {:<2}         {} ({:?}){extra}",
            k + 1,
            st.name,
            st.kind
        );
    }
}

/// Runs (or checks) a CD scene on every rank; returns the exit code.
pub fn run(
    scene: &Scene,
    opts: &Options,
    comm: &MpiComm,
    particles: Particles,
    sbox: SimBox,
    restart: Option<Restart>,
) -> i32 {
    let root = comm.rank() == 0;
    let mut cd = prepare(scene, particles, sbox);
    let mut progress = None;
    if let Some(r) = &restart {
        use crate::cd::checkpoint as cc;
        let resumed = (|| -> Result<_, String> {
            let p = super::restart::progress(r, scene, "cd")?;
            let same = cd
                .resume(
                    r.table(cc::PARTICLES)?,
                    r.table(cc::CONTACTS)?,
                    r.table(cc::SCALARS)?,
                    comm,
                )
                .map_err(|e| r.bad(e))?;
            Ok((p, same))
        })();
        match agree(comm, resumed.map_err(|e| (exit::BAD_INPUT, e))) {
            Ok(x) => progress = Some(x),
            Err(e) => return report(e),
        }
    }
    // a periodic box must hold three cells of the detection cutoff (as in MD): refused
    // before anything is written, with the key that sets the box
    let cutoff = 2.0 * cd.p.radius_range().1 + cd.params.alert;
    if let Err(e) = crate::neighbor::check_periodic_box(&cd.sbox, cutoff) {
        return report((
            exit::BAD_INPUT,
            root.then(|| {
                crate::config::InputError::new(&scene.path, setup::box_key(scene), e.0).to_string()
            }),
        ));
    }
    if opts.command == Command::Check {
        if root {
            print_check(scene, &cd);
        }
        return exit::OK;
    }
    // (every rank holds the whole packing until it is shared out: share it first, then count)
    cd.distribute(comm);
    let n = comm_sum(comm, cd.n_own() as u64);
    let mut intro = Vec::new();
    if let (Some(r), Some((_, same))) = (&restart, &progress) {
        intro.push(format!(
            "# resumed from the checkpoint {} at step {}{}",
            r.path.display(),
            cd.step,
            if *same {
                ", on its number of ranks: the same bits as the run that was not stopped"
            } else {
                ", on another number of ranks than it was written on: the particles are distributed anew and the sweeps coupled differently (the same physics, other bits)"
            }
        ));
    }
    let s = &cd.params.solver;
    intro.push(format!(
        "# {n} rigid {}, {} rank(s), contact dynamics: Moreau–Jean (theta {}), dt {:.4e} s, alert {:.3e} m; nonlinear Gauss–Seidel with the exact local Signorini–Coulomb solution, {:?} <= {:.1e}, at most {} sweeps, checked every {}, {}; wall mass {:.4e} kg",
        if cd.shapes().is_some() {
            "convex polyhedra"
        } else {
            "spheres"
        },
        comm.size(),
        cd.params.theta,
        cd.params.dt,
        cd.params.alert,
        s.criterion,
        s.tolerance,
        s.max_sweeps,
        s.check_every,
        match s.order {
            crate::cd::nlgs::Order::List => "contacts in key order".to_string(),
            crate::cd::nlgs::Order::Slabs => format!(
                "contacts in slabs, the slabs of one parity at once on {} thread(s) per rank",
                rayon::current_num_threads()
            ),
        },
        cd.wall_mass
    ));
    if comm.size() > 1 {
        intro.push(format!(
            "# {} domains by recursive coordinate bisection (re-balanced when the imbalance exceeds {}); each rank sweeps its own contacts, the shared particles' velocities are exchanged every {} sweep(s) and before every test of the criterion, which is global",
            comm.size(),
            cd.balance_threshold,
            s.exchange_every
        ));
    }
    run::run_method(&mut cd, scene, opts, comm, n, &intro, progress.map(|p| p.0))
}

impl Report for Cd {
    /// Where the time of the steps went (largest over the ranks), the sweeps and the rate.
    fn closing(&self, comm: &dyn Comm, total: f64, out_dir: &Path) -> Vec<String> {
        let t = self.timers;
        let mut secs = [
            t.detect.as_secs_f64(),
            t.solve.as_secs_f64(),
            t.exchange.as_secs_f64(),
        ];
        comm.max_f64s(&mut secs);
        let mut ci = [t.contact_iterations];
        comm.sum_u64(&mut ci);
        vec![
            format!(
                "# time per stage of the step (largest over the {} rank(s)): detection {:.3} s, solve {:.3} s (of which exchanges {:.3} s); {} sweeps, {:.4e} contact-iterations in all, {:.3} M contact-iterations/s per rank in the solve",
                comm.size(),
                secs[0],
                secs[1],
                secs[2],
                t.sweeps,
                ci[0] as f64,
                ci[0] as f64 / secs[1].max(1e-12) / comm.size() as f64 / 1e6
            ),
            format!(
                "# solves redone: {} halved for their rotations (cd.max_turn_error), {} detected again (cd.max_redetections)",
                t.turn_halvings, t.redetections
            ),
            format!(
                "# total {total:.3} s, {} load balances, imbalance {:.3}; final state {}",
                self.balances,
                self.imbalance,
                out_dir.join("final.h5").display()
            ),
        ]
    }
}

/// The CD system of a scene in this process, for [`run_serial`](super::run_serial).
pub(crate) fn serial(
    scene: &Scene,
    out_dir: &Path,
    particles: Particles,
    sbox: SimBox,
) -> Result<SerialRun, String> {
    run::run_in_process(&mut prepare(scene, particles, sbox), scene, out_dir)
}
