//! Contact dynamics end to end (method = "cd"): the quick S1 compaction reproducible bit for
//! bit on a fixed number of ranks and statistically the same on 1 and 2 ranks; a stacked
//! lattice whose particles sit on domain boundaries and corners on 2 and 4 ranks; the sweep
//! cap reported, never accepted; the triaxial stage with rigid particles.

mod common;

use common::{root, run_ok, same_bits_for, small, write_input};
use granmpi::io::h5;

/// Normal forces of the particle pairs of a state file (wall contacts left out).
fn pair_forces(st: &h5::State) -> Vec<f64> {
    let c = &st.contacts;
    (0..c.i.len())
        .filter(|&k| c.j[k] < u32::MAX as u64)
        .map(|k| c.fnormal[k])
        .filter(|&f| f > 0.0)
        .collect()
}

/// (mean, its standard error, fraction below the mean, its standard error).
fn moments(f: &[f64]) -> (f64, f64, f64, f64) {
    let n = f.len() as f64;
    let mean = f.iter().sum::<f64>() / n;
    let var = f.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    let below = f.iter().filter(|&&x| x < mean).count() as f64 / n;
    (
        mean,
        (var / n).sqrt(),
        below,
        (below * (1.0 - below) / n).sqrt(),
    )
}

#[test]
fn quick_s1_is_the_same_bits_run_after_run_and_one_and_two_ranks_agree() {
    let dir = tempfile::tempdir().unwrap();
    let input = small(dir.path(), "s1", 400);
    // 1 rank with 1 and 2 threads, 2 ranks with 1 and 2 threads: the same bits within each
    // rank count (in key order CD is serial within a rank: threads change nothing)
    let one = same_bits_for(&input, &[(1, 1), (1, 2)], &["final.h5"]);
    let input2 = write_input(
        dir.path(),
        "s1two.in",
        &std::fs::read_to_string(&input).unwrap(),
    );
    let two = same_bits_for(&input2, &[(2, 1), (2, 2)], &["final.h5"]);
    for log in [&one[0], &two[0]] {
        assert!(log.contains("\"compaction\" converged after"), "{log}");
        assert!(!log.contains("NOT CONVERGED"), "{log}");
    }
    assert!(two[0].contains("2 domains by recursive coordinate bisection"));
    // the head counts every particle once, however many ranks share them
    assert!(
        one[0].contains("# 400 rigid spheres, 1 rank(s)"),
        "{}",
        one[0]
    );
    assert!(
        two[0].contains("# 400 rigid spheres, 2 rank(s)"),
        "{}",
        two[0]
    );
    let a = h5::read_state(&dir.path().join("runs-s1/r1t1/final.h5")).unwrap();
    let b = h5::read_state(&dir.path().join("runs-s1two/r2t1/final.h5")).unwrap();
    assert_eq!(a.meta.method, "cd");
    assert!(a.meta.converged && b.meta.converged);
    // 1 and 2 ranks sweep in different orders (Jacobi between the ranks): different
    // packings of the same statistics
    let (fa, fb) = (pair_forces(&a), pair_forces(&b));
    assert!(
        fa.len() > 300 && fb.len() > 300,
        "{} {}",
        fa.len(),
        fb.len()
    );
    let (ma, ea, ba, eba) = moments(&fa);
    let (mb, eb, bb, ebb) = moments(&fb);
    assert!(
        (ma - mb).abs() < 3.0 * (ea * ea + eb * eb).sqrt(),
        "mean force {ma:e} ± {ea:e} (1 rank) vs {mb:e} ± {eb:e} (2 ranks)"
    );
    assert!(
        (ba - bb).abs() < 3.0 * (eba * eba + ebb * ebb).sqrt(),
        "fraction below the mean {ba} ± {eba} vs {bb} ± {ebb}"
    );
    assert!(ba > 0.5 && bb > 0.5, "{ba} {bb}");
    let fit = |st: h5::State, label: &str| {
        let s =
            granmpi::analysis::Sample::from_state(st, std::path::Path::new("x.h5"), label).unwrap();
        granmpi::analysis::analyze(s)
            .summary
            .forces
            .beta
            .expect("a beta fit")
    };
    let (ba, bb) = (fit(a.clone(), "one"), fit(b.clone(), "two"));
    assert!(
        (ba.rate - bb.rate).abs() < 3.0 * ba.error.hypot(bb.error),
        "beta {} ± {} vs {} ± {}",
        ba.rate,
        ba.error,
        bb.rate,
        bb.error
    );
    // the same solid fraction and wall stress to the tolerances of the stage
    assert!((a.meta.solid_fraction - b.meta.solid_fraction).abs() < 0.01);
    // every step of the stage is in the table, every one converged
    let table = std::fs::read_to_string(dir.path().join("runs-s1two/r2t1/cd-steps-1.csv")).unwrap();
    let rows: Vec<&str> = table.lines().skip(1).collect();
    assert_eq!(rows.len() as u64, b.meta.step);
    assert!(rows.iter().all(|r| r.split(',').nth(3) == Some("1")));
}

