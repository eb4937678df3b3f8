//! Input layer: reads a `.in` file (TOML), checks it strictly and resolves it into a
//! [`Scene`]. The engine never sees the file format; it only sees the `Scene`.

pub mod error;
pub mod schema;

use std::path::{Path, PathBuf};

pub use error::InputError;
use schema::{Input, StageIn};

/// The method that solves the contacts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Molecular dynamics: soft contacts, explicit time stepping.
    Md,
    /// Contact dynamics: rigid particles, Moreau–Jean stepping, nonlinear Gauss–Seidel.
    Cd,
}

/// The contact-dynamics settings of a scene (`[cd]`), SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CdSettings {
    /// Time step, s.
    pub dt: f64,
    /// θ of the scheme.
    pub theta: f64,
    /// Alert distance, m (None: 1e-3 of the smallest diameter).
    pub alert: Option<f64>,
    /// Share of an existing overlap removed per step, in [0, 1].
    pub push_out: f64,
    /// Solver settings (tolerance, criterion, sweep cap, check and exchange intervals).
    pub solver: crate::cd::nlgs::Settings,
    /// Mass of a stress-controlled wall, kg (None: the particles' total mass).
    pub wall_mass: Option<f64>,
}

/// How the normal damping is given.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Damping {
    /// Restitution coefficient e: c = 2ζ√(kn m*), ζ = −ln e / √(π² + ln² e).
    Restitution(f64),
    /// Rate γn (1/s): c = m* γn.
    Rate(f64),
}

/// Contact material.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    /// Normal stiffness, N/m.
    pub kn: f64,
    /// Tangential stiffness, N/m.
    pub kt: f64,
    /// Normal damping.
    pub damping: Damping,
    /// Tangential damping rate, 1/s (None: half the normal damping coefficient).
    pub gamma_t: Option<f64>,
    /// Friction coefficient.
    pub mu: f64,
    /// Clamp the normal force at zero.
    pub normal_clamp: bool,
}

/// Size distribution of generated particles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SizeDistribution {
    /// Uniform in diameter.
    Uniform,
    /// Equal solid volume per size class (pdf ∝ d⁻³).
    UniformVolume,
}

/// Where the particles come from.
#[derive(Debug, Clone, PartialEq)]
pub enum PackingSource {
    /// A random loose packing generated from a seed.
    Generate {
        /// Number of particles.
        count: usize,
        /// Smallest diameter, m.
        d_min: f64,
        /// Largest diameter, m.
        d_max: f64,
        /// Size distribution.
        distribution: SizeDistribution,
        /// Density, kg/m³.
        density: f64,
        /// Random seed.
        seed: u64,
        /// Solid fraction of the loose packing.
        solid_fraction: f64,
        /// Box aspect ratio.
        aspect: [f64; 3],
    },
    /// A packing read from a file.
    File {
        /// Resolved path.
        path: PathBuf,
        /// Relax deep overlaps instead of refusing them.
        relax: bool,
        /// Largest accepted overlap, fraction of the smaller radius.
        max_overlap: f64,
    },
}

/// Wall behaviour during a stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WallMode {
    /// Walls do not move.
    Fixed,
    /// Walls are servo-controlled to hold the last compaction pressure.
    Servo,
}

/// The liquid of a wet scene, SI units (physics.md §3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wet {
    /// Gravimetric water content (liquid mass over solid mass).
    pub water_content: f64,
    /// Liquid density, kg/m³.
    pub density: f64,
    /// Surface tension, N/m.
    pub surface_tension: f64,
    /// Contact angle, radians.
    pub contact_angle: f64,
    /// The decay-length constant c.
    pub lambda_c: f64,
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
    let input: Input = toml::from_str(text).map_err(|e| serde_error(path, text, &e))?;
    validate(path, text, input).map_err(|mut e| {
        if e.line.is_none() && e.file == path {
            e.line = error::locate(text, &e.key);
        }
        e
    })
}

fn serde_error(path: &Path, text: &str, e: &toml::de::Error) -> InputError {
    let msg = e.message().trim().to_string();
    let (line, key) = match e.span() {
        Some(span) => {
            let line = error::line_of(text, span.start);
            (Some(line), key_at(text, span.start, &msg))
        }
        None => (None, String::new()),
    };
    let message = if let Some(field) = between(&msg, "unknown field `", "`") {
        unknown_key_message(field, &msg)
    } else if between(&msg, "missing field `", "`").is_some() {
        format!("is required: {}", required_hint(&key))
    } else if msg.starts_with("invalid type")
        || msg.starts_with("invalid value")
        || msg.starts_with("invalid length")
    {
        plain_expected(&msg)
    } else {
        msg
    };
    InputError {
        file: path.to_path_buf(),
        line,
        key,
        message,
    }
}

