//! The protocol of a contact-dynamics scene: the same stages, log, state files and
//! triaxial table as MD, with CD's equilibrium test and a record of every step's solve.
//!
//! **Equilibrium** (compaction, relaxation): the step's solve converged, the unbalanced
//! ratio `mean |m Δv/dt| / mean |f|` (the net force, contacts and gravity, over the mean
//! contact force) is at most `max_unbalanced`, the translational
//! kinetic energy over `p V` (p the stage's pressure or, with fixed walls, the wall stress)
//! is at most `max_ke_ratio`, and, in a compaction, every wall stress is within the
//! tolerance of the pressure. Rigid particles store no elastic energy: `p V` is the energy
//! scale, and `ke / (p V) ~ ρ v² / p` is the square of an inertial number.
//!
//! **Every step** goes into `cd-steps-<k>.csv` (written by rank 0 at the end of the stage,
//! whole or not at all): sweeps, whether the criterion was reached, residual, change,
//! contacts, active contacts and the largest interpenetration. A step whose solve hit the
//! sweep cap is also logged as a warning (the first ten of a stage, then a count), and a
//! stage whose last step did not converge is reported NOT CONVERGED.

use std::path::Path;
use std::time::Instant;

use super::checkpoint::{at_stage_end as checkpoint_at_stage_end, Checkpointer, Due, Progress};
use super::{
    criteria_hold, describe_for, finish_triaxial, next_step, stop_if, unconverged_detail,
    walls_of_stage, write_on_root, Log, Next, RunError, StageReport, WriteFn,
};
use crate::cd::step::{Cd, StepReport};
use crate::config::Scene;
use crate::domain::Comm;
use crate::stats::Stats;

/// The log's column header of a CD run.
pub const HEADER: &str = "      step         time    solid_frac     p_wall(Pa)      z       ke(J)      ke/(pV)   unbalanced  sweeps    residual  overlap/d_min  Mci/s  imbalance";

/// Steps whose solve did not converge that are logged one by one in a stage.
const WARN_STEPS: u64 = 10;

fn ke_ratio(s: &Stats, p: f64, volume: f64) -> f64 {
    let e = p.abs() * volume;
    if e > 0.0 {
        s.ke_trans / e
    } else if s.ke_trans == 0.0 {
        0.0
    } else {
        f64::INFINITY
    }
}

fn log_row(cd: &Cd, s: &Stats, p_ref: f64, d_min: f64, rate: f64) -> String {
    let r = &cd.last;
    format!(
        "{:>10} {:>12.6e} {:>13.6} {:>14.6e} {:>6.3} {:>11.4e} {:>12.4e} {:>12.4e} {:>7} {:>11.4e} {:>14.4e} {:>6.2} {:>10.3}",
        cd.step,
        cd.time,
        s.solid_fraction,
        s.wall_pressure,
        s.coordination,
        s.ke,
        ke_ratio(s, p_ref, cd.sbox.volume()),
        s.unbalanced,
        r.solve.sweeps,
        r.solve.residual,
        r.max_overlap / d_min,
        rate / 1e6,
        cd.imbalance
    )
}

/// The smallest diameter of all particles (collective).
fn smallest_diameter(cd: &Cd, comm: &dyn Comm) -> f64 {
    let r = cd.p.radius[..cd.n_own()]
        .iter()
        .fold(f64::INFINITY, |a, &b| a.min(b));
    2.0 / comm.max_f64(1.0 / r)
}

/// One row per step of a stage.
#[derive(Default)]
struct StepTable {
    rows: String,
    steps: u64,
    sweeps: u64,
}

impl StepTable {
    const HEADER: &'static str =
        "step,time,sweeps,converged,residual,change,contacts,active,max_overlap\n";

    fn push(&mut self, step: u64, time: f64, r: &StepReport) {
        self.steps += 1;
        self.sweeps += r.solve.sweeps as u64;
        self.rows.push_str(&format!(
            "{step},{time:e},{},{},{:e},{:e},{},{},{:e}\n",
            r.solve.sweeps,
            r.solve.converged as u8,
            r.solve.residual,
            r.solve.change,
            r.contacts,
            r.active,
            r.max_overlap
        ));
    }

    fn write(&self, path: &Path) -> Result<(), String> {
        let tmp = path.with_extension("csv.partial");
        std::fs::write(&tmp, format!("{}{}", Self::HEADER, self.rows))
            .and_then(|_| std::fs::rename(&tmp, path))
            .map_err(|e| format!("{}: {e}", path.display()))
    }
}

fn save(
    cd: &Cd,
    scene: &Scene,
    comm: &dyn Comm,
    path: &Path,
    stage: &str,
    converged: bool,
    write: &WriteFn,
) -> Result<(), RunError> {
    let st = cd.state(&scene.text, stage, converged, comm);
    write(path, &st).map_err(RunError::Io)
}

