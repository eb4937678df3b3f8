//! The protocol: an ordered list of stages (compaction, relaxation, fixed-length runs),
//! each with its equilibrium test, its log lines and its state file.

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use crate::config::{Scene, Stage, StageKind, WallMode};
use crate::domain::{wall_id, Comm};
use crate::exact::ExactSum;
use crate::io::h5::{ContactRows, Meta, ParticleRows, State, WetMeta};
use crate::laws::{CohesionLaw, LiquidLaw, NormalLaw, TangentialLaw};
use crate::md::{Md, Stats, StepError};

pub mod cd;
pub mod checkpoint;

use checkpoint::{Checkpointer, Due, Progress};

/// Writes a state file (collective); given by the application so that the protocol does
/// not know about MPI.
pub type WriteFn<'a> = dyn Fn(&Path, &State) -> Result<(), String> + 'a;

/// Where the protocol sends its lines: rank 0 prints, the others are silent.
pub struct Log<'a> {
    /// Sink (stdout plus log file on rank 0; `None` elsewhere).
    pub out: Option<&'a mut dyn Write>,
}

impl Log<'_> {
    /// The log's first lines: version, input file and title.
    pub fn head(&mut self, scene: &Scene) {
        self.line(&format!(
            "# granmpi {} — {}",
            env!("CARGO_PKG_VERSION"),
            scene.path.display()
        ));
        if !scene.title.is_empty() {
            self.line(&format!("# {}", scene.title));
        }
    }

    /// One line.
    pub fn line(&mut self, s: &str) {
        if let Some(o) = self.out.as_mut() {
            let _ = writeln!(o, "{s}");
            let _ = o.flush();
        }
    }
}

/// How one stage ended.
#[derive(Debug, Clone, PartialEq)]
pub struct StageReport {
    /// Stage name.
    pub name: String,
    /// Steps taken.
    pub steps: u64,
    /// Whether its criteria held (always true for a run stage).
    pub converged: bool,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Statistics at the end.
    pub stats: Stats,
}

/// A run that could not finish.
#[derive(Debug)]
pub enum RunError {
    /// A step failed; the last good state was written to the named file (if any).
    Step(StepError, Option<String>),
    /// A contact-dynamics step failed (the message), the last good state as above.
    Cd(String, Option<String>),
    /// An output file could not be written.
    Io(String),
    /// A signal stopped the run after the step, the checkpoint written to the file.
    Stopped {
        /// The signal's number.
        signal: usize,
        /// The last step taken.
        step: u64,
        /// The checkpoint.
        file: String,
    },
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunError::Step(e, Some(file)) => write!(f, "{e}; the last good state is in {file}"),
            RunError::Step(e, None) => write!(f, "{e}"),
            RunError::Cd(e, Some(file)) => write!(f, "{e}; the last good state is in {file}"),
            RunError::Cd(e, None) => write!(f, "{e}"),
            RunError::Io(m) => write!(f, "{m}"),
            RunError::Stopped { signal, step, file } => write!(
                f,
                "stopped by {} after step {step}; the checkpoint is {file}",
                checkpoint::signal_name(*signal)
            ),
        }
    }
}

/// The log's column header.
pub const HEADER: &str = "      step         time    solid_frac     p_wall(Pa)      z       ke(J)  ke_tr/elastic   unbalanced   Mpart-steps/s  imbalance";

/// The extra columns of a wet scene: bond coordination, compressive and tensile bonds
/// apart, and the total liquid (bridges plus held).
pub const WET_HEADER: &str = "  z_comp  z_tens      liquid(m3)";

fn log_row(md_step: u64, time: f64, s: &Stats, rate: f64, imbalance: f64, wet: bool) -> String {
    let mut row = format!(
        "{md_step:>10} {time:>12.6e} {:>13.6} {:>14.6e} {:>6.3} {:>11.4e} {:>13.4e} {:>12.4e} {:>15.3} {imbalance:>10.3}",
        s.solid_fraction,
        s.wall_pressure,
        s.coordination,
        s.ke,
        s.ke_ratio(),
        s.unbalanced,
        rate / 1e6
    );
    if wet {
        let (zc, zt) = s.bond_coordination();
        row.push_str(&format!(
            " {zc:>7.3} {zt:>7.3} {:>15.9e}",
            s.liquid_volume()
        ));
    }
    row
}

/// Reference quantities of a wet scene: (f0 = κ R_max, p0 = f0 / <d>²).
pub fn wet_references<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    md: &Md<N, T, C>,
    mean_d: f64,
) -> (f64, f64) {
    let f0 = md.cohesion.kappa() * md.rmax();
    (f0, f0 / (mean_d * mean_d))
}