/// "unknown field `x`, expected one of `a`, `b`" → the allowed keys and, for a likely typo,
/// the key that was probably meant.
fn unknown_key_message(field: &str, msg: &str) -> String {
    let allowed: Vec<&str> = match msg.split_once(", expected ") {
        Some((_, list)) => list.split('`').skip(1).step_by(2).collect(),
        None => Vec::new(),
    };
    let mut out = format!("unknown key `{field}`");
    let close = allowed
        .iter()
        .map(|a| (edit_distance(field, a), *a))
        .filter(|(d, a)| *d <= 2.max(a.len() / 4) && *d < a.len())
        .min_by_key(|x| x.0);
    if let Some((_, a)) = close {
        out.push_str(&format!(" (did you mean `{a}`?)"));
    }
    if allowed.is_empty() {
        out.push_str("; see docs/input.md for the keys of this table");
    } else {
        let list: Vec<String> = allowed.iter().map(|a| format!("`{a}`")).collect();
        out.push_str(&format!("; allowed keys here: {}", list.join(", ")));
    }
    out
}

/// Levenshtein distance (for "did you mean").
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for j in 0..b.len() {
            let cur = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != b[j]))
                .min(row[j] + 1)
                .min(cur + 1);
            prev = cur;
        }
    }
    row[b.len()]
}

/// What a required key holds, for "missing field" errors (`key` is its dotted path).
fn required_hint(key: &str) -> String {
    let last = key.rsplit('.').next().unwrap_or(key);
    let last = last.split('[').next().unwrap_or(last);
    match last {
        "version" => "the format version of the input file; allowed: 1".into(),
        "method" => "the method; allowed: \"md\", \"cd\"".into(),
        "particles" => "a [particles] table: `count`, `d_min`, `d_max`, `density`, `solid_fraction` to generate a packing, or `file` to read one".into(),
        "material" => "a [material] table with `kn`, `mu` and `restitution` or `gamma_n`".into(),
        "kn" => "the normal stiffness kn, N/m; allowed: a number > 0".into(),
        "mu" => "the friction coefficient; allowed: a number >= 0".into(),
        "stage" => "at least one [[stage]] table; allowed kinds: \"compaction\", \"relaxation\", \"run\", \"triaxial\", \"wet\"".into(),
        "kind" => "the stage kind; allowed: \"compaction\", \"relaxation\", \"run\", \"triaxial\", \"wet\"".into(),
        _ => "see docs/input.md".into(),
    }
}

/// Rewrites serde's "expected f64" and the like in words.
fn plain_expected(msg: &str) -> String {
    let Some((head, expected)) = msg.rsplit_once(", expected ") else {
        return msg.to_string();
    };
    let words = match expected.trim() {
        "f64" | "f32" => "a number (e.g. 1.0e3, without quotes)".to_string(),
        "u64" | "u32" | "usize" => "a non-negative integer (e.g. 100, without quotes)".to_string(),
        "a boolean" => "true or false (without quotes)".to_string(),
        "a string" => "a quoted string (e.g. \"md\")".to_string(),
        "a sequence" => "an array (e.g. [1.0, 1.0, 1.0])".to_string(),
        e if e.starts_with("an array of length") => {
            format!("{e} (e.g. [1.0, 1.0, 1.0])")
        }
        e => e.to_string(),
    };
    format!("{head}; allowed: {words}")
}

fn between<'a>(s: &'a str, a: &str, b: &str) -> Option<&'a str> {
    let i = s.find(a)? + a.len();
    let j = s[i..].find(b)? + i;
    Some(&s[i..j])
}

