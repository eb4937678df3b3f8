//! Checkpoints of a run: when they are written, what the protocol adds to the system's
//! tables (the stage and its progress), and the signals that stop a run cleanly.
//!
//! A checkpoint is a state file (readable like any other: `/particles`, `/contacts`) with a
//! `/checkpoint` group holding, bit for bit, what the run needs to continue exactly: the
//! system's tables (MD: `md::checkpoint`; CD: `cd::checkpoint`) and the protocol's progress
//! (this module). It is written to `checkpoint.h5` in the output directory through a
//! temporary name and a rename, so the previous checkpoint stays whole until the new one is.
//!
//! When: every `every_steps` steps, every `every_minutes` of wall time (rank 0's clock,
//! agreed by all ranks), at the end of every stage (`at_stage_end`), and when a signal
//! (SIGTERM, SIGUSR1, SIGINT) asks the run to stop. The ranks agree on signals and on the
//! clock every `poll` steps with one small reduction; they then write the checkpoint after
//! the same step and stop with [`RunError::Stopped`](super::RunError::Stopped).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use super::{StageRecord, StageReport, Triaxial, TriaxialRow};
use crate::config::schema::CheckpointIn;
use crate::domain::Comm;
use crate::io::h5::{scalar, scalar_table};
use crate::io::h5::{Column, State, Table};
use crate::system::Stats;

/// Format version of the `/checkpoint` group.
pub const FORMAT: u64 = 4;
/// The progress table.
pub const PROGRESS: &str = "checkpoint/progress";
/// The triaxial rows so far.
pub const TRIAXIAL_ROWS: &str = "checkpoint/triaxial_rows";
/// The stages done.
pub const REPORTS: &str = "checkpoint/reports";

/// Writes a checkpoint file (collective): the state part and the extra tables.
pub type CheckpointFn<'a> = dyn Fn(&Path, &State, &[Table]) -> Result<(), String> + 'a;

/// The protocol's progress: where a resumed run continues; `R` the method's record of the
/// stage in progress.
#[derive(Debug, Clone, Default)]
pub struct Progress<R> {
    /// The stage in progress, or the next one to start (`start` None); the number of stages
    /// when every stage is done.
    pub stage: usize,
    /// The step at which the stage in progress started.
    pub start: Option<u64>,
    /// Whether every stage so far converged.
    pub all_converged: bool,
    /// The pressure of the stages before (walls that keep the last pressure).
    pub last_pressure: Option<f64>,
    /// The triaxial record of the stage in progress.
    pub triaxial: Option<Triaxial>,
    /// The stages done.
    pub reports: Vec<StageReport>,
    /// The method's record of the stage in progress (CD: the per-step table so far).
    pub record: R,
}

/// Where a run's stage loop starts: from the beginning, or from a checkpoint's progress.
pub(crate) struct Start {
    /// The first stage to run (the one in progress at the checkpoint, or the next).
    pub first: usize,
    /// The reports of the stages done.
    pub reports: Vec<StageReport>,
    /// The pressure of the stages before.
    pub last_pressure: Option<f64>,
    /// Whether every stage so far converged.
    pub all_converged: bool,
}

impl Start {
    /// The start of a run resumed from `resume` (its reports are taken; the rest, the stage
    /// in progress, stays for the stage loop), or of a new run.
    pub fn of<R>(resume: &mut Option<Progress<R>>) -> Self {
        Start {
            first: resume.as_ref().map_or(0, |r| r.stage),
            reports: resume
                .as_mut()
                .map_or(Vec::new(), |r| std::mem::take(&mut r.reports)),
            last_pressure: resume.as_ref().and_then(|r| r.last_pressure),
            all_converged: resume.as_ref().is_none_or(|r| r.all_converged),
        }
    }
}

