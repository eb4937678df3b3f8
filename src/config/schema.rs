//! The input schema: what a `.in` file may contain (TOML, parsed with serde).
//!
//! Every struct refuses unknown keys. Units are SI. Defaults are given on each field and in
//! `docs/input.md`, which documents every key.

use serde::Deserialize;

/// The whole input file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Input {
    /// Format version of the input file. Only `1` exists.
    pub version: u32,
    /// Free text, echoed in the log and the output files.
    #[serde(default)]
    pub title: String,
    /// The method: `"md"` (molecular dynamics) or `"cd"` (contact dynamics).
    pub method: String,
    /// The particles: generated or read from a file.
    pub particles: ParticlesIn,
    /// Contact material parameters.
    pub material: MaterialIn,
    /// The effects the scene calls for; only these are simulated.
    #[serde(default)]
    pub effects: EffectsIn,
    /// The simulation box and its boundaries.
    #[serde(rename = "box", default)]
    pub sbox: BoxIn,
    /// Servo-controlled walls.
    #[serde(default)]
    pub walls: WallsIn,
    /// Molecular-dynamics numerical parameters.
    pub md: Option<MdIn>,
    /// Contact-dynamics numerical parameters.
    pub cd: Option<CdIn>,
    /// The protocol: an ordered list of stages.
    #[serde(rename = "stage")]
    pub stages: Vec<StageIn>,
    /// Output: log and saved states.
    #[serde(default)]
    pub output: OutputIn,
    /// Checkpoints: when the run writes one to continue from.
    #[serde(default)]
    pub checkpoint: CheckpointIn,
    /// Load balance of the rank domains.
    #[serde(default)]
    pub balance: BalanceIn,
    /// The liquid of a wet scene (`effects.cohesion = true`).
    pub liquid: Option<LiquidIn>,
    /// The particles' shape (default: spheres).
    pub shape: Option<ShapeIn>,
}

/// `[shape]`: spheres, or convex polyhedra (CD only; docs/models.md).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShapeIn {
    /// `"sphere"` (default) or `"polyhedron"`.
    #[serde(default = "default_sphere")]
    pub kind: String,
    /// Points of each random hull (default 20).
    pub vertices: Option<u64>,
    /// Semi-axes of the ellipsoid the points lie on (default [1, 1, 1]).
    pub axes: Option<[f64; 3]>,
    /// Distinct random shapes (default 64).
    pub prototypes: Option<u64>,
    /// A regular solid instead: `"cube"`, `"tetrahedron"` or `"octahedron"`.
    pub solid: Option<String>,
    /// Seed of the shapes and orientations (default: `particles.seed`).
    pub seed: Option<u64>,
}

fn default_sphere() -> String {
    "sphere".into()
}

/// `[liquid]`: the liquid bridges of a wet scene (physics.md §3). Defaults: the paper's water.
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct LiquidIn {
    /// Gravimetric water content w: liquid mass over solid mass (default 0.007).
    pub water_content: Option<f64>,
    /// Liquid density, kg/m³ (default 1000).
    pub density: Option<f64>,
    /// Surface tension γs, N/m (default 0.0728, water).
    pub surface_tension: Option<f64>,
    /// Contact angle θ, degrees, in [0, 90) (default 0: perfectly wettable).
    pub contact_angle: Option<f64>,
    /// The constant c of the decay length λ = c r^{-1/2} √(Vb/R') (default 0.9).
    pub lambda_c: Option<f64>,
}

/// `[balance]`
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct BalanceIn {
    /// Re-balance at a neighbour rebuild when the busiest rank's work over the mean exceeds
    /// this (default 1.1; must be > 1).
    pub threshold: Option<f64>,
    /// What the work of a particle is: `"pairs"` (1 plus its pair candidates, default) or
    /// `"particles"` (1 each).
    pub weight: Option<String>,
}

