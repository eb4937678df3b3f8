//! Bounded fuzzing of every file granmpi reads, in the normal test suite: no input may make
//! it panic or crash. Each property calls the entry points the binary uses (`config::load`,
//! then `app::build_packing`, `app::resolve` and the MD `app::prepare`, or `app::cd::prepare`
//! and the periodic-box check) under `catch_unwind`; a panic fails the test with the input.
//!
//! - input files: arbitrary bytes, and the inputs of `inputs/quick/` and
//!   `tests/bad_inputs/` mutated at the TOML level (values replaced by arbitrary TOML values
//!   of any type, keys deleted, inserted or renamed, tables duplicated);
//! - CSV packings: arbitrary bytes and mutated valid packings;
//! - HDF5 packings and results: arbitrary bytes, valid files with flipped bytes (in a child
//!   process, so that a crash of the HDF5 C library is reported, not fatal), and valid files
//!   whose datasets and attributes are replaced through the HDF5 library;
//! - `granmpi check` through the binary on a few hundred mutated inputs.
//!
//! The runs are seeded (the same cases every time; `GRANMPI_FUZZ_SEED` picks others and
//! `GRANMPI_FUZZ_SCALE` multiplies the case counts). Each crash found became a named
//! regression test in `tests/input_errors.rs` or `tests/bad_files.rs`.

use std::panic::{catch_unwind, AssertUnwindSafe};
mod common;

use common::{no_file_locks, root};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use granmpi::app;
use granmpi::config::{self, Method, PackingSource, Scene};
use granmpi::domain::SimBox;
use granmpi::io::h5;
use granmpi::laws::{combos, CohesionLaw, NormalLaw, TangentialLaw};
use granmpi::particles::Particles;
use proptest::prelude::*;
use proptest::strategy::ValueTree;
use proptest::test_runner::{Config, RngSeed, TestCaseError, TestRunner};
use toml_edit::{Array, DocumentMut, InlineTable, Item, Table, Value};

const BIN: &str = env!("CARGO_BIN_EXE_granmpi");

fn seed() -> u64 {
    std::env::var("GRANMPI_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20_240_601)
}

/// `n` cases, times `GRANMPI_FUZZ_SCALE`.
fn cases(n: u32) -> u32 {
    let k: f64 = std::env::var("GRANMPI_FUZZ_SCALE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1.0);
    ((n as f64 * k).round() as u32).max(1)
}

fn runner(n: u32, salt: u64) -> TestRunner {
    TestRunner::new(Config {
        cases: cases(n),
        rng_seed: RngSeed::Fixed(seed() ^ salt),
        failure_persistence: None,
        max_shrink_iters: 500,
        ..Config::default()
    })
}

/// Runs `f` and turns a panic into a test failure naming `what`.
fn no_panic<T>(what: &str, f: impl FnOnce() -> T) -> Result<T, TestCaseError> {
    catch_unwind(AssertUnwindSafe(f)).map_err(|p| {
        let msg = p
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_default();
        TestCaseError::fail(format!("panic on {what}: {msg}"))
    })
}

// ---- the binary's sequence, in this process ----

struct Prepare<'a> {
    scene: &'a Scene,
    resolved: &'a app::Resolved,
    particles: Particles,
    sbox: SimBox,
}

impl combos::WithLaws for Prepare<'_> {
    type Out = Result<(), String>;
    fn call<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
        self,
        normal: N,
        tangential: T,
        cohesion: C,
    ) -> Self::Out {
        app::md::prepare(
            self.scene,
            self.resolved,
            self.particles,
            self.sbox,
            (normal, tangential, cohesion),
            &granmpi::domain::Serial,
            None,
        )
        .map(|_| ())
        .map_err(|e| e.1.unwrap_or_default())
    }
}

/// What `granmpi check` does with a loaded scene: the packing, the derived parameters, the
/// MD system (cell grid, contact lists, overlap check) or the CD one. Returns the refusal,
/// if any. Work that is large by the input's own measure (more than 3000 particles to
/// generate, an overlap relaxation) is skipped: it is not a failure, only slow.
fn check_scene(scene: &Scene) -> Result<(), String> {
    if let PackingSource::Generate { count, .. } = &scene.packing {
        if *count > 3000 {
            return Ok(());
        }
    }
    let (particles, sbox) = app::build_packing(scene).map_err(|e| e.to_string())?;
    check_packing(scene, particles, sbox)
}

fn check_packing(scene: &Scene, particles: Particles, sbox: SimBox) -> Result<(), String> {
    match scene.method {
        Method::Cd => {
            let cd = app::cd::prepare(scene, particles, sbox);
            let cutoff = 2.0 * cd.p.radius_range().1 + cd.params.alert;
            granmpi::neighbor::check_periodic_box(&cd.sbox, cutoff).map_err(|e| e.0)
        }
        Method::Md => {
            let resolved = app::resolve(scene, &particles).map_err(|e| e.to_string())?;
            if matches!(scene.packing, PackingSource::File { relax: true, .. }) {
                // the overlap relaxation: up to 2,000,000 steps (slow, not wrong)
                return Ok(());
            }
            combos::dispatch(
                &scene.laws(),
                Prepare {
                    scene,
                    resolved: &resolved,
                    particles,
                    sbox,
                },
            )
        }
    }
}

/// Loads and checks an input file; panics propagate.
fn check_input(path: &Path) -> Result<(), String> {
    let scene = config::load(path).map_err(|e| {
        assert!(
            !e.message.is_empty(),
            "an empty message for {}",
            path.display()
        );
        e.to_string()
    })?;
    check_scene(&scene)
}

static TALLY: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());

/// Counts the outcomes (GRANMPI_FUZZ_TALLY=1 prints them): accepted, or the refusal's key.
fn tally(r: &Result<(), String>) {
    if std::env::var("GRANMPI_FUZZ_TALLY").is_err() {
        return;
    }
    let k = match r {
        Ok(()) => "accepted".to_string(),
        Err(e) => {
            let key = e.split("key `").nth(1).and_then(|s| s.split('`').next());
            match key {
                Some(k) => format!(
                    "key {k}: {}",
                    e.split("`: ")
                        .nth(1)
                        .unwrap_or("")
                        .chars()
                        .take(40)
                        .collect::<String>()
                ),
                None => e.chars().skip(e.find(": ").unwrap_or(0)).take(60).collect(),
            }
        }
    };
    TALLY.lock().unwrap().push(k);
}

fn report_tally() {
    let v = std::mem::take(&mut *TALLY.lock().unwrap());
    if v.is_empty() {
        return;
    }
    let mut m = std::collections::BTreeMap::new();
    for k in v {
        *m.entry(k).or_insert(0) += 1;
    }
    let mut v: Vec<_> = m.into_iter().collect();
    v.sort_by_key(|x| std::cmp::Reverse(x.1));
    for (k, n) in v.iter().take(40) {
        eprintln!("{n:6} {k}");
    }
}

// ---- arbitrary TOML values and mutations ----