fn stats_words(s: &Stats) -> [u64; 16] {
    [
        s.n,
        s.pair_contacts,
        s.wall_contacts,
        s.ke.to_bits(),
        s.ke_trans.to_bits(),
        s.elastic.to_bits(),
        s.unbalanced.to_bits(),
        s.coordination.to_bits(),
        s.solid_fraction.to_bits(),
        s.wall_pressure.to_bits(),
        s.virial_pressure.to_bits(),
        s.bonds_compressive,
        s.bonds_tensile,
        s.liquid_bridges,
        s.liquid_held,
        s.quantum.to_bits(),
    ]
}

fn stats_of(w: &[u64]) -> Stats {
    let f = f64::from_bits;
    Stats {
        n: w[0],
        pair_contacts: w[1],
        wall_contacts: w[2],
        ke: f(w[3]),
        ke_trans: f(w[4]),
        elastic: f(w[5]),
        unbalanced: f(w[6]),
        coordination: f(w[7]),
        solid_fraction: f(w[8]),
        wall_pressure: f(w[9]),
        virial_pressure: f(w[10]),
        bonds_compressive: w[11],
        bonds_tensile: w[12],
        liquid_bridges: w[13],
        liquid_held: w[14],
        quantum: f(w[15]),
    }
}

/// A text as words: its length in bytes, then its bytes eight to a word.
pub(crate) fn text_words(s: &str) -> Vec<u64> {
    let b = s.as_bytes();
    let mut w = vec![b.len() as u64];
    w.extend(b.chunks(8).map(|c| {
        let mut a = [0u8; 8];
        a[..c.len()].copy_from_slice(c);
        u64::from_le_bytes(a)
    }));
    w
}

/// The text of [`text_words`].
pub(crate) fn words_text(w: &[u64]) -> Result<String, String> {
    let n = *w.first().ok_or("an empty text")? as usize;
    if n > 8 * (w.len() - 1) {
        return Err(format!("a text of {n} bytes in {} words", w.len() - 1));
    }
    let b: Vec<u8> = w[1..]
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .take(n)
        .collect();
    String::from_utf8(b).map_err(|e| e.to_string())
}

impl<R: StageRecord> Progress<R> {
    /// The progress after stage `si` ended: the next stage starts.
    pub fn after(
        si: usize,
        reports: &[StageReport],
        last_pressure: Option<f64>,
        all_converged: bool,
    ) -> Self {
        Progress {
            stage: si + 1,
            start: None,
            all_converged,
            last_pressure,
            reports: reports.to_vec(),
            ..Default::default()
        }
    }

    /// The progress inside stage `si`, started at step `start`.
    pub fn during(
        si: usize,
        start: u64,
        all_converged: bool,
        last_pressure: Option<f64>,
        triaxial: &Option<Triaxial>,
        reports: &[StageReport],
    ) -> Self {
        Progress {
            stage: si,
            start: Some(start),
            triaxial: triaxial.clone(),
            ..Progress::after(si, reports, last_pressure, all_converged)
        }
    }