#[test]
fn quick_s1_swept_in_slabs_is_the_same_bits_on_one_and_two_threads() {
    // cd.sweep = "slabs": the slabs of one parity are swept at once on the rank's threads;
    // 1 and 2 threads give the same bits, on 1 rank and on 2
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(small(dir.path(), "s1", 400)).unwrap();
    assert!(text.contains("[cd]\n"));
    let text = text.replace("[cd]\n", "[cd]\nsweep = \"slabs\"\n");
    let input = write_input(dir.path(), "slabs.in", &text);
    for ranks in [1, 2] {
        let logs = same_bits_for(&input, &[(ranks, 1), (ranks, 2)], &["final.h5"]);
        assert!(
            logs[1].contains("contacts in slabs, the slabs of one parity at once on 2 thread(s)"),
            "{}",
            logs[1]
        );
        assert!(
            logs[0].contains("\"compaction\" converged after"),
            "{}",
            logs[0]
        );
        assert!(!logs[0].contains("NOT CONVERGED"), "{}", logs[0]);
    }
}

/// A 3 × 3 × 3 stacked lattice of equal spheres touching each other and the side walls,
/// resting on the floor under gravity, as a CSV packing with its run input.
/// A 3 × 3 × 3 lattice of particles of radius `radius` and density 2600, `side` apart,
/// the first at `side / 2` from the origin on each axis, ids 1..27 x fastest, into `path`.
fn lattice_csv(path: &std::path::Path, radius: f64, side: f64) {
    let mut csv = String::from("id,radius,density,x,y,z\n");
    let mut id = 1;
    let c = |i: usize| side / 2.0 + side * i as f64;
    for z in 0..3 {
        for y in 0..3 {
            for x in 0..3 {
                csv.push_str(&format!(
                    "{id},{radius},2600.0,{},{},{}\n",
                    c(x),
                    c(y),
                    c(z)
                ));
                id += 1;
            }
        }
    }
    std::fs::write(path, csv).unwrap();
}

/// Every particle of a [`lattice_csv`] lattice still within `tol` (m) of its place.
fn in_place(st: &h5::State, side: f64, tol: f64, ranks: usize) {
    for k in 0..27 {
        let id = st.particles.id[k] as usize - 1;
        let c = [id % 3, (id / 3) % 3, id / 9].map(|i| side / 2.0 + side * i as f64);
        for a in 0..3 {
            assert!(
                (st.particles.position[k][a] - c[a]).abs() < tol,
                "{ranks} ranks: particle {} moved to {:?}",
                id + 1,
                st.particles.position[k]
            );
        }
    }
}

fn lattice(dir: &std::path::Path) -> std::path::PathBuf {
    lattice_csv(&dir.join("lattice.csv"), 1e-3, 2e-3);
    write_input(
        dir,
        "lattice.in",
        r#"version = 1
method = "cd"
[particles]
file = "lattice.csv"
[material]
mu = 0.4
[effects]
gravity = [0.0, 0.0, -9.81]
[box]
boundary = ["walls", "walls", "walls"]
lo = [0.0, 0.0, 0.0]
hi = [0.006, 0.006, 0.01]
[walls]
friction = 0.4
[cd]
dt = 1e-4
tolerance = 1e-8
max_sweeps = 20000
[[stage]]
kind = "run"
steps = 20
[output]
log_every = 10
"#,
    )
}