/// The mean diameter of all particles (collective).
pub fn mean_diameter<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    md: &Md<N, T, C>,
    comm: &dyn Comm,
) -> f64 {
    let n = md.n_own();
    let mut acc = [ExactSum::new()];
    for &r in &md.p.radius[..n] {
        acc[0].add(2.0 * r);
    }
    comm.sum_exact(&mut acc);
    let mut c = [n as u64];
    comm.sum_u64(&mut c);
    acc[0].value() / c[0].max(1) as f64
}

/// The liquid volume of a wet scene: water content × solid mass / liquid density (collective).
pub fn liquid_volume<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    md: &Md<N, T, C>,
    wet: &crate::config::Wet,
    comm: &dyn Comm,
) -> f64 {
    let mut acc = [ExactSum::new()];
    for &m in &md.p.mass[..md.n_own()] {
        acc[0].add(m);
    }
    comm.sum_exact(&mut acc);
    wet.water_content * acc[0].value() / wet.density
}

/// Builds the state-file content of this rank: its owned particles, and the contacts whose
/// first particle (the lower id) it owns, so that each contact is in one rank's rows.
pub fn state_of<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    md: &Md<N, T, C>,
    scene: &Scene,
    stage: &str,
    converged: bool,
    stats: &Stats,
    mean_d: f64,
) -> State {
    let nu = stats.solid_fraction;
    use crate::particles::stress::{scale_by_volume, Side};
    let p = &md.p;
    let n_own = md.n_own();
    let mut c = ContactRows::default();
    // rows of the pairs whose first particle is a ghost: for the stress of the second only
    let mut ghost_rows = ContactRows::default();
    let mut pair_row: Vec<Option<(bool, usize)>> = vec![None; md.pairs.a.len()];
    let mut wall_row: Vec<Option<usize>> = vec![None; md.wl.p.len()];
    let quantum = md.cohesion.liquid().quantum();
    for k in 0..md.pairs.a.len() {
        let (n, _, gap) = md.pair_geometry(k);
        // a contact, or with cohesion any interacting pair (bridges across a gap too)
        if C::ACTIVE {
            if !md.pairs.touch[k] {
                continue;
            }
        } else if gap >= 0.0 {
            continue;
        }
        let (a, b) = (md.pairs.a[k] as usize, md.pairs.b[k] as usize);
        let f = md.pairs.out[k].f;
        let fnm = -f.dot(&n);
        let ft = f + n * fnm;
        let point = md.sbox.wrap(&(p.x[a] + n * (p.radius[a] + 0.5 * gap)));
        let rows = if a < n_own { &mut c } else { &mut ghost_rows };
        rows.i.push(p.id[a]);
        rows.j.push(p.id[b]);
        rows.point.push(point.into());
        rows.normal.push(n.into());
        rows.fnormal.push(fnm);
        rows.ft.push(ft.into());
        rows.gap.push(gap);
        rows.history
            .push(T::history_vector(&md.pairs.hist[k].t).into());
        if C::ACTIVE {
            let h = &md.pairs.hist[k].c;
            rows.volume.push(crate::md::liquid::quanta::<C>(h) as f64 * quantum);
            rows.bonded.push(C::bonded(h) as u8);
        }
        pair_row[k] = Some((a >= n_own, rows.i.len() - 1));
    }
    for k in 0..md.wl.p.len() {
        let gap = md.wall_gap(k);
        if gap >= 0.0 {
            continue;
        }
        let i = md.wl.p[k] as usize;
        let w = md.wl.wall[k] as usize;
        let n = crate::walls::Walls::normal(w);
        let f = md.wl.force[k];
        let fnm = md.wl.fnormal[k];
        let ft = f + n * fnm;
        c.i.push(p.id[i]);
        c.j.push(wall_id(w));
        c.point.push(
            md.sbox
                .wrap(&(p.x[i] + n * (p.radius[i] + 0.5 * gap)))
                .into(),
        );
        c.normal.push(n.into());
        c.fnormal.push(fnm);
        c.ft.push(ft.into());
        c.gap.push(gap);
        c.history.push(T::history_vector(&md.wl.hist[k]).into());
        if C::ACTIVE {
            // walls are dry
            c.volume.push(0.0);
            c.bonded.push(0);
        }
        wall_row[k] = Some(c.i.len() - 1);
    }
    // Each particle sums its contacts in the order of its forces (pairs as the lower id by
    // partner id, then as the higher id by partner id, then walls): the same bits on any
    // number of ranks.
    let mut stress = vec![[0.0f64; 9]; n_own];
    let (start, entries) = (&md.gather.start, &md.gather.entries);
    for (i, s) in stress.iter_mut().enumerate() {
        let r = p.radius[i];
        let own = &pair_row[md.pairs.a_start[i] as usize..md.pairs.a_start[i + 1] as usize];
        for (_, row) in own.iter().flatten() {
            c.add_to_stress(*row, s, r, Side::I);
        }
        for &e in &entries[start[i] as usize..start[i + 1] as usize] {
            let k = (e >> 2) as usize;
            if e & 3 == crate::neighbor::AS_B {
                if let Some((ghost, row)) = pair_row[k] {
                    (if ghost { &ghost_rows } else { &c }).add_to_stress(row, s, r, Side::J);
                }
            } else if let Some(row) = wall_row[k] {
                c.add_to_stress(row, s, r, Side::I);
            }
        }
        scale_by_volume(s, r, nu);
    }
    let liquid = if C::ACTIVE {
        p.film[..n_own]
            .iter()
            .map(|&q| q as f64 * quantum)
            .collect()
    } else {
        Vec::new()
    };
    let particles = ParticleRows::owned(p, n_own, &md.sbox, stress, liquid);
    let wet = C::ACTIVE.then(|| {
        let (f0, p0) = wet_references(md, mean_d);
        WetMeta {
            kappa: md.cohesion.kappa(),
            f0,
            p0,
            liquid_volume: md.liquid.volume,
            liquid_bridges: stats.liquid_bridges as f64 * quantum,
            liquid_held: stats.liquid_held as f64 * quantum,
            distributed: md.cohesion.liquid().started(),
        }
    });
    State {
        meta: Meta {
            version: env!("CARGO_PKG_VERSION").to_string(),
            input: scene.text.clone(),
            method: "md".into(),
            stage: stage.into(),
            step: md.step,
            time: md.time,
            solid_fraction: nu,
            box_lo: md.sbox.lo.into(),
            box_hi: md.sbox.hi.into(),
            periodic: md.sbox.periodic,
            converged,
            wet,
        },
        particles,
        contacts: c,
        particle_rank: Vec::new(),
    }
}

