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

use super::method::{Method, StageRecord, Terms};
use super::{write_on_root, Log, RunError};
use crate::cd::step::{Cd, CdState, StepReport};
use crate::config::{Scene, Stage};
use crate::domain::{Comm, SimBox};
use crate::io::h5::{State, Table};
use crate::system::{Stats, StepError};
use crate::walls::Walls;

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

fn log_row(cd: &Cd, s: &Stats, p_ref: f64, rate: f64) -> String {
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
        r.max_overlap / cd.d_min,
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

/// The record of a CD stage: a row per step (`cd-steps-<k>.csv`), the steps and sweeps, and
/// the steps whose solve did not converge.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepTable {
    rows: String,
    steps: u64,
    sweeps: u64,
    unconverged: u64,
}

impl StepTable {
    const HEADER: &'static str =
        "step,time,sweeps,converged,residual,change,contacts,active,max_overlap,stress_x,stress_y,stress_z,substeps,detections\n";

    /// A step's row; `stress`: each axis's wall stress (the mean of its two walls), Pa.
    fn push(&mut self, step: u64, time: f64, r: &StepReport, stress: [f64; 3]) {
        self.steps += 1;
        self.sweeps += r.solve.sweeps as u64;
        self.rows.push_str(&format!(
            "{step},{time:e},{},{},{:e},{:e},{},{},{:e},{:e},{:e},{:e},{},{}\n",
            r.solve.sweeps,
            r.solve.converged as u8,
            r.solve.residual,
            r.solve.change,
            r.contacts,
            r.active,
            r.max_overlap,
            stress[0],
            stress[1],
            stress[2],
            r.substeps,
            r.detections
        ));
    }

    /// The steps that were redone in shorter steps (see [`Cd::max_halvings`]).
    fn halved(&self) -> usize {
        self.rows
            .lines()
            .filter(|l| l.split(',').nth(12).is_some_and(|f| f != "1"))
            .count()
    }

    /// The steps that were detected again (see [`Cd::max_redetections`]).
    fn redetected(&self) -> usize {
        self.rows
            .lines()
            .filter(|l| l.split(',').nth(13).is_some_and(|f| f != "1"))
            .count()
    }

    /// The largest interpenetration of the stage's steps, m, and its step (0: no step).
    fn largest_overlap(&self) -> (f64, u64) {
        self.rows
            .lines()
            .filter_map(|l| {
                let mut f = l.split(',');
                let step = f.next()?.parse().ok()?;
                Some((f.nth(7)?.parse().ok()?, step))
            })
            .fold((0.0, 0), |a, b| if b.0 > a.0 { b } else { a })
    }

    fn write(&self, path: &Path) -> Result<(), String> {
        let tmp = path.with_extension("csv.partial");
        std::fs::write(&tmp, format!("{}{}", Self::HEADER, self.rows))
            .and_then(|_| std::fs::rename(&tmp, path))
            .map_err(|e| format!("{}: {e}", path.display()))
    }
}

impl StageRecord for StepTable {
    fn words(&self) -> Vec<u64> {
        let mut w = vec![self.steps, self.sweeps, self.unconverged];
        w.extend(super::checkpoint::text_words(&self.rows));
        w
    }

    fn from_words(w: &[u64]) -> Result<Self, String> {
        if w.len() < 4 {
            return Err(format!("a CD stage record of {} words", w.len()));
        }
        Ok(StepTable {
            steps: w[0],
            sweeps: w[1],
            unconverged: w[2],
            rows: super::checkpoint::words_text(&w[3..])?,
        })
    }
}

impl Method for Cd {
    const NAME: &'static str = "cd";
    const POLL: u64 = 1;
    const TERMS: Terms = Terms {
        walls: "stress-controlled rigid walls",
        ke_ratio: "ke/(pV)",
    };
    type Record = StepTable;
    type Snapshot = CdState;

    /// Shares the particles out; the smallest diameter for the log.
    fn begin(&mut self, _: &Scene, comm: &dyn Comm, _: &mut Log, _: bool) -> Result<(), RunError> {
        self.distribute(comm);
        self.d_min = smallest_diameter(self, comm);
        Ok(())
    }

    fn steps(&self) -> u64 {
        self.step
    }

    fn time(&self) -> f64 {
        self.time
    }

    fn sbox(&self) -> &SimBox {
        &self.sbox
    }

    fn walls(&self) -> &Walls {
        &self.walls
    }

    fn walls_mut(&mut self) -> &mut Walls {
        &mut self.walls
    }

    fn start_walls(&mut self, target: Option<f64>) {
        self.set_walls(target, self.wall_mass);
    }