/// The dotted key at a byte offset: the table header in force there plus the key on the line.
fn key_at(text: &str, offset: usize, msg: &str) -> String {
    let upto = &text[..offset.min(text.len())];
    let line_start = upto.rfind('\n').map(|p| p + 1).unwrap_or(0);
    let line_end = text[line_start..]
        .find('\n')
        .map(|p| p + line_start)
        .unwrap_or(text.len());
    let line = text[line_start..line_end].trim();
    let mut header = String::new();
    let mut stage_index: i64 = -1;
    for l in text[..line_start].lines() {
        let l = l.trim();
        if l.starts_with("[[") {
            let name = l.trim_matches(|c| c == '[' || c == ']').trim().to_string();
            if name == "stage" {
                stage_index += 1;
                header = format!("stage[{stage_index}]");
            } else {
                header = name;
            }
        } else if l.starts_with('[') {
            header = l.trim_matches(|c| c == '[' || c == ']').trim().to_string();
        }
    }
    let field =
        between(msg, "unknown field `", "`").or_else(|| between(msg, "missing field `", "`"));
    let here = if line.starts_with('[') {
        let l = line.trim_matches(|c| c == '[' || c == ']').trim();
        if line.starts_with("[[") && l == "stage" {
            format!("stage[{}]", stage_index + 1)
        } else {
            l.to_string()
        }
    } else {
        let k = line.split('=').next().unwrap_or("").trim().to_string();
        if header.is_empty() {
            k
        } else {
            format!("{header}.{k}")
        }
    };
    match field {
        Some(f) if line.starts_with('[') || line.is_empty() => {
            if here.is_empty() {
                f.to_string()
            } else {
                format!("{here}.{f}")
            }
        }
        Some(f) if !line.contains(f) => {
            if header.is_empty() {
                f.to_string()
            } else {
                format!("{header}.{f}")
            }
        }
        _ => here,
    }
}

struct Checker<'a> {
    path: &'a Path,
}