/// Writes a CD checkpoint: the state and the system's and the protocol's tables.
fn write_checkpoint(
    cd: &Cd,
    scene: &Scene,
    comm: &dyn Comm,
    ck: &mut Checkpointer,
    progress: &Progress,
    stage: &str,
    converged: bool,
) -> Result<(), RunError> {
    let st = cd.state(&scene.text, stage, converged, comm);
    let mut tables = cd.checkpoint_tables(comm);
    tables.extend(progress.tables(comm.rank() == 0, "cd"));
    ck.write_now(&st, &tables, comm).map_err(RunError::Io)
}

/// Runs every stage of a CD scene on `cd`, writing state files and tables into `out_dir`
/// and checkpoints by `ck`; `wall_mass` is the mass of a stress-controlled wall; `resume`:
/// continues from a checkpoint's progress.
#[allow(clippy::too_many_arguments)]
pub fn run(
    cd: &mut Cd,
    scene: &Scene,
    comm: &dyn Comm,
    out_dir: &Path,
    write: &WriteFn,
    log: &mut Log,
    wall_mass: f64,
    ck: &mut Checkpointer,
    resume: Option<Progress>,
) -> Result<Vec<StageReport>, RunError> {
    let mut resume = resume;
    let super::checkpoint::Start {
        first,
        mut reports,
        mut last_pressure,
        mut all_converged,
    } = super::checkpoint::Start::of(&mut resume);
    cd.distribute(comm);
    let mut good = cd.clone();
    let d_min = smallest_diameter(cd, comm);
    // the checkpoint at the end of stage si (and the stop a signal asks for)
    let stage_end = |cd: &Cd, ck: &mut Checkpointer, log: &mut Log, progress: Progress| {
        let name = &scene.stages[progress.stage - 1].name;
        checkpoint_at_stage_end(ck, comm, log, cd.step, progress, |ck, p| {
            write_checkpoint(cd, scene, comm, ck, p, name, p.all_converged)
        })
    };
    for (si, stage) in scene.stages.iter().enumerate().skip(first) {
        let t0 = Instant::now();
        let in_progress = resume.take().filter(|r| r.start.is_some());
        let Some((target, equilibrium)) = walls_of_stage(&stage.kind, &mut last_pressure) else {
            return Err(RunError::Cd(
                "a \"wet\" stage needs capillary cohesion, which contact dynamics does not have"
                    .into(),
                None,
            ));
        };
        let mut table = StepTable::default();
        let mut unconverged = 0u64;
        let (start, mut triaxial) = match in_progress {
            Some(r) => {
                // the walls (imposed speeds, pressure, mass) are the checkpoint's
                table.rows = r.text;
                if let [steps, sweeps, un] = r.method[..] {
                    (table.steps, table.sweeps, unconverged) = (steps, sweeps, un);
                }
                let start = r.start.unwrap_or(cd.step);
                log.line(&format!(
                    "# stage {} \"{}\" resumed from the checkpoint at step {} ({} steps done): {}",
                    si + 1,
                    stage.name,
                    cd.step,
                    cd.step - start,
                    describe_for(stage, true)
                ));
                (start, r.triaxial)
            }
            None => {
                // triaxial: the two axial walls move inwards at a constant speed
                cd.walls.imposed = [None; 6];
                let triaxial = super::triaxial_start(stage, &cd.sbox).map(|(axis, v, t)| {
                    cd.walls.impose_inward(axis, v);
                    t
                });
                cd.set_walls(target, wall_mass);
                log.line(&format!(
                    "# stage {} \"{}\": {}",
                    si + 1,
                    stage.name,
                    describe_for(stage, true)
                ));
                (cd.step, triaxial)
            }
        };
        log.line(HEADER);
        let mut converged = !equilibrium;
        let mut stats = cd.stats(comm);
        let p_ref = |s: &Stats| target.unwrap_or(s.wall_pressure);
        log.line(&log_row(cd, &stats, p_ref(&stats), d_min, 0.0));
        let mut t_rate = Instant::now();
        let mut ci_rate = cd.timers.contact_iterations;
        loop {
            match next_step(stage, equilibrium, cd.step - start, &triaxial, &cd.sbox) {
                Next::Step => {}
                Next::Stop => break,
                Next::StopShort => {
                    converged = false;
                    break;
                }
            }
            let rep = match cd.step(comm) {
                Ok(r) => r,
                Err(e) => {
                    let file = out_dir.join("last_good.h5");
                    let st = good.state(
                        &scene.text,
                        &format!("last good state before: {e}"),
                        false,
                        comm,
                    );
                    let saved = write(&file, &st).ok().map(|_| file.display().to_string());
                    return Err(RunError::Cd(e, saved));
                }
            };
            table.push(cd.step, cd.time, &rep);
            if !rep.solve.converged {
                unconverged += 1;
                if unconverged <= WARN_STEPS {
                    log.line(&format!(
                        "# WARNING: step {}: the solver did not converge in {} sweeps (residual {:.3e}, change {:.3e}, tolerance {:.1e}){}",
                        cd.step,
                        rep.solve.sweeps,
                        rep.solve.residual,
                        rep.solve.change,
                        cd.params.solver.tolerance,
                        if unconverged == WARN_STEPS { "; further ones are counted at the end of the stage" } else { "" }
                    ));
                }
            }
            let done = cd.step - start;
            let mut checked = false;
            if equilibrium && done % stage.check_every == 0 {
                stats = cd.stats(comm);
                checked = true;
                let ke = ke_ratio(&stats, p_ref(&stats), cd.sbox.volume());
                if rep.solve.converged && criteria_hold(stage, &stats, ke, |p| cd.stress_error(p)) {
                    converged = true;
                }
            }
            let finished = converged && equilibrium;
            if cd.step % scene.output.log_every == 0 || finished {
                if !checked {
                    stats = cd.stats(comm);
                }
                let el = t_rate.elapsed().as_secs_f64();
                let mut ci = [cd.timers.contact_iterations - ci_rate];
                comm.sum_u64(&mut ci);
                let rate = if el > 0.0 { ci[0] as f64 / el } else { 0.0 };
                log.line(&log_row(cd, &stats, p_ref(&stats), d_min, rate));
                t_rate = Instant::now();
                ci_rate = cd.timers.contact_iterations;
                good.clone_from(cd);
                if let Some(t) = &mut triaxial {
                    t.record(cd.step, cd.time, &cd.walls.stresses(&cd.sbox), &cd.sbox);
                }
            }
            if scene.output.save_every > 0 && cd.step % scene.output.save_every == 0 {
                save(
                    cd,
                    scene,
                    comm,
                    &out_dir.join(format!("state-{:010}.h5", cd.step)),
                    &stage.name,
                    all_converged && converged,
                    write,
                )?;
            }
            if finished {
                break;
            }
            let due = ck.after_step(cd.step, comm);
            if due != Due::No {
                let progress = Progress {
                    method: vec![table.steps, table.sweeps, unconverged],
                    text: table.rows.clone(),
                    ..Progress::during(si, start, all_converged, last_pressure, &triaxial, &reports)
                };
                write_checkpoint(cd, scene, comm, ck, &progress, &stage.name, all_converged)?;
                stop_if(due, cd.step, ck, log)?;
            }
        }
        let stats = cd.stats(comm);
        if cd.step > start && !cd.last.solve.converged {
            converged = false;
        }
        write_on_root(
            comm,
            &out_dir.join(format!("cd-steps-{}.csv", si + 1)),
            |f| table.write(f),
        )?;
        if let Some(mut t) = triaxial.take() {
            t.record(cd.step, cd.time, &cd.walls.stresses(&cd.sbox), &cd.sbox);
            finish_triaxial(&t, si, &stage.name, log, comm, out_dir)?;
            cd.walls.imposed = [None; 6];
        }
        let steps = cd.step - start;
        log.line(&format!(
            "# stage {} \"{}\": {} of {} steps converged within {} sweeps (tolerance {:.1e}); {:.1} sweeps per step on average; table cd-steps-{}.csv",
            si + 1,
            stage.name,
            steps - unconverged,
            steps,
            cd.params.solver.max_sweeps,
            cd.params.solver.tolerance,
            table.sweeps as f64 / table.steps.max(1) as f64,
            si + 1
        ));
        if !converged {
            all_converged = false;
            log.line(&format!(
                "# WARNING: stage {} \"{}\" NOT CONVERGED after {} steps: last step's solve {}, unbalanced {:.3e} (max {:.1e}), ke/(pV) {:.3e} (max {:.1e}){}",
                si + 1,
                stage.name,
                steps,
                if cd.last.solve.converged { "converged" } else { "did not converge" },
                stats.unbalanced,
                stage.max_unbalanced,
                ke_ratio(&stats, p_ref(&stats), cd.sbox.volume()),
                stage.max_ke_ratio,
                unconverged_detail(stage, |p| cd.stress_error(p))
            ));
        }
        let seconds = t0.elapsed().as_secs_f64();
        log.line(&format!(
            "# stage {} \"{}\" {} after {} steps, {:.2} s: solid fraction {:.5}, wall pressure {:.6e} Pa, virial pressure {:.6e} Pa, z {:.4}, largest interpenetration {:.3e} d_min",
            si + 1,
            stage.name,
            if converged { if equilibrium { "converged" } else { "done" } } else { "stopped" },
            steps,
            seconds,
            stats.solid_fraction,
            stats.wall_pressure,
            stats.virial_pressure,
            stats.coordination,
            cd.last.max_overlap / d_min
        ));
        if scene.output.save_stages {
            save(
                cd,
                scene,
                comm,
                &out_dir.join(format!("stage-{}.h5", si + 1)),
                &stage.name,
                all_converged,
                write,
            )?;
        }
        reports.push(StageReport {
            name: stage.name.clone(),
            steps,
            converged,
            seconds,
            stats,
        });
        stage_end(
            cd,
            ck,
            log,
            Progress::after(si, &reports, last_pressure, all_converged),
        )?;
    }
    let last = super::last_stage_name(scene);
    save(
        cd,
        scene,
        comm,
        &out_dir.join("final.h5"),
        &last,
        all_converged,
        write,
    )?;
    Ok(reports)
}
