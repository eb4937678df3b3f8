//! Input layer: reads a `.in` file (TOML), checks it strictly and resolves it into a
//! [`Scene`]. The engine never sees the file format; it only sees the `Scene`.

mod cd;
pub mod error;
mod material;
mod packing;
pub mod schema;
mod shape;
mod stages;

use std::path::{Path, PathBuf};

pub use cd::CdSettings;
pub use error::InputError;
pub use material::{Damping, Material, Normal, Wet};
pub use packing::PackingSource;
use schema::Input;
pub use shape::{ShapeSpec, Solid};
pub use stages::{Stage, StageKind, WallMode};

/// The method that solves the contacts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Molecular dynamics: soft contacts, explicit time stepping.
    Md,
    /// Contact dynamics: rigid particles, Moreau–Jean stepping, nonlinear Gauss–Seidel.
    Cd,
}

pub use crate::particles::generate::SizeDistribution;

/// A validated scene: everything the engine needs, in SI units.
#[derive(Debug, Clone)]
pub struct Scene {
    /// The input file.
    pub path: PathBuf,
    /// Its text (stored in output files).
    pub text: String,
    /// Title.
    pub title: String,
    /// Method.
    pub method: Method,
    /// The contact-dynamics settings (method = "cd").
    pub cd: Option<CdSettings>,
    /// Particles.
    pub packing: PackingSource,
    /// Material.
    pub material: Material,
    /// Friction on.
    pub friction: bool,
    /// Gravity vector, if any.
    pub gravity: Option<[f64; 3]>,
    /// Periodic axes.
    pub periodic: [bool; 3],
    /// Box corners given in the input.
    pub box_lo: Option<[f64; 3]>,
    /// Upper corner.
    pub box_hi: Option<[f64; 3]>,
    /// Servo gain (None: 0.5 dt/tc).
    pub servo_gain: Option<f64>,
    /// Largest wall speed (None: derived).
    pub max_wall_speed: Option<f64>,
    /// Wall friction coefficient.
    pub wall_friction: f64,
    /// Inertial number of the wall servo.
    pub inertial_number: f64,
    /// Time step given directly.
    pub dt: Option<f64>,
    /// Time step as a fraction of tc.
    pub dt_fraction: f64,
    /// Verlet skin (None: 0.1 d_min).
    pub skin: Option<f64>,
    /// Stages.
    pub stages: Vec<Stage>,
    /// Output settings.
    pub output: schema::OutputIn,
    /// Checkpoint settings.
    pub checkpoint: schema::CheckpointIn,
    /// Load-balance threshold (busiest rank's work over the mean).
    pub balance_threshold: f64,
    /// Balance by pair candidates (true) or particle counts.
    pub balance_by_pairs: bool,
    /// The liquid, when capillary cohesion is on.
    pub cohesion: Option<Wet>,
    /// The particles' shape.
    pub shape: ShapeSpec,
}

/// Largest accepted time step as a fraction of the contact time (physics.md §1).
pub const DT_STABILITY_FRACTION: f64 = 1.0 / 25.0;

/// Reads and validates an input file.
pub fn load(path: &Path) -> Result<Scene, InputError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| InputError::new(path, "", format!("cannot read the input file: {e}")))?;
    parse(path, &text)
}

/// Parses and validates an input text (the file name is used in messages only).
pub fn parse(path: &Path, text: &str) -> Result<Scene, InputError> {
    let input: Input = toml::from_str(text).map_err(|e| error::serde_error(path, text, &e))?;
    validate(path, text, input).map_err(|mut e| {
        if e.line.is_none() && e.file == path {
            e.line = error::locate(text, &e.key);
        }
        e
    })
}

/// Checks values for the messages of one input file.
pub(crate) struct Checker<'a> {
    path: &'a Path,
}