#[derive(Clone, Debug)]
enum Gen {
    Int(i64),
    Float(f64),
    Str(String),
    Bool(bool),
    Date,
    Arr(Vec<Gen>),
    Tab(Vec<(String, Gen)>),
}

const KEYS: &[&str] = &[
    "version",
    "title",
    "method",
    "particles",
    "material",
    "effects",
    "box",
    "walls",
    "md",
    "cd",
    "stage",
    "output",
    "balance",
    "liquid",
    "checkpoint",
    "count",
    "d_min",
    "d_max",
    "distribution",
    "density",
    "seed",
    "solid_fraction",
    "aspect",
    "file",
    "overlap",
    "max_overlap",
    "kn",
    "kt",
    "restitution",
    "gamma_n",
    "gamma_t",
    "mu",
    "normal_clamp",
    "normal",
    "young",
    "poisson",
    "impact_velocity",
    "friction",
    "gravity",
    "cohesion",
    "boundary",
    "lo",
    "hi",
    "servo_gain",
    "max_speed",
    "inertial_number",
    "dt",
    "dt_fraction",
    "skin",
    "theta",
    "alert",
    "push_out",
    "recovery_velocity",
    "allowed_overlap",
    "max_interpenetration",
    "tolerance",
    "criterion",
    "sweep",
    "max_sweeps",
    "check_every",
    "ramp_steps",
    "exchange_every",
    "wall_mass",
    "wall_overshoot",
    "max_halvings",
    "max_redetections",
    "max_violation",
    "max_turn_error",
    "kind",
    "name",
    "pressure",
    "pressure_tolerance",
    "max_unbalanced",
    "max_ke_ratio",
    "max_ke_per_particle",
    "max_steps",
    "steps",
    "axis",
    "strain_rate",
    "strain",
    "log_every",
    "save_stages",
    "save_every",
    "threshold",
    "weight",
    "water_content",
    "surface_tension",
    "contact_angle",
    "lambda_c",
    "every",
    "keep",
    "every_steps",
    "every_minutes",
    "at_stage_end",
];

const STRINGS: &[&str] = &[
    "md",
    "cd",
    "linear",
    "hertz",
    "walls",
    "periodic",
    "compaction",
    "relaxation",
    "run",
    "triaxial",
    "wet",
    "uniform",
    "uniform_volume",
    "refuse",
    "relax",
    "fixed",
    "servo",
    "x",
    "y",
    "z",
    "w",
    "residual",
    "change",
    "both",
    "max",
    "quad",
    "maxm",
    "list",
    "slabs",
    "pairs",
    "particles",
    "dense-800.h5",
    "good.h5",
    "nan.h5",
    "cut.h5",
    "text.h5",
    "csv_overlap.csv",
    "periodic_box_too_small.csv",
    "csv_column_count.csv",
    "good.csv",
    "empty.csv",
    "huge.csv",
    "missing.csv",
    "p.txt",
    "",
    ".",
    "..",
    "/",
    "/dev/null",
    "dense-800.h5/x",
    "\u{0}",
    "é",
    "🙂",
];

fn float() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => any::<f64>(),
        3 => prop::sample::select(vec![
            0.0, -0.0, 1e-300, 5e-324, 1e300, f64::MAX, f64::MIN, f64::MIN_POSITIVE,
            f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 0.5, 1.0, 2.0, 1e-3, 1e-6, 1e-12,
            0.35, 0.4, 0.74, 0.9999, 1.0001, 100.0, 1e9, -1.0, -1e-9,
        ]),
        2 => -1e3f64..1e3,
        2 => 0.0f64..1.0,
    ]
}

fn int() -> impl Strategy<Value = i64> {
    prop_oneof![
        2 => any::<i64>(),
        3 => prop::sample::select(vec![
            0, 1, -1, 2, 3, 4, 7, 100, 800, 1_000_000, i32::MAX as i64, 1 << 31, 1 << 32,
            u32::MAX as i64, (1 << 32) + 1, 1 << 53, i64::MAX, i64::MIN, -(1 << 31),
        ]),
        2 => 0i64..5000,
    ]
}

fn string() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => prop::sample::select(STRINGS).prop_map(|s| s.to_string()),
        1 => "\\PC{0,12}",
        1 => (1usize..20_000).prop_map(|n| "a".repeat(n)),
    ]
}

fn leaf() -> impl Strategy<Value = Gen> {
    prop_oneof![
        3 => int().prop_map(Gen::Int),
        4 => float().prop_map(Gen::Float),
        3 => string().prop_map(Gen::Str),
        1 => any::<bool>().prop_map(Gen::Bool),
        1 => Just(Gen::Date),
    ]
}

fn gen() -> impl Strategy<Value = Gen> {
    let key = || prop::sample::select(KEYS).prop_map(|s| s.to_string());
    prop_oneof![
        8 => leaf(),
        2 => prop::collection::vec(leaf(), 0..5).prop_map(Gen::Arr),
        1 => prop::collection::vec(prop::collection::vec(leaf(), 0..3).prop_map(Gen::Arr), 0..3)
            .prop_map(Gen::Arr),
        1 => prop::collection::vec((key(), leaf()), 0..3).prop_map(Gen::Tab),
        1 => prop::collection::vec(
            (key(), prop::collection::vec(leaf(), 0..3).prop_map(Gen::Arr)),
            0..2
        )
        .prop_map(Gen::Tab),
    ]
}

fn value(g: &Gen) -> Value {
    match g {
        Gen::Int(i) => Value::from(*i),
        Gen::Float(f) => Value::from(*f),
        Gen::Str(s) => Value::from(s.as_str()),
        Gen::Bool(b) => Value::from(*b),
        Gen::Date => Value::from(
            "1979-05-27T07:32:00Z"
                .parse::<toml_edit::Datetime>()
                .unwrap(),
        ),
        Gen::Arr(v) => {
            let mut a = Array::new();
            for x in v {
                a.push(value(x));
            }
            Value::Array(a)
        }
        Gen::Tab(kv) => {
            let mut t = InlineTable::new();
            for (k, x) in kv {
                t.insert(k.as_str(), value(x));
            }
            Value::InlineTable(t)
        }
    }
}

#[derive(Clone, Debug)]
enum Seg {
    Key(String),
    Idx(usize),
}

/// Every key, array-of-tables entry and array element of a document.
fn paths(doc: &DocumentMut) -> Vec<Vec<Seg>> {
    fn walk(t: &Table, pre: &mut Vec<Seg>, out: &mut Vec<Vec<Seg>>) {
        for (k, item) in t.iter() {
            pre.push(Seg::Key(k.to_string()));
            out.push(pre.clone());
            match item {
                Item::Table(sub) => walk(sub, pre, out),
                Item::ArrayOfTables(a) => {
                    for (i, sub) in a.iter().enumerate() {
                        pre.push(Seg::Idx(i));
                        out.push(pre.clone());
                        walk(sub, pre, out);
                        pre.pop();
                    }
                }
                Item::Value(Value::Array(a)) => {
                    for i in 0..a.len() {
                        pre.push(Seg::Idx(i));
                        out.push(pre.clone());
                        pre.pop();
                    }
                }
                _ => {}
            }
            pre.pop();
        }
    }
    let mut out = Vec::new();
    walk(doc.as_table(), &mut Vec::new(), &mut out);
    out
}

