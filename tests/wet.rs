//! Wet granular media (capillary bridges, physics.md §3), end to end and in hard cases:
//! - a wet sample through dry compaction, wetting, unconfined relaxation and wet compaction
//!   on 1 and 2 ranks: the same bits, the total liquid equal to the input's amount at every
//!   logged step, tensile bonds across gaps in the files, a static self-stressed state at
//!   zero confinement;
//! - a dry scene carries no bridge data; a wet scene with zero water is still wet;
//! - two bonded spheres pulled apart and pushed together: the force follows the law, drops
//!   to zero at rupture without a spike and has no jump at contact;
//! - a cluster of spheres of size ratio 10 with bridges: no NaN, bounded energy.

use std::path::Path;
use std::time::Duration;

mod common;
use common::{mpirun_command, root, run_with_timeout, same_bits_for, small, text, write_input};

use granmpi::config::{Damping, Material, Normal};
use granmpi::domain::{Serial, SimBox};
use granmpi::io::h5;
use granmpi::laws::capillary::{Capillary, TOTAL_QUANTA};
use granmpi::laws::linear_dashpot::LinearDashpot;
use granmpi::laws::Off;
use granmpi::md::Md;
use granmpi::particles::{Particles, V3};
use granmpi::walls::Walls;

/// The log rows of a run (lines starting with a step number), split in columns.
fn rows(log: &str) -> Vec<Vec<String>> {
    log.lines()
        .filter(|l| {
            l.trim_start()
                .chars()
                .next()
                .is_some_and(|c| c.is_ascii_digit())
        })
        .map(|l| l.split_whitespace().map(String::from).collect())
        .collect()
}

#[test]
fn liquid_is_conserved_and_rank_independent_through_the_s7_protocol() {
    let dir = tempfile::tempdir().unwrap();
    let input = small(dir.path(), "s7", 400);
    // stages: 1 dry compaction, 2 wetting, 3 unconfined relaxation, 4 wet compaction
    let logs = same_bits_for(
        &input,
        &[(1, 1), (2, 1)],
        &["stage-2.h5", "stage-3.h5", "final.h5"],
    );
    let fin = h5::read_state(&dir.path().join("runs-s7/r1t1/final.h5")).unwrap();
    // the input's amount, computed here from the particles: w × solid mass / liquid density
    let solid_mass: f64 = (0..fin.particles.id.len())
        .map(|k| {
            let r = fin.particles.radius[k];
            fin.particles.density[k] * 4.0 / 3.0 * std::f64::consts::PI * r * r * r
        })
        .sum();
    let expected = 0.007 * solid_mass / 1000.0;
    let wet = fin.meta.wet.expect("a wet file");
    assert!((wet.liquid_volume / expected - 1.0).abs() < 1e-12);
    assert!(wet.distributed);
    assert!(
        ((wet.liquid_bridges + wet.liquid_held) / wet.liquid_volume - 1.0).abs() < 1e-12,
        "bridges {} + held {} vs {}",
        wet.liquid_bridges,
        wet.liquid_held,
        wet.liquid_volume
    );
    for log in &logs {
        assert!(log.contains("bisection iterations, residual"), "{log}");
        let mut wet_rows = 0;
        for r in rows(log) {
            // wet rows have 13 columns, the last the liquid total
            assert_eq!(r.len(), 13, "{r:?}");
            let liquid: f64 = r[12].parse().unwrap();
            if liquid > 0.0 {
                wet_rows += 1;
                assert!(
                    (liquid / expected - 1.0).abs() < 1e-9,
                    "logged liquid {liquid} vs {expected}"
                );
                // the same digits on every row: the total never changes
                assert_eq!(r[12], format!("{:.9e}", wet.liquid_volume));
            }
        }
        assert!(wet_rows >= 3, "{log}");
        // every equilibrium stage converged
        assert_eq!(log.matches("converged after").count(), 3, "{log}");
    }
    // bonds across gaps are in the file, tensile, with their volume
    let c = &fin.contacts;
    let across: Vec<usize> = (0..c.i.len()).filter(|&k| c.gap[k] > 0.0).collect();
    assert!(!across.is_empty());
    for &k in &across {
        assert!(c.fnormal[k] < 0.0 && c.bonded[k] == 1 && c.volume[k] > 0.0);
    }
    let in_bridges: f64 = c.volume.iter().sum();
    assert!(in_bridges <= wet.liquid_bridges * (1.0 + 1e-12));
    assert!(c.fnormal.iter().all(|f| f.is_finite()));
    // zero confinement: the relaxed packing is static and self-stressed, neither apart nor
    // collapsed (solid fraction within 3% of the compacted one: 2.0% here, since broken
    // bridges are released at rebuild steps too), the walls nearly unloaded
    let s2 = h5::read_state(&dir.path().join("runs-s7/r1t1/stage-2.h5")).unwrap();
    let s3 = h5::read_state(&dir.path().join("runs-s7/r1t1/stage-3.h5")).unwrap();
    assert!(s3.meta.converged);
    let nu = (s3.meta.solid_fraction, s2.meta.solid_fraction);
    assert!((nu.0 / nu.1 - 1.0).abs() < 0.03, "{nu:?}");
    let tensile = s3.contacts.fnormal.iter().filter(|&&f| f < 0.0).count();
    let compressive = s3.contacts.fnormal.iter().filter(|&&f| f > 0.0).count();
    assert!(tensile > 0 && compressive > 0, "{tensile} {compressive}");
    let f0 = s3.meta.wet.unwrap().f0;
    let wall_f: f64 = (0..s3.contacts.i.len())
        .filter(|&k| s3.contacts.j[k] > u64::MAX - 6)
        .map(|k| s3.contacts.fnormal[k])
        .sum();
    assert!(
        wall_f < 5.0 * f0,
        "walls still carry {wall_f} N (f0 = {f0} N)"
    );
}

