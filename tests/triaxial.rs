//! The triaxial stage (MD): after an isotropic compaction at 100 Pa, the z walls move in at
//! a constant strain rate (0.1 1/s, inertial number about 8e-4) while the lateral walls
//! hold 100 Pa, up to 2% axial strain. The
//! table it writes, the stresses it reaches, and the same bits on 1 and 2 ranks.

mod common;

use common::{root, same_bits_for, write_input};

/// The quick S5 input (300 particles) with a triaxial stage after its compaction.
fn triaxial_input(dir: &std::path::Path) -> std::path::PathBuf {
    let text = std::fs::read_to_string(root().join("inputs/quick/s5.in")).unwrap();
    let text = text
        .replace("count = 800\n", "count = 300\n")
        .replace(
            "[output]",
            "[[stage]]\nkind = \"triaxial\"\nname = \"triaxial\"\naxis = \"z\"\nstrain_rate = 0.1\nstrain = 0.02\n\n[output]",
        )
        .replace("log_every = 5000", "log_every = 500");
    write_input(dir, "tri.in", &text)
}

#[test]
fn a_triaxial_stage_loads_the_axis_holds_the_sides_and_is_rank_independent() {
    let dir = tempfile::tempdir().unwrap();
    let input = triaxial_input(dir.path());
    let logs = same_bits_for(&input, &[(1, 1), (2, 1)], &["stage-1.h5", "final.h5"]);
    let log = &logs[0];
    assert!(log.contains("triaxial loading along z"), "{log}");
    assert!(log.contains("table triaxial-2.csv"), "{log}");
    // the table, the same bytes on both layouts
    let runs = dir.path().join("runs-tri");
    let table = runs.join("r1t1/triaxial-2.csv");
    assert!(table.is_file(), "no triaxial-2.csv written: {log}");
    assert_eq!(
        std::fs::read(&table).unwrap(),
        std::fs::read(runs.join("r2t1/triaxial-2.csv")).unwrap()
    );
    let text = std::fs::read_to_string(&table).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("step,time,axial_strain,volumetric_strain,axial_stress,lateral_stress,q,q_over_p")
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert!(rows.len() > 5, "{} rows", rows.len());
    // the axial strain grows to the target, at the imposed rate
    for w in rows.windows(2) {
        assert!(w[1][2] >= w[0][2], "axial strain decreased: {w:?}");
    }
    let last = rows.last().unwrap();
    assert!(
        last[2] >= 0.02 && last[2] < 0.0205,
        "final axial strain {}",
        last[2]
    );
    let (t0, t1) = (rows[0][1], last[1]);
    let rate = (last[2] - rows[0][2]) / (t1 - t0);
    assert!((rate - 0.1).abs() < 0.01, "strain rate {rate}");
    // the sides hold 100 Pa (servo; it lags the loading by about 10% at this rate, see
    // docs/input.md), the axis carries more: q > 0
    for r in &rows[rows.len() / 2..] {
        assert!((r[5] - 100.0).abs() < 15.0, "lateral stress {}", r[5]);
        assert!(r[6] > 0.0, "q {}", r[6]);
    }
    assert!(last[7] > 0.05 && last[7] < 2.0, "q/p {}", last[7]);
}
