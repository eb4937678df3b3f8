//! The triaxial stage: its start (the axial walls move in at a constant speed), its record
//! (a row per log line: strains, axial and lateral stresses) and its table.

use std::path::Path;

use super::{write_on_root, Log, RunError};
use crate::config::{Stage, StageKind};
use crate::domain::Comm;

/// A triaxial stage's start: its axis, the inward speed of each axial wall (half the strain
/// rate times the length along the axis), and its record from `sbox`.
pub(crate) fn start(stage: &Stage, sbox: &crate::domain::SimBox) -> Option<(usize, f64, Triaxial)> {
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

/// Logs the last row of a triaxial stage (stage index `si`) and writes its table
/// `triaxial-<si+1>.csv` (rank 0; collective).
pub(crate) fn finish(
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
    /// Length along the axis at the start, m.
    pub(crate) l0: f64,
    /// Volume at the start, m³.
    pub(crate) v0: f64,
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