#[derive(Clone, Debug)]
enum Op {
    /// Replace the value at the path by another of its type (a float by a float, ...).
    Retype(f64, i64, String, bool),
    /// Replace the value at the path.
    Set(Gen),
    /// Delete it.
    Delete,
    /// Insert a key into the table at (or holding) the path.
    Insert(String, Gen),
    /// Rename the key (a typo).
    Rename(String),
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        10 => (float(), int(), string(), any::<bool>()).prop_map(|(f, i, s, b)| Op::Retype(f, i, s, b)),
        4 => gen().prop_map(Op::Set),
        3 => Just(Op::Delete),
        2 => (prop::sample::select(KEYS).prop_map(|s| s.to_string()), gen())
            .prop_map(|(k, g)| Op::Insert(k, g)),
        1 => prop_oneof![
            prop::sample::select(KEYS).prop_map(|s| s.to_string()),
            "[a-z_]{1,8}",
        ]
        .prop_map(Op::Rename),
    ]
}

/// The value of `old`'s type for a `Retype`.
fn retyped(old: Option<&Value>, op: &Op) -> Op {
    let Op::Retype(f, i, s, b) = op else {
        return op.clone();
    };
    Op::Set(match old {
        Some(Value::Integer(_)) => Gen::Int(*i),
        Some(Value::String(_)) => Gen::Str(s.clone()),
        Some(Value::Boolean(_)) => Gen::Bool(*b),
        Some(Value::Array(a)) => Gen::Arr(
            a.iter()
                .map(|v| match retyped(Some(v), op) {
                    Op::Set(g) => g,
                    _ => Gen::Float(*f),
                })
                .collect(),
        ),
        _ => Gen::Float(*f),
    })
}

/// Applies `op` at `path` below table `t`; false when the path does not fit.
fn apply(t: &mut Table, path: &[Seg], op: &Op) -> bool {
    if let (Op::Retype(..), [Seg::Key(k)]) = (op, path) {
        let op = retyped(t.get(k).and_then(|i| i.as_value()), op);
        return apply(t, path, &op);
    }
    match path {
        [Seg::Key(k)] => match op {
            Op::Set(g) => {
                match g {
                    // a table value becomes a [table] sometimes, an inline table otherwise
                    Gen::Tab(kv) if kv.len() % 2 == 1 => {
                        let mut sub = Table::new();
                        for (kk, x) in kv {
                            sub.insert(kk, Item::Value(value(x)));
                        }
                        t.insert(k, Item::Table(sub));
                    }
                    _ => {
                        t.insert(k, Item::Value(value(g)));
                    }
                }
                true
            }
            Op::Delete => t.remove(k).is_some(),
            Op::Insert(nk, g) => {
                match t.get_mut(k) {
                    Some(Item::Table(sub)) => {
                        sub.insert(nk, Item::Value(value(g)));
                    }
                    _ => {
                        t.insert(nk, Item::Value(value(g)));
                    }
                }
                true
            }
            Op::Rename(nk) => match t.remove(k) {
                Some(item) => {
                    t.insert(nk, item);
                    true
                }
                None => false,
            },
            // handled above
            Op::Retype(..) => false,
        },
        [Seg::Key(k), rest @ ..] => match (t.get_mut(k), rest) {
            (Some(Item::Table(sub)), _) => apply(sub, rest, op),
            (Some(Item::ArrayOfTables(a)), [Seg::Idx(i)]) => {
                if *i >= a.len() {
                    return false;
                }
                match op {
                    Op::Delete => {
                        a.remove(*i);
                        true
                    }
                    Op::Insert(nk, g) => {
                        a.get_mut(*i).unwrap().insert(nk, Item::Value(value(g)));
                        true
                    }
                    // another stage: a copy of this one
                    _ => {
                        let copy = a.get(*i).unwrap().clone();
                        a.push(copy);
                        true
                    }
                }
            }
            (Some(Item::ArrayOfTables(a)), [Seg::Idx(i), rest2 @ ..]) => match a.get_mut(*i) {
                Some(sub) => apply(sub, rest2, op),
                None => false,
            },
            (Some(Item::Value(Value::Array(arr))), [Seg::Idx(i)]) => {
                if *i >= arr.len() {
                    return false;
                }
                let op = &retyped(arr.get(*i), op);
                match op {
                    Op::Delete => {
                        arr.remove(*i);
                    }
                    Op::Set(g) | Op::Insert(_, g) => {
                        arr.replace(*i, value(g));
                    }
                    Op::Rename(_) | Op::Retype(..) => arr.push(arr.get(*i).unwrap().clone()),
                }
                true
            }
            _ => false,
        },
        _ => false,
    }
}

/// Duplicates the `n`-th table header of a text with its lines (a duplicate `[table]` is a
/// TOML error, a duplicate `[[stage]]` one more stage).
fn duplicate_table(text: &str, n: usize) -> String {
    let lines: Vec<&str> = text.lines().collect();
    let heads: Vec<usize> = (0..lines.len())
        .filter(|&i| lines[i].trim_start().starts_with('['))
        .collect();
    if heads.is_empty() {
        return text.to_string();
    }
    let h = heads[n % heads.len()];
    let end = heads
        .iter()
        .find(|&&k| k > h)
        .copied()
        .unwrap_or(lines.len());
    let mut out = text.to_string();
    out.push('\n');
    for l in &lines[h..end] {
        out.push_str(l);
        out.push('\n');
    }
    out
}

/// The base inputs: `inputs/quick/*.in` and `tests/bad_inputs/*.in`, with their text.
fn base_inputs() -> Vec<(String, String)> {
    let mut v = Vec::new();
    for dir in ["inputs/quick", "tests/bad_inputs"] {
        for f in common::input_files(dir) {
            v.push((
                f.file_name().unwrap().to_string_lossy().to_string(),
                std::fs::read_to_string(&f).unwrap(),
            ));
        }
    }
    v
}

/// A working directory with the packing files the inputs (and the mutations) name: the
/// CSVs of `tests/bad_inputs/`, `dense-800.h5`, and a few made here.
fn workdir() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for e in std::fs::read_dir(root().join("tests/bad_inputs")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|e| e == "csv") {
            std::fs::copy(&p, d.join(p.file_name().unwrap())).unwrap();
        }
    }
    std::fs::copy(
        root().join("tests/data/dense-800.h5"),
        d.join("dense-800.h5"),
    )
    .unwrap();
    let s = small_state();
    h5::write_state(&d.join("good.h5"), &s, h5::Driver::Serial).unwrap();
    let mut nan = s.clone();
    nan.particles.velocity[3][1] = f64::NAN;
    h5::write_state(&d.join("nan.h5"), &nan, h5::Driver::Serial).unwrap();
    let bytes = std::fs::read(d.join("good.h5")).unwrap();
    std::fs::write(d.join("cut.h5"), &bytes[..bytes.len() / 3]).unwrap();
    std::fs::write(d.join("text.h5"), "not HDF5\n").unwrap();
    std::fs::write(d.join("good.csv"), good_csv()).unwrap();
    std::fs::write(d.join("empty.csv"), "").unwrap();
    std::fs::write(
        d.join("huge.csv"),
        "id,radius,density,x,y,z\n1,1e300,1e300,0,0,0\n2,1e-300,1,1e308,-1e308,1e308\n",
    )
    .unwrap();
    std::fs::write(d.join("p.txt"), "1,2,3\n").unwrap();
    dir
}