impl Checker<'_> {
    fn err(&self, key: &str, msg: impl Into<String>) -> InputError {
        InputError::unlocated(self.path, key, msg)
    }
    fn positive(&self, key: &str, v: f64) -> Result<f64, InputError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(self.err(key, format!("must be a finite number > 0, got {v}")))
        }
    }
    fn non_negative(&self, key: &str, v: f64) -> Result<f64, InputError> {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(self.err(key, format!("must be a finite number >= 0, got {v}")))
        }
    }
    fn required<T>(&self, key: &str, v: Option<T>, why: &str) -> Result<T, InputError> {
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
    let cd = cd_settings(&c, method, &inp)?;
    let cohesion = wet(&c, inp.effects.cohesion, inp.liquid.as_ref())?;
    let gravity = match inp.effects.gravity {
        Some(g) if g.iter().any(|x| !x.is_finite()) => {
            return Err(c.err("effects.gravity", "must be three finite numbers (m/s²)"))
        }
        g => g,
    };

    // Material.
    let m = &inp.material;
    if method == Method::Cd {
        for (k, set) in [
            ("kn", m.kn.is_some()),
            ("kt", m.kt.is_some()),
            ("restitution", m.restitution.is_some()),
            ("gamma_n", m.gamma_n.is_some()),
            ("gamma_t", m.gamma_t.is_some()),
        ] {
            if set {
                return Err(c.err(
                    &format!("material.{k}"),
                    "is not used by method = \"cd\" (rigid particles: friction `mu` is the only material parameter); allowed in [material]: `mu`",
                ));
            }
        }
    }
    let kn = match (m.kn, method) {
        (Some(kn), _) => c.positive("material.kn", kn)?,
        (None, Method::Md) => {
            return Err(c.err(
                "material.kn",
                "is required: the normal stiffness kn, N/m; allowed: a number > 0",
            ))
        }
        // rigid: no stiffness (the MD laws are never built)
        (None, Method::Cd) => 1.0,
    };
    let kt = match m.kt {
        Some(kt) => c.non_negative("material.kt", kt)?,
        None => 2.0 / 7.0 * kn,
    };
    let damping = match (m.restitution, m.gamma_n) {
        (Some(_), Some(_)) => {
            return Err(c.err(
                "material.gamma_n",
                "give either `restitution` or `gamma_n`, not both",
            ))
        }
        (Some(e), None) => {
            if !(e > 0.0 && e <= 1.0) {
                return Err(c.err(
                    "material.restitution",
                    format!("must be in (0, 1], got {e}"),
                ));
            }
            Damping::Restitution(e)
        }
        (None, Some(g)) => Damping::Rate(c.non_negative("material.gamma_n", g)?),
        (None, None) if method == Method::Cd => Damping::Restitution(1.0),
        (None, None) => {
            return Err(c.err(
                "material.restitution",
                "is required: the normal restitution coefficient, allowed (0, 1] (or give `gamma_n` instead, a damping rate >= 0 in 1/s)",
            ))
        }
    };
    let gamma_t = match m.gamma_t {
        Some(g) => Some(c.non_negative("material.gamma_t", g)?),
        None => None,
    };
    if !(m.mu.is_finite() && m.mu >= 0.0) {
        return Err(c.err(
            "material.mu",
            format!("must be a finite number >= 0, got {}", m.mu),
        ));
    }
    if inp.effects.friction && kt == 0.0 && m.mu > 0.0 {
        return Err(c.err(
            "material.kt",
            "must be > 0 when friction is on with mu > 0 (or set effects.friction = false)",
        ));
    }
    let material = Material {
        kn,
        kt,
        damping,
        gamma_t,
        mu: m.mu,
        normal_clamp: m.normal_clamp,
    };

    // Particles.
    let p = &inp.particles;
    let packing = if let Some(f) = &p.file {
        for (k, set) in [
            ("count", p.count.is_some()),
            ("d_min", p.d_min.is_some()),
            ("d_max", p.d_max.is_some()),
            ("density", p.density.is_some()),
            ("solid_fraction", p.solid_fraction.is_some()),
        ] {
            if set {
                return Err(c.err(
                    &format!("particles.{k}"),
                    "is not allowed with `particles.file` (the file gives the particles)",
                ));
            }
        }
        let base = path.parent().unwrap_or(Path::new("."));
        let fp = base.join(f);
        if !fp.is_file() {
            return Err(c.err(
                "particles.file",
                format!("cannot read the packing file {}", fp.display()),
            ));
        }
        let ext = fp.extension().and_then(|e| e.to_str()).unwrap_or("");
        if ext != "csv" && ext != "h5" {
            return Err(c.err(
                "particles.file",
                format!("unknown packing format \".{ext}\"; allowed: .csv, .h5"),
            ));
        }
        let relax = match p.overlap.as_str() {
            "refuse" => false,
            "relax" => true,
            o => {
                return Err(c.err(
                    "particles.overlap",
                    format!("unknown value \"{o}\"; allowed: \"refuse\", \"relax\""),
                ))
            }
        };
        let max_overlap = c.positive("particles.max_overlap", p.max_overlap)?;
        PackingSource::File {
            path: fp,
            relax,
            max_overlap,
        }
    } else {
        let why = |what: &str| {
            format!("for a generated packing: {what} (or give `particles.file` to read a packing)")
        };
        let count = c.required(
            "particles.count",
            p.count,
            &why(&format!(
                "the number of particles, an integer in [1, {}]",
                u32::MAX / 2
            )),
        )?;
        if count == 0 || count > u32::MAX as u64 / 2 {
            return Err(c.err(
                "particles.count",
                format!("must be in [1, {}], got {count}", u32::MAX / 2),
            ));
        }
        let d_min = c.positive(
            "particles.d_min",
            c.required(
                "particles.d_min",
                p.d_min,
                &why("the smallest diameter in m, a number > 0"),
            )?,
        )?;
        let d_max = c.positive(
            "particles.d_max",
            c.required(
                "particles.d_max",
                p.d_max,
                &why("the largest diameter in m, a number >= d_min"),
            )?,
        )?;
        if d_max < d_min {
            return Err(c.err(
                "particles.d_max",
                format!("must be >= d_min ({d_min}), got {d_max}"),
            ));
        }
        let density = c.positive(
            "particles.density",
            c.required(
                "particles.density",
                p.density,
                &why("the solid density in kg/m³, a number > 0"),
            )?,
        )?;
        let nu = c.required(
            "particles.solid_fraction",
            p.solid_fraction,
            &why("the solid fraction of the loose packing, in (0, 0.4]"),
        )?;
        if !(nu > 0.0 && nu < 0.74) {
            return Err(c.err(
                "particles.solid_fraction",
                format!("must be in (0, 0.4] (the solid fraction of the generated loose packing; no sphere packing exceeds 0.74), got {nu}"),
            ));
        }
        if nu > 0.4 {
            return Err(c.err(
                "particles.solid_fraction",
                format!("{nu} is too dense for a random loose packing (random sequential addition reaches about 0.35); allowed: (0, 0.4]"),
            ));
        }
        // every sphere's volume and the box's must be ordinary double-precision numbers
        let sphere = |d: f64| std::f64::consts::PI / 6.0 * d * d * d;
        if !(sphere(d_min) >= f64::MIN_POSITIVE) {
            return Err(c.err(
                "particles.d_min",
                format!("{d_min:e} m is too small: the volume of such a sphere is not representable in double precision; allowed: at least 1.6e-102 m (diameters are in m, e.g. 1e-3)"),
            ));
        }
        let box_volume = count as f64 * sphere(d_max) / nu;
        if !box_volume.is_finite() {
            return Err(c.err(
                "particles.d_max",
                format!("{d_max:e} m is too large: the box of {count} such spheres at solid fraction {nu} is beyond the range of double precision ({box_volume:e} m³); allowed: count × π d_max³ / (6 solid_fraction) below 1.8e308 m³ (diameters are in m, e.g. 1e-3)"),
            ));
        }
        let distribution = match p.distribution.as_str() {
            "uniform" => SizeDistribution::Uniform,
            "uniform_volume" => SizeDistribution::UniformVolume,
            d => {
                return Err(c.err(
                    "particles.distribution",
                    format!(
                        "unknown distribution \"{d}\"; allowed: \"uniform\", \"uniform_volume\""
                    ),
                ))
            }
        };
        for (i, a) in p.aspect.iter().enumerate() {
            c.positive(&format!("particles.aspect[{i}]"), *a)?;
        }
        PackingSource::Generate {
            count: count as usize,
            d_min,
            d_max,
            distribution,
            density,
            seed: p.seed,
            solid_fraction: nu,
            aspect: p.aspect,
        }
    };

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
                && !fp_is_h5(&packing)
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
    let max_wall_speed = match inp.walls.max_speed {
        Some(v) => Some(c.positive("walls.max_speed", v)?),
        None => None,
    };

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
    let skin = match md.skin {
        Some(s) => Some(c.positive("md.skin", s)?),
        None => None,
    };

    // Stages.
    if inp.stages.is_empty() {
        return Err(c.err("stage", "at least one [[stage]] is required"));
    }
    let mut stages = Vec::new();
    let mut have_pressure = false;
    for (i, s) in inp.stages.iter().enumerate() {
        stages.push(stage(&c, i, s, &periodic, &mut have_pressure, method)?);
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
    })
}