/// Writes an MD checkpoint: the state and the system's and the protocol's tables.
#[allow(clippy::too_many_arguments)]
fn write_checkpoint<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    md: &mut Md<N, T, C>,
    scene: &Scene,
    comm: &dyn Comm,
    ck: &mut Checkpointer,
    progress: &Progress,
    stage: &str,
    converged: bool,
    mean_d: f64,
) -> Result<(), RunError> {
    let t = Instant::now();
    let stats = md.stats(comm);
    let st = state_of(md, scene, stage, converged, &stats, mean_d);
    let root = comm.rank() == 0;
    let mut tables = md.checkpoint_tables(root);
    tables.extend(progress.tables(root, "md"));
    let r = ck.write_now(&st, &tables, comm).map_err(RunError::Io);
    md.timers.output += t.elapsed();
    r
}

/// After a checkpoint asked for by `due`: the run stops if a signal asked for it.
pub(crate) fn stop_if(
    due: Due,
    step: u64,
    ck: &Checkpointer,
    log: &mut Log,
) -> Result<(), RunError> {
    if let Due::Stop(signal) = due {
        let e = RunError::Stopped {
            signal,
            step,
            file: ck.path.display().to_string(),
        };
        log.line(&format!("# {e}"));
        return Err(e);
    }
    Ok(())
}

