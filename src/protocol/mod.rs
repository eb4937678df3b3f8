//! The protocol: an ordered list of stages (compaction, relaxation, fixed-length runs),
//! each with its equilibrium test, its log lines and its state file.

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use crate::config::{Scene, Stage, StageKind, WallMode};
use crate::domain::{wall_id, Comm};
use crate::io::h5::{ContactRows, Meta, ParticleRows, State};
use crate::laws::{NormalLaw, TangentialLaw};
use crate::md::{Md, Stats, StepError};

/// Writes a state file (collective); given by the application so that the protocol does
/// not know about MPI.
pub type WriteFn<'a> = dyn Fn(&Path, &State) -> Result<(), String> + 'a;

/// Where the protocol sends its lines: rank 0 prints, the others are silent.
pub struct Log<'a> {
    /// Sink (stdout plus log file on rank 0; `None` elsewhere).
    pub out: Option<&'a mut dyn Write>,
}

impl Log<'_> {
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
    /// An output file could not be written.
    Io(String),
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunError::Step(e, Some(file)) => write!(f, "{e}; the last good state is in {file}"),
            RunError::Step(e, None) => write!(f, "{e}"),
            RunError::Io(m) => write!(f, "{m}"),
        }
    }
}

/// The log's column header.
pub const HEADER: &str = "      step         time    solid_frac     p_wall(Pa)      z       ke(J)  ke_tr/elastic   unbalanced   Mpart-steps/s  imbalance";

fn log_row(md_step: u64, time: f64, s: &Stats, rate: f64, imbalance: f64) -> String {
    format!(
        "{md_step:>10} {time:>12.6e} {:>13.6} {:>14.6e} {:>6.3} {:>11.4e} {:>13.4e} {:>12.4e} {:>15.3} {imbalance:>10.3}",
        s.solid_fraction,
        s.wall_pressure,
        s.coordination,
        s.ke,
        s.ke_ratio(),
        s.unbalanced,
        rate / 1e6
    )
}

/// Builds the state-file content of this rank: its owned particles, and the contacts whose
/// first particle (the lower id) it owns, so that each contact is in one rank's rows.
pub fn state_of<N: NormalLaw, T: TangentialLaw>(
    md: &Md<N, T>,
    scene: &Scene,
    stage: &str,
    converged: bool,
    nu: f64,
) -> State {
    use crate::analysis::stress::{add_contact, scale_by_volume, Side};
    let p = &md.p;
    let n_own = md.n_own();
    let mut c = ContactRows::default();
    // rows of the pairs whose first particle is a ghost: for the stress of the second only
    let mut ghost_rows = ContactRows::default();
    let mut pair_row: Vec<Option<(bool, usize)>> = vec![None; md.pairs.a.len()];
    let mut wall_row: Vec<Option<usize>> = vec![None; md.wl.p.len()];
    for k in 0..md.pairs.a.len() {
        let (n, _, gap) = md.pair_geometry(k);
        if gap >= 0.0 {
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
            .push(T::history_vector(&md.pairs.hist[k]).into());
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
            add_contact(s, r, &c, *row, Side::I);
        }
        for &e in &entries[start[i] as usize..start[i + 1] as usize] {
            let k = (e >> 2) as usize;
            if e & 3 == crate::neighbor::AS_B {
                if let Some((ghost, row)) = pair_row[k] {
                    add_contact(s, r, if ghost { &ghost_rows } else { &c }, row, Side::J);
                }
            } else if let Some(row) = wall_row[k] {
                add_contact(s, r, &c, row, Side::I);
            }
        }
        scale_by_volume(s, r, nu);
    }
    let pressure = stress
        .iter()
        .map(crate::analysis::stress::pressure)
        .collect();
    let particles = ParticleRows {
        id: p.id[..n_own].to_vec(),
        radius: p.radius[..n_own].to_vec(),
        density: p.density[..n_own].to_vec(),
        position: p.x[..n_own]
            .iter()
            .map(|x| md.sbox.wrap(x).into())
            .collect(),
        velocity: p.v[..n_own].iter().map(|v| (*v).into()).collect(),
        angular_velocity: p.w[..n_own].iter().map(|w| (*w).into()).collect(),
        stress,
        pressure,
    };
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
        },
        particles,
        contacts: c,
        particle_rank: Vec::new(),
    }
}