impl Checker<'_> {
    pub(crate) fn err(&self, key: &str, msg: impl Into<String>) -> InputError {
        InputError::unlocated(self.path, key, msg)
    }
    pub(crate) fn positive(&self, key: &str, v: f64) -> Result<f64, InputError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(self.err(key, format!("must be a finite number > 0, got {v}")))
        }
    }
    pub(crate) fn non_negative(&self, key: &str, v: f64) -> Result<f64, InputError> {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(self.err(key, format!("must be a finite number >= 0, got {v}")))
        }
    }
    pub(crate) fn required<T>(&self, key: &str, v: Option<T>, why: &str) -> Result<T, InputError> {
        v.ok_or_else(|| self.err(key, format!("is required {why}")))
    }
}

fn validate(path: &Path, text: &str, inp: Input) -> Result<Scene, InputError> {
    let c = Checker { path };
    if inp.version != 1 {
        return Err(c.err(
            "version",
            format!("unsupported format version {}; allowed: 1", inp.version),
        ));
    }
    let method = match inp.method.as_str() {
        "md" => Method::Md,
        "cd" => Method::Cd,
        m => {
            return Err(c.err(
                "method",
                format!("unknown method \"{m}\"; allowed: \"md\", \"cd\""),
            ))
        }
    };
    let cd = cd::cd_settings(&c, method, &inp)?;
    let cohesion = material::wet(&c, inp.effects.cohesion, inp.liquid.as_ref())?;
    let gravity = match inp.effects.gravity {
        Some(g) if g.iter().any(|x| !x.is_finite()) => {
            return Err(c.err("effects.gravity", "must be three finite numbers (m/s²)"))
        }
        g => g,
    };

    let material = material::material(&c, method, &inp)?;

    let packing = packing::packing(&c, path, &inp.particles)?;
    let shape = shape::shape(
        &c,
        method,
        inp.effects.cohesion,
        inp.particles.seed,
        inp.shape.as_ref(),
    )?;

    // Box.
    let mut periodic = [false; 3];
    for (i, b) in inp.sbox.boundary.iter().enumerate() {
        periodic[i] = match b.as_str() {
            "walls" => false,
            "periodic" => true,
            o => {
                return Err(c.err(
                    &format!("box.boundary[{i}]"),
                    format!("unknown boundary \"{o}\"; allowed: \"walls\", \"periodic\""),
                ))
            }
        };
    }
    match (inp.sbox.lo, inp.sbox.hi) {
        (Some(lo), Some(hi)) => {
            for i in 0..3 {
                if !(lo[i].is_finite() && hi[i].is_finite() && hi[i] > lo[i]) {
                    return Err(c.err(
                        "box.hi",
                        format!(
                            "must be finite and above box.lo on every axis (axis {i}: lo {} hi {})",
                            lo[i], hi[i]
                        ),
                    ));
                }
            }
        }
        (None, None) => {
            if matches!(packing, PackingSource::File { .. })
                && periodic.iter().any(|&x| x)
                && !packing::is_h5(&packing)
            {
                return Err(c.err(
                    "box.lo",
                    "is required (with box.hi) for a CSV packing with periodic axes",
                ));
            }
        }
        _ => return Err(c.err("box.lo", "give both `box.lo` and `box.hi`, or neither")),
    }
    if matches!(packing, PackingSource::Generate { .. }) && inp.sbox.lo.is_some() {
        return Err(c.err("box.lo", "is not allowed with a generated packing (its box follows from count and solid_fraction)"));
    }

    // Walls.
    let g = inp.walls.servo_gain;
    if let Some(g) = g {
        if !(g > 0.0 && g <= 1.0) {
            return Err(c.err("walls.servo_gain", format!("must be in (0, 1], got {g}")));
        }
    }
    let max_wall_speed = inp
        .walls
        .max_speed
        .map(|v| c.positive("walls.max_speed", v))
        .transpose()?;

    // MD.
    let md = inp.md.clone().unwrap_or_default();
    if method == Method::Md && md.dt.is_some() && md.dt_fraction.is_some() {
        return Err(c.err(
            "md.dt_fraction",
            "give either `dt` or `dt_fraction`, not both",
        ));
    }
    let dt = match md.dt {
        Some(dt) => Some(c.positive("md.dt", dt)?),
        None => None,
    };
    let dt_fraction = match md.dt_fraction {
        Some(f) => {
            let f = c.positive("md.dt_fraction", f)?;
            if f > DT_STABILITY_FRACTION {
                return Err(c.err("md.dt_fraction", format!("{f} is above the stability limit: allowed (0, {DT_STABILITY_FRACTION}] (dt <= tc/25, see docs/models.md)")));
            }
            f
        }
        None => 0.02,
    };
    let skin = md.skin.map(|s| c.positive("md.skin", s)).transpose()?;

    // Stages.
    if inp.stages.is_empty() {
        return Err(c.err("stage", "at least one [[stage]] is required"));
    }
    let mut stages = Vec::new();
    let mut have_pressure = false;
    for (i, s) in inp.stages.iter().enumerate() {
        stages.push(stages::stage(
            &c,
            i,
            s,
            &periodic,
            &mut have_pressure,
            method,
        )?);
    }
    let wet_stages: Vec<usize> = (0..stages.len())
        .filter(|&i| stages[i].kind == StageKind::Wet)
        .collect();
    if let Some(&i) = wet_stages.first() {
        if cohesion.is_none() {
            return Err(c.err(
                &format!("stage[{i}].kind"),
                "\"wet\" distributes the liquid of a wet scene: it needs effects.cohesion = true (and a [liquid] table, or its defaults)",
            ));
        }
    }
    if let Some(&i) = wet_stages.get(1) {
        return Err(c.err(
            &format!("stage[{i}].kind"),
            "the liquid is distributed once: only one \"wet\" stage is allowed",
        ));
    }

    // Load balance.
    let balance_threshold = inp.balance.threshold.unwrap_or(1.1);
    if !(balance_threshold.is_finite() && balance_threshold > 1.0) {
        return Err(c.err(
            "balance.threshold",
            format!("{balance_threshold} is not allowed: the imbalance (busiest rank's work over the mean) is at least 1; allowed: a number > 1, e.g. 1.1"),
        ));
    }
    let balance_by_pairs = match inp.balance.weight.as_deref().unwrap_or("pairs") {
        "pairs" => true,
        "particles" => false,
        other => {
            return Err(c.err(
                "balance.weight",
                format!("\"{other}\" is not a balance weight; allowed: \"pairs\", \"particles\""),
            ))
        }
    };

    // Output.
    if inp.output.log_every == 0 {
        return Err(c.err("output.log_every", "must be >= 1"));
    }
    let m = inp.checkpoint.every_minutes;
    if !(m.is_finite() && m >= 0.0) {
        return Err(c.err(
            "checkpoint.every_minutes",
            format!("{m} is not a duration; allowed: a number of minutes >= 0 (0: no checkpoint by time)"),
        ));
    }

    Ok(Scene {
        path: path.to_path_buf(),
        text: text.to_string(),
        title: inp.title.clone(),
        method,
        cd,
        packing,
        material,
        friction: inp.effects.friction,
        gravity,
        periodic,
        box_lo: inp.sbox.lo,
        box_hi: inp.sbox.hi,
        servo_gain: g,
        max_wall_speed,
        wall_friction: c.non_negative("walls.friction", inp.walls.friction)?,
        inertial_number: c.positive(
            "walls.inertial_number",
            inp.walls.inertial_number.unwrap_or(5e-3),
        )?,
        dt,
        dt_fraction,
        skin,
        stages,
        output: inp.output.clone(),
        checkpoint: inp.checkpoint.clone(),
        balance_threshold,
        balance_by_pairs,
        cohesion,
        shape,
    })
}