/// Runs every stage of the scene on `md`, writing state files into `out_dir` and
/// checkpoints by `ck`; `resume`: continues from a checkpoint's progress.
#[allow(clippy::too_many_arguments)]
pub fn run<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    md: &mut Md<N, T, C>,
    scene: &Scene,
    comm: &dyn Comm,
    out_dir: &Path,
    write: &WriteFn,
    log: &mut Log,
    ck: &mut Checkpointer,
    resume: Option<Progress>,
) -> Result<Vec<StageReport>, RunError> {
    let resumed = resume.is_some();
    let mut resume = resume;
    let checkpoint::Start {
        first,
        mut reports,
        mut last_pressure,
        mut all_converged,
    } = checkpoint::Start::of(&mut resume);
    let mut good = md.clone();
    let mean_d = mean_diameter(md, comm);
    let wet = C::ACTIVE;
    if wet && !resumed && !scene.stages.iter().any(|s| s.kind == StageKind::Wet) {
        // a wet scene without a "wet" stage is wet from the start
        wet_now(md, scene, comm, log, mean_d)?;
        good.clone_from(md);
    }
    // the state at the end of stage si, unless the output says not to save stages
    let save_stage = |md: &mut Md<N, T, C>, si: usize, name: &str, converged: bool| {
        if !scene.output.save_stages {
            return Ok(());
        }
        let path = out_dir.join(format!("stage-{}.h5", si + 1));
        save(md, scene, comm, &path, name, converged, write, mean_d)
    };
    let header = if wet {
        format!("{HEADER}{WET_HEADER}")
    } else {
        HEADER.to_string()
    };
    // the checkpoint at the end of stage si (and the stop a signal asks for)
    let stage_end = |md: &mut Md<N, T, C>,
                     ck: &mut Checkpointer,
                     log: &mut Log,
                     progress: Progress|
     -> Result<(), RunError> {
        let (step, name) = (md.step, &scene.stages[progress.stage - 1].name);
        checkpoint::at_stage_end(ck, comm, log, step, progress, |ck, p| {
            write_checkpoint(md, scene, comm, ck, p, name, p.all_converged, mean_d)
        })
    };
    for (si, stage) in scene.stages.iter().enumerate().skip(first) {
        let t0 = Instant::now();
        // a stage in progress at the checkpoint goes on from where it was
        let in_progress = resume.take().and_then(|r| r.start.map(|s| (s, r.triaxial)));
        let (target, equilibrium) = match walls_of_stage(&stage.kind, &mut last_pressure) {
            Some(x) => x,
            None => {
                log.line(&format!(
                    "# stage {} \"{}\": {}",
                    si + 1,
                    stage.name,
                    describe(stage)
                ));
                wet_now(md, scene, comm, log, mean_d)?;
                good.clone_from(md);
                save_stage(md, si, &stage.name, all_converged)?;
                reports.push(StageReport {
                    name: stage.name.clone(),
                    steps: 0,
                    converged: true,
                    seconds: t0.elapsed().as_secs_f64(),
                    stats: md.stats(comm),
                });
                stage_end(
                    md,
                    ck,
                    log,
                    Progress::after(si, &reports, last_pressure, all_converged),
                )?;
                continue;
            }
        };
        md.walls.target = target;
        let (start, mut triaxial) = match in_progress {
            Some((start, triaxial)) => {
                // the walls' imposed speeds and servo state are the checkpoint's
                log.line(&format!(
                    "# stage {} \"{}\" resumed from the checkpoint at step {} ({} steps done): {}",
                    si + 1,
                    stage.name,
                    md.step,
                    md.step - start,
                    describe(stage)
                ));
                (start, triaxial)
            }
            None => {
                let t = start_stage(md, stage);
                log.line(&format!(
                    "# stage {} \"{}\": {}",
                    si + 1,
                    stage.name,
                    describe(stage)
                ));
                (md.step, t)
            }
        };
        log.line(&header);
        let mut converged = !equilibrium;
        let mut last_stats = md.stats(comm);
        let mut t_rate = Instant::now();
        let mut rate_steps = 0u64;
        log.line(&log_row(
            md.step,
            md.time,
            &last_stats,
            0.0,
            md.imbalance,
            wet,
        ));
        loop {
            match next_step(stage, equilibrium, md.step - start, &triaxial, &md.sbox) {
                Next::Step => {}
                Next::Stop => break,
                Next::StopShort => {
                    converged = false;
                    break;
                }
            }
            if let Err(e) = md.step(comm) {
                let file = out_dir.join("last_good.h5");
                let gs = good.stats(comm);
                // the reason the lowest rank that failed gives (the others only know that
                // another rank did): the same text in the file on every rank
                let from = comm
                    .first_rank_with(!matches!(e, crate::md::StepError::Remote))
                    .unwrap_or(0);
                let why = comm.text_from(&e.to_string(), from);
                let st = state_of(
                    &good,
                    scene,
                    &format!("last good state before: {why}"),
                    false,
                    &gs,
                    mean_d,
                );
                let saved = write(&file, &st).ok().map(|_| file.display().to_string());
                return Err(RunError::Step(e, saved));
            }
            rate_steps += 1;
            let done = md.step - start;
            let mut checked = false;
            if equilibrium && done % stage.check_every == 0 {
                last_stats = md.stats(comm);
                checked = true;
                if criteria_hold(stage, &last_stats, last_stats.ke_ratio(), |p| {
                    md.walls.stress_error(&md.sbox, p)
                }) {
                    converged = true;
                }
            }
            let finished = converged && equilibrium;
            if md.step % scene.output.log_every == 0 || finished {
                if !checked {
                    last_stats = md.stats(comm);
                }
                let el = t_rate.elapsed().as_secs_f64();
                let rate = if el > 0.0 {
                    (rate_steps * last_stats.n) as f64 / el
                } else {
                    0.0
                };
                log.line(&log_row(
                    md.step,
                    md.time,
                    &last_stats,
                    rate,
                    md.imbalance,
                    wet,
                ));
                t_rate = Instant::now();
                rate_steps = 0;
                good.clone_from(md);
                if let Some(t) = &mut triaxial {
                    t.record(
                        md.step,
                        md.time,
                        &md.walls.stresses(&md.sbox),
                        &md.sbox,
                    );
                }
            }
            if scene.output.save_every > 0 && md.step % scene.output.save_every == 0 {
                save(
                    md,
                    scene,
                    comm,
                    &out_dir.join(format!("state-{:010}.h5", md.step)),
                    &stage.name,
                    all_converged && converged,
                    write,
                    mean_d,
                )?;
            }
            if finished {
                break;
            }
            let due = ck.after_step(md.step, comm);
            if due != Due::No {
                let progress =
                    Progress::during(si, start, all_converged, last_pressure, &triaxial, &reports);
                write_checkpoint(
                    md,
                    scene,
                    comm,
                    ck,
                    &progress,
                    &stage.name,
                    all_converged,
                    mean_d,
                )?;
                stop_if(due, md.step, ck, log)?;
            }
        }
        let stats = md.stats(comm);
        if let Some(mut t) = triaxial.take() {
            md.walls.imposed = [None; 6];
            t.record(
                md.step,
                md.time,
                &md.walls.stresses(&md.sbox),
                &md.sbox,
            );
            finish_triaxial(&t, si, &stage.name, log, comm, out_dir)?;
        }
        if !converged {
            all_converged = false;
            log.line(&format!(
                "# WARNING: stage {} \"{}\" NOT CONVERGED after {} steps (max_steps): unbalanced {:.3e} (max {:.1e}), ke/elastic {:.3e} (max {:.1e}){}",
                si + 1,
                stage.name,
                md.step - start,
                stats.unbalanced,
                stage.max_unbalanced,
                stats.ke_ratio(),
                stage.max_ke_ratio,
                unconverged_detail(stage, |p| md.walls.stress_error(&md.sbox, p))
            ));
        }
        let seconds = t0.elapsed().as_secs_f64();
        log.line(&format!(
            "# stage {} \"{}\" {} after {} steps, {:.2} s: solid fraction {:.5}, wall pressure {:.6e} Pa, virial pressure {:.6e} Pa, z {:.4}",
            si + 1,
            stage.name,
            if converged { if equilibrium { "converged" } else { "done" } } else { "stopped" },
            md.step - start,
            seconds,
            stats.solid_fraction,
            stats.wall_pressure,
            stats.virial_pressure,
            stats.coordination
        ));
        save_stage(md, si, &stage.name, all_converged)?;
        if wet {
            let (zc, zt) = stats.bond_coordination();
            log.line(&format!(
                "# stage {} \"{}\": bonds per particle {:.4} compressive + {:.4} tensile = {:.4}; liquid {:.12e} m3, of which held by particles {:.3e} m3",
                si + 1,
                stage.name,
                zc,
                zt,
                zc + zt,
                stats.liquid_volume(),
                stats.liquid_held as f64 * stats.quantum
            ));
        }
        reports.push(StageReport {
            name: stage.name.clone(),
            steps: md.step - start,
            converged,
            seconds,
            stats,
        });
        stage_end(
            md,
            ck,
            log,
            Progress::after(si, &reports, last_pressure, all_converged),
        )?;
    }
    let last = last_stage_name(scene);
    save(
        md,
        scene,
        comm,
        &out_dir.join("final.h5"),
        &last,
        all_converged,
        write,
        mean_d,
    )?;
    Ok(reports)
}