    /// The step, into the table; a step whose solve hit the sweep cap is logged (the first
    /// ten of a stage).
    fn step(
        &mut self,
        comm: &dyn Comm,
        table: &mut StepTable,
        log: &mut Log,
    ) -> Result<(), StepError> {
        let rep = Cd::step(self, comm)?;
        let s = self.walls.stresses(&self.sbox);
        let axes = [0, 1, 2].map(|k| 0.5 * (s[2 * k] + s[2 * k + 1]));
        table.push(self.step, self.time, &rep, axes);
        // (the steps halved for their rotations only are counted at the end of the run)
        if rep.substeps > 1 + rep.turned {
            log.line(&format!(
                "# step {}: a solve reached the sweep cap; the step was redone as {} steps of dt / 2 or shorter, {} sweeps in all",
                self.step, rep.substeps, rep.solve.sweeps
            ));
        }
        if !rep.solve.converged {
            table.unconverged += 1;
            if table.unconverged <= WARN_STEPS {
                log.line(&format!(
                    "# WARNING: step {}: the solver did not converge in {} sweeps (residual {:.3e}, change {:.3e}, tolerance {:.1e}){}",
                    self.step,
                    rep.solve.sweeps,
                    rep.solve.residual,
                    rep.solve.change,
                    self.params.solver.tolerance,
                    if table.unconverged == WARN_STEPS { "; further ones are counted at the end of the stage" } else { "" }
                ));
            }
        }
        Ok(())
    }

    fn stats(&mut self, comm: &dyn Comm) -> Stats {
        Cd::stats(self, comm)
    }

    /// Kinetic energy over `p V`, p the walls' target or, with fixed walls, their stress.
    fn ke_ratio(&self, stats: &Stats, target: Option<f64>) -> f64 {
        ke_ratio(
            stats,
            target.unwrap_or(stats.wall_pressure),
            self.sbox.volume(),
        )
    }

    fn step_converged(&self) -> bool {
        self.last.solve.converged
    }

    fn header(&self) -> String {
        HEADER.to_string()
    }

    fn row(&self, stats: &Stats, target: Option<f64>, rate: f64) -> String {
        log_row(self, stats, target.unwrap_or(stats.wall_pressure), rate)
    }

    /// Contact-iterations.
    fn work(&self) -> u64 {
        self.timers.contact_iterations
    }

    /// Contact-iterations per second, summed over the ranks.
    fn rate(&self, work: u64, _: &Stats, seconds: f64, comm: &dyn Comm) -> f64 {
        let mut ci = [work];
        comm.sum_u64(&mut ci);
        if seconds > 0.0 {
            ci[0] as f64 / seconds
        } else {
            0.0
        }
    }

    fn state(&mut self, scene: &Scene, stage: &str, converged: bool, comm: &dyn Comm) -> State {
        Cd::state(self, &scene.text, stage, converged, comm)
    }

    fn snapshot(&self) -> CdState {
        self.save_state()
    }

    fn snapshot_into(&self, s: &mut CdState) {
        self.save_state_into(s);
    }

    fn snapshot_state(
        &mut self,
        s: &mut CdState,
        scene: &Scene,
        stage: &str,
        comm: &dyn Comm,
    ) -> State {
        self.swap_state(s);
        let st = Cd::state(self, &scene.text, stage, false, comm);
        self.swap_state(s);
        st
    }

    fn checkpoint_tables(&mut self, comm: &dyn Comm) -> Vec<Table> {
        Cd::checkpoint_tables(self, comm)
    }

    fn wet(&mut self, _: &Scene, _: &dyn Comm, _: &mut Log) -> Result<(), RunError> {
        Err(RunError::Io(
            "a \"wet\" stage needs capillary cohesion, which contact dynamics does not have".into(),
        ))
    }

    /// The table `cd-steps-<k>.csv` and its summary line.
    fn stage_done(
        &mut self,
        table: &StepTable,
        si: usize,
        stage: &Stage,
        comm: &dyn Comm,
        log: &mut Log,
        out_dir: &Path,
    ) -> Result<(), RunError> {
        write_on_root(
            comm,
            &out_dir.join(format!("cd-steps-{}.csv", si + 1)),
            |f| table.write(f),
        )?;
        log.line(&format!(
            "# stage {} \"{}\": {} of {} steps converged within {} sweeps (tolerance {:.1e}), {} of them in shorter steps, {} detected again (a body faster than the alert allowed for); {:.1} sweeps per step on average; table cd-steps-{}.csv",
            si + 1,
            stage.name,
            table.steps - table.unconverged,
            table.steps,
            self.params.solver.max_sweeps,
            self.params.solver.tolerance,
            table.halved(),
            table.redetected(),
            table.sweeps as f64 / table.steps.max(1) as f64,
            si + 1
        ));
        Ok(())
    }

    /// A step's interpenetration beyond `cd.max_interpenetration`.
    fn stage_failure(&self, table: &StepTable) -> Option<String> {
        let (x, step) = table.largest_overlap();
        (x > self.max_interpenetration * self.d_min).then(|| {
            format!(
                "the largest interpenetration reached {:.3e} d_min at step {step}, beyond cd.max_interpenetration = {:.1e}",
                x / self.d_min,
                self.max_interpenetration
            )
        })
    }

    fn unconverged(&self) -> (&'static str, String) {
        (
            "",
            format!(
                "last step's solve {}, ",
                if self.last.solve.converged {
                    "converged"
                } else {
                    "did not converge"
                }
            ),
        )
    }

    fn closing_detail(&self) -> String {
        format!(
            ", largest interpenetration {:.3e} d_min",
            self.last.max_overlap / self.d_min
        )
    }
}