/// `[particles]`
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParticlesIn {
    /// Number of particles to generate (ignored with `file`).
    pub count: Option<u64>,
    /// Smallest diameter, m.
    pub d_min: Option<f64>,
    /// Largest diameter, m.
    pub d_max: Option<f64>,
    /// Diameter distribution: `"uniform"` (uniform in diameter) or `"uniform_volume"`
    /// (each size class carries the same solid volume: pdf of d ∝ d⁻³).
    #[serde(default = "default_distribution")]
    pub distribution: String,
    /// Solid density, kg/m³.
    pub density: Option<f64>,
    /// Seed of the random generator (PCG64) for sizes and positions.
    #[serde(default)]
    pub seed: u64,
    /// Solid fraction of the generated loose packing, in (0, 0.4]: random sequential
    /// addition reaches about 0.35 at most.
    pub solid_fraction: Option<f64>,
    /// Box aspect ratio Lx:Ly:Lz of the generated packing.
    #[serde(default = "default_aspect")]
    pub aspect: [f64; 3],
    /// Read the packing from a file instead: granmpi's HDF5 output (`.h5`) or a CSV of
    /// `id,radius,density,x,y,z[,vx,vy,vz,wx,wy,wz]` (`.csv`). Relative to the input file.
    pub file: Option<String>,
    /// What to do with overlaps deeper than `max_overlap` in a read packing:
    /// `"refuse"` (default) or `"relax"` (quenched steps before stage 1, see docs/models.md).
    #[serde(default = "default_overlap")]
    pub overlap: String,
    /// Largest accepted initial overlap, as a fraction of the smaller radius of the pair.
    #[serde(default = "default_max_overlap")]
    pub max_overlap: f64,
}

/// `[material]`
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialIn {
    /// Normal stiffness kn, N/m.
    pub kn: Option<f64>,
    /// Tangential stiffness kt, N/m (default 2/7 kn).
    pub kt: Option<f64>,
    /// Normal restitution coefficient e in (0, 1]; gives γn = 2ζ√(kn m*). Exclusive with `gamma_n`.
    pub restitution: Option<f64>,
    /// Normal damping rate γn, 1/s: force m* γn vn (LAMMPS granular convention). Exclusive with `restitution`.
    pub gamma_n: Option<f64>,
    /// Tangential damping rate γt, 1/s: force m* γt vt (default: half the normal damping
    /// coefficient, as LAMMPS does).
    pub gamma_t: Option<f64>,
    /// Friction coefficient μ ≥ 0 (used when `effects.friction` is on).
    pub mu: f64,
    /// Clamp the normal force at zero, so that damping never makes a dry contact attractive
    /// (default true; LAMMPS's gran/hooke/history does not clamp: set false to match it).
    #[serde(default = "default_true")]
    pub normal_clamp: bool,
    /// The normal law: `"linear"` (spring–dashpot, `kn`; the default) or `"hertz"` (Hertz with
    /// a Mindlin tangential spring, `young` and `poisson`).
    pub normal: Option<String>,
    /// Young's modulus E, Pa (`normal = "hertz"`).
    pub young: Option<f64>,
    /// Poisson's ratio ν, in (−1, 0.5] (`normal = "hertz"`).
    pub poisson: Option<f64>,
    /// Reference impact velocity, m/s, of the Hertz law's contact time, damping and stiffness
    /// (`normal = "hertz"`; default 1).
    pub impact_velocity: Option<f64>,
}

/// `[effects]`: the physics the scene calls for.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EffectsIn {
    /// Tangential friction (spring with history, Coulomb cap). Default true.
    #[serde(default = "default_true")]
    pub friction: bool,
    /// Gravity vector, m/s², or absent for none.
    pub gravity: Option<[f64; 3]>,
    /// Capillary cohesion between particles (liquid bridges, see `[liquid]`). Default false.
    #[serde(default)]
    pub cohesion: bool,
}

impl Default for EffectsIn {
    fn default() -> Self {
        Self {
            friction: true,
            gravity: None,
            cohesion: false,
        }
    }
}

/// `[box]`
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxIn {
    /// Boundary per axis x, y, z: `"walls"` (two servo-controlled rigid walls) or `"periodic"`.
    #[serde(default = "default_boundaries")]
    pub boundary: [String; 3],
    /// Lower corner, m (required for a read packing with periodic axes; otherwise derived).
    pub lo: Option<[f64; 3]>,
    /// Upper corner, m.
    pub hi: Option<[f64; 3]>,
}

impl Default for BoxIn {
    fn default() -> Self {
        Self {
            boundary: default_boundaries(),
            lo: None,
            hi: None,
        }
    }
}