/// What a stepping stage sets up when it starts: a triaxial stage's axial walls move
/// inwards at a constant speed (its record returned), and the servo takes the stage's target.
fn start_stage<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    md: &mut Md<N, T, C>,
    stage: &Stage,
) -> Option<Triaxial> {
    let triaxial = triaxial_start(stage, &md.sbox).map(|(axis, v, t)| {
        md.walls.impose_inward(axis, v);
        t
    });
    md.walls.update_servo(&md.sbox, md.dt);
    triaxial
}

/// A triaxial stage's start: its axis, the inward speed of each axial wall (half the strain
/// rate times the length along the axis), and its record from `sbox`.
pub(crate) fn triaxial_start(
    stage: &Stage,
    sbox: &crate::domain::SimBox,
) -> Option<(usize, f64, Triaxial)> {
    match &stage.kind {
        StageKind::Triaxial {
            axis,
            strain_rate,
            strain,
            ..
        } => Some((
            *axis,
            strain_rate * 0.5 * sbox.len()[*axis],
            Triaxial::new(*axis, *strain, sbox),
        )),
        _ => None,
    }
}

/// The walls of a stepping stage: the pressure the moving walls hold (None: fixed) and
/// whether the stage runs to equilibrium; `last` is the pressure of the stages before,
/// updated. None for a "wet" stage (no steps).
pub(crate) fn walls_of_stage(
    kind: &StageKind,
    last: &mut Option<f64>,
) -> Option<(Option<f64>, bool)> {
    let mut held = |walls: &WallMode, pressure: &Option<f64>| {
        if let Some(p) = pressure {
            *last = Some(*p);
        }
        if *walls == WallMode::Servo {
            *last
        } else {
            None
        }
    };
    Some(match kind {
        StageKind::Compaction { pressure, .. } => {
            *last = Some(*pressure);
            (Some(*pressure), true)
        }
        StageKind::Relaxation { walls, pressure } => (held(walls, pressure), true),
        StageKind::Run {
            walls, pressure, ..
        } => (held(walls, pressure), false),
        StageKind::Triaxial { pressure, .. } => {
            if let Some(p) = pressure {
                *last = Some(*p);
            }
            (*last, false)
        }
        StageKind::Wet => return None,
    })
}