/// 27 spheres on a cubic lattice, as a state.
fn small_state() -> h5::State {
    let mut s = h5::State::default();
    s.meta.version = "test".into();
    s.meta.method = "md".into();
    s.meta.box_lo = [0.0; 3];
    s.meta.box_hi = [0.006; 3];
    let p = &mut s.particles;
    for k in 0..27u64 {
        let (a, b, c) = (k % 3, (k / 3) % 3, k / 9);
        p.id.push(k + 1);
        p.radius.push(0.9e-3);
        p.density.push(2600.0);
        p.position.push([
            1e-3 + 2e-3 * a as f64,
            1e-3 + 2e-3 * b as f64,
            1e-3 + 2e-3 * c as f64,
        ]);
        p.velocity.push([0.0; 3]);
        p.angular_velocity.push([0.0; 3]);
        p.stress.push([0.0; 9]);
        p.pressure.push(0.0);
    }
    s
}

fn good_csv() -> String {
    let mut t = String::from("id,radius,density,x,y,z,vx,vy,vz,wx,wy,wz\n");
    for k in 0..27u64 {
        let (a, b, c) = (k % 3, (k / 3) % 3, k / 9);
        t.push_str(&format!(
            "{},0.0009,2600,{},{},{},0,0,0,0,0,0\n",
            k + 1,
            1e-3 + 2e-3 * a as f64,
            1e-3 + 2e-3 * b as f64,
            1e-3 + 2e-3 * c as f64
        ));
    }
    t
}

/// The number of valid inputs at the head of [`base_inputs`]: those of `inputs/quick/`.
fn quick_inputs() -> usize {
    common::input_files("inputs/quick").len()
}

/// Half the time a valid input (those of `inputs/quick/`, first in `bases`), so that the
/// mutations reach the packing and the MD or CD set-up; otherwise any.
fn pick(bases: &[(String, String)], which: usize) -> &(String, String) {
    static QUICK: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    if which % 2 == 0 {
        &bases[(which / 2) % *QUICK.get_or_init(quick_inputs)]
    } else {
        &bases[(which / 2) % bases.len()]
    }
}

/// A mutated input text: `ops` at paths picked by `at`, then maybe a duplicated table.
fn mutate(text: &str, ops: &[(usize, Op)], dup: Option<usize>) -> String {
    let Ok(mut doc) = text.parse::<DocumentMut>() else {
        return text.to_string();
    };
    for (at, op) in ops {
        let ps = paths(&doc);
        if ps.is_empty() {
            break;
        }
        let p = &ps[at % ps.len()];
        apply(doc.as_table_mut(), p, op);
    }
    let out = doc.to_string();
    match dup {
        Some(n) => duplicate_table(&out, n),
        None => out,
    }
}

fn mutation() -> impl Strategy<Value = (usize, Vec<(usize, Op)>, Option<usize>)> {
    (
        any::<usize>(),
        prop_oneof![
            3 => prop::collection::vec((any::<usize>(), op()), 1..2),
            1 => prop::collection::vec((any::<usize>(), op()), 2..5),
        ],
        prop::option::weighted(0.05, any::<usize>()),
    )
}

// ---- input files ----

#[test]
fn arbitrary_bytes_as_an_input_file_never_panic() {
    no_file_locks();
    let dir = workdir();
    let path = dir.path().join("in.in");
    let tokens = prop::sample::select(vec![
        "[particles]",
        "[[stage]]",
        "[material]",
        "[box]",
        "=",
        "\n",
        "\"",
        "'",
        "[",
        "]",
        "{",
        "}",
        ",",
        ".",
        "version = 1",
        "method = \"md\"",
        "kn",
        "1e400",
        "nan",
        "-inf",
        "0x10",
        "1_000",
        "\"\"\"",
        "#",
        "\t",
        " ",
        "count = 3",
        "file = \"good.h5\"",
    ]);
    let mut r = runner(400, 1);
    r.run(
        &prop_oneof![
            prop::collection::vec(any::<u8>(), 0..600),
            prop::collection::vec(tokens, 0..60).prop_map(|t| t.concat().into_bytes()),
        ],
        |bytes| {
            std::fs::write(&path, &bytes).unwrap();
            let _ = no_panic(
                &format!("input bytes {:?}", String::from_utf8_lossy(&bytes)),
                || check_input(&path),
            )?;
            Ok(())
        },
    )
    .unwrap();
}

#[test]
fn mutated_inputs_never_panic() {
    no_file_locks();
    let dir = workdir();
    let bases = base_inputs();
    let path = dir.path().join("mutated.in");
    let t0 = Instant::now();
    let mut r = runner(3000, 2);
    let (accepted, all) = (std::cell::Cell::new(0u32), std::cell::Cell::new(0u32));
    r.run(&mutation(), |(which, ops, dup)| {
        let (name, text) = pick(&bases, which);
        let m = mutate(text, &ops, dup);
        std::fs::write(&path, &m).unwrap();
        let r = no_panic(
            &format!("{name} mutated by {ops:?} (dup {dup:?}):\n{m}"),
            || check_input(&path),
        )?;
        all.set(all.get() + 1);
        accepted.set(accepted.get() + r.is_ok() as u32);
        tally(&r);
        Ok(())
    })
    .unwrap();
    report_tally();
    // the mutations reach the packing and the solver set-up, not only the parser's refusals
    assert!(
        accepted.get() * 20 >= all.get(),
        "only {} of {} mutated inputs passed the checks",
        accepted.get(),
        all.get()
    );
    eprintln!("mutated inputs: {:.1} s", t0.elapsed().as_secs_f64());
}

// ---- CSV packings ----

/// An MD and a CD scene reading `p.csv` of `dir` (MD between walls, CD periodic with a box).
fn csv_scenes(dir: &Path) -> Vec<Scene> {
    let csv = dir.join("p.csv");
    std::fs::write(&csv, good_csv()).unwrap();
    let md = dir.join("csv-md.in");
    std::fs::write(
        &md,
        "version = 1\nmethod = \"md\"\n[particles]\nfile = \"p.csv\"\noverlap = \"refuse\"\n[material]\nkn = 1000.0\nrestitution = 0.5\nmu = 0.4\n[[stage]]\nkind = \"run\"\nsteps = 10\n",
    )
    .unwrap();
    let cd = dir.join("csv-cd.in");
    std::fs::write(
        &cd,
        "version = 1\nmethod = \"cd\"\n[particles]\nfile = \"p.csv\"\n[material]\nmu = 0.4\n[box]\nboundary = [\"periodic\", \"walls\", \"walls\"]\nlo = [0.0, 0.0, 0.0]\nhi = [0.006, 0.006, 0.006]\n[cd]\ndt = 1e-5\n[[stage]]\nkind = \"run\"\nsteps = 10\n",
    )
    .unwrap();
    vec![config::load(&md).unwrap(), config::load(&cd).unwrap()]
}