    /// The progress tables (rows on rank 0 only).
    pub fn tables(&self, root: bool, kind: &str) -> Vec<Table> {
        let opt = |o: Option<f64>| vec![o.is_some() as u64, o.unwrap_or(0.0).to_bits()];
        let tri = self.triaxial.as_ref();
        let mut tables = vec![scalar_table(
            PROGRESS,
            root,
            &[
                ("format", vec![FORMAT]),
                ("method", text_words(kind)),
                ("stage", vec![self.stage as u64]),
                (
                    "start",
                    vec![self.start.is_some() as u64, self.start.unwrap_or(0)],
                ),
                ("all_converged", vec![self.all_converged as u64]),
                ("last_pressure", opt(self.last_pressure)),
                (
                    "triaxial",
                    tri.map_or(vec![0; 5], |t| {
                        vec![
                            1,
                            t.axis as u64,
                            t.strain.to_bits(),
                            t.l0.to_bits(),
                            t.v0.to_bits(),
                        ]
                    }),
                ),
                ("record", {
                    let w = self.record.words();
                    let mut m = vec![w.len() as u64];
                    m.extend(w);
                    m
                }),
            ],
        )];
        let rows = tri.map_or(&[][..], |t| &t.rows[..]);
        let n = if root { rows.len() } else { 0 };
        let mut t = Table::new(TRIAXIAL_ROWS, n);
        let mut w = Vec::new();
        for r in rows.iter().take(n) {
            w.extend([
                r.step,
                r.time.to_bits(),
                r.axial_strain.to_bits(),
                r.volumetric_strain.to_bits(),
                r.axial_stress.to_bits(),
                r.lateral_stress.to_bits(),
            ]);
        }
        t.col("row", 6, Column::U64(w));
        tables.push(t);
        let n = if root { self.reports.len() } else { 0 };
        let mut t = Table::new(REPORTS, n);
        let mut w = Vec::new();
        for r in self.reports.iter().take(n) {
            w.extend([r.steps, r.converged as u64, r.seconds.to_bits()]);
            w.extend(stats_words(&r.stats));
        }
        t.col("report", 19, Column::U64(w));
        tables.push(t);
        tables
    }

    /// The progress from its tables; `names` are the scene's stage names (the reports take
    /// theirs), `kind` the method the run expects.
    pub fn from_tables(
        scalars: &Table,
        rows: &Table,
        reports: &Table,
        names: &[String],
        kind: &str,
    ) -> Result<Self, String> {
        let s = |k: &str, n: usize| scalar(scalars, k, n);
        let format = s("format", 1)?[0];
        if format != FORMAT {
            return Err(format!(
                "checkpoint format {format}; this build reads format {FORMAT}"
            ));
        }
        let method = scalar_any(scalars, "method").and_then(words_text)?;
        if method != kind {
            return Err(format!(
                "the checkpoint is of a {method} run, the input's method is {kind}"
            ));
        }
        let stage = s("stage", 1)?[0] as usize;
        if stage > names.len() {
            return Err(format!(
                "the checkpoint is at stage {}, the input has {} stages",
                stage + 1,
                names.len()
            ));
        }
        let start = s("start", 2)?;
        let lp = s("last_pressure", 2)?;
        let tri = s("triaxial", 5)?;
        let f = f64::from_bits;
        let mut triaxial = (tri[0] != 0).then(|| Triaxial {
            axis: (tri[1] as usize).min(2),
            strain: f(tri[2]),
            l0: f(tri[3]),
            v0: f(tri[4]),
            rows: Vec::new(),
        });
        if let Some(t) = triaxial.as_mut() {
            let w = rows.u64s("row", 6)?;
            t.rows = w
                .chunks_exact(6)
                .map(|r| TriaxialRow {
                    step: r[0],
                    time: f(r[1]),
                    axial_strain: f(r[2]),
                    volumetric_strain: f(r[3]),
                    axial_stress: f(r[4]),
                    lateral_stress: f(r[5]),
                })
                .collect();
        }
        let w = reports.u64s("report", 19)?;
        if reports.rows > stage {
            return Err(format!(
                "{} stage reports for a checkpoint at stage {}",
                reports.rows,
                stage + 1
            ));
        }
        let reports = w
            .chunks_exact(19)
            .enumerate()
            .map(|(k, r)| StageReport {
                name: names[k].clone(),
                steps: r[0],
                converged: r[1] != 0,
                seconds: f(r[2]),
                stats: stats_of(&r[3..]),
            })
            .collect();
        let m = scalar_any(scalars, "record")?;
        if m.is_empty() || m[0] as usize != m.len() - 1 {
            return Err("/checkpoint/progress/record has a wrong length".into());
        }
        Ok(Progress {
            stage,
            start: (start[0] != 0).then_some(start[1]),
            all_converged: s("all_converged", 1)?[0] != 0,
            last_pressure: (lp[0] != 0).then(|| f(lp[1])),
            triaxial,
            reports,
            record: R::from_words(&m[1..])?,
        })
    }
}