/// What a stepping stage does before its next step.
pub(crate) enum Next {
    /// Take it.
    Step,
    /// The stage is over (its steps done, or an equilibrium stage at its cap: its criteria
    /// say whether it converged).
    Stop,
    /// The stage stops short of its goal (a triaxial stage at its step cap).
    StopShort,
}

pub(crate) fn next_step(
    stage: &Stage,
    equilibrium: bool,
    done: u64,
    triaxial: &Option<Triaxial>,
    sbox: &crate::domain::SimBox,
) -> Next {
    match &stage.kind {
        StageKind::Run { steps, .. } if done >= *steps => return Next::Stop,
        _ if equilibrium && done >= stage.max_steps => return Next::Stop,
        StageKind::Triaxial { .. } if done >= stage.max_steps => return Next::StopShort,
        _ => {}
    }
    match triaxial {
        Some(t) if t.axial_strain(sbox) >= t.strain => Next::Stop,
        _ => Next::Step,
    }
}

/// The end of a NOT CONVERGED line: how far a compaction's walls are from its pressure
/// (`stress_error(p)`), or the strain a triaxial stage did not reach.
pub(crate) fn unconverged_detail(stage: &Stage, stress_error: impl Fn(f64) -> f64) -> String {
    match &stage.kind {
        StageKind::Compaction {
            pressure,
            tolerance,
        } => format!(
            ", wall stress error {:.3e} (max {:.1e})",
            stress_error(*pressure),
            tolerance
        ),
        StageKind::Triaxial { strain, .. } => {
            format!("; the axial strain {strain} was not reached")
        }
        _ => String::new(),
    }
}

/// Logs the last row of a triaxial stage (stage index `si`) and writes its table
/// `triaxial-<si+1>.csv` (rank 0; collective).
pub(crate) fn finish_triaxial(
    t: &Triaxial,
    si: usize,
    name: &str,
    log: &mut Log,
    comm: &dyn Comm,
    out_dir: &Path,
) -> Result<(), RunError> {
    let last = t.rows.last().copied().unwrap_or_default();
    log.line(&format!(
        "# stage {} \"{}\": axial strain {:.5}, volumetric strain {:.5}, axial stress {:.6e} Pa, lateral {:.6e} Pa, q {:.6e} Pa, q/p {:.4}; table triaxial-{}.csv",
        si + 1,
        name,
        last.axial_strain,
        last.volumetric_strain,
        last.axial_stress,
        last.lateral_stress,
        last.axial_stress - last.lateral_stress,
        last.q_over_p(),
        si + 1
    ));
    write_on_root(
        comm,
        &out_dir.join(format!("triaxial-{}.csv", si + 1)),
        |f| t.write(f),
    )
}

/// The name of the scene's last stage (the stage the final state belongs to).
pub(crate) fn last_stage_name(scene: &Scene) -> String {
    scene
        .stages
        .last()
        .map(|s| s.name.clone())
        .unwrap_or_default()
}