fn csv_field() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => float().prop_map(|f| format!("{f}")),
        2 => float().prop_map(|f| format!("{f:e}")),
        2 => int().prop_map(|i| i.to_string()),
        1 => prop::sample::select(vec![
            "", " ", "nan", "NaN", "inf", "-inf", "+1", "1e309", "-0", "0x1", "1,5", "id",
            "#", "\"1\"", "1 2",
        ])
        .prop_map(|s| s.to_string()),
        1 => "\\PC{0,6}",
    ]
}

#[derive(Clone, Debug)]
enum CsvOp {
    Field(usize, usize, String),
    DeleteLine(usize),
    DuplicateLine(usize),
    AddColumn(usize, String),
    DropColumn(usize),
}

fn csv_op() -> impl Strategy<Value = CsvOp> {
    prop_oneof![
        6 => (any::<usize>(), any::<usize>(), csv_field()).prop_map(|(l, c, f)| CsvOp::Field(l, c, f)),
        1 => any::<usize>().prop_map(CsvOp::DeleteLine),
        1 => any::<usize>().prop_map(CsvOp::DuplicateLine),
        1 => (any::<usize>(), csv_field()).prop_map(|(l, f)| CsvOp::AddColumn(l, f)),
        1 => any::<usize>().prop_map(CsvOp::DropColumn),
    ]
}

fn mutate_csv(text: &str, ops: &[CsvOp]) -> String {
    let mut lines: Vec<Vec<String>> = text
        .lines()
        .map(|l| l.split(',').map(|s| s.to_string()).collect())
        .collect();
    for op in ops {
        if lines.is_empty() {
            break;
        }
        let n = lines.len();
        match op {
            CsvOp::Field(l, c, f) => {
                let row = &mut lines[l % n];
                let k = c % row.len().max(1);
                if k < row.len() {
                    row[k] = f.clone();
                }
            }
            CsvOp::DeleteLine(l) => {
                lines.remove(l % n);
            }
            CsvOp::DuplicateLine(l) => {
                let row = lines[l % n].clone();
                lines.push(row);
            }
            CsvOp::AddColumn(l, f) => lines[l % n].push(f.clone()),
            CsvOp::DropColumn(l) => {
                lines[l % n].pop();
            }
        }
    }
    let mut out: String = lines.iter().map(|r| r.join(",") + "\n").collect();
    if ops.len() == 3 {
        out.pop();
    }
    out
}

#[test]
fn arbitrary_and_mutated_csv_packings_never_panic() {
    no_file_locks();
    let dir = workdir();
    let scenes = csv_scenes(dir.path());
    let csv = dir.path().join("p.csv");
    let base = good_csv();
    let mut r = runner(1500, 3);
    let strategy = prop_oneof![
        1 => prop::collection::vec(any::<u8>(), 0..400),
        4 => prop::collection::vec(csv_op(), 1..6).prop_map(move |ops| mutate_csv(&base, &ops).into_bytes()),
    ];
    r.run(&(strategy, any::<bool>()), |(bytes, cd)| {
        std::fs::write(&csv, &bytes).unwrap();
        let scene = &scenes[cd as usize];
        let text = String::from_utf8_lossy(&bytes).to_string();
        let r = no_panic(
            &format!("CSV packing ({:?}):\n{text}", scene.method),
            || check_scene(scene),
        )?;
        tally(&r);
        Ok(())
    })
    .unwrap();
    report_tally();
}

// ---- HDF5 packings and results ----

/// An MD and a CD scene reading `p.h5` of `dir`.
fn h5_scenes(dir: &Path) -> Vec<Scene> {
    h5::write_state(&dir.join("p.h5"), &small_state(), h5::Driver::Serial).unwrap();
    let md = dir.join("h5-md.in");
    std::fs::write(
        &md,
        "version = 1\nmethod = \"md\"\n[particles]\nfile = \"p.h5\"\n[material]\nkn = 1000.0\nrestitution = 0.5\nmu = 0.4\n[[stage]]\nkind = \"run\"\nsteps = 10\n",
    )
    .unwrap();
    let cd = dir.join("h5-cd.in");
    std::fs::write(
        &cd,
        "version = 1\nmethod = \"cd\"\n[particles]\nfile = \"p.h5\"\n[material]\nmu = 0.4\n[box]\nboundary = [\"periodic\", \"periodic\", \"walls\"]\n[cd]\ndt = 1e-5\n[[stage]]\nkind = \"run\"\nsteps = 10\n",
    )
    .unwrap();
    vec![config::load(&md).unwrap(), config::load(&cd).unwrap()]
}

/// A change to a valid state file through the HDF5 library.
#[derive(Clone, Debug)]
enum H5Op {
    /// Replace a dataset by one of another type, shape or values.
    Dataset(usize, u8, Vec<usize>, Vec<f64>),
    /// Delete a dataset or an attribute.
    Delete(usize),
    /// Replace a root attribute by a value of another type or shape.
    Attr(usize, u8, Vec<f64>),
}

/// Every dataset and root attribute a state file may have: those of every file, the wet
/// ones, and `schema_version`, `cohesion`.
fn h5_datasets() -> Vec<&'static str> {
    let mut v = h5::DATASETS.to_vec();
    v.extend(["particles/liquid", "contacts/volume", "contacts/bonded"]);
    v
}
fn h5_attrs() -> Vec<&'static str> {
    let mut v = h5::ROOT_ATTRS.to_vec();
    v.extend(["schema_version", "cohesion", "kappa", "liquid_distributed"]);
    v
}

fn h5_op() -> impl Strategy<Value = H5Op> {
    let shape = prop::collection::vec(
        prop_oneof![
            Just(0usize),
            Just(1),
            Just(2),
            Just(3),
            Just(9),
            Just(26),
            Just(27),
            Just(28)
        ],
        0..4,
    );
    prop_oneof![
        4 => (any::<usize>(), 0u8..6, shape, prop::collection::vec(float(), 0..8))
            .prop_map(|(d, t, s, v)| H5Op::Dataset(d, t, s, v)),
        2 => any::<usize>().prop_map(H5Op::Delete),
        3 => (any::<usize>(), 0u8..6, prop::collection::vec(float(), 0..5))
            .prop_map(|(a, t, v)| H5Op::Attr(a, t, v)),
    ]
}