/// A one-row column of any width.
fn scalar_any<'a>(t: &'a Table, key: &str) -> Result<&'a [u64], String> {
    let w = t
        .cols
        .iter()
        .find(|c| c.0 == key)
        .map(|c| c.1)
        .ok_or_else(|| format!("dataset /{}/{key} is missing", t.name))?;
    scalar(t, key, w)
}

/// The checkpoint file of an output directory.
pub fn path_in(out_dir: &Path) -> PathBuf {
    out_dir.join("checkpoint.h5")
}

/// The signal that asked the run to stop (0: none).
static SIGNAL: OnceLock<Arc<AtomicUsize>> = OnceLock::new();

/// Makes SIGTERM, SIGUSR1 and SIGINT ask for a checkpoint and a stop, instead of killing
/// the process. A second SIGINT (Ctrl-C again at a terminal) kills it at once; a repeated
/// SIGTERM or SIGUSR1 changes nothing (batch systems may deliver one twice, and send
/// SIGKILL themselves when the grace time is over).
pub fn catch_signals() -> Result<(), String> {
    use signal_hook::consts::{SIGINT, SIGTERM, SIGUSR1};
    let flag = SIGNAL.get_or_init(|| Arc::new(AtomicUsize::new(0)));
    {
        let s = SIGINT;
        // registered first, so it runs before the flag is set: at the second signal
        let second = Arc::new(std::sync::atomic::AtomicBool::new(false));
        signal_hook::flag::register_conditional_shutdown(s, 1, second.clone())
            .map_err(|e| e.to_string())?;
        signal_hook::flag::register(s, second).map_err(|e| e.to_string())?;
    }
    for s in [SIGTERM, SIGINT, SIGUSR1] {
        signal_hook::flag::register_usize(s, flag.clone(), s as usize)
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// The signal received, if any.
pub fn pending_signal() -> usize {
    SIGNAL.get().map_or(0, |f| f.load(Ordering::Relaxed))
}

/// A signal's name.
pub fn signal_name(s: usize) -> &'static str {
    match s as i32 {
        signal_hook::consts::SIGTERM => "SIGTERM",
        signal_hook::consts::SIGINT => "SIGINT",
        signal_hook::consts::SIGUSR1 => "SIGUSR1",
        _ => "a signal",
    }
}

/// At the end of a stage: the checkpoint the policy or an agreed signal asks for (`write`
/// writes it, collective), then the stop a signal asks for.
pub(crate) fn at_stage_end<R>(
    ck: &mut Checkpointer,
    comm: &dyn Comm,
    log: &mut super::Log,
    step: u64,
    progress: Progress<R>,
    write: impl FnOnce(&mut Checkpointer, &Progress<R>) -> Result<(), super::RunError>,
) -> Result<(), super::RunError> {
    let due = ck.agree(comm);
    if ck.policy.at_stage_end || due != Due::No {
        write(ck, &progress)?;
    }
    super::stop_if(due, step, ck, log)
}

/// What to do after a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Due {
    /// Nothing.
    No,
    /// Write a checkpoint and go on.
    Write,
    /// Write a checkpoint and stop (the signal's number).
    Stop(usize),
}

/// When checkpoints are written.
pub struct Checkpointer<'a> {
    /// The settings.
    pub policy: CheckpointIn,
    /// The checkpoint file.
    pub path: PathBuf,
    /// Writes it.
    pub write: &'a CheckpointFn<'a>,
    /// Steps between two agreements on signals and the clock.
    pub poll: u64,
    last: Instant,
    /// Checkpoints written.
    pub written: u64,
    /// The time spent writing them.
    pub spent: Duration,
    /// The size of the last one, bytes.
    pub bytes: u64,
}

