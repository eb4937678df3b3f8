//! Bad inputs are refused before anything runs: exit code 2, a message on stderr naming the
//! file, the line, the key and what is allowed, and no output directory or file.
//!
//! Each case is a small file in `tests/bad_inputs/` named after it. Every test runs the real
//! binary twice, `granmpi check FILE` and `granmpi --out <fresh temp dir>/out FILE`, from a
//! fresh working directory, and checks that the working directory is still empty afterwards
//! (so neither `--out` nor the default `results/<stem>/` was created).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_granmpi");

/// Absolute path of a file of `tests/bad_inputs/`.
fn bad_input(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/bad_inputs")
        .join(name)
}

/// Runs the binary with `args` from the working directory `cwd`.
fn granmpi(cwd: &Path, args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("cannot start the granmpi binary")
}

fn dir_entries(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .expect("cannot list the temp dir")
        .map(|e| e.expect("cannot list the temp dir").path())
        .collect()
}

/// What the message of a refused input must contain.
struct Expect<'a> {
    /// Line of the offending key in the input file (None: the message names no line).
    line: Option<usize>,
    /// The dotted key (None: the message names no key).
    key: Option<&'a str>,
    /// Fragments of the message: what is wrong and what is allowed.
    says: &'a [&'a str],
}

/// Asserts that `name` is refused by `check` and by a run, as described by `want`.
fn refused(name: &str, want: Expect) {
    let input = bad_input(name);
    assert!(input.is_file(), "missing test input {}", input.display());
    let input_s = input.to_str().expect("non-UTF-8 path");
    // The message starts with the file, then `:<line>` when known, then `: key `<key>`: `.
    let mut head = input_s.to_string();
    if let Some(l) = want.line {
        head.push_str(&format!(":{l}"));
    }
    head.push_str(": ");
    if let Some(k) = want.key {
        head.push_str(&format!("key `{k}`: "));
    }

    let work = tempfile::tempdir().expect("cannot create a temp dir");
    let out_dir = work.path().join("out");
    let out_s = out_dir.to_str().expect("non-UTF-8 path");
    let runs: [(&str, Vec<&str>); 2] = [
        ("check", vec!["check", input_s]),
        ("run", vec!["--out", out_s, input_s]),
    ];
    for (what, args) in runs {
        let o = granmpi(work.path(), &args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        let ctx = format!("`granmpi {}` on {name}; stderr:\n{stderr}", args.join(" "));
        assert_eq!(o.status.code(), Some(2), "{what}: exit code, {ctx}");
        assert!(
            stderr.contains(name),
            "{what}: file name not in the message, {ctx}"
        );
        assert!(
            stderr.contains(&head),
            "{what}: expected `{head}` (file, line, key) in the message, {ctx}"
        );
        if let Some(k) = want.key {
            assert!(stderr.contains(k), "{what}: key not in the message, {ctx}");
        }
        for s in want.says {
            assert!(
                stderr.contains(s),
                "{what}: expected `{s}` in the message, {ctx}"
            );
        }
        assert!(
            !out_dir.exists(),
            "{what}: the output directory was created, {ctx}"
        );
        assert!(
            dir_entries(work.path()).is_empty(),
            "{what}: files were created in the working directory: {:?}, {ctx}",
            dir_entries(work.path())
        );
    }
}

// ---- unknown, misspelled, mistyped and missing keys (serde) ----

#[test]
fn unknown_key_top_level() {
    refused(
        "unknown_key_top.in",
        Expect {
            line: Some(4),
            key: Some("colour"),
            says: &[
                "unknown key `colour`",
                "allowed keys here: `version`, `title`, `method`",
            ],
        },
    );
}

#[test]
fn unknown_key_in_table() {
    refused(
        "unknown_key_table.in",
        Expect {
            line: Some(16),
            key: Some("material.stiffness"),
            says: &[
                "unknown key `stiffness`",
                "allowed keys here: `kn`, `kt`, `restitution`",
            ],
        },
    );
}

#[test]
fn misspelled_key() {
    refused(
        "misspelled_key.in",
        Expect {
            line: Some(14),
            key: Some("material.restitusion"),
            says: &["did you mean `restitution`?", "allowed keys here: `kn`"],
        },
    );
}

#[test]
fn wrong_type_string_for_number() {
    refused(
        "wrong_type.in",
        Expect {
            line: Some(13),
            key: Some("material.kn"),
            says: &["invalid type: string", "allowed: a number"],
        },
    );
}

#[test]
fn missing_material_kn() {
    refused(
        "missing_kn.in",
        Expect {
            line: Some(12), // the [material] table it belongs in
            key: Some("material.kn"),
            says: &["is required", "normal stiffness", "a number > 0"],
        },
    );
}

#[test]
fn missing_particles_count_for_generated_packing() {
    refused(
        "missing_count.in",
        Expect {
            line: Some(5), // the [particles] table
            key: Some("particles.count"),
            says: &[
                "is required for a generated packing",
                "an integer in [1, ",
                "particles.file",
            ],
        },
    );
}

// ---- values out of range ----

#[test]
fn diameter_negative() {
    refused(
        "diameter_negative.in",
        Expect {
            line: Some(7),
            key: Some("particles.d_min"),
            says: &["must be a finite number > 0", "got -0.001"],
        },
    );
}

/// Found by tests/fuzz.rs: the generator's cell count overflowed (a panic).
#[test]
fn d_max_huge_overflows_the_box() {
    refused(
        "d_max_huge.in",
        Expect {
            line: Some(9),
            key: Some("particles.d_max"),
            says: &[
                "1e300 m is too large",
                "beyond the range of double precision",
                "allowed: count × π d_max³ / (6 solid_fraction) below 1.8e308 m³",
            ],
        },
    );
}

/// Found by tests/fuzz.rs: NaN diameters, refused late under the wrong key.
#[test]
fn d_min_tiny_has_no_volume() {
    refused(
        "d_min_tiny.in",
        Expect {
            line: Some(9),
            key: Some("particles.d_min"),
            says: &["1e-200 m is too small", "allowed: at least 1.6e-102 m"],
        },
    );
}

#[test]
fn d_max_below_d_min() {
    refused(
        "dmax_below_dmin.in",
        Expect {
            line: Some(8),
            key: Some("particles.d_max"),
            says: &["must be >= d_min (0.001)", "got 0.0005"],
        },
    );
}

#[test]
fn mu_negative() {
    refused(
        "mu_negative.in",
        Expect {
            line: Some(15),
            key: Some("material.mu"),
            says: &["must be a finite number >= 0", "got -0.1"],
        },
    );
}

#[test]
fn solid_fraction_zero() {
    refused(
        "solid_fraction_zero.in",
        Expect {
            line: Some(10),
            key: Some("particles.solid_fraction"),
            says: &["must be in (0, 0.4]", "got 0"],
        },
    );
}

#[test]
fn solid_fraction_too_high() {
    refused(
        "solid_fraction_high.in",
        Expect {
            line: Some(10),
            key: Some("particles.solid_fraction"),
            says: &["must be in (0, 0.4]", "got 0.8"],
        },
    );
}

#[test]
fn dt_above_stability_limit() {
    // found after the packing is built (app.rs `resolve`), still located in the input
    refused(
        "dt_above_limit.in",
        Expect {
            line: Some(22),
            key: Some("md.dt"),
            says: &["above the stability limit tc/25", "allowed: (0, "],
        },
    );
}

#[test]
fn dt_fraction_above_one_25th() {
    refused(
        "dt_fraction_above_limit.in",
        Expect {
            line: Some(22),
            key: Some("md.dt_fraction"),
            says: &["0.05 is above the stability limit", "allowed (0, 0.04]"],
        },
    );
}

#[test]
fn pressure_negative() {
    refused(
        "pressure_negative.in",
        Expect {
            line: Some(19),
            key: Some("stage[0].pressure"),
            says: &["must be a finite pressure > 0 Pa", "got -100"],
        },
    );
}

#[test]
fn pressure_zero() {
    refused(
        "pressure_zero.in",
        Expect {
            line: Some(19),
            key: Some("stage[0].pressure"),
            says: &["must be a finite pressure > 0 Pa", "got 0"],
        },
    );
}

#[test]
fn version_2() {
    refused(
        "version_2.in",
        Expect {
            line: Some(2),
            key: Some("version"),
            says: &["unsupported format version 2", "allowed: 1"],
        },
    );
}

#[test]
fn method_unknown() {
    refused(
        "method_unknown.in",
        Expect {
            line: Some(3),
            key: Some("method"),
            says: &["unknown method \"fem\"", "allowed: \"md\", \"cd\""],
        },
    );
}

#[test]
fn cd_refuses_a_stiffness() {
    refused(
        "cd_with_stiffness.in",
        Expect {
            line: Some(13),
            key: Some("material.kn"),
            says: &[
                "is not used by method = \"cd\"",
                "allowed in [material]: `mu`",
            ],
        },
    );
}

#[test]
fn cd_needs_its_table() {
    refused(
        "cd_without_table.in",
        Expect {
            line: None,
            key: Some("cd"),
            says: &["is required with method = \"cd\"", "`dt`"],
        },
    );
}

#[test]
fn cd_refuses_the_md_table() {
    refused(
        "cd_md_table.in",
        Expect {
            line: Some(15),
            key: Some("md"),
            says: &["belongs to method = \"md\"", "[cd] table instead"],
        },
    );
}

#[test]
fn cd_theta_out_of_range() {
    refused(
        "cd_theta_low.in",
        Expect {
            line: Some(17),
            key: Some("cd.theta"),
            says: &["must be in [0.5, 1], got 0.3"],
        },
    );
}

#[test]
fn cd_halvings_and_wall_overshoot_out_of_range() {
    refused(
        "cd_max_halvings_big.in",
        Expect {
            line: Some(17),
            key: Some("cd.max_halvings"),
            says: &["must be an integer in [0, 20]", "got 21"],
        },
    );
    refused(
        "cd_max_redetections_big.in",
        Expect {
            line: Some(17),
            key: Some("cd.max_redetections"),
            says: &["must be an integer in [0, 20]", "got 21"],
        },
    );
    refused(
        "cd_max_violation_zero.in",
        Expect {
            line: Some(17),
            key: Some("cd.max_violation"),
            says: &["must be a finite number > 0, got 0"],
        },
    );
    refused(
        "cd_max_turn_error_zero.in",
        Expect {
            line: Some(17),
            key: Some("cd.max_turn_error"),
            says: &["must be a finite number > 0, got 0"],
        },
    );
    refused(
        "cd_wall_overshoot_zero.in",
        Expect {
            line: Some(17),
            key: Some("cd.wall_overshoot"),
            says: &["must be a finite number > 0, got 0"],
        },
    );
}

#[test]
fn cd_unknown_criterion() {
    refused(
        "cd_criterion_unknown.in",
        Expect {
            line: Some(17),
            key: Some("cd.criterion"),
            says: &[
                "unknown criterion \"energy\"",
                "\"residual\", \"change\", \"both\"",
                "\"quad\", \"maxm\"",
            ],
        },
    );
}

#[test]
fn cd_unknown_sweep_order() {
    refused(
        "cd_sweep_unknown.in",
        Expect {
            line: Some(17),
            key: Some("cd.sweep"),
            says: &[
                "unknown sweep order \"colours\"",
                "allowed: \"list\", \"slabs\"",
            ],
        },
    );
}

#[test]
fn polyhedra_are_refused_outside_cd_and_with_an_unknown_solid_or_a_flat_ellipsoid() {
    refused(
        "shape_polyhedra_md.in",
        Expect {
            line: Some(13),
            key: Some("shape.kind"),
            says: &["allowed with method = \"cd\""],
        },
    );
    refused(
        "shape_solid_unknown.in",
        Expect {
            line: Some(14),
            key: Some("shape.solid"),
            says: &[
                "unknown solid \"dodecahedron\"",
                "allowed: \"cube\", \"tetrahedron\", \"octahedron\"",
            ],
        },
    );
    refused(
        "shape_axes_flat.in",
        Expect {
            line: Some(14),
            key: Some("shape.axes"),
            says: &["allowed: ratios >= 0.05"],
        },
    );
}

#[test]
fn cd_refuses_cohesion() {
    refused(
        "cd_wet.in",
        Expect {
            line: Some(16),
            key: Some("effects.cohesion"),
            says: &["method = \"md\" only"],
        },
    );
}

#[test]
fn md_refuses_the_cd_table() {
    refused(
        "md_with_cd_table.in",
        Expect {
            line: Some(17),
            key: Some("cd"),
            says: &["belongs to method = \"cd\""],
        },
    );
}

#[test]
fn liquid_table_in_a_dry_scene() {
    refused(
        "liquid_without_cohesion.in",
        Expect {
            line: Some(17),
            key: Some("liquid"),
            says: &["needs effects.cohesion = true", "allowed: remove it"],
        },
    );
}

#[test]
fn contact_angle_of_95_degrees() {
    refused(
        "contact_angle_high.in",
        Expect {
            line: Some(21),
            key: Some("liquid.contact_angle"),
            says: &["in degrees in [0, 90)", "got 95"],
        },
    );
}

#[test]
fn negative_water_content() {
    refused(
        "water_content_negative.in",
        Expect {
            line: Some(21),
            key: Some("liquid.water_content"),
            says: &["-0.01", "allowed: [0, 0.1]"],
        },
    );
}

#[test]
fn wet_stage_in_a_dry_scene() {
    refused(
        "wet_stage_dry_scene.in",
        Expect {
            line: Some(22),
            key: Some("stage[1].kind"),
            says: &["\"wet\"", "needs effects.cohesion = true"],
        },
    );
}

#[test]
fn two_wet_stages() {
    refused(
        "two_wet_stages.in",
        Expect {
            line: Some(28),
            key: Some("stage[2].kind"),
            says: &["only one \"wet\" stage is allowed"],
        },
    );
}

#[test]
fn relaxation_pressure_with_fixed_walls() {
    refused(
        "relaxation_pressure_fixed_walls.in",
        Expect {
            line: Some(19),
            key: Some("stage[0].pressure"),
            says: &["it needs walls = \"servo\""],
        },
    );
}

#[test]
fn restitution_and_gamma_n_both() {
    refused(
        "restitution_and_gamma_n.in",
        Expect {
            line: Some(15),
            key: Some("material.gamma_n"),
            says: &["give either `restitution` or `gamma_n`, not both"],
        },
    );
}

#[test]
fn restitution_above_one() {
    refused(
        "restitution_high.in",
        Expect {
            line: Some(14),
            key: Some("material.restitution"),
            says: &["must be in (0, 1]", "got 1.5"],
        },
    );
}

#[test]
fn box_boundary_unknown() {
    refused(
        "boundary_unknown.in",
        Expect {
            line: Some(18),
            key: Some("box.boundary[1]"),
            says: &[
                "unknown boundary \"open\"",
                "allowed: \"walls\", \"periodic\"",
            ],
        },
    );
}

#[test]
fn stage_kind_unknown() {
    refused(
        "stage_kind_unknown.in",
        Expect {
            line: Some(18),
            key: Some("stage[0].kind"),
            says: &[
                "unknown stage kind \"shear\"",
                "allowed: \"compaction\", \"relaxation\", \"run\"",
            ],
        },
    );
}

#[test]
fn compaction_without_pressure() {
    refused(
        "compaction_without_pressure.in",
        Expect {
            line: Some(17), // the [[stage]] table
            key: Some("stage[0].pressure"),
            says: &["is required for a compaction stage", "a number > 0"],
        },
    );
}

#[test]
fn compaction_with_all_axes_periodic() {
    refused(
        "compaction_all_periodic.in",
        Expect {
            line: Some(21),
            key: Some("stage[0].kind"),
            says: &[
                "compaction needs walls on at least one axis",
                "allowed: \"walls\" on at least one axis of box.boundary",
            ],
        },
    );
}

#[test]
fn servo_gain_above_one() {
    refused(
        "servo_gain_high.in",
        Expect {
            line: Some(18),
            key: Some("walls.servo_gain"),
            says: &["must be in (0, 1]", "got 2"],
        },
    );
}

// ---- the normal law: linear or Hertz ----

/// What the refusal of a linear-law key with the Hertz law says.
const HERTZ_ALLOWED: &str = "allowed with material.normal = \"hertz\": `young`, `poisson`, `restitution`, `impact_velocity`, `mu`, `normal_clamp`";

#[test]
fn hertz_refuses_kn() {
    refused(
        "hertz_with_kn.in",
        Expect {
            line: Some(18),
            key: Some("material.kn"),
            says: &[
                "is not used with material.normal = \"hertz\"",
                "the linear law's normal stiffness",
                HERTZ_ALLOWED,
            ],
        },
    );
}

#[test]
fn hertz_refuses_kt() {
    refused(
        "hertz_with_kt.in",
        Expect {
            line: Some(18),
            key: Some("material.kt"),
            says: &[
                "is not used with material.normal = \"hertz\"",
                "the linear law's tangential stiffness",
                HERTZ_ALLOWED,
            ],
        },
    );
}

#[test]
fn hertz_refuses_gamma_n() {
    refused(
        "hertz_with_gamma_n.in",
        Expect {
            line: Some(18),
            key: Some("material.gamma_n"),
            says: &[
                "is not used with material.normal = \"hertz\"",
                "the Hertz law's damping is set by `restitution`",
                HERTZ_ALLOWED,
            ],
        },
    );
}

#[test]
fn hertz_refuses_gamma_t() {
    refused(
        "hertz_with_gamma_t.in",
        Expect {
            line: Some(18),
            key: Some("material.gamma_t"),
            says: &[
                "is not used with material.normal = \"hertz\"",
                "the Mindlin damping follows from `restitution`",
                HERTZ_ALLOWED,
            ],
        },
    );
}

/// What the refusal of a Hertz-law key with the linear law says.
const LINEAR_ALLOWED: &str = "allowed: set material.normal = \"hertz\", or remove it (the linear law's keys: `kn`, `kt`, `restitution`, `gamma_n`, `gamma_t`, `mu`, `normal_clamp`)";

#[test]
fn linear_refuses_young() {
    refused(
        "linear_with_young.in",
        Expect {
            line: Some(16),
            key: Some("material.young"),
            says: &[
                "is the Hertz law's Young's modulus, not used by the linear spring-dashpot",
                LINEAR_ALLOWED,
            ],
        },
    );
}

#[test]
fn linear_refuses_poisson() {
    refused(
        "linear_with_poisson.in",
        Expect {
            line: Some(17),
            key: Some("material.poisson"),
            says: &[
                "is the Hertz law's Poisson's ratio, not used by the linear spring-dashpot",
                LINEAR_ALLOWED,
            ],
        },
    );
}

#[test]
fn linear_refuses_impact_velocity() {
    refused(
        "linear_with_impact_velocity.in",
        Expect {
            line: Some(16),
            key: Some("material.impact_velocity"),
            says: &[
                "is the Hertz law's reference impact velocity",
                LINEAR_ALLOWED,
            ],
        },
    );
}

#[test]
fn hertz_needs_young() {
    refused(
        "hertz_without_young.in",
        Expect {
            line: Some(12), // the [material] table it belongs in
            key: Some("material.young"),
            says: &[
                "is required with material.normal = \"hertz\"",
                "Young's modulus E, Pa",
                "allowed: a number > 0",
            ],
        },
    );
}

#[test]
fn hertz_needs_poisson() {
    refused(
        "hertz_without_poisson.in",
        Expect {
            line: Some(12),
            key: Some("material.poisson"),
            says: &[
                "is required with material.normal = \"hertz\"",
                "allowed: a number in (-1, 0.5]",
            ],
        },
    );
}

#[test]
fn hertz_needs_restitution() {
    refused(
        "hertz_without_restitution.in",
        Expect {
            line: Some(12),
            key: Some("material.restitution"),
            says: &[
                "is required with material.normal = \"hertz\"",
                "allowed: (0, 1]",
            ],
        },
    );
}

#[test]
fn hertz_young_negative() {
    refused(
        "hertz_young_negative.in",
        Expect {
            line: Some(14),
            key: Some("material.young"),
            says: &["must be a finite number > 0, got -20000000"],
        },
    );
}

#[test]
fn hertz_poisson_above_one_half() {
    refused(
        "hertz_poisson_high.in",
        Expect {
            line: Some(15),
            key: Some("material.poisson"),
            says: &["must be in (-1, 0.5]", "got 0.6"],
        },
    );
}

#[test]
fn hertz_impact_velocity_zero() {
    refused(
        "hertz_impact_velocity_zero.in",
        Expect {
            line: Some(18),
            key: Some("material.impact_velocity"),
            says: &["must be a finite number > 0, got 0"],
        },
    );
}

#[test]
fn hertz_effective_modulus_overflows() {
    refused(
        "hertz_modulus_overflow.in",
        Expect {
            line: Some(14),
            key: Some("material.young"),
            says: &["is not a finite number", "allowed: a smaller modulus"],
        },
    );
}

#[test]
fn normal_law_unknown() {
    refused(
        "normal_unknown.in",
        Expect {
            line: Some(13),
            key: Some("material.normal"),
            says: &[
                "unknown normal law \"jkr\"",
                "allowed: \"linear\" (spring-dashpot, the default), \"hertz\"",
            ],
        },
    );
}

#[test]
fn hertz_with_cohesion_is_not_compiled() {
    refused(
        "hertz_wet.in",
        Expect {
            line: Some(13),
            key: Some("material.normal"),
            says: &[
                "\"hertz\" with effects.cohesion = true is not compiled",
                "allowed: material.normal = \"linear\" with cohesion, or \"hertz\" with effects.cohesion = false",
            ],
        },
    );
}

#[test]
fn cd_refuses_the_hertz_law() {
    refused(
        "cd_with_hertz.in",
        Expect {
            line: Some(13),
            key: Some("material.normal"),
            says: &[
                "is not used by method = \"cd\"",
                "allowed in [material]: `mu`",
            ],
        },
    );
}

// ---- packing files ----

#[test]
fn packing_file_missing() {
    refused(
        "packing_file_missing.in",
        Expect {
            line: Some(6),
            key: Some("particles.file"),
            says: &["cannot read the packing file", "no_such_packing.csv"],
        },
    );
}

#[test]
fn csv_wrong_column_count() {
    refused(
        "csv_column_count.in",
        Expect {
            line: Some(6),
            key: Some("particles.file"),
            says: &[
                "csv_column_count.csv:5: ",
                "expected 6 or 12 columns (id,radius,density,x,y,z[,vx,vy,vz,wx,wy,wz]), found 5",
            ],
        },
    );
}

#[test]
fn csv_not_a_number() {
    refused(
        "csv_not_a_number.in",
        Expect {
            line: Some(6),
            key: Some("particles.file"),
            says: &["csv_not_a_number.csv:4: ", "column 5 `abc` is not a number"],
        },
    );
}

/// The overlap is found once the contact lists exist (app.rs `Job::call`), which formats the
/// message itself, without the line: see `csv_deep_overlap_names_line` (ignored).
#[test]
fn csv_deep_overlap_names_line() {
    refused(
        "csv_overlap.in",
        Expect {
            line: Some(6),
            key: Some("particles.file"),
            says: &["particles 7 and 12", "particles.overlap = \"relax\""],
        },
    );
}

#[test]
fn periodic_box_too_small_names_key() {
    refused(
        "periodic_box_too_small.in",
        Expect {
            line: Some(16),
            key: Some("box.hi"),
            says: &[
                "too small along axis 0",
                "at least 3 × the pair cutoff (largest diameter + skin in MD",
            ],
        },
    );
}

#[test]
fn cd_periodic_box_too_small_is_refused_before_the_run() {
    refused(
        "cd_periodic_box_too_small.in",
        Expect {
            line: Some(14),
            key: Some("box.hi"),
            says: &["too small along axis 0", "+ alert distance in CD"],
        },
    );
}

// ---- a valid input ----

#[test]
fn valid_input_passes_check() {
    let input = Path::new(env!("CARGO_MANIFEST_DIR")).join("inputs/quick/s5.in");
    let text = std::fs::read_to_string(&input).expect("cannot read inputs/quick/s5.in");
    let doc: toml::Table = text.parse().expect("inputs/quick/s5.in is not TOML");
    let count = doc["particles"]["count"]
        .as_integer()
        .expect("inputs/quick/s5.in: particles.count");
    let work = tempfile::tempdir().expect("cannot create a temp dir");
    let o = granmpi(work.path(), &["check", input.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(
        o.status.code(),
        Some(0),
        "check s5.in: stdout:\n{stdout}\nstderr:\n{stderr}"
    );
    let line = |label: &str| {
        stdout
            .lines()
            .find(|l| l.starts_with(label))
            .unwrap_or_else(|| panic!("no `{label}` line in:\n{stdout}"))
            .to_string()
    };
    let particles = line("particles ");
    assert_eq!(
        particles.split_whitespace().nth(1),
        Some(count.to_string().as_str()),
        "particle count: {particles}"
    );
    assert!(line("dt ").contains(" s = tc/"), "{stdout}");
    assert!(line("contact time tc").contains(" s "), "{stdout}");
    assert!(stdout.contains("stiffness level kn/(p<d>) = "), "{stdout}");
    assert!(
        dir_entries(work.path()).is_empty(),
        "check created files: {:?}",
        dir_entries(work.path())
    );
}

#[test]
fn valid_hertz_input_passes_check() {
    let input = Path::new(env!("CARGO_MANIFEST_DIR")).join("inputs/quick/s5-hertz.in");
    let work = tempfile::tempdir().expect("cannot create a temp dir");
    let o = granmpi(work.path(), &["check", input.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        o.status.code(),
        Some(0),
        "check s5-hertz.in: stdout:\n{stdout}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        stdout.contains("laws             Hertz normal with viscoelastic damping (LIGGGHTS hertz) + Mindlin tangential spring with Coulomb cap"),
        "{stdout}"
    );
    let hertz = stdout
        .lines()
        .find(|l| l.starts_with("E, nu, e, v_ref  "))
        .unwrap_or_else(|| panic!("no Hertz parameter line in:\n{stdout}"));
    assert!(
        hertz.starts_with(
            "E, nu, e, v_ref  2.000000e7 Pa, 0.3, 0.2, 1.0000e0 m/s: E* = 1.098901e7 Pa"
        ),
        "{hertz}"
    );
    // the tc it prints is the contact time of the `contact time tc` line
    let tc = stdout
        .lines()
        .find(|l| l.starts_with("contact time tc"))
        .and_then(|l| l.split_whitespace().nth(3))
        .unwrap_or_else(|| panic!("no tc in:\n{stdout}"));
    assert!(hertz.contains(&format!("tc = {tc} s")), "{hertz} / {tc}");
    assert!(!stdout.contains("kn, kt"), "{stdout}");
    assert!(
        stdout.contains("stiffness level (E/((1-nu^2) p))^(2/3) = "),
        "{stdout}"
    );
    assert!(dir_entries(work.path()).is_empty());
}

#[test]
fn balance_threshold_not_above_one() {
    refused(
        "balance_threshold.in",
        Expect {
            line: Some(22),
            key: Some("balance.threshold"),
            says: &["0.9 is not allowed", "allowed: a number > 1"],
        },
    );
}

#[test]
fn balance_weight_unknown() {
    refused(
        "balance_weight.in",
        Expect {
            line: Some(22),
            key: Some("balance.weight"),
            says: &[
                "\"contacts\" is not a balance weight",
                "allowed: \"pairs\", \"particles\"",
            ],
        },
    );
}

#[test]
fn triaxial_periodic_lateral() {
    refused(
        "triaxial_periodic_lateral.in",
        Expect {
            line: Some(25),
            key: Some("stage[1].kind"),
            says: &["a triaxial stage needs walls on all three axes"],
        },
    );
}

#[test]
fn triaxial_strain_high() {
    refused(
        "triaxial_strain_high.in",
        Expect {
            line: Some(28),
            key: Some("stage[1].strain"),
            says: &["must be in (0, 0.5], got 0.8"],
        },
    );
}

#[test]
fn triaxial_key_in_compaction() {
    refused(
        "triaxial_key_in_compaction.in",
        Expect {
            line: Some(23),
            key: Some("stage[0].axis"),
            says: &["is not a key of a \"compaction\" stage", "allowed keys"],
        },
    );
}

#[test]
fn ramp_steps_as_long_as_the_stage() {
    refused(
        "ramp_steps_too_long.in",
        Expect {
            line: Some(24),
            key: Some("stage[0].ramp_steps"),
            says: &["must be less than the stage's max_steps (500)", "got 500"],
        },
    );
}

#[test]
fn ramp_steps_in_a_relaxation() {
    refused(
        "ramp_steps_in_relaxation.in",
        Expect {
            line: Some(26),
            key: Some("stage[1].ramp_steps"),
            says: &["is not a key of a \"relaxation\" stage", "allowed keys"],
        },
    );
}

#[test]
fn triaxial_without_pressure() {
    refused(
        "triaxial_without_pressure.in",
        Expect {
            line: Some(20),
            key: Some("stage[0].pressure"),
            says: &["is missing", "lateral pressure"],
        },
    );
}