/// The `[liquid]` table, checked against `effects.cohesion`.
fn wet(c: &Checker, on: bool, l: Option<&schema::LiquidIn>) -> Result<Option<Wet>, InputError> {
    if !on {
        if l.is_some() {
            return Err(c.err(
                "liquid",
                "a [liquid] table needs effects.cohesion = true (a dry scene has no liquid); allowed: remove it, or set effects.cohesion = true",
            ));
        }
        return Ok(None);
    }
    let d = schema::LiquidIn::default();
    let l = l.unwrap_or(&d);
    let water_content = l.water_content.unwrap_or(0.007);
    if !(water_content.is_finite() && (0.0..=0.1).contains(&water_content)) {
        return Err(c.err(
            "liquid.water_content",
            format!("{water_content} is not a gravimetric water content of the pendular state the bridge model describes; allowed: [0, 0.1] (the paper uses 0.007)"),
        ));
    }
    let density = c.positive("liquid.density", l.density.unwrap_or(1000.0))?;
    let surface_tension = c.positive(
        "liquid.surface_tension",
        l.surface_tension.unwrap_or(0.0728),
    )?;
    let theta = l.contact_angle.unwrap_or(0.0);
    if !(theta.is_finite() && (0.0..90.0).contains(&theta)) {
        return Err(c.err(
            "liquid.contact_angle",
            format!("must be in degrees in [0, 90) (a bridge attracts only when cos θ > 0), got {theta}"),
        ));
    }
    let lambda_c = c.positive("liquid.lambda_c", l.lambda_c.unwrap_or(0.9))?;
    Ok(Some(Wet {
        water_content,
        density,
        surface_tension,
        contact_angle: theta.to_radians(),
        lambda_c,
    }))
}

fn fp_is_h5(p: &PackingSource) -> bool {
    matches!(p, PackingSource::File { path, .. } if path.extension().is_some_and(|e| e == "h5"))
}