impl<'a> Checkpointer<'a> {
    /// Checkpoints into `out_dir` by `policy`, agreeing every `poll` steps.
    pub fn new(
        policy: CheckpointIn,
        out_dir: &Path,
        write: &'a CheckpointFn<'a>,
        poll: u64,
    ) -> Self {
        Checkpointer {
            policy,
            path: path_in(out_dir),
            write,
            poll: poll.max(1),
            last: Instant::now(),
            written: 0,
            spent: Duration::ZERO,
            bytes: 0,
        }
    }

    /// After step `step`: whether to write (its count, or the agreed clock) or to stop (an
    /// agreed signal). Collective every `poll` steps (all ranks call it at every step).
    pub fn after_step(&mut self, step: u64, comm: &dyn Comm) -> Due {
        let by_steps = self.policy.every_steps > 0 && step % self.policy.every_steps == 0;
        if step % self.poll != 0 {
            return if by_steps { Due::Write } else { Due::No };
        }
        match self.agree(comm) {
            Due::No if by_steps => Due::Write,
            d => d,
        }
    }

    /// The agreement on signals and on the clock (collective).
    pub fn agree(&mut self, comm: &dyn Comm) -> Due {
        let minutes = self.policy.every_minutes;
        let late = comm.rank() == 0
            && minutes > 0.0
            && self.last.elapsed() >= Duration::from_secs_f64(60.0 * minutes);
        let mut v = [pending_signal() as u64, late as u64];
        if comm.size() > 1 {
            // the largest signal number: every rank stops for the same one
            let all = comm.all_gather(&v);
            v = [
                all.iter().map(|x| x[0]).max().unwrap_or(0),
                all.iter().map(|x| x[1]).max().unwrap_or(0),
            ];
        }
        if v[0] != 0 {
            Due::Stop(v[0] as usize)
        } else if v[1] != 0 {
            Due::Write
        } else {
            Due::No
        }
    }

    /// Writes a checkpoint (collective). With `keep`, it is written as
    /// `checkpoint-<step>.h5` and `checkpoint.h5` becomes a second name of it (a hard link
    /// renamed into place, so that the name always holds a whole file).
    pub fn write_now(
        &mut self,
        state: &State,
        tables: &[Table],
        comm: &dyn Comm,
    ) -> Result<(), String> {
        let t0 = Instant::now();
        if self.policy.keep {
            let kept = self
                .path
                .with_file_name(format!("checkpoint-{:010}.h5", state.meta.step));
            (self.write)(&kept, state, tables)?;
            let mut linked = Ok(());
            if comm.rank() == 0 {
                let tmp = crate::io::h5::partial_name(&self.path);
                let _ = std::fs::remove_file(&tmp);
                linked = std::fs::hard_link(&kept, &tmp)
                    .and_then(|_| std::fs::rename(&tmp, &self.path))
                    .map_err(|e| format!("{}: {e}", self.path.display()));
            }
            if comm.all_gather(&[linked.is_err() as u64])[0][0] != 0 {
                return Err(linked.err().unwrap_or_else(|| {
                    format!("{}: rank 0 could not link it", self.path.display())
                }));
            }
        } else {
            (self.write)(&self.path, state, tables)?;
        }
        self.spent += t0.elapsed();
        self.bytes = std::fs::metadata(&self.path).map(|m| m.len()).unwrap_or(0);
        self.last = Instant::now();
        self.written += 1;
        Ok(())
    }

    /// The log's closing line on the checkpoints written (rank 0's clock).
    pub fn summary(&self) -> String {
        if self.written == 0 {
            return "# checkpoints: none written".into();
        }
        let s = self.spent.as_secs_f64();
        format!(
            "# checkpoints: {} written in {s:.3} s ({:.3} s each), the last {:.2} MB: {}",
            self.written,
            s / self.written as f64,
            self.bytes as f64 / 1e6,
            self.path.display()
        )
    }
}