#[test]
fn a_lattice_on_domain_boundaries_and_corners_carries_its_weight_on_1_2_and_4_ranks() {
    // 27 particles in layers of 9: the bisection puts at least ⌈27/2⌉ = 14 particles on the
    // left of its first cut, so the cut lies at the middle layer, whose 9 particles sit on
    // the boundary between the two domains (to rounding); on 4 ranks each half is cut again
    // through its own middle layer, and the particles on both cuts sit on a domain edge,
    // the centre one on the corner where the 4 domains meet
    let dir = tempfile::tempdir().unwrap();
    let input = lattice(dir.path());
    let (r, rho, g) = (1e-3, 2600.0, 9.81);
    let m = rho * 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    for ranks in [1, 2, 4] {
        let out = dir.path().join(format!("r{ranks}"));
        let log = run_ok(ranks, 1, &input, &out);
        assert!(
            log.contains("20 of 20 steps converged"),
            "{ranks} ranks: {log}"
        );
        let st = h5::read_state(&out.join("final.h5")).unwrap();
        assert_eq!(st.particles.id.len(), 27);
        // nothing moved, nothing overlaps
        in_place(&st, 2.0 * r, 1e-12, ranks);
        // each vertical contact carries the spheres above it: a floor contact 3 m g, the
        // one above 2 m g, the top one m g; horizontal contacts carry nothing
        let c = &st.contacts;
        let mut floor = 0.0;
        for k in 0..c.i.len() {
            assert!(c.gap[k] > -1e-12, "{ranks} ranks: overlap {}", c.gap[k]);
            let f = c.fnormal[k];
            assert!(f.is_finite() && f >= 0.0);
            let layer = (c.i[k] as usize - 1) / 9;
            let vertical = c.normal[k][2].abs() > 0.5;
            let expect = if !vertical {
                0.0
            } else if c.j[k] >= u32::MAX as u64 {
                floor += f;
                3.0 * m * g
            } else {
                (2 - layer) as f64 * m * g
            };
            assert!(
                (f - expect).abs() < 1e-6 * 3.0 * m * g,
                "{ranks} ranks: contact {}-{} carries {f:e}, expected {expect:e}",
                c.i[k],
                c.j[k]
            );
        }
        assert!((floor - 27.0 * m * g).abs() < 1e-6 * 27.0 * m * g);
    }
}

/// `inputs/quick/s1.in` with each `(from, to)` replaced (every `from` must be there),
/// written to `dir/name`.
fn quick_s1(dir: &std::path::Path, name: &str, edits: &[(&str, &str)]) -> std::path::PathBuf {
    let mut text = std::fs::read_to_string(root().join("inputs/quick/s1.in")).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "inputs/quick/s1.in: {from:?} expected");
        text = text.replace(from, to);
    }
    write_input(dir, name, &text)
}

#[test]
fn the_sweep_cap_is_reported_as_not_converged() {
    let dir = tempfile::tempdir().unwrap();
    let input = quick_s1(
        dir.path(),
        "capped.in",
        &[
            ("count = 800\n", "count = 100\n"),
            ("max_sweeps = 5000", "max_sweeps = 2\nmax_halvings = 0"),
            ("max_steps = 20000", "max_steps = 200"),
        ],
    );
    let out = dir.path().join("out");
    let log = run_ok(1, 1, &input, &out);
    assert!(
        log.contains("the solver did not converge in 2 sweeps"),
        "{log}"
    );
    assert!(!log.contains("the step was redone"), "{log}");
    // halved once: a capped step is redone as two or three steps (column substeps), its
    // sweeps summed (at least 2 + 2 × 1 sweeps), and named
    let halved = quick_s1(
        dir.path(),
        "halved.in",
        &[
            ("count = 800\n", "count = 100\n"),
            ("max_sweeps = 5000", "max_sweeps = 2\nmax_halvings = 1"),
            ("max_steps = 20000", "max_steps = 200"),
        ],
    );
    let log_h = run_ok(1, 1, &halved, &dir.path().join("out-h"));
    assert!(
        log_h.contains("a solve reached the sweep cap; the step was redone as 2 steps"),
        "{log_h}"
    );
    let table_h = std::fs::read_to_string(dir.path().join("out-h/cd-steps-1.csv")).unwrap();
    assert!(
        table_h
            .lines()
            .skip(1)
            .any(|r| r.split(',').nth(12) == Some("2")
                && r.split(',').nth(2).and_then(|x| x.parse::<u32>().ok()) >= Some(4)),
        "{table_h}"
    );
    assert!(log.contains("NOT CONVERGED"), "{log}");
    let st = h5::read_state(&out.join("final.h5")).unwrap();
    assert!(!st.meta.converged);
    let table = std::fs::read_to_string(out.join("cd-steps-1.csv")).unwrap();
    assert!(
        table
            .lines()
            .skip(1)
            .any(|r| r.split(',').nth(3) == Some("0")),
        "{table}"
    );
}