/// `[walls]`
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallsIn {
    /// Servo gain g in (0, 1]: each step a wall moves by g (F − pA)/K, K = kn × (its contact
    /// count). Default 0.5 dt/tc: the stress error then decays over about 2 tc/dt steps per
    /// (L/d), slower than a wave crosses the sample, so the servo does not oscillate.
    pub servo_gain: Option<f64>,
    /// Largest wall speed, m/s (default: 0.02 <d> / tc).
    pub max_speed: Option<f64>,
    /// Inertial number I of the compaction: walls move at most at the strain rate
    /// I √(p/ρ)/<d> (default 5e-3; quasi-static below about 1e-3).
    pub inertial_number: Option<f64>,
    /// Wall–particle friction coefficient (default 0: frictionless walls, so that a wall's
    /// normal stress is the sample's stress along its axis).
    #[serde(default)]
    pub friction: f64,
}

impl Default for WallsIn {
    fn default() -> Self {
        Self {
            servo_gain: None,
            max_speed: None,
            inertial_number: None,
            friction: 0.0,
        }
    }
}

/// `[md]`
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct MdIn {
    /// Time step, s. Exclusive with `dt_fraction`.
    pub dt: Option<f64>,
    /// Time step as a fraction of the contact time tc (default 0.02 when `dt` is absent).
    pub dt_fraction: Option<f64>,
    /// Verlet skin, m (default 0.1 × d_min).
    pub skin: Option<f64>,
}

/// `[cd]`: contact dynamics (method = "cd").
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct CdIn {
    /// Time step, s (required).
    pub dt: Option<f64>,
    /// θ of the Moreau–Jean scheme, in [0.5, 1] (default 1).
    pub theta: Option<f64>,
    /// Alert distance, m (default 1e-3 of the smallest diameter).
    pub alert: Option<f64>,
    /// Share of an overlap beyond `allowed_overlap` removed per step, in [0, 1] (default 1).
    pub push_out: Option<f64>,
    /// Largest velocity at which an overlap is pushed out, m/s (default: the bound
    /// `max_interpenetration × d_min` per 50 steps).
    pub recovery_velocity: Option<f64>,
    /// Overlap left alone, m: only what exceeds it is pushed out (default: a fifth of the
    /// bound `max_interpenetration × d_min`).
    pub allowed_overlap: Option<f64>,
    /// Largest interpenetration a stage may reach at any step, over the smallest diameter
    /// (default 1e-3): beyond it the stage ends NOT CONVERGED.
    pub max_interpenetration: Option<f64>,
    /// Tolerance of the convergence criterion (default 1e-4).
    pub tolerance: Option<f64>,
    /// "residual" (default), "change", "both", "max", "quad" or "maxm".
    pub criterion: Option<String>,
    /// The order of a sweep: "list" (default: every contact in key order) or "slabs"
    /// (slabs of one parity at once on the rank's threads; the same bits for any number).
    pub sweep: Option<String>,
    /// Sweep cap per step (default 10,000).
    pub max_sweeps: Option<u64>,
    /// Sweeps between two evaluations of the criterion (default 10).
    pub check_every: Option<u64>,
    /// Sweeps between two halo exchanges in a distributed solve (default 1).
    pub exchange_every: Option<u64>,
    /// Mass of a stress-controlled wall, kg (default: the particles' total mass × their
    /// mean diameter / the cube root of the initial box volume, a layer of particles).
    pub wall_mass: Option<f64>,
    /// A stress-controlled wall's speed is capped at this many steps of the pressure's push
    /// `p A dt / M` (default 3): the wall's stress overshoots p by at most this factor when
    /// the packing jams and stops it within a step.
    pub wall_overshoot: Option<f64>,
    /// Times a step whose solve reaches `max_sweeps` is redone as two steps of half the
    /// time step (default 3: down to dt / 8).
    pub max_halvings: Option<u64>,
    /// Times a step whose solve moved a body faster than its detection's alert distance
    /// allowed for is detected and solved again (default 3).
    pub max_redetections: Option<u64>,
    /// The largest overlap a contact may gain in a step beyond what its anticipated gap
    /// allows, over the smallest diameter: a solve whose criterion is met sweeps on while a
    /// contact's normal velocity leaves more (default, polyhedra: the push-out's recovery
    /// per step, `max_interpenetration / 50`; spheres: no such check).
    pub max_violation: Option<f64>,
    /// The largest second-order term, over the smallest diameter, that the rotations of a
    /// step leave out of a contact point's linearised gap, estimated as
    /// `φ s + (φ_a² |l_a| + φ_b² |l_b|) / 2` (φ = |ω| dt, s the distance the point slides):
    /// a step beyond it is redone as two half steps, up to `max_halvings` times
    /// (polyhedra; default the allowed overlap, `max_interpenetration / 5`).
    pub max_turn_error: Option<f64>,
}

