//! The `[[stage]]` tables: the protocol's stages with their equilibrium thresholds.

use super::schema::StageIn;
use super::{Checker, InputError, Method};

/// Wall behaviour during a stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WallMode {
    /// Walls do not move.
    Fixed,
    /// Walls are servo-controlled to hold the last compaction pressure.
    Servo,
}

/// One resolved protocol stage.
#[derive(Debug, Clone, PartialEq)]
pub enum StageKind {
    /// Isotropic compaction at a pressure until equilibrium.
    Compaction {
        /// Target pressure, Pa.
        pressure: f64,
        /// Relative tolerance on every wall stress.
        tolerance: f64,
        /// Steps over which the pressure rises linearly to `pressure` (0: none).
        ramp: u64,
    },
    /// Run until equilibrium with the given wall mode.
    Relaxation {
        /// Walls fixed or servo-controlled.
        walls: WallMode,
        /// The pressure servo walls hold, Pa (None: the last one).
        pressure: Option<f64>,
    },
    /// A fixed number of steps.
    Run {
        /// Number of steps.
        steps: u64,
        /// Walls fixed or servo-controlled.
        walls: WallMode,
        /// The pressure servo walls hold, Pa (None: the last one).
        pressure: Option<f64>,
    },
    /// Distributes the liquid over the pairs (no steps): the stages before are dry.
    Wet,
    /// Triaxial loading: the two walls of `axis` move inwards at a constant speed (the
    /// strain rate times half the axis length at the start), the lateral walls hold
    /// `pressure` (servo), until the axial strain reaches `strain`.
    Triaxial {
        /// The compressed axis (0 x, 1 y, 2 z).
        axis: usize,
        /// Axial strain rate, 1/s.
        strain_rate: f64,
        /// Lateral pressure, Pa (None: the last stage's).
        pressure: Option<f64>,
        /// Final axial strain.
        strain: f64,
    },
}

/// A stage with its equilibrium thresholds.
#[derive(Debug, Clone, PartialEq)]
pub struct Stage {
    /// Name in the log.
    pub name: String,
    /// What the stage does.
    pub kind: StageKind,
    /// Largest unbalanced-force ratio.
    pub max_unbalanced: f64,
    /// Largest kinetic/elastic energy ratio.
    pub max_ke_ratio: f64,
    /// Largest translational kinetic energy per particle, J (None: not tested).
    pub max_ke_per_particle: Option<f64>,
    /// Cap on steps.
    pub max_steps: u64,
    /// Steps between checks.
    pub check_every: u64,
}

/// The cap on an equilibrium stage's steps when `max_steps` is not given.
const DEFAULT_MAX_STEPS: u64 = 1_000_000;