/// Runs every stage of the scene on `md`, writing state files into `out_dir`.
pub fn run<N: NormalLaw, T: TangentialLaw>(
    md: &mut Md<N, T>,
    scene: &Scene,
    comm: &dyn Comm,
    out_dir: &Path,
    write: &WriteFn,
    log: &mut Log,
) -> Result<Vec<StageReport>, RunError> {
    let mut reports = Vec::new();
    let mut last_pressure: Option<f64> = None;
    let mut all_converged = true;
    let mut good = md.clone();
    let kn = md.normal.stiffness();
    for (si, stage) in scene.stages.iter().enumerate() {
        let t0 = Instant::now();
        let (target, equilibrium) = match &stage.kind {
            StageKind::Compaction { pressure, .. } => {
                last_pressure = Some(*pressure);
                (Some(*pressure), true)
            }
            StageKind::Relaxation { walls } => (
                if *walls == WallMode::Servo {
                    last_pressure
                } else {
                    None
                },
                true,
            ),
            StageKind::Run { walls, .. } => (
                if *walls == WallMode::Servo {
                    last_pressure
                } else {
                    None
                },
                false,
            ),
        };
        md.walls.target = target;
        md.walls.update_servo(&md.sbox, kn, md.dt);
        log.line(&format!(
            "# stage {} \"{}\": {}",
            si + 1,
            stage.name,
            describe(stage)
        ));
        log.line(HEADER);
        let start = md.step;
        let mut converged = !equilibrium;
        let mut last_stats = md.stats(comm);
        let mut t_rate = Instant::now();
        let mut rate_steps = 0u64;
        log.line(&log_row(md.step, md.time, &last_stats, 0.0, md.imbalance));
        loop {
            let done = md.step - start;
            match &stage.kind {
                StageKind::Run { steps, .. } if done >= *steps => break,
                _ if equilibrium && done >= stage.max_steps => break,
                _ => {}
            }
            if let Err(e) = md.step(comm) {
                let file = out_dir.join("last_good.h5");
                let nu = good.stats(comm).solid_fraction;
                let st = state_of(
                    &good,
                    scene,
                    &format!("last good state before: {e}"),
                    false,
                    nu,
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
                if criteria_hold(stage, &last_stats, md) {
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
                log.line(&log_row(md.step, md.time, &last_stats, rate, md.imbalance));
                t_rate = Instant::now();
                rate_steps = 0;
                good.clone_from(md);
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
                )?;
            }
            if finished {
                break;
            }
        }
        let stats = md.stats(comm);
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
                match &stage.kind {
                    StageKind::Compaction { pressure, tolerance } =>
                        format!(", wall stress error {:.3e} (max {:.1e})", md.walls.stress_error(&md.sbox, *pressure), tolerance),
                    _ => String::new(),
                }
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
        if scene.output.save_stages {
            save(
                md,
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
            steps: md.step - start,
            converged,
            seconds,
            stats,
        });
    }
    let last = scene
        .stages
        .last()
        .map(|s| s.name.clone())
        .unwrap_or_default();
    save(
        md,
        scene,
        comm,
        &out_dir.join("final.h5"),
        &last,
        all_converged,
        write,
    )?;
    Ok(reports)
}

fn save<N: NormalLaw, T: TangentialLaw>(
    md: &mut Md<N, T>,
    scene: &Scene,
    comm: &dyn Comm,
    path: &Path,
    stage: &str,
    converged: bool,
    write: &WriteFn,
) -> Result<(), RunError> {
    let t = Instant::now();
    let nu = md.stats(comm).solid_fraction;
    let st = state_of(md, scene, stage, converged, nu);
    let r = write(path, &st).map_err(RunError::Io);
    md.timers.output += t.elapsed();
    r
}

fn criteria_hold<N: NormalLaw, T: TangentialLaw>(stage: &Stage, s: &Stats, md: &Md<N, T>) -> bool {
    let base = s.unbalanced <= stage.max_unbalanced
        && s.ke_ratio() <= stage.max_ke_ratio
        && stage
            .max_ke_per_particle
            .is_none_or(|m| s.ke_trans <= m * s.n as f64);
    match &stage.kind {
        StageKind::Compaction {
            pressure,
            tolerance,
        } => base && md.walls.stress_error(&md.sbox, *pressure) <= *tolerance,
        _ => base,
    }
}

fn describe(stage: &Stage) -> String {
    let ke = stage
        .max_ke_per_particle
        .map(|m| format!(", ke/particle <= {m:.1e} J"))
        .unwrap_or_default();
    format!("{}{ke}", describe_kind(stage))
}

fn describe_kind(stage: &Stage) -> String {
    match &stage.kind {
        StageKind::Compaction { pressure, tolerance } => format!(
            "compaction at {pressure} Pa by the servo walls (every non-periodic axis) until every wall is within {tolerance} of it, unbalanced <= {:.1e}, ke/elastic <= {:.1e} (at most {} steps)",
            stage.max_unbalanced, stage.max_ke_ratio, stage.max_steps
        ),
        StageKind::Relaxation { walls } => format!(
            "relaxation, walls {:?}, until unbalanced <= {:.1e}, ke/elastic <= {:.1e} (at most {} steps)",
            walls, stage.max_unbalanced, stage.max_ke_ratio, stage.max_steps
        ),
        StageKind::Run { steps, walls } => format!("{steps} steps, walls {walls:?}"),
    }
}
