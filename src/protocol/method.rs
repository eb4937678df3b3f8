//! What the stage loop needs of a method, as LAMMPS's `Integrate` styles or lumol's
//! propagators: MD (`md.rs`) and CD (`cd.rs`) implement [`Method`]; the loop, the
//! checkpoints, the triaxial stage, the signals and the log are written once, in `super`.

use std::path::Path;
use std::time::Duration;

use super::{Log, RunError};
use crate::config::{Scene, Stage};
use crate::domain::{Comm, SimBox};
use crate::io::h5::{State, Table};
use crate::system::{Stats, StepError};
use crate::walls::Walls;

/// A method's record of the stage in progress, kept in checkpoints as words (CD: the table
/// of its steps so far; MD: nothing).
pub trait StageRecord: Default + Clone + std::fmt::Debug {
    /// The record as words.
    fn words(&self) -> Vec<u64>;
    /// The record from its words (a checkpoint's).
    fn from_words(w: &[u64]) -> Result<Self, String>;
}

/// No record.
impl StageRecord for () {
    fn words(&self) -> Vec<u64> {
        Vec::new()
    }
    fn from_words(w: &[u64]) -> Result<(), String> {
        if w.is_empty() {
            Ok(())
        } else {
            Err(format!(
                "a stage record of {} words, none expected",
                w.len()
            ))
        }
    }
}

/// The words a method uses in the log's stage descriptions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Terms {
    /// What moves the walls of a compaction ("the servo walls").
    pub walls: &'static str,
    /// The kinetic-energy ratio of the equilibrium test ("ke/elastic").
    pub ke_ratio: &'static str,
}

/// A method that steps a system through the stages of a protocol.
///
/// Every method's equilibrium test is the same: the unbalanced-force ratio, a kinetic-energy
/// ratio (its energy scale is the method's: the elastic energy in MD, `p V` in CD, see
/// [`Method::ke_ratio`]), and in a compaction the walls' stress error; a method may add a
/// condition on its last step ([`Method::step_converged`]).
pub trait Method {
    /// The method's name in state files and checkpoints.
    const NAME: &'static str;
    /// Steps between two agreements on signals and the clock.
    const POLL: u64;
    /// The words of the stage descriptions.
    const TERMS: Terms;
    /// What the method records of a stage in progress.
    type Record: StageRecord;
    /// The state apart from the engine (particles, box, walls, clock, contact histories),
    /// copied at each log row and written as the last good state when a step fails.
    type Snapshot;

    /// What the method does before the first stage (collective); `resumed`: the run continues
    /// from a checkpoint.
    fn begin(
        &mut self,
        scene: &Scene,
        comm: &dyn Comm,
        log: &mut Log,
        resumed: bool,
    ) -> Result<(), RunError>;
    /// Steps done.
    fn steps(&self) -> u64;
    /// Simulated time, s.
    fn time(&self) -> f64;
    /// The box.
    fn sbox(&self) -> &SimBox;
    /// The walls.
    fn walls(&self) -> &Walls;
    /// The walls, to impose their speeds.
    fn walls_mut(&mut self) -> &mut Walls;
    /// Puts the walls of a stage in motion: the walls that are not imposed hold `target`
    /// (None: they are fixed).
    fn start_walls(&mut self, target: Option<f64>);
    /// One step, recorded in `record` (collective).
    fn step(
        &mut self,
        comm: &dyn Comm,
        record: &mut Self::Record,
        log: &mut Log,
    ) -> Result<(), StepError>;
    /// Global statistics of the current state (collective).
    fn stats(&mut self, comm: &dyn Comm) -> Stats;
    /// The kinetic-energy ratio of the equilibrium test, for the walls' `target` pressure.
    fn ke_ratio(&self, stats: &Stats, target: Option<f64>) -> f64;
    /// Whether the last step itself converged (CD: its solve).
    fn step_converged(&self) -> bool {
        true
    }
    /// The log table's header.
    fn header(&self) -> String;
    /// A row of the log table.
    fn row(&self, stats: &Stats, target: Option<f64>, rate: f64) -> String;
    /// A counter of the work done on this rank (the log's rate column measures it).
    fn work(&self) -> u64;
    /// The rate of the log's column: `work` done in `seconds` since the last row (collective).
    fn rate(&self, work: u64, stats: &Stats, seconds: f64, comm: &dyn Comm) -> f64;
    /// This rank's part of the state file (collective).
    fn state(&mut self, scene: &Scene, stage: &str, converged: bool, comm: &dyn Comm) -> State;
    /// A snapshot of the current state.
    fn snapshot(&self) -> Self::Snapshot;
    /// Copies the current state into `s`.
    fn snapshot_into(&self, s: &mut Self::Snapshot);
    /// This rank's part of the state file of a snapshot (collective): the engine computes it
    /// with the snapshot's state in place of its own, which it then gets back.
    fn snapshot_state(
        &mut self,
        s: &mut Self::Snapshot,
        scene: &Scene,
        stage: &str,
        comm: &dyn Comm,
    ) -> State;
    /// This rank's share of the method's checkpoint tables.
    fn checkpoint_tables(&mut self, comm: &dyn Comm) -> Vec<Table>;
    /// Time spent writing files, for the method's timers.
    fn output_time(&mut self, _: Duration) {}
    /// A "wet" stage: distributes the liquid (collective).
    fn wet(&mut self, scene: &Scene, comm: &dyn Comm, log: &mut Log) -> Result<(), RunError>;
    /// What the method writes and logs at the end of stage `si` (collective).
    fn stage_done(
        &mut self,
        _record: &Self::Record,
        _si: usize,
        _stage: &Stage,
        _comm: &dyn Comm,
        _log: &mut Log,
        _out_dir: &Path,
    ) -> Result<(), RunError> {
        Ok(())
    }
    /// Why a stage that met its criteria still failed (CD: an interpenetration beyond the
    /// bound at some step of it); it then ends NOT CONVERGED with this reason.
    fn stage_failure(&self, _record: &Self::Record) -> Option<String> {
        None
    }
    /// What a NOT CONVERGED line says of the method: before the colon, and first after it.
    fn unconverged(&self) -> (&'static str, String);
    /// The end of a stage's closing line.
    fn closing_detail(&self) -> String {
        String::new()
    }
    /// Lines logged after a stage's state file.
    fn stage_lines(&self, _si: usize, _stage: &Stage, _stats: &Stats) -> Vec<String> {
        Vec::new()
    }
}