/// Applies the op; HDF5 errors (e.g. an absent dataset) are ignored: the file stays valid
/// HDF5 either way.
fn apply_h5(f: &hdf5::File, op: &H5Op) {
    let fill = |v: &[f64], n: usize| -> Vec<f64> {
        (0..n)
            .map(|k| if v.is_empty() { 1.0 } else { v[k % v.len()] })
            .collect()
    };
    match op {
        H5Op::Dataset(d, t, shape, v) => {
            let path = h5_datasets()[d % h5_datasets().len()];
            let (g, name) = path.split_once('/').unwrap();
            let Ok(g) = f.group(g) else { return };
            let _ = g.unlink(name);
            let n: usize = shape.iter().product();
            let vals = fill(v, n);
            let sh = shape.clone();
            let _ = match t {
                0 => g
                    .new_dataset::<f64>()
                    .shape(sh)
                    .create(name)
                    .and_then(|ds| ds.write_raw(&vals)),
                1 => {
                    let u: Vec<u64> = vals.iter().map(|x| *x as u64).collect();
                    g.new_dataset::<u64>()
                        .shape(sh)
                        .create(name)
                        .and_then(|ds| ds.write_raw(&u))
                }
                2 => {
                    let u: Vec<u32> = vals.iter().map(|x| *x as u32).collect();
                    g.new_dataset::<u32>()
                        .shape(sh)
                        .create(name)
                        .and_then(|ds| ds.write_raw(&u))
                }
                3 => {
                    let u: Vec<u8> = vals.iter().map(|x| *x as u8).collect();
                    g.new_dataset::<u8>()
                        .shape(sh)
                        .create(name)
                        .and_then(|ds| ds.write_raw(&u))
                }
                4 => {
                    let u: Vec<i32> = vals.iter().map(|x| *x as i32).collect();
                    g.new_dataset::<i32>()
                        .shape(sh)
                        .create(name)
                        .and_then(|ds| ds.write_raw(&u))
                }
                // never written: the library's fill value
                _ => g.new_dataset::<f64>().shape(sh).create(name).map(|_| ()),
            };
        }
        H5Op::Delete(k) => {
            let (ds, attrs) = (h5_datasets(), h5_attrs());
            let all = ds.len() + attrs.len();
            let k = k % all;
            if k < ds.len() {
                let (g, name) = ds[k].split_once('/').unwrap();
                if let Ok(g) = f.group(g) {
                    let _ = g.unlink(name);
                }
            } else {
                let _ = f.delete_attr(attrs[k - ds.len()]);
            }
        }
        H5Op::Attr(a, t, v) => {
            let name = h5_attrs()[a % h5_attrs().len()];
            let _ = f.delete_attr(name);
            let _ = match t {
                0 => f
                    .new_attr::<f64>()
                    .create(name)
                    .and_then(|x| x.write_scalar(&fill(v, 1)[0])),
                1 => f
                    .new_attr::<u64>()
                    .create(name)
                    .and_then(|x| x.write_scalar(&(fill(v, 1)[0] as u64))),
                2 => f
                    .new_attr::<u8>()
                    .create(name)
                    .and_then(|x| x.write_scalar(&(fill(v, 1)[0] as u8))),
                3 => f
                    .new_attr::<f64>()
                    .shape(v.len())
                    .create(name)
                    .and_then(|x| x.write_raw(v)),
                4 => {
                    let u: Vec<u8> = v.iter().map(|x| *x as u8).collect();
                    f.new_attr::<u8>()
                        .shape(u.len())
                        .create(name)
                        .and_then(|x| x.write_raw(&u))
                }
                _ => f
                    .new_attr::<u32>()
                    .create(name)
                    .and_then(|x| x.write_scalar(&(fill(v, 1)[0] as u32))),
            };
        }
    }
}

/// A valid state (dry or wet) changed through the HDF5 library, then read as a result file
/// and as a packing (MD and CD).
#[test]
fn hdf5_files_with_replaced_datasets_and_attributes_never_panic() {
    no_file_locks();
    let dir = workdir();
    let scenes = h5_scenes(dir.path());
    let p = dir.path().join("p.h5");
    let mut wet = small_state();
    wet.meta.wet = Some(h5::WetMeta {
        kappa: 0.45,
        f0: 4e-4,
        p0: 100.0,
        liquid_volume: 1e-9,
        liquid_bridges: 0.0,
        liquid_held: 1e-9,
        distributed: false,
    });
    wet.particles.liquid = vec![1e-11; 27];
    let mut r = runner(500, 4);
    r.run(
        &(
            prop::collection::vec(h5_op(), 1..4),
            any::<bool>(),
            any::<bool>(),
        ),
        |(ops, is_wet, cd)| {
            let s = if is_wet { wet.clone() } else { small_state() };
            h5::write_state(&p, &s, h5::Driver::Serial).unwrap();
            {
                let f = hdf5::File::open_rw(&p)
                    .unwrap_or_else(|e| panic!("cannot reopen {}: {e}", p.display()));
                for op in &ops {
                    apply_h5(&f, op);
                }
            }
            let what = format!("state file changed by {ops:?} (wet {is_wet})");
            let read = no_panic(&what, || h5::read_state(&p))?;
            if let Ok(st) = &read {
                // what was read is consistent (the checks the reader makes, again)
                prop_assert!(h5::check_state(st).is_ok(), "{what}");
            }
            let r = no_panic(&what, || check_scene(&scenes[cd as usize]))?;
            tally(&r);
            Ok(())
        },
    )
    .unwrap();
    report_tally();
}

/// `small_state` with contacts: the lattice neighbours along x (touching, a small force)
/// and the spheres on the x-lo wall.
fn state_with_contacts() -> h5::State {
    let mut s = small_state();
    s.meta.input = "version = 1\n".into();
    s.meta.stage = "compaction-1".into();
    let c = &mut s.contacts;
    for k in 0..27u64 {
        let x = s.particles.position[k as usize];
        if k % 3 < 2 {
            c.i.push(k + 1);
            c.j.push(k + 2);
            c.point.push([x[0] + 1e-3, x[1], x[2]]);
            c.normal.push([1.0, 0.0, 0.0]);
            c.fnormal.push(1e-3 * (1 + k % 5) as f64);
            c.ft.push([0.0, 1e-5, 0.0]);
            c.gap.push(-1e-6);
            c.history.push([0.0; 3]);
        } else {
            c.i.push(k - 1);
            c.j.push(u64::MAX); // wall 0, x lo
            c.point.push([0.0, x[1], x[2]]);
            c.normal.push([-1.0, 0.0, 0.0]);
            c.fnormal.push(2e-3);
            c.ft.push([0.0; 3]);
            c.gap.push(-1e-6);
            c.history.push([0.0; 3]);
        }
    }
    for p in 0..27 {
        s.particles.stress[p] = [-1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0];
        s.particles.pressure[p] = 1.0;
    }
    s
}