#[test]
fn a_ramped_pressure_compacts_to_static_and_the_stage_outlasts_its_ramp() {
    let dir = tempfile::tempdir().unwrap();
    let input = quick_s1(
        dir.path(),
        "ramped.in",
        &[
            ("count = 800\n", "count = 200\n"),
            ("pressure = 100.0\n", "pressure = 100.0\nramp_steps = 400\n"),
        ],
    );
    let out = dir.path().join("out");
    let log = run_ok(1, 1, &input, &out);
    assert!(
        log.contains("compaction at 100 Pa (reached linearly over the first 400 steps)"),
        "{log}"
    );
    assert!(!log.contains("NOT CONVERGED"), "{log}");
    let st = h5::read_state(&out.join("final.h5")).unwrap();
    assert!(st.meta.converged);
    let table = std::fs::read_to_string(out.join("cd-steps-1.csv")).unwrap();
    let rows: Vec<Vec<f64>> = table
        .lines()
        .skip(1)
        .map(|r| r.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert!(rows.len() > 400, "{} steps", rows.len());
    // the last step's walls hold the whole pressure (columns stress_x, _y, _z)
    let last = rows.last().unwrap();
    for k in 9..12 {
        assert!((last[k] - 100.0).abs() <= 1.0, "{last:?}");
    }
}

#[test]
fn a_cd_triaxial_stage_loads_the_axis_and_holds_the_sides() {
    let dir = tempfile::tempdir().unwrap();
    let input = small(dir.path(), "s2", 300);
    let text = std::fs::read_to_string(&input)
        .unwrap()
        .replace("strain = 0.05", "strain = 0.02")
        .replace("log_every = 200", "log_every = 50");
    let input = write_input(dir.path(), "s2.in", &text);
    let logs = same_bits_for(&input, &[(2, 1), (2, 2)], &["stage-1.h5", "final.h5"]);
    assert!(logs[0].contains("triaxial loading along z"), "{}", logs[0]);
    let runs = dir.path().join("runs-s2");
    let table = runs.join("r2t1/triaxial-2.csv");
    assert_eq!(
        std::fs::read(&table).unwrap(),
        std::fs::read(runs.join("r2t2/triaxial-2.csv")).unwrap()
    );
    let text = std::fs::read_to_string(&table).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert!(rows.len() > 5);
    let last = rows.last().unwrap();
    assert!(
        last[2] >= 0.02 && last[2] < 0.0205,
        "axial strain {}",
        last[2]
    );
    // rigid walls under 100 Pa: the lateral stress is the pressure to the solver's
    // tolerance; the axial stress grows with the strain
    for row in &rows {
        assert!(
            (row[5] - 100.0).abs() < 5.0,
            "lateral stress {} at strain {}",
            row[5],
            row[2]
        );
    }
    assert!(last[4] > 110.0, "axial stress {}", last[4]);
    assert!(last[7] > 0.05, "q/p {}", last[7]);
}

#[test]
fn an_interpenetration_beyond_the_bound_ends_the_stage_not_converged() {
    // 100 spheres compacted to static, with a bound no packing can keep (1e-9 d_min): the
    // stage meets its other criteria, and still ends NOT CONVERGED, naming the step
    let dir = tempfile::tempdir().unwrap();
    let input = quick_s1(
        dir.path(),
        "bound.in",
        &[
            ("count = 800\n", "count = 100\n"),
            (
                "max_sweeps = 5000",
                "max_sweeps = 5000\nmax_interpenetration = 1e-9",
            ),
        ],
    );
    let out = dir.path().join("out");
    let log = run_ok(1, 1, &input, &out);
    assert!(
        log.contains("NOT CONVERGED") && log.contains("beyond cd.max_interpenetration = 1.0e-9"),
        "{log}"
    );
    let st = h5::read_state(&out.join("final.h5")).unwrap();
    assert!(!st.meta.converged);
}

#[test]
fn a_lattice_of_cubes_on_domain_boundaries_and_a_corner_carries_its_weight_on_1_2_and_4_ranks() {
    // 27 cubes face to face in layers of 9, touching the walls: each face pair a degenerate
    // manifold of 4 points; on 2 ranks the middle layer sits on the boundary between the
    // domains, and on 4 ranks the centre cube on a corner of 4 domains (the second step's
    // solve diverged there before mass splitting: docs/parallel.md)
    let dir = tempfile::tempdir().unwrap();
    let a = 2e-3; // side
    let r = a * 3f64.sqrt() / 2.0; // circumscribed radius
    lattice_csv(&dir.path().join("cubes.csv"), r, a);
    let input = write_input(
        dir.path(),
        "cubes.in",
        &format!(
            r#"version = 1
method = "cd"
[particles]
file = "cubes.csv"
[shape]
kind = "polyhedron"
solid = "cube"
[material]
mu = 0.4
[effects]
gravity = [0.0, 0.0, -9.81]
[box]
boundary = ["walls", "walls", "walls"]
lo = [0.0, 0.0, 0.0]
hi = [{w}, {w}, {h}]
[walls]
friction = 0.0
[cd]
dt = 1e-4
criterion = "quad"
tolerance = 1e-5
max_sweeps = 20000
[[stage]]
kind = "run"
steps = 10
[output]
log_every = 5
"#,
            w = 3.0 * a,
            h = 5.0 * a
        ),
    );
    let m = 2600.0 * a * a * a;
    let g = 9.81;
    for ranks in [1, 2, 4] {
        let out = dir.path().join(format!("r{ranks}"));
        let log = run_ok(ranks, 1, &input, &out);
        assert!(
            log.contains("10 of 10 steps converged"),
            "{ranks} ranks: {log}"
        );
        let st = h5::read_state(&out.join("final.h5")).unwrap();
        assert_eq!(st.particles.id.len(), 27);
        in_place(&st, a, 1e-6 * a, ranks);
        // the pairs across each horizontal cut carry the layers above it (the sum over their
        // points): the floor 27 m g, the next cut 18 m g, the top one 9 m g; how a load is
        // shared between a face pair's 4 points, and lateral forces between the side faces
        // (balanced between the frictionless walls), are not determined
        let c = &st.contacts;
        // (the upward force on the upper body of each contact across a cut: face pairs,
        // and the edge pairs of diagonal neighbours)
        let mut cut = [0.0f64; 3];
        let layer = |id: u64| (id as usize - 1) / 9;
        for k in 0..c.i.len() {
            // (to what a solve to 1e-5 lets close in 10 steps)
            assert!(c.gap[k] > -1e-6 * a, "{ranks} ranks: overlap {}", c.gap[k]);
            assert!(c.fnormal[k].is_finite() && c.fnormal[k] >= 0.0);
            // the force on i: −fn n + ft
            let fz = -c.fnormal[k] * c.normal[k][2] + c.ft[k][2];
            let li = layer(c.i[k]);
            if c.j[k] >= u32::MAX as u64 {
                if li == 0 && c.normal[k][2] < -0.5 {
                    cut[0] += fz;
                }
                continue;
            }
            let lj = layer(c.j[k]);
            if li == lj + 1 {
                cut[li] += fz;
            } else if lj == li + 1 {
                cut[lj] -= fz;
            }
        }
        for (k, f) in cut.iter().enumerate() {
            let expect = (3 - k) as f64 * 9.0 * m * g;
            assert!(
                (f - expect).abs() < 1e-3 * expect,
                "{ranks} ranks: cut {k} carries {f:e}, expected {expect:e}"
            );
        }
        let floor = cut[0];
        assert!(
            (floor - 27.0 * m * g).abs() < 1e-3 * 27.0 * m * g,
            "{floor}"
        );
        polyhedra_file_and_pairs(&st, &out.join("final.h5"), a, ranks);
    }
}

/// What a polyhedra state file holds besides a sphere one, and what the analysis makes of
/// it (the cube lattice of cubes of side `a`): the cube in the shape table, every particle
/// its shape and a unit orientation, every point its pair's kind, the pairs the sums of
/// their points, the face neighbours face contacts, the particle stresses the points'.
fn polyhedra_file_and_pairs(st: &h5::State, file: &std::path::Path, a: f64, ranks: usize) {
    let t = st
        .shapes
        .as_ref()
        .expect("a polyhedra file has a shape table");
    assert_eq!(
        (t.vertices.len(), t.vertices[0].len(), t.faces[0].len()),
        (1, 8, 6)
    );
    let unit = (2.0 / 3f64.sqrt()).powi(3); // a cube of circumscribed radius 1
    assert!((t.volume(0) - unit).abs() < 1e-12, "{}", t.volume(0));
    let p = &st.particles;
    assert!(p.shape.iter().all(|&k| k == 0) && p.orientation.len() == 27);
    for q in &p.orientation {
        assert!(
            (q.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-12,
            "{q:?}"
        );
    }
    let c = &st.contacts;
    assert!(c.touch.len() == c.i.len() && c.touch.iter().all(|k| (1..=3).contains(k)));
    let sample = granmpi::analysis::Sample::read(file, "cubes").unwrap();
    // one edge per pair, its force the sum over the pair's points
    let mut pairs = std::collections::BTreeMap::<(u64, u64), f64>::new();
    for k in 0..c.i.len() {
        if c.j[k] < u32::MAX as u64 && (c.fnormal[k] != 0.0 || c.gap[k] < 0.0) {
            *pairs.entry((c.i[k], c.j[k])).or_default() += c.fnormal[k];
        }
    }
    assert_eq!(sample.fnormal.len(), pairs.len(), "{ranks} ranks");
    let total: f64 = pairs.values().sum();
    let summed: f64 = sample.fnormal.iter().sum();
    assert!((total - summed).abs() < 1e-12 * total, "{total} {summed}");
    // the cubes one on another are face contacts, each carrying some of the load
    let m_g = 2600.0 * a * a * a * 9.81;
    let mut stacked = 0;
    for (e, (&f, &kind)) in sample
        .edges
        .iter()
        .zip(sample.fnormal.iter().zip(&sample.touch))
    {
        let d: Vec<f64> = (0..3)
            .map(|x| sample.position[e.b][x] - sample.position[e.a][x])
            .collect();
        if d[0].abs() < 0.1 * a && d[1].abs() < 0.1 * a && (d[2].abs() - a).abs() < 0.1 * a {
            stacked += 1;
            assert_eq!(kind, 3, "{ranks} ranks: a cube on a cube is a face contact");
            // (how much of a layer goes down through the diagonal neighbours' edges, the
            // rest of the load across a cut, is not determined)
            assert!(
                f > 0.0 && f < 18.0 * m_g,
                "{ranks} ranks: {f:e} against m g {m_g:e}"
            );
        }
    }
    assert_eq!(stacked, 18, "{ranks} ranks");
    let an = granmpi::analysis::analyze(sample);
    let kinds = an
        .summary
        .forces
        .touch
        .expect("polyhedra: contacts by kind");
    assert!(kinds[2] >= 18, "{kinds:?}");
    assert!(
        an.summary.stress.file_vs_contacts < 1e-6,
        "{}",
        an.summary.stress.file_vs_contacts
    );
}