/// The closing table of a run: steps, seconds and outcome of each stage.
pub fn log_stage_times(log: &mut Log, reports: &[StageReport]) {
    log.line("# time per stage of the protocol:");
    for (k, r) in reports.iter().enumerate() {
        log.line(&format!(
            "#   {:>2} {:<24} {:>10} steps {:>10.2} s  {}",
            k + 1,
            r.name,
            r.steps,
            r.seconds,
            if r.converged {
                "converged"
            } else {
                "NOT CONVERGED"
            }
        ));
    }
}

/// Rank 0 writes a file; every rank learns whether it could (no rank runs on alone).
pub(crate) fn write_on_root(
    comm: &dyn Comm,
    file: &Path,
    write: impl FnOnce(&Path) -> Result<(), String>,
) -> Result<(), RunError> {
    let written = if comm.rank() == 0 {
        write(file)
    } else {
        Ok(())
    };
    if comm.all_gather(&[written.is_err() as u64])[0][0] != 0 {
        return Err(RunError::Io(written.err().unwrap_or_else(|| {
            format!("{}: rank 0 could not write it", file.display())
        })));
    }
    Ok(())
}

/// Distributes the liquid now and logs how (collective).
fn wet_now<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    md: &mut Md<N, T, C>,
    scene: &Scene,
    comm: &dyn Comm,
    log: &mut Log,
    mean_d: f64,
) -> Result<(), RunError> {
    let Some(w) = &scene.cohesion else {
        return Ok(());
    };
    let volume = liquid_volume(md, w, comm);
    let d = md
        .distribute_liquid(volume, comm)
        .map_err(|e| RunError::Step(e, None))?;
    let (f0, p0) = wet_references(md, mean_d);
    log.line(&format!(
        "# liquid: {volume:.12e} m3 (water content {}, liquid density {} kg/m3) over {} bridges ({} across a gap), in proportion to the reduced diameter; fixed point of the eligible set in {} bisection iterations, residual {:.3e}; largest rupture distance {:.4e} m; {} quanta held by particles (rounding)",
        w.water_content,
        w.density,
        d.bridges,
        d.across_gaps,
        d.iterations,
        d.residual,
        d.reach,
        d.held
    ));
    log.line(&format!(
        "# capillary law: kappa = {:.6e} N/m, f0 = kappa R_max = {f0:.6e} N, p0 = f0/<d>^2 = {p0:.6e} Pa",
        md.cohesion.kappa()
    ));
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn save<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    md: &mut Md<N, T, C>,
    scene: &Scene,
    comm: &dyn Comm,
    path: &Path,
    stage: &str,
    converged: bool,
    write: &WriteFn,
    mean_d: f64,
) -> Result<(), RunError> {
    let t = Instant::now();
    let stats = md.stats(comm);
    let st = state_of(md, scene, stage, converged, &stats, mean_d);
    let r = write(path, &st).map_err(RunError::Io);
    md.timers.output += t.elapsed();
    r
}

/// A stage's equilibrium thresholds on the statistics `s`, with the method's kinetic-energy
/// ratio `ke_ratio` and the walls' relative stress error `stress_error(p)` (compaction).
pub(crate) fn criteria_hold(
    stage: &Stage,
    s: &Stats,
    ke_ratio: f64,
    stress_error: impl Fn(f64) -> f64,
) -> bool {
    let base = s.unbalanced <= stage.max_unbalanced
        && ke_ratio <= stage.max_ke_ratio
        && stage
            .max_ke_per_particle
            .is_none_or(|m| s.ke_trans <= m * s.n as f64);
    match &stage.kind {
        StageKind::Compaction {
            pressure,
            tolerance,
        } => base && stress_error(*pressure) <= *tolerance,
        _ => base,
    }
}

fn describe(stage: &Stage) -> String {
    describe_for(stage, false)
}

/// The log's description of a stage; `cd`: in contact dynamics' terms (stress-controlled
/// rigid walls, kinetic energy over p V).
pub(crate) fn describe_for(stage: &Stage, cd: bool) -> String {
    let ke = stage
        .max_ke_per_particle
        .map(|m| format!(", ke/particle <= {m:.1e} J"))
        .unwrap_or_default();
    format!("{}{ke}", describe_kind(stage, cd))
}

