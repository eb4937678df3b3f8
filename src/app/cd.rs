//! A contact-dynamics run (method = "cd"): the CD system of a scene, `granmpi check`'s
//! report of it, and the run with its closing figures.

use super::{exit, open_output, report, Options};
use crate::cd::step::{Cd, Params};
use crate::config::{Scene, StageKind};
use crate::domain::{mpi_comm::MpiComm, Comm, SimBox};
use crate::io::h5;
use crate::particles::{Particles, V3};

/// The CD system of a scene (every rank holds the whole packing; the first step
/// distributes it) and the mass of a stress-controlled wall.
pub fn prepare(scene: &Scene, particles: Particles, sbox: SimBox) -> (Cd, f64) {
    let s = scene
        .cd
        .expect("a CD scene has CD settings (config refuses one without)");
    let (rmin, _) = particles.radius_range();
    let wall_mass = s
        .wall_mass
        .unwrap_or_else(|| particles.mass.iter().sum::<f64>());
    let params = Params {
        dt: s.dt,
        theta: s.theta,
        alert: s.alert.unwrap_or(2e-3 * rmin),
        push_out: s.push_out,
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
    cd.balance_threshold = scene.balance_threshold;
    (cd, wall_mass)
}

fn print_check(scene: &Scene, cd: &Cd, wall_mass: f64) {
    let p = &cd.p;
    let (rmin, rmax) = p.radius_range();
    let pr = &cd.params;
    let s = &pr.solver;
    super::print_check_head(
        scene,
        "cd (rigid spheres, Moreau–Jean, nonlinear Gauss–Seidel)",
        p.len() as u64,
        &format!("{:.4e} .. {:.4e} m", 2.0 * rmin, 2.0 * rmax),
        &cd.sbox,
        p.solid_volume(),
    );
    println!("friction         mu {} (walls {})", pr.mu, pr.mu_wall);
    println!("dt, theta        {:.6e} s, {}", pr.dt, pr.theta);
    println!(
        "alert distance   {:.4e} m (+ 2 v_max dt each step); overlaps pushed out at {} per step",
        pr.alert, pr.push_out
    );
    println!(
        "solver           {:?} <= {:.1e}, at most {} sweeps, checked every {}, halo exchange every {} sweep(s)",
        s.criterion, s.tolerance, s.max_sweeps, s.check_every, s.exchange_every
    );
    println!("wall mass        {wall_mass:.6e} kg");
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
    restart: Option<super::restart::Restart>,
) -> i32 {
    let root = comm.rank() == 0;
    let (mut cd, mut wall_mass) = prepare(scene, particles, sbox);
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
        match super::agree(comm, resumed.map_err(|e| (exit::BAD_INPUT, e))) {
            Ok((p, same)) => {
                progress = Some((p, same));
                // the mass the stages gave the walls (the sum over the particles in their
                // first order)
                wall_mass = cd.wall_mass;
            }
            Err(e) => return report(e),
        }
    }
    // a periodic box must hold three cells of the detection cutoff (as in MD): refused
    // before anything is written, with the key that sets the box
    let cutoff = 2.0 * cd.p.radius_range().1 + cd.params.alert;
    if let Err(e) = crate::neighbor::check_periodic_box(&cd.sbox, cutoff) {
        let key = match (&scene.packing, scene.box_hi) {
            (_, Some(_)) => "box.hi",
            (crate::config::PackingSource::File { .. }, None) => "particles.file",
            (crate::config::PackingSource::Generate { .. }, None) => "particles.count",
        };
        return report((
            exit::BAD_INPUT,
            root.then(|| crate::config::InputError::new(&scene.path, key, e.0).to_string()),
        ));
    }
    if opts.command == super::Command::Check {
        if root {
            print_check(scene, &cd, wall_mass);
        }
        return exit::OK;
    }
    let n_all = {
        let mut v = [cd.n_own() as u64];
        comm.sum_u64(&mut v);
        v[0]
    };
    let (out_dir, mut tee) = match open_output(scene, opts, comm, n_all) {
        Ok(x) => x,
        Err(e) => return report(e),
    };
    let mut log = crate::protocol::Log {
        out: if root { Some(&mut tee) } else { None },
    };
    let n = n_all;
    log.head(scene);
    if let (Some(r), Some((_, same))) = (&restart, &progress) {
        log.line(&format!(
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
    log.line(&format!(
        "# {n} rigid spheres, {} rank(s), contact dynamics: Moreau–Jean (theta {}), dt {:.4e} s, alert {:.3e} m; nonlinear Gauss–Seidel with the exact local Signorini–Coulomb solution, {:?} <= {:.1e}, at most {} sweeps, checked every {}; wall mass {:.4e} kg",
        comm.size(),
        cd.params.theta,
        cd.params.dt,
        cd.params.alert,
        s.criterion,
        s.tolerance,
        s.max_sweeps,
        s.check_every,
        wall_mass
    ));
    if comm.size() > 1 {
        log.line(&format!(
            "# {} domains by recursive coordinate bisection (re-balanced when the imbalance exceeds {}); each rank sweeps its own contacts, the shared particles' velocities are exchanged every {} sweep(s) and before every test of the criterion, which is global",
            comm.size(),
            cd.balance_threshold,
            s.exchange_every
        ));
    }
    let world = &comm.world;
    let write = h5::Driver::Mpi(world).state_writer();
    let write_ck = h5::Driver::Mpi(world).checkpoint_writer();
    let mut ck = crate::protocol::checkpoint::Checkpointer::new(
        scene.checkpoint.clone(),
        &out_dir,
        &write_ck,
        1,
    );
    let t0 = std::time::Instant::now();
    let result = crate::protocol::cd::run(
        &mut cd,
        scene,
        comm,
        &out_dir,
        &write,
        &mut log,
        wall_mass,
        &mut ck,
        progress.map(|p| p.0),
    );
    let total = t0.elapsed().as_secs_f64();
    match result {
        Ok(reports) => {
            crate::protocol::log_stage_times(&mut log, &reports);
            let t = cd.timers;
            let mut secs = [
                t.detect.as_secs_f64(),
                t.solve.as_secs_f64(),
                t.exchange.as_secs_f64(),
            ];
            comm.max_f64s(&mut secs);
            let mut ci = [t.contact_iterations];
            comm.sum_u64(&mut ci);
            log.line(&format!(
                "# time per stage of the step (largest over the {} rank(s)): detection {:.3} s, solve {:.3} s (of which exchanges {:.3} s); {} sweeps, {:.4e} contact-iterations in all, {:.3} M contact-iterations/s per rank in the solve",
                comm.size(),
                secs[0],
                secs[1],
                secs[2],
                t.sweeps,
                ci[0] as f64,
                ci[0] as f64 / secs[1].max(1e-12) / comm.size() as f64 / 1e6
            ));
            log.line(&format!(
                "# total {total:.3} s, {} load balances, imbalance {:.3}; final state {}",
                cd.balances,
                cd.imbalance,
                out_dir.join("final.h5").display()
            ));
            log.line(&ck.summary());
            if reports.iter().any(|r| !r.converged) {
                log.line("# WARNING: at least one stage did not converge (see above); the files say converged = 0");
            }
            exit::OK
        }
        Err(crate::protocol::RunError::Io(m)) => {
            if root {
                eprintln!("granmpi: error: {m}");
            }
            exit::IO
        }
        Err(e @ crate::protocol::RunError::Stopped { .. }) => {
            if root {
                eprintln!("granmpi: {}", super::stopped_message(&e, scene));
            }
            exit::STOPPED
        }
        Err(e) => report((exit::RUN_FAILED, root.then(|| e.to_string()))),
    }
}