fn run_one(input: &Path, out: &Path) -> String {
    let o = run_with_timeout(
        mpirun_command()
            .args(["-np", "1", common::bin(), "--out"])
            .arg(out)
            .arg(input),
        Duration::from_secs(300),
    );
    assert!(
        o.status.success(),
        "{}\n{}",
        text(&o.stdout),
        text(&o.stderr)
    );
    text(&o.stdout)
}

#[test]
fn a_dry_scene_has_no_bridge_data_and_zero_water_is_still_wet() {
    let dir = tempfile::tempdir().unwrap();
    let dry = std::fs::read_to_string(root().join("inputs/quick/s5.in"))
        .unwrap()
        .replace("count = 800\n", "count = 200\n");
    let log = run_one(
        &write_input(dir.path(), "dry.in", &dry),
        &dir.path().join("dry"),
    );
    assert!(!log.contains("z_comp") && !log.contains("liquid"));
    let st = h5::read_state(&dir.path().join("dry/final.h5")).unwrap();
    assert!(st.meta.wet.is_none());
    assert!(st.contacts.volume.is_empty() && st.particles.liquid.is_empty());
    // wet without water: bonds in contact (adhesion), none across a gap, no liquid
    let zero = std::fs::read_to_string(small(dir.path(), "s7", 200))
        .unwrap()
        .replace("water_content = 0.007", "water_content = 0.0");
    let log = run_one(
        &write_input(dir.path(), "zero.in", &zero),
        &dir.path().join("zero"),
    );
    assert!(log.contains("z_comp"), "{log}");
    let st = h5::read_state(&dir.path().join("zero/final.h5")).unwrap();
    let w = st.meta.wet.unwrap();
    assert_eq!(
        (w.liquid_volume, w.liquid_bridges, w.liquid_held),
        (0.0, 0.0, 0.0)
    );
    let c = &st.contacts;
    assert!(c.bonded.iter().any(|&b| b == 1));
    assert!(c.gap.iter().all(|&g| g <= 0.0));
    assert!(c.volume.iter().all(|&v| v == 0.0));
}

const R: f64 = 1e-3;
const KN: f64 = 1000.0;

/// Two spheres with a bridge of `v` m³ at gap `gap`, no damping, no friction, far from walls.
fn bonded_pair(r2: f64, gap: f64, v: f64) -> Md<LinearDashpot, Off, Capillary> {
    let mut p = Particles::default();
    let c = V3::repeat(0.01);
    p.push(1, R, 2600.0, c - V3::new(R + 0.5 * gap, 0.0, 0.0));
    p.push(2, r2, 2600.0, c + V3::new(r2 + 0.5 * gap, 0.0, 0.0));
    let meff = p.mass[0] * p.mass[1] / (p.mass[0] + p.mass[1]);
    let tc = std::f64::consts::PI / (KN / meff).sqrt();
    let sbox = SimBox {
        lo: V3::zeros(),
        hi: V3::repeat(0.02),
        periodic: [false; 3],
    };
    let walls = Walls::new(&sbox, 0.01, 1.0, 0.0, KN);
    let m = Material {
        kn: KN,
        kt: 0.0,
        damping: Damping::Restitution(1.0),
        gamma_t: None,
        mu: 0.0,
        normal_clamp: true,
        normal: Normal::Linear,
    };
    let mut md = Md::with_cohesion(
        p,
        sbox,
        walls,
        m.linear_dashpot(),
        Off,
        Capillary::new(0.0728, 0.0, 0.9),
        None,
        0.02 * tc,
        1e-5,
    );
    md.setup(&Serial).unwrap();
    let d = md.distribute_liquid(v, &Serial).unwrap();
    assert_eq!(d.bridges, 1, "{d:?}");
    md
}