fn describe_kind(stage: &Stage, cd: bool) -> String {
    let (walls_by, ke) = if cd {
        ("stress-controlled rigid walls", "ke/(pV)")
    } else {
        ("the servo walls", "ke/elastic")
    };
    match &stage.kind {
        StageKind::Compaction { pressure, tolerance } => format!(
            "compaction at {pressure} Pa by {walls_by} (every non-periodic axis) until every wall is within {tolerance} of it, unbalanced <= {:.1e}, {ke} <= {:.1e} (at most {} steps)",
            stage.max_unbalanced, stage.max_ke_ratio, stage.max_steps
        ),
        StageKind::Relaxation { walls, pressure } => format!(
            "relaxation, walls {:?}{}, until unbalanced <= {:.1e}, {ke} <= {:.1e} (at most {} steps)",
            walls,
            pressure.map(|p| format!(" at {p} Pa")).unwrap_or_default(),
            stage.max_unbalanced,
            stage.max_ke_ratio,
            stage.max_steps
        ),
        StageKind::Run {
            steps,
            walls,
            pressure,
        } => format!(
            "{steps} steps, walls {walls:?}{}",
            pressure.map(|p| format!(" at {p} Pa")).unwrap_or_default()
        ),
        StageKind::Wet => "the liquid is distributed over the pairs; bonds form from now on".into(),
        StageKind::Triaxial {
            axis,
            strain_rate,
            pressure,
            strain,
        } => format!(
            "triaxial loading along {}: the axial walls move in at a strain rate of {strain_rate} 1/s up to an axial strain of {strain}, the lateral walls hold {} (at most {} steps)",
            ["x", "y", "z"][*axis],
            pressure.map_or("the last pressure".to_string(), |p| format!("{p} Pa")),
            stage.max_steps
        ),
    }
}

/// One row of a triaxial stage's table.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TriaxialRow {
    /// Step.
    pub step: u64,
    /// Time, s.
    pub time: f64,
    /// `(L0 − L) / L0` along the axis.
    pub axial_strain: f64,
    /// `(V0 − V) / V0`.
    pub volumetric_strain: f64,
    /// Mean stress on the two axial walls, Pa.
    pub axial_stress: f64,
    /// Mean stress on the four lateral walls, Pa.
    pub lateral_stress: f64,
}

impl TriaxialRow {
    /// `q / p` with `q = σ_a − σ_l`, `p = (σ_a + 2 σ_l) / 3`.
    pub fn q_over_p(&self) -> f64 {
        let p = (self.axial_stress + 2.0 * self.lateral_stress) / 3.0;
        (self.axial_stress - self.lateral_stress) / p
    }
}

/// The record of a triaxial stage: the starting box and a row per log line.
#[derive(Debug, Clone)]
pub struct Triaxial {
    /// Compressed axis.
    pub axis: usize,
    /// Final axial strain.
    pub strain: f64,
    l0: f64,
    v0: f64,
    /// Rows.
    pub rows: Vec<TriaxialRow>,
}

impl Triaxial {
    /// A record starting from `sbox`.
    pub fn new(axis: usize, strain: f64, sbox: &crate::domain::SimBox) -> Self {
        Triaxial {
            axis,
            strain,
            l0: sbox.len()[axis],
            v0: sbox.volume(),
            rows: Vec::new(),
        }
    }

    /// The axial strain of `sbox`.
    pub fn axial_strain(&self, sbox: &crate::domain::SimBox) -> f64 {
        (self.l0 - sbox.len()[self.axis]) / self.l0
    }

    /// Adds a row, from the stress on each wall.
    pub fn record(
        &mut self,
        step: u64,
        time: f64,
        stress: &[f64; 6],
        sbox: &crate::domain::SimBox,
    ) {
        let a = self.axis;
        let axial = 0.5 * (stress[2 * a] + stress[2 * a + 1]);
        let lateral = (0..6)
            .filter(|w| w / 2 != a)
            .map(|w| stress[w])
            .sum::<f64>()
            / 4.0;
        self.rows.push(TriaxialRow {
            step,
            time,
            axial_strain: self.axial_strain(sbox),
            volumetric_strain: (self.v0 - sbox.volume()) / self.v0,
            axial_stress: axial,
            lateral_stress: lateral,
        });
    }

    /// Writes the table as CSV, whole or not at all.
    pub fn write(&self, path: &Path) -> Result<(), String> {
        let mut s = String::from(
            "step,time,axial_strain,volumetric_strain,axial_stress,lateral_stress,q,q_over_p\n",
        );
        for r in &self.rows {
            s.push_str(&format!(
                "{},{:e},{:e},{:e},{:e},{:e},{:e},{:e}\n",
                r.step,
                r.time,
                r.axial_strain,
                r.volumetric_strain,
                r.axial_stress,
                r.lateral_stress,
                r.axial_stress - r.lateral_stress,
                r.q_over_p()
            ));
        }
        let tmp = path.with_extension("csv.partial");
        std::fs::write(&tmp, s)
            .and_then(|_| std::fs::rename(&tmp, path))
            .map_err(|e| format!("{}: {e}", path.display()))
    }
}
