//! `granmpi analyze` end to end: a quick dry and a quick wet run analysed together (the
//! report, JSON, CSVs and figures exist and agree), and bad files refused by name.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use common::{run_ok, run_with_timeout, small, text};
use serde_json::Value;

fn analyze(args: &[&std::ffi::OsStr]) -> Output {
    run_with_timeout(
        Command::new(common::bin()).arg("analyze").args(args),
        Duration::from_secs(120),
    )
}

/// Reads a CSV of a pdf: (x_lo, count, pdf) rows.
fn csv(path: &Path) -> Vec<(f64, u64, f64)> {
    let t = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = t.lines();
    assert_eq!(lines.next(), Some("x_lo,x_hi,x,count,pdf,pdf_error"));
    lines
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (
                v[0].parse().unwrap(),
                v[3].parse().unwrap(),
                v[4].parse().unwrap(),
            )
        })
        .collect()
}

fn num(v: &Value, path: &str) -> f64 {
    let mut x = v;
    for k in path.split('.') {
        x = &x[k];
    }
    x.as_f64()
        .unwrap_or_else(|| panic!("{path} is not a finite number: {x}"))
}

/// Runs the quick S5 (dry) and S7 (wet) protocols with 300 particles, once for all tests.
fn runs() -> &'static (PathBuf, PathBuf, tempfile::TempDir) {
    static RUNS: std::sync::OnceLock<(PathBuf, PathBuf, tempfile::TempDir)> =
        std::sync::OnceLock::new();
    RUNS.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let dry = small(dir.path(), "s5", 300);
        let wet = small(dir.path(), "s7", 300);
        run_ok(1, 1, &dry, &dir.path().join("dry"));
        run_ok(1, 1, &wet, &dir.path().join("wet"));
        (
            dir.path().join("dry/final.h5"),
            dir.path().join("wet/final.h5"),
            dir,
        )
    })
}

/// `granmpi analyze DRY WET --labels dry,wet --out OUT`.
fn analyze_both(dry: &Path, wet: &Path, out: &Path) -> Output {
    analyze(&[
        dry.as_os_str(),
        wet.as_os_str(),
        "--labels".as_ref(),
        "dry,wet".as_ref(),
        "--out".as_ref(),
        out.as_os_str(),
    ])
}

#[test]
fn a_quick_dry_and_a_quick_wet_run_analysed_end_to_end() {
    let (dry, wet, dir) = runs();
    let out = dir.path().join("an");
    let o = analyze_both(dry, wet, &out);
    assert!(
        o.status.success(),
        "{}\n{}",
        text(&o.stdout),
        text(&o.stderr)
    );
    let head = text(&o.stdout);
    assert!(
        head.contains("dry: 300 particles") && head.contains("wet: 300 particles"),
        "{head}"
    );
    let json: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let samples = json["samples"].as_array().unwrap();
    assert_eq!(samples.len(), 2);
    for (s, label, wet) in [(&samples[0], "dry", false), (&samples[1], "wet", true)] {
        assert_eq!(s["label"], label);
        assert_eq!(s["wet"], wet);
        // finite headline numbers
        for k in [
            "forces.mean_compressive",
            "forces.below_mean_fraction",
            "forces.pdf_at_zero",
            "forces.beta.rate",
            "forces.beta.error",
            "coordination.z",
            "stress.particle_sum_pressure",
            "pressure.mean",
            "anisotropy.a_c",
        ] {
            let v = num(s, k);
            assert!(v.is_finite(), "{label}: {k} = {v}");
        }
        // the CSV holds every contact, and the JSON's value at zero is its bin [0, h)
        let rows = csv(&out.join(format!("{label}_force_pdf.csv")));
        let total: u64 = rows.iter().map(|r| r.1).sum();
        assert_eq!(total as f64, num(s, "forces.contacts"), "{label}");
        let zero = rows.iter().find(|r| r.0 == 0.0).expect("0 is a bin edge");
        assert_eq!(zero.2, num(s, "forces.pdf_at_zero"), "{label}");
        // z = 2 contacts / particles, and z splits into its compressive and tensile parts
        let z = num(s, "coordination.z");
        assert_eq!(z, 2.0 * num(s, "forces.contacts") / 300.0);
        let split = num(s, "coordination.z_compressive") + num(s, "coordination.z_tensile");
        assert!((z - split).abs() < 1e-12, "{label}: {z} vs {split}");
        // the connectivity table sums to the particles
        let conn: usize = s["coordination"]["connectivity"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as usize)
            .sum();
        assert_eq!(conn, 300);
        // both runs end compacted at 100 Pa between walls: the particle stresses add up to
        // the wall stress
        for ax in 0..3 {
            let d = s["stress"]["relative_difference"][ax].as_f64().unwrap();
            assert!(
                d.abs() < 0.05,
                "{label}: axis {ax}: relative difference {d}"
            );
            let w = s["stress"]["wall_stress"][ax].as_f64().unwrap();
            assert!((w - 100.0).abs() < 5.0, "{label}: wall stress {w}");
        }
        assert!(num(s, "stress.file_vs_contacts") < 1e-12);
        for f in [
            "force_pdf_log.csv",
            "pressure_pdf.csv",
            "connectivity.csv",
            "direction.csv",
            "force_network.svg",
            "force_network.png",
            "pressure_sign.svg",
            "pressure_sign.png",
        ] {
            assert!(out.join(format!("{label}_{f}")).is_file(), "{label}_{f}");
        }
    }
    // wet: tensile bonds, both fits, a pdf over f0 whose counts are the contacts
    let w = &samples[1];
    assert!(num(w, "coordination.z_tensile") > 0.0);
    assert!(num(w, "wet_forces.alpha_compressive.rate") > 0.0);
    assert!(num(w, "wet_forces.alpha_tensile.rate").is_finite());
    let rows = csv(&out.join("wet_force_pdf_f0.csv"));
    assert_eq!(
        rows.iter().map(|r| r.1).sum::<u64>() as f64,
        num(w, "forces.contacts")
    );
    assert!(
        rows.iter().all(|r| r.0 >= -1.0 - 0.2),
        "no tension beyond -f0 (one bin of slack)"
    );
    assert_eq!(json["overlay"]["reference"], "wet");
    // dry: no tension, no wet section
    assert_eq!(num(&samples[0], "coordination.z_tensile"), 0.0);
    assert!(samples[0]["wet_forces"].is_null());
    // the figures: SVG text and PNG images
    for f in [
        "force_pdf",
        "force_pdf_log",
        "force_pdf_loglog",
        "force_pdf_f0",
        "pressure_pdf",
    ] {
        let svg = std::fs::read_to_string(out.join(format!("{f}.svg"))).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("</svg>"), "{f}.svg");
        let png = std::fs::read(out.join(format!("{f}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{f}.png");
        let md = std::fs::read_to_string(out.join("report.md")).unwrap();
        assert!(
            md.contains(&format!("]({f}.svg)")),
            "report.md embeds {f}.svg"
        );
    }
    // the same files give the same bytes
    let again = dir.path().join("an2");
    let o = analyze_both(dry, wet, &again);
    assert!(o.status.success());
    for f in [
        "summary.json",
        "report.md",
        "wet_force_pdf.csv",
        "force_pdf.svg",
    ] {
        assert_eq!(
            std::fs::read(out.join(f)).unwrap(),
            std::fs::read(again.join(f)).unwrap(),
            "{f}"
        );
    }
}

/// Runs analyze expecting exit code 2 and a message; checks nothing was written to `out`.
fn refused(args: &[&std::ffi::OsStr], out: &Path, expect: &[&str]) {
    let o = analyze(args);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    for e in expect {
        assert!(err.contains(e), "expected {e:?} in: {err}");
    }
    assert!(!out.exists(), "{} was written", out.display());
    let parent = out.parent().unwrap();
    for e in std::fs::read_dir(parent).unwrap() {
        let n = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!n.contains(".partial"), "left behind: {n}");
    }
}