/// One `[[stage]]` of the protocol.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageIn {
    /// `"compaction"`, `"relaxation"`, `"run"`, `"triaxial"` or `"wet"` (distribute the
    /// liquid).
    pub kind: String,
    /// Name for the log (default: the kind and its index).
    pub name: Option<String>,
    /// Confining pressure, Pa (compaction, > 0); for relaxation and run stages with
    /// `walls = "servo"`, the pressure the walls hold (>= 0; default: the last one).
    pub pressure: Option<f64>,
    /// Relative tolerance on every wall's stress, |σw − p| ≤ tol p (compaction; default 0.01).
    pub pressure_tolerance: Option<f64>,
    /// Compaction: the pressure rises linearly over this many steps, `p k / ramp_steps` at
    /// the stage's k-th step, then holds (default 0: the whole pressure from the first step).
    pub ramp_steps: Option<u64>,
    /// Largest unbalanced-force ratio at equilibrium (default 1e-3).
    pub max_unbalanced: Option<f64>,
    /// Largest ratio of translational kinetic to elastic energy at equilibrium (default 1e-3).
    pub max_ke_ratio: Option<f64>,
    /// Largest translational kinetic energy per particle at equilibrium, J (default: none,
    /// only the ratio to the elastic energy is tested).
    pub max_ke_per_particle: Option<f64>,
    /// Cap on the steps of an equilibrium stage (default 1,000,000); "not converged" when hit.
    pub max_steps: Option<u64>,
    /// Number of steps of a `run` stage.
    pub steps: Option<u64>,
    /// Walls during relaxation/run: `"fixed"` (default) or `"servo"` (hold the last pressure).
    pub walls: Option<String>,
    /// Steps between two equilibrium checks (default 100).
    pub check_every: Option<u64>,
    /// Triaxial stage: the compressed axis, `"x"`, `"y"` or `"z"`.
    pub axis: Option<String>,
    /// Triaxial stage: the axial strain rate, 1/s (> 0; the axial walls move at a constant
    /// speed, `strain_rate × L0 / 2` each).
    pub strain_rate: Option<f64>,
    /// Triaxial stage: the axial strain at which it ends, `(L0 − L) / L0`, in (0, 0.5].
    pub strain: Option<f64>,
}

/// `[output]`
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputIn {
    /// Steps between two log lines (default 1000).
    #[serde(default = "default_log_every")]
    pub log_every: u64,
    /// Save a state file `stage-<k>.h5` at the end of every stage (default true); `final.h5` is always written.
    #[serde(default = "default_true")]
    pub save_stages: bool,
    /// Steps between periodic state files `state-<step>.h5` (0: none).
    #[serde(default)]
    pub save_every: u64,
}

/// `[checkpoint]`: when `checkpoint.h5` is written (atomically) in the output directory.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CheckpointIn {
    /// Steps between two checkpoints (0: none by step count; default 0).
    #[serde(default)]
    pub every_steps: u64,
    /// Minutes of wall time between two checkpoints (0: none by time; default 0).
    #[serde(default)]
    pub every_minutes: f64,
    /// A checkpoint at the end of every stage (default true).
    #[serde(default = "default_true")]
    pub at_stage_end: bool,
    /// Keep every checkpoint as `checkpoint-<step>.h5` too (default false: only the last,
    /// `checkpoint.h5`).
    #[serde(default)]
    pub keep: bool,
}

impl Default for CheckpointIn {
    fn default() -> Self {
        Self {
            every_steps: 0,
            every_minutes: 0.0,
            at_stage_end: true,
            keep: false,
        }
    }
}

impl Default for OutputIn {
    fn default() -> Self {
        Self {
            log_every: default_log_every(),
            save_stages: true,
            save_every: 0,
        }
    }
}

fn default_true() -> bool {
    true
}
fn default_distribution() -> String {
    "uniform".into()
}
fn default_aspect() -> [f64; 3] {
    [1.0, 1.0, 1.0]
}
fn default_overlap() -> String {
    "refuse".into()
}
fn default_max_overlap() -> f64 {
    0.05
}
fn default_boundaries() -> [String; 3] {
    ["walls".into(), "walls".into(), "walls".into()]
}
fn default_log_every() -> u64 {
    1000
}