/// Readable result files with strange but finite values (huge, tiny, zero, negative forces
/// and positions, degenerate normals, periodic flags): `granmpi analyze`'s pass
/// (statistics, fits, percolation, figures) refuses or completes, never panics.
#[test]
fn analyze_never_panics_on_readable_files() {
    no_file_locks();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("final.h5");
    let finite = float().prop_filter("finite", |f| f.is_finite());
    let edit = (0usize..14, any::<usize>(), finite);
    let mut r = runner(60, 7);
    let t0 = Instant::now();
    r.run(&prop::collection::vec(edit, 1..5), |edits| {
        let mut s = state_with_contacts();
        for (what, row, v) in &edits {
            let (pp, c) = (&mut s.particles, &mut s.contacts);
            let (n, m) = (pp.id.len(), c.i.len());
            let (a, b) = (row % n, row % m);
            match what {
                0 => pp.radius[a] = v.abs().max(f64::MIN_POSITIVE),
                1 => pp.position[a][row % 3] = *v,
                2 => c.fnormal[b] = *v,
                3 => c.normal[b][row % 3] = *v,
                4 => c.ft[b][row % 3] = *v,
                5 => c.gap[b] = *v,
                6 => pp.stress[a][row % 9] = *v,
                7 => pp.pressure[a] = *v,
                8 => s.meta.box_hi[row % 3] = s.meta.box_lo[row % 3] + v.abs().max(1e-300),
                9 => s.meta.periodic[row % 3] = !s.meta.periodic[row % 3],
                10 => c.j[b] = u64::MAX - (row % 6) as u64,
                11 => c.point[b][row % 3] = *v,
                12 => pp.velocity[a][row % 3] = *v,
                _ => s.meta.solid_fraction = *v,
            }
        }
        h5::write_state(&p, &s, h5::Driver::Serial).unwrap();
        if std::env::var("GRANMPI_FUZZ_TALLY").is_ok() {
            eprintln!("analyze case {edits:?}");
        }
        let out = dir.path().join("analysis");
        let req = granmpi::analysis::report::Request {
            files: vec![p.clone()],
            labels: None,
            out: Some(out.clone()),
        };
        let _ = no_panic(&format!("analyze on a state edited by {edits:?}"), || {
            granmpi::analysis::report::run(&req)
        })?;
        let _ = std::fs::remove_dir_all(&out);
        Ok(())
    })
    .unwrap();
    eprintln!("analyze: {:.1} s", t0.elapsed().as_secs_f64());
}

/// Arbitrary bytes, and valid files with bytes flipped or overwritten, read as result files
/// and packings in a child process (a crash of the HDF5 library kills the child, and the
/// parent reports the case it was on).
#[test]
fn hdf5_files_with_arbitrary_and_flipped_bytes_never_crash() {
    no_file_locks();
    let me = std::env::current_exe().unwrap();
    let mut child = common::no_inherited_fds(&mut Command::new(me))
        .args([
            "--exact",
            "hdf5_bytes_child",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let ro = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut out, &mut s).unwrap();
        s
    });
    let re = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut err, &mut s).unwrap();
        s
    });
    let t0 = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break Some(st);
        }
        if t0.elapsed() > Duration::from_secs(300) {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let out = ro.join().unwrap();
    let err = re.join().unwrap();
    let last = out
        .lines()
        .rev()
        .find(|l| l.starts_with("case "))
        .unwrap_or("none");
    let tail: String = err.lines().rev().take(30).collect::<Vec<_>>().join("\n");
    match status {
        Some(st) if st.success() && out.contains("fuzz done") => {}
        Some(st) => panic!("the child failed ({st}) on the last case {last}; its stderr (last lines, reversed):\n{tail}"),
        None => panic!("the child hung on the last case {last}"),
    }
}

/// Run by hdf5_files_with_arbitrary_and_flipped_bytes_never_crash in a process of its own,
/// so that a crash of the HDF5 library fails the parent with the case; run by hand
/// (`--ignored`), it fuzzes in this process.
#[test]
#[ignore = "the child of hdf5_files_with_arbitrary_and_flipped_bytes_never_crash, which runs it in a process of its own"]
fn hdf5_bytes_child() {
    no_file_locks();
    use std::io::Write;
    let dir = workdir();
    let scenes = h5_scenes(dir.path());
    let p = dir.path().join("p.h5");
    let good = std::fs::read(&p).unwrap();
    let mut wet = small_state();
    wet.meta.wet = Some(h5::WetMeta::default());
    wet.particles.liquid = vec![0.0; 27];
    let w = dir.path().join("wet.h5");
    h5::write_state(&w, &wet, h5::Driver::Serial).unwrap();
    let good_wet = std::fs::read(&w).unwrap();
    let mut r = runner(1200, 5);
    let flips = (
        any::<bool>(),
        prop::collection::vec((any::<usize>(), any::<u8>(), any::<bool>()), 1..6),
    );
    let strategy = prop_oneof![
        1 => prop::collection::vec(any::<u8>(), 0..2000).prop_map(|b| (b, false)),
        // the signature, then a superblock of the checksummed versions, then anything
        1 => (2u8..4, prop::collection::vec(any::<u8>(), 0..3000)).prop_map(|(v, rest)| {
            let mut b = b"\x89HDF\r\n\x1a\n".to_vec();
            b.push(v);
            b.extend(rest);
            (b, false)
        }),
        6 => flips.prop_map(move |(wet, f)| {
            let mut b = if wet { good_wet.clone() } else { good.clone() };
            let len = b.len();
            for (at, x, set) in f {
                if set {
                    b[at % len] = x;
                } else {
                    b[at % len] ^= x.max(1);
                }
            }
            (b, true)
        }),
    ];
    let count = std::cell::Cell::new(0usize);
    r.run(&(strategy, any::<bool>()), |((bytes, flipped), cd)| {
        count.set(count.get() + 1);
        let mut out = std::io::stdout().lock();
        writeln!(
            out,
            "case {}: {} bytes, flipped {flipped}: {:?}",
            count.get(),
            bytes.len(),
            &bytes[..bytes.len().min(64)]
        )
        .unwrap();
        out.flush().unwrap();
        std::fs::write(&p, &bytes).unwrap();
        let read = no_panic("bytes as a state file", || h5::read_state(&p))?;
        if read.is_ok() {
            let _ = no_panic("bytes as a packing", || check_scene(&scenes[cd as usize]))?;
        }
        Ok(())
    })
    .unwrap();
    println!("fuzz done ({} cases)", count.get());
}

// ---- `granmpi check` through the binary ----