#[test]
fn files_that_are_not_granmpi_results_get_a_clear_error() {
    let (dry, _, _) = runs();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    // not HDF5 at all
    let txt = dir.path().join("notes.h5");
    std::fs::write(&txt, "not hdf5").unwrap();
    refused(
        &[txt.as_os_str(), "--out".as_ref(), out.as_os_str()],
        &out,
        &["notes.h5", "cannot be opened as an HDF5 file"],
    );
    // HDF5, but not written by granmpi
    let other = dir.path().join("other.h5");
    {
        let f = hdf5::File::with_options()
            .with_fapl(|p| p.libver_v18())
            .create(&other)
            .unwrap();
        f.new_dataset::<f64>().shape(3).create("x").unwrap();
    }
    refused(
        &[other.as_os_str(), "--out".as_ref(), out.as_os_str()],
        &out,
        &["other.h5", "not a granmpi output file", "granmpi_version"],
    );
    // a granmpi file that lost a dataset
    let cut = dir.path().join("cut.h5");
    std::fs::copy(dry, &cut).unwrap();
    {
        let f = hdf5::File::open_rw(&cut).unwrap();
        f.group("contacts").unwrap().unlink("fn").unwrap();
    }
    refused(
        &[cut.as_os_str(), "--out".as_ref(), out.as_os_str()],
        &out,
        &["cut.h5", "dataset /contacts/fn is missing"],
    );
    // a missing file
    let none = dir.path().join("none.h5");
    refused(
        &[none.as_os_str(), "--out".as_ref(), out.as_os_str()],
        &out,
        &["none.h5"],
    );
    // labels that do not match the files
    refused(
        &[
            dry.as_os_str(),
            "--labels".as_ref(),
            "a,b".as_ref(),
            "--out".as_ref(),
            out.as_os_str(),
        ],
        &out,
        &["--labels", "2 labels for 1 files"],
    );
    // an output directory that is not an earlier analysis (here: the run's own directory,
    // holding the input) is refused, and nothing in it is touched
    let run_dir = dry.parent().unwrap();
    let before: Vec<_> = std::fs::read_dir(run_dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    let o = analyze(&[dry.as_os_str(), "--out".as_ref(), run_dir.as_os_str()]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("is not an analysis directory"),
        "{}",
        text(&o.stderr)
    );
    let after: Vec<_> = std::fs::read_dir(run_dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(before, after);
    assert!(dry.is_file());
    // an earlier analysis is replaced whole
    let first = dir.path().join("first");
    assert!(
        analyze(&[dry.as_os_str(), "--out".as_ref(), first.as_os_str()])
            .status
            .success()
    );
    std::fs::write(first.join("stale.txt"), "from before").unwrap();
    assert!(
        analyze(&[dry.as_os_str(), "--out".as_ref(), first.as_os_str()])
            .status
            .success()
    );
    assert!(!first.join("stale.txt").exists() && first.join("report.md").is_file());
    // a good file next to a bad one: nothing is written either
    refused(
        &[
            dry.as_os_str(),
            other.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ],
        &out,
        &["other.h5", "not a granmpi output file"],
    );
}