/// The `[cd]` table: required with method = "cd", refused otherwise, and the MD-only
/// tables and keys refused with it.
fn cd_settings(c: &Checker, method: Method, inp: &Input) -> Result<Option<CdSettings>, InputError> {
    use crate::cd::nlgs::{Criterion, Settings};
    if method == Method::Md {
        if inp.cd.is_some() {
            return Err(c.err(
                "cd",
                "the [cd] table belongs to method = \"cd\"; this input has method = \"md\" (its settings are in [md])",
            ));
        }
        return Ok(None);
    }
    if inp.md.is_some() {
        return Err(c.err(
            "md",
            "the [md] table belongs to method = \"md\"; a contact-dynamics input has a [cd] table instead",
        ));
    }
    if inp.effects.cohesion {
        return Err(c.err(
            "effects.cohesion",
            "capillary cohesion is available with method = \"md\" only (the wet samples S6 and S7 are MD); allowed with \"cd\": false",
        ));
    }
    for (k, set) in [
        ("servo_gain", inp.walls.servo_gain.is_some()),
        ("max_speed", inp.walls.max_speed.is_some()),
        ("inertial_number", inp.walls.inertial_number.is_some()),
    ] {
        if set {
            return Err(c.err(
                &format!("walls.{k}"),
                "belongs to MD's wall servo; in contact dynamics a stress-controlled wall is a rigid body under the force p A (its mass is cd.wall_mass); allowed in [walls] with \"cd\": `friction`",
            ));
        }
    }
    let Some(t) = &inp.cd else {
        return Err(c.err(
            "cd",
            "is required with method = \"cd\": a [cd] table with at least `dt`, the time step in s",
        ));
    };
    let dt = c.positive(
        "cd.dt",
        c.required(
            "cd.dt",
            t.dt,
            "with method = \"cd\": the time step in s, a number > 0",
        )?,
    )?;
    let theta = t.theta.unwrap_or(1.0);
    if !(0.5..=1.0).contains(&theta) {
        return Err(c.err("cd.theta", format!("must be in [0.5, 1], got {theta}")));
    }
    let alert = match t.alert {
        Some(a) => Some(c.non_negative("cd.alert", a)?),
        None => None,
    };
    let push_out = t.push_out.unwrap_or(0.0);
    if !(0.0..=1.0).contains(&push_out) {
        return Err(c.err(
            "cd.push_out",
            format!("must be in [0, 1] (the share of an overlap removed per step), got {push_out}"),
        ));
    }
    let tolerance = t.tolerance.unwrap_or(1e-4);
    if !(tolerance.is_finite() && tolerance > 0.0 && tolerance < 1.0) {
        return Err(c.err(
            "cd.tolerance",
            format!("must be in (0, 1), got {tolerance}"),
        ));
    }
    let criterion = match t.criterion.as_deref().unwrap_or("residual") {
        "residual" => Criterion::Residual,
        "change" => Criterion::Change,
        "both" => Criterion::Both,
        "max" => Criterion::Max,
        o => {
            return Err(c.err(
                "cd.criterion",
                format!(
                "unknown criterion \"{o}\"; allowed: \"residual\", \"change\", \"both\", \"max\""
            ),
            ))
        }
    };
    let count = |k: &str, v: Option<u64>, d: u64| -> Result<usize, InputError> {
        let v = v.unwrap_or(d);
        if v == 0 || v > u32::MAX as u64 {
            return Err(c.err(
                &format!("cd.{k}"),
                format!("must be an integer in [1, {}], got {v}", u32::MAX),
            ));
        }
        Ok(v as usize)
    };
    let solver = Settings {
        tolerance,
        max_sweeps: count("max_sweeps", t.max_sweeps, 10_000)?,
        check_every: count("check_every", t.check_every, 10)?,
        criterion,
        exchange_every: count("exchange_every", t.exchange_every, 1)?,
    };
    let wall_mass = match t.wall_mass {
        Some(m) => Some(c.positive("cd.wall_mass", m)?),
        None => None,
    };
    Ok(Some(CdSettings {
        dt,
        theta,
        alert,
        push_out,
        solver,
        wall_mass,
    }))
}

fn stage(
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
                "compaction" => "`kind`, `name`, `pressure`, `pressure_tolerance`, `max_unbalanced`, `max_ke_ratio`, `max_ke_per_particle`, `max_steps`, `check_every`",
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
            *have_pressure = true;
            StageKind::Compaction {
                pressure: p,
                tolerance: tol,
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
    let max_ke_per_particle = match s.max_ke_per_particle {
        Some(v) => Some(c.positive(&key("max_ke_per_particle"), v)?),
        None => None,
    };
    let max_steps = s.max_steps.unwrap_or(1_000_000);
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