/// A few hundred mutated inputs through `granmpi check`, two at a time: every one exits 0
/// or 2 (with a `granmpi: error:` message), none panics, crashes or hangs.
#[test]
fn granmpi_check_on_mutated_inputs_exits_0_or_2() {
    no_file_locks();
    let dir = workdir();
    let bases: Vec<(String, String)> = base_inputs();
    // the cases, drawn once
    let mut r = runner(1, 6);
    let mut list = Vec::new();
    let strategy = prop::collection::vec(mutation(), cases(200) as usize);
    let tree = strategy.new_tree(&mut r).unwrap();
    for (k, (which, ops, dup)) in tree.current().into_iter().enumerate() {
        let (name, text) = pick(&bases, which);
        let m = mutate(text, &ops, dup);
        // big generated packings are slow to check, not wrong: left to the in-process test
        if let Ok(scene) = config::parse(&dir.path().join("x.in"), &m) {
            if let PackingSource::Generate { count, .. } = scene.packing {
                if count > 3000 {
                    continue;
                }
            }
            if matches!(scene.packing, PackingSource::File { relax: true, .. }) {
                continue;
            }
        }
        let f = dir.path().join(format!("m{k:04}.in"));
        std::fs::write(&f, &m).unwrap();
        list.push((f, name.clone(), m));
    }
    let t0 = Instant::now();
    let results = std::sync::Mutex::new(Vec::new());
    let next = std::sync::atomic::AtomicUsize::new(0);
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| loop {
                let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some((f, name, text)) = list.get(k) else {
                    break;
                };
                let t = Instant::now();
                let o = run_limited(
                    Command::new(BIN)
                        .args(["check", f.to_str().unwrap()])
                        .current_dir(dir.path()),
                    Duration::from_secs(60),
                );
                if std::env::var("GRANMPI_FUZZ_TALLY").is_ok() {
                    eprintln!(
                        "{:.3} s {name} {:?}",
                        t.elapsed().as_secs_f64(),
                        o.as_ref().map(|x| x.0)
                    );
                }
                results
                    .lock()
                    .unwrap()
                    .push((name.clone(), text.clone(), o));
            });
        }
    });
    let results = results.into_inner().unwrap();
    let mut codes = std::collections::BTreeMap::new();
    for (name, text, o) in &results {
        let Some((code, err)) = o else {
            panic!("granmpi check hung on {name} mutated to:\n{text}");
        };
        *codes.entry(*code).or_insert(0) += 1;
        assert!(
            (*code == Some(0) || *code == Some(2)) && !err.contains("panicked"),
            "granmpi check exited with {code:?} on {name} mutated to:\n{text}\nstderr:\n{err}"
        );
        if *code == Some(2) {
            assert!(err.starts_with("granmpi: error: "), "{err}");
        }
    }
    eprintln!(
        "granmpi check: {} mutated inputs in {:.1} s, exit codes {codes:?}",
        results.len(),
        t0.elapsed().as_secs_f64()
    );
}

/// Runs a command with a time limit: (exit code, stderr), or None when it hung.
fn run_limited(cmd: &mut Command, limit: Duration) -> Option<(Option<i32>, String)> {
    let mut child = common::no_inherited_fds(cmd)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = child.stderr.take().unwrap();
    let re = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = std::io::Read::read_to_string(&mut err, &mut s);
        s
    });
    let t0 = Instant::now();
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            return Some((st.code(), re.join().unwrap()));
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

// ---- regressions: each crash the fuzzing found ----

/// Runs `f` on a thread; fails when it panics or takes more than `limit`.
fn within<T: Send + 'static>(
    what: &str,
    limit: Duration,
    f: impl FnOnce() -> T + Send + 'static,
) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(catch_unwind(AssertUnwindSafe(f)));
    });
    match rx.recv_timeout(limit) {
        Ok(Ok(x)) => x,
        Ok(Err(_)) => panic!("{what}: panicked"),
        Err(_) => panic!("{what}: still running after {limit:?}"),
    }
}

/// Strange but finite result files that made `granmpi analyze` panic or loop: each now
/// gives its figures (clipped to the window) or a refusal.
#[test]
fn regression_analyze_strange_but_finite_files() {
    no_file_locks();
    type Edit = fn(&mut h5::State);
    let cases: [(&str, Edit, Option<&str>); 5] = [
        (
            "a contact 1e9 m long (plotters overflowed a pixel coordinate)",
            |s| s.contacts.gap[2] = 1e9,
            None,
        ),
        (
            "a sphere of radius f64::MAX (an infinite map window: plotters looped)",
            |s| s.particles.radius[0] = f64::MAX,
            None,
        ),
        (
            "a sphere at z = 1e300 (the map's height overflowed its u32)",
            |s| s.particles.position[1][2] = 1e300,
            None,
        ),
        (
            "a normal force of f64::MAX (the stroke width overflowed)",
            |s| s.contacts.fnormal[0] = f64::MAX,
            None,
        ),
        (
            "a periodic box 1e-300 m long (the image shifts overflowed)",
            |s| {
                s.meta.periodic[0] = true;
                s.meta.box_hi[0] = s.meta.box_lo[0] + 1e-300;
            },
            Some("box lengths along axis 0; a contact joins neighbouring periodic images"),
        ),
    ];
    for (what, edit, refusal) in cases {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("final.h5");
        let mut s = state_with_contacts();
        edit(&mut s);
        h5::write_state(&p, &s, h5::Driver::Serial).unwrap();
        let req = granmpi::analysis::report::Request {
            files: vec![p],
            labels: None,
            out: Some(dir.path().join("analysis")),
        };
        let r = within(what, Duration::from_secs(120), move || {
            granmpi::analysis::report::run(&req)
                .map(|_| ())
                .map_err(|e| e.to_string())
        });
        match refusal {
            None => assert!(r.is_ok(), "{what}: {r:?}"),
            Some(m) => {
                let e = r.expect_err(what);
                assert!(e.contains(m), "{what}: {e}");
            }
        }
    }
}

/// `granmpi check` under a 2 GB address-space limit and a minute: (exit code, stderr).
fn check_bounded(dir: &Path, input: &Path) -> (Option<i32>, String) {
    let o = run_limited(
        Command::new("sh")
            .arg("-c")
            .arg(format!(
                "ulimit -v 2000000; exec '{BIN}' check '{}'",
                input.display()
            ))
            .current_dir(dir),
        Duration::from_secs(60),
    );
    o.unwrap_or_else(|| {
        panic!(
            "granmpi check {} ran for more than a minute",
            input.display()
        )
    })
}

/// A generated packing at solid fraction 1e-9: its cell grid once asked for 4.5 TB (an
/// abort); it is checked now in little memory.
#[test]
fn regression_a_tiny_solid_fraction_is_checked_in_bounded_memory() {
    no_file_locks();
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(root().join("inputs/quick/s5.in")).unwrap();
    let mut doc: DocumentMut = text.parse().unwrap();
    doc["particles"]["solid_fraction"] = toml_edit::value(1e-9);
    let f = dir.path().join("sparse.in");
    std::fs::write(&f, doc.to_string()).unwrap();
    let (code, err) = check_bounded(dir.path(), &f);
    assert_eq!(code, Some(0), "{err}");
}

/// Two spheres of a CSV packing 1e10 m apart: the MD cell grid once had 1024³ cells (8.4 GB,
/// more than a minute for `granmpi check`); it has a few now.
#[test]
fn regression_a_sparse_csv_packing_is_checked_quickly() {
    no_file_locks();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("sparse.csv"),
        "id,radius,density,x,y,z\n1,0.001,2600,0,0,0\n2,0.001,2600,1e10,1e10,1e10\n",
    )
    .unwrap();
    let f = d.join("sparse.in");
    std::fs::write(
        &f,
        "version = 1\nmethod = \"md\"\n[particles]\nfile = \"sparse.csv\"\n[material]\nkn = 1000.0\nrestitution = 0.5\nmu = 0.4\n[[stage]]\nkind = \"run\"\nsteps = 10\n",
    )
    .unwrap();
    let (code, err) = check_bounded(d, &f);
    assert_eq!(code, Some(0), "{err}");
}