/// Drives the pair at relative speed `u` (m/s, > 0 apart) for `steps` steps; returns
/// (gap, normal force compressive positive, expected force) after each step.
fn drive(md: &mut Md<LinearDashpot, Off, Capillary>, u: f64, steps: usize) -> Vec<(f64, f64, f64)> {
    let law = md.cohesion;
    let mut out = Vec::new();
    for _ in 0..steps {
        // kinematic: the velocity after the step's first half kick is the imposed one
        for (i, s) in [(0, -0.5), (1, 0.5)] {
            let kick = md.p.f[i] * (0.5 * md.dt / md.p.mass[i]);
            md.p.v[i] = V3::new(s * u, 0.0, 0.0) - kick;
            md.p.w[i] = V3::zeros();
        }
        md.step(&Serial).unwrap();
        if md.pairs.a.is_empty() {
            out.push((f64::INFINITY, 0.0, 0.0));
            continue;
        }
        let (n, _, gap) = md.pair_geometry(0);
        let f = -md.pairs.out[0].f.dot(&n);
        let h = md.pairs.hist[0].c;
        let (ra, rb) = (md.p.radius[0], md.p.radius[1]);
        let fc = if h.bonded {
            -law.formula(h.q as f64 * law.quantum, gap, ra, rb)
        } else {
            0.0
        };
        let want = KN * (-gap).max(0.0) - fc;
        out.push((gap, f, want));
    }
    out
}

#[test]
fn a_bonded_pair_pulled_apart_follows_the_law_and_breaks_without_a_spike() {
    for r2 in [R, 0.5 * R, 0.1 * R] {
        let v = 1e-12;
        let mut md = bonded_pair(r2, -1e-7, v);
        let law = md.cohesion;
        let f0 = law.adhesion(R, r2);
        let dmax = law.rupture_distance(v);
        let u = 1e-3;
        let steps = ((dmax + 2e-7) / (u * md.dt) * 1.3) as usize;
        let trace = drive(&mut md, u, steps);
        let mut broke = None;
        for (k, &(gap, f, want)) in trace.iter().enumerate() {
            assert!(f.is_finite());
            assert!(
                f >= -f0 * (1.0 + 1e-12),
                "step {k}: {f} beyond the adhesion {f0}"
            );
            if broke.is_none() {
                assert!(
                    (f - want).abs() <= 1e-9 * f0,
                    "r2 {r2}, step {k}, gap {gap}: force {f}, law {want}"
                );
                if f == 0.0 && gap > 0.0 {
                    broke = Some(k);
                }
            } else {
                // once broken, nothing: no spike, no bond coming back apart
                assert_eq!(f, 0.0, "step {k} after rupture");
            }
        }
        let k = broke.expect("the bridge broke");
        let gap_at = trace[k].0;
        assert!(
            gap_at >= dmax && gap_at <= dmax + 2.0 * u * md.dt,
            "{gap_at} vs {dmax}"
        );
        // the last force before the rupture is the law's smallest, the value at δn_max (to
        // within the one step of gap it is short of it): the force drops from there to zero
        let before = -trace[k - 1].1;
        let lam = law.lambda(v, R, r2);
        let at_max = f0 * (-dmax / lam).exp();
        let one_step = (u * md.dt / lam).exp();
        assert!(
            before >= at_max * (1.0 - 1e-9) && before <= at_max * one_step * (1.0 + 1e-9),
            "{before} vs {at_max}"
        );
        // the liquid is still all there (on the broken pair until the next rebuild, then
        // held by the two particles)
        let on_pair: u64 = md.pairs.hist.iter().map(|h| h.c.q).sum();
        let held: u64 = md.p.film.iter().sum();
        assert_eq!(on_pair + held, TOTAL_QUANTA);
    }
}