pub(super) fn stage(
    c: &Checker,
    i: usize,
    s: &StageIn,
    periodic: &[bool; 3],
    have_pressure: &mut bool,
    method: Method,
) -> Result<Stage, InputError> {
    let key = |k: &str| format!("stage[{i}].{k}");
    let not_for = |k: &str, set: bool, kind: &str| -> Result<(), InputError> {
        if set {
            let allowed = match kind {
                "compaction" => "`kind`, `name`, `pressure`, `pressure_tolerance`, `ramp_steps`, `max_unbalanced`, `max_ke_ratio`, `max_ke_per_particle`, `max_steps`, `check_every`",
                "relaxation" => "`kind`, `name`, `walls`, `pressure` (with walls = \"servo\"), `max_unbalanced`, `max_ke_ratio`, `max_ke_per_particle`, `max_steps`, `check_every`",
                "wet" => "`kind`, `name`",
                "triaxial" => "`kind`, `name`, `axis`, `strain_rate`, `strain`, `pressure` (lateral; default the last one), `max_steps`",
                _ => "`kind`, `name`, `steps`, `walls`, `pressure` (with walls = \"servo\"), `check_every`",
            };
            Err(c.err(
                &key(k),
                format!("is not a key of a \"{kind}\" stage; allowed keys: {allowed}"),
            ))
        } else {
            Ok(())
        }
    };
    let held = |s: &StageIn| -> Result<Option<f64>, InputError> {
        match s.pressure {
            None => Ok(None),
            Some(p) => {
                if s.walls.as_deref() != Some("servo") {
                    return Err(c.err(
                        &key("pressure"),
                        "is the pressure servo walls hold: it needs walls = \"servo\" in this stage",
                    ));
                }
                if !(p.is_finite() && p >= 0.0) {
                    return Err(c.err(
                        &key("pressure"),
                        format!("must be a finite pressure >= 0 Pa (0 removes the confinement), got {p}"),
                    ));
                }
                Ok(Some(p))
            }
        }
    };
    let walls_mode = |w: &Option<String>, explicit: bool| -> Result<WallMode, InputError> {
        match w.as_deref() {
            None | Some("fixed") => Ok(WallMode::Fixed),
            Some("servo") => {
                if periodic.iter().all(|&x| x) {
                    return Err(c.err(
                        &key("walls"),
                        "\"servo\" needs walls on at least one axis of box.boundary",
                    ));
                }
                if !*have_pressure && !explicit {
                    return Err(c.err(
                        &key("walls"),
                        "\"servo\" needs an earlier compaction stage (it holds that pressure) or a `pressure` in this stage",
                    ));
                }
                Ok(WallMode::Servo)
            }
            Some(o) => Err(c.err(
                &key("walls"),
                format!("unknown value \"{o}\"; allowed: \"fixed\", \"servo\""),
            )),
        }
    };
    if s.kind != "compaction" {
        not_for("ramp_steps", s.ramp_steps.is_some(), s.kind.as_str())?;
    }
    // the triaxial keys belong to triaxial stages only
    if s.kind != "triaxial" {
        for (k, set) in [
            ("axis", s.axis.is_some()),
            ("strain_rate", s.strain_rate.is_some()),
            ("strain", s.strain.is_some()),
        ] {
            not_for(k, set, s.kind.as_str())?;
        }
    }
    let kind = match s.kind.as_str() {
        "triaxial" => {
            for (k, set) in [
                ("steps", s.steps.is_some()),
                ("walls", s.walls.is_some()),
                ("pressure_tolerance", s.pressure_tolerance.is_some()),
                ("max_unbalanced", s.max_unbalanced.is_some()),
                ("max_ke_ratio", s.max_ke_ratio.is_some()),
                ("max_ke_per_particle", s.max_ke_per_particle.is_some()),
                ("check_every", s.check_every.is_some()),
            ] {
                not_for(k, set, "triaxial")?;
            }
            let axis_name = c.required(
                &key("axis"),
                s.axis.clone(),
                "for a triaxial stage: the compressed axis, \"x\", \"y\" or \"z\"",
            )?;
            let axis = match axis_name.as_str() {
                "x" => 0,
                "y" => 1,
                "z" => 2,
                o => {
                    return Err(c.err(
                        &key("axis"),
                        format!("unknown axis \"{o}\"; allowed: \"x\", \"y\", \"z\""),
                    ))
                }
            };
            if (0..3).any(|k| periodic[k]) {
                return Err(c.err(
                    &key("kind"),
                    "a triaxial stage needs walls on all three axes (box.boundary = [\"walls\", \"walls\", \"walls\"]): two axial walls that move, four lateral walls that hold the pressure",
                ));
            }
            let rate = c.required(
                &key("strain_rate"),
                s.strain_rate,
                "for a triaxial stage: the axial strain rate in 1/s, a number > 0",
            )?;
            if !(rate.is_finite() && rate > 0.0) {
                return Err(c.err(
                    &key("strain_rate"),
                    format!("must be a finite strain rate > 0 (1/s), got {rate}"),
                ));
            }
            let strain = c.required(
                &key("strain"),
                s.strain,
                "for a triaxial stage: the final axial strain (L0 - L)/L0, in (0, 0.5]",
            )?;
            if !(strain > 0.0 && strain <= 0.5) {
                return Err(c.err(
                    &key("strain"),
                    format!("must be in (0, 0.5], got {strain}"),
                ));
            }
            let pressure = match s.pressure {
                Some(p) if p.is_finite() && p > 0.0 => Some(p),
                Some(p) => {
                    return Err(c.err(
                        &key("pressure"),
                        format!("the lateral pressure must be a finite pressure > 0 Pa, got {p}"),
                    ))
                }
                None if *have_pressure => None,
                None => {
                    return Err(c.err(
                        &key("pressure"),
                        "is missing: a triaxial stage needs the lateral pressure (Pa), or an earlier compaction stage whose pressure it keeps",
                    ))
                }
            };
            *have_pressure = true;
            StageKind::Triaxial {
                axis,
                strain_rate: rate,
                pressure,
                strain,
            }
        }
        "compaction" => {
            not_for("steps", s.steps.is_some(), "compaction")?;
            not_for("walls", s.walls.is_some(), "compaction")?;
            let p = c.required(
                &key("pressure"),
                s.pressure,
                "for a compaction stage: the confining pressure in Pa, a number > 0",
            )?;
            if !(p.is_finite() && p > 0.0) {
                return Err(c.err(&key("pressure"), format!("must be a finite pressure > 0 Pa, got {p} (for \"0 Pa\" use a small pressure such as 10 Pa, see docs/models.md)")));
            }
            if periodic.iter().all(|&x| x) {
                return Err(c.err(&key("kind"), "compaction needs walls on at least one axis (a stress-controlled periodic cell is not available); allowed: \"walls\" on at least one axis of box.boundary, or a \"relaxation\" or \"run\" stage"));
            }
            let tol = s.pressure_tolerance.unwrap_or(0.01);
            if !(tol > 0.0 && tol < 1.0) {
                return Err(c.err(
                    &key("pressure_tolerance"),
                    format!("must be in (0, 1), got {tol}"),
                ));
            }
            let ramp = s.ramp_steps.unwrap_or(0);
            let max_steps = s.max_steps.unwrap_or(DEFAULT_MAX_STEPS);
            if ramp >= max_steps {
                return Err(c.err(
                    &key("ramp_steps"),
                    format!("must be less than the stage's max_steps ({max_steps}), got {ramp}"),
                ));
            }
            *have_pressure = true;
            StageKind::Compaction {
                pressure: p,
                tolerance: tol,
                ramp,
            }
        }
        "relaxation" => {
            not_for("steps", s.steps.is_some(), "relaxation")?;
            not_for(
                "pressure_tolerance",
                s.pressure_tolerance.is_some(),
                "relaxation",
            )?;
            let pressure = held(s)?;
            let walls = walls_mode(&s.walls, pressure.is_some())?;
            *have_pressure |= pressure.is_some();
            StageKind::Relaxation { walls, pressure }
        }
        "wet" => {
            for (k, set) in [
                ("steps", s.steps.is_some()),
                ("pressure", s.pressure.is_some()),
                ("pressure_tolerance", s.pressure_tolerance.is_some()),
                ("max_unbalanced", s.max_unbalanced.is_some()),
                ("max_ke_ratio", s.max_ke_ratio.is_some()),
                ("max_ke_per_particle", s.max_ke_per_particle.is_some()),
                ("max_steps", s.max_steps.is_some()),
                ("walls", s.walls.is_some()),
                ("check_every", s.check_every.is_some()),
            ] {
                not_for(k, set, "wet")?;
            }
            StageKind::Wet
        }
        "run" => {
            not_for("pressure_tolerance", s.pressure_tolerance.is_some(), "run")?;
            not_for("max_unbalanced", s.max_unbalanced.is_some(), "run")?;
            not_for("max_ke_ratio", s.max_ke_ratio.is_some(), "run")?;
            not_for(
                "max_ke_per_particle",
                s.max_ke_per_particle.is_some(),
                "run",
            )?;
            not_for("max_steps", s.max_steps.is_some(), "run")?;
            let steps = c.required(
                &key("steps"),
                s.steps,
                "for a run stage: the number of steps, an integer >= 0",
            )?;
            let pressure = held(s)?;
            let walls = walls_mode(&s.walls, pressure.is_some())?;
            *have_pressure |= pressure.is_some();
            StageKind::Run {
                steps,
                walls,
                pressure,
            }
        }
        k => {
            return Err(c.err(
                &key("kind"),
                format!(
                    "unknown stage kind \"{k}\"; allowed: \"compaction\", \"relaxation\", \"run\", \"triaxial\", \"wet\""
                ),
            ))
        }
    };
    let max_unbalanced = s.max_unbalanced.unwrap_or(1e-3);
    c.positive(&key("max_unbalanced"), max_unbalanced)?;
    // MD: kinetic over elastic energy; CD (no elastic energy): kinetic energy over p V
    let max_ke_ratio = s.max_ke_ratio.unwrap_or(match method {
        Method::Md => 1e-3,
        Method::Cd => 1e-8,
    });
    c.positive(&key("max_ke_ratio"), max_ke_ratio)?;
    let max_ke_per_particle = s
        .max_ke_per_particle
        .map(|v| c.positive(&key("max_ke_per_particle"), v))
        .transpose()?;
    let max_steps = s.max_steps.unwrap_or(DEFAULT_MAX_STEPS);
    if max_steps == 0 {
        return Err(c.err(&key("max_steps"), "must be >= 1"));
    }
    let check_every = s.check_every.unwrap_or(match method {
        Method::Md => 100,
        Method::Cd => 10,
    });
    if check_every == 0 {
        return Err(c.err(&key("check_every"), "must be >= 1"));
    }
    Ok(Stage {
        name: s
            .name
            .clone()
            .unwrap_or_else(|| format!("{}-{}", s.kind, i + 1)),
        kind,
        max_unbalanced,
        max_ke_ratio,
        max_ke_per_particle,
        max_steps,
        check_every,
    })
}