#[test]
fn a_bonded_pair_pushed_together_has_no_jump_at_contact() {
    let v: f64 = 1e-12;
    let mut md = bonded_pair(0.5 * R, 0.3 * v.cbrt(), v);
    let law = md.cohesion;
    let lam = law.lambda(v, R, 0.5 * R);
    let u = 1e-3;
    let step = u * md.dt;
    let steps = ((0.3 * v.cbrt() + 1e-6) / step) as usize;
    let trace = drive(&mut md, -u, steps);
    // the largest force change per step the law's slopes allow (kn in contact, f0/λ outside)
    let bound = (KN + law.adhesion(R, 0.5 * R) / lam) * step;
    let mut crossed = false;
    for w in trace.windows(2) {
        let ((g0, f0, want0), (g1, f1, _)) = (w[0], w[1]);
        assert!((f0 - want0).abs() <= 1e-9 * law.adhesion(R, 0.5 * R));
        assert!(
            (f1 - f0).abs() <= 1.5 * bound,
            "jump {} at gap {g0} → {g1}",
            f1 - f0
        );
        crossed |= g0 > 0.0 && g1 <= 0.0;
    }
    assert!(crossed, "the spheres did not reach contact");
}

#[test]
fn a_cluster_of_size_ratio_10_with_bridges_stays_finite_and_bounded() {
    let dir = tempfile::tempdir().unwrap();
    // two big spheres in contact, each covered by small ones (ratio 10) slightly overlapping
    let (big, small) = (1e-3, 1e-4);
    let c = [5e-3, 5e-3, 5e-3];
    let mut csv = String::from("id,radius,density,x,y,z\n");
    let centres = [[c[0] - big, c[1], c[2]], [c[0] + big - 1e-7, c[1], c[2]]];
    let mut id = 1;
    for (b, ctr) in centres.iter().enumerate() {
        csv.push_str(&format!(
            "{id},{big},2600,{},{},{}\n",
            ctr[0], ctr[1], ctr[2]
        ));
        id += 1;
        let n = 40;
        for k in 0..n {
            // Fibonacci points on the sphere, on the outer side of each big sphere
            let z = 1.0 - 2.0 * (k as f64 + 0.5) / n as f64;
            let phi = k as f64 * 2.399963;
            let (s, cz) = ((1.0 - z * z).sqrt(), z);
            let dirv = [
                cz * if b == 0 { -1.0 } else { 1.0 },
                s * phi.cos(),
                s * phi.sin(),
            ];
            if (b == 0 && dirv[0] > 0.5) || (b == 1 && dirv[0] < -0.5) {
                continue; // not between the two big spheres
            }
            let d = big + small - 2e-8;
            csv.push_str(&format!(
                "{id},{small},2600,{},{},{}\n",
                ctr[0] + d * dirv[0],
                ctr[1] + d * dirv[1],
                ctr[2] + d * dirv[2]
            ));
            id += 1;
        }
    }
    std::fs::write(dir.path().join("cluster.csv"), csv).unwrap();
    let input = write_input(
        dir.path(),
        "cluster.in",
        r#"version = 1
method = "md"
[particles]
file = "cluster.csv"
[material]
kn = 1000.0
restitution = 0.5
mu = 0.4
[effects]
cohesion = true
[liquid]
water_content = 0.02
[box]
lo = [0.0, 0.0, 0.0]
hi = [0.01, 0.01, 0.01]
[md]
dt_fraction = 0.04
[[stage]]
kind = "run"
steps = 20000
[output]
log_every = 500
"#,
    );
    let log = run_one(&input, &dir.path().join("out"));
    let r = rows(&log);
    assert!(r.len() >= 40);
    let ke: Vec<f64> = r.iter().map(|r| r[5].parse().unwrap()).collect();
    assert!(ke.iter().all(|k| k.is_finite()), "{log}");
    let st = h5::read_state(&dir.path().join("out/final.h5")).unwrap();
    let p = &st.particles;
    assert!(p.position.iter().flatten().all(|x| x.is_finite()));
    // bounded: the capillary forces can at most release their adhesion work, a few f0 × the
    // rupture distance per bond; no particle left the cluster by far
    let f0 = st.meta.wet.unwrap().f0;
    let bonds = st.contacts.i.len() as f64;
    let bound = 2.0 * bonds * f0 * 1e-4;
    assert!(
        ke.iter().all(|&k| k <= bound),
        "ke up to {:?} > {bound}",
        ke.iter().cloned().fold(0.0, f64::max)
    );
    for x in &p.position {
        let d = ((x[0] - c[0]).powi(2) + (x[1] - c[1]).powi(2) + (x[2] - c[2]).powi(2)).sqrt();
        assert!(d < 3.5 * big, "a particle at {d} m from the centre");
    }
    // tensile bonds hold the cluster together
    assert!(st.contacts.fnormal.iter().any(|&f| f < 0.0));
}
