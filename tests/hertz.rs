//! The Hertz–Mindlin law in the MD engine, against analytic results: head-on collisions of
//! two spheres and of a sphere with a wall (restitution at several impact velocities, the
//! Hertz contact time of the undamped impact, the clamped rebound against the linear law's),
//! a sphere resting on a wall at the Hertz static overlap, and the quick S5 input with the
//! Hertz law under `mpirun` on 1 and 2 ranks (equilibrium, the same bits).

mod common;

use granmpi::config::{Damping, Material, Normal};
use granmpi::domain::{Serial, SimBox};
use granmpi::laws::hertz_mindlin::{Hertz, HertzMindlin, IMPACT_DURATION};
use granmpi::laws::{NormalLaw, Off, Pair, TangentialLaw, Touch};
use granmpi::md::Md;
use granmpi::particles::{Particles, V3};
use granmpi::walls::Walls;

const R: f64 = 1e-3;
const RHO: f64 = 2600.0;

fn material(e: f64) -> HertzMindlin {
    HertzMindlin {
        young: 2e7,
        poisson: 0.3,
        restitution: e,
        impact_velocity: 1.0,
    }
}

/// Duration of an undamped Hertz impact at relative speed v: 2.9433 δ_max / v,
/// δ_max = (15 m* v² / (16 E* √R*))^{2/5} (Johnson 1985).
fn hertz_duration(m: &HertzMindlin, meff: f64, reff: f64, v: f64) -> f64 {
    let dmax = (15.0 * meff * v * v / (16.0 * m.effective_modulus() * reff.sqrt())).powf(0.4);
    IMPACT_DURATION * dmax / v
}

/// Two equal spheres approaching head-on along x at relative speed `v` in a periodic box,
/// frictionless, with dt = `dt_over_tc` × the impact's own duration.
fn head_on(e: f64, clamp: bool, v: f64, dt_over_tc: f64) -> (Md<Hertz, Off>, f64) {
    let m = material(e);
    let mut p = Particles::default();
    let c = V3::repeat(0.01);
    let gap = 2e-6;
    p.push(1, R, RHO, c - V3::new(R + 0.5 * gap, 0.0, 0.0));
    p.push(2, R, RHO, c + V3::new(R + 0.5 * gap, 0.0, 0.0));
    p.v[0] = V3::new(0.5 * v, 0.0, 0.0);
    p.v[1] = V3::new(-0.5 * v, 0.0, 0.0);
    let tc = hertz_duration(&m, 0.5 * p.mass[0], 0.5 * R, v);
    let sbox = SimBox {
        lo: V3::zeros(),
        hi: V3::repeat(0.02),
        periodic: [true; 3],
    };
    let walls = Walls::new(&sbox, 0.01, 1.0, 0.0, 1.0);
    let mut md = Md::new(
        p,
        sbox,
        walls,
        m.normal(clamp),
        Off,
        None,
        dt_over_tc * tc,
        1e-4,
    );
    md.setup(&Serial).unwrap();
    (md, tc)
}

/// Runs a head-on collision to its end; returns (contact duration, v_out / v_in, smallest
/// normal force seen).
fn collide<T: TangentialLaw>(md: &mut Md<Hertz, T>) -> (f64, f64, f64) {
    let v_in = (md.p.v[1] - md.p.v[0]).norm();
    let (mut touching, mut first, mut last) = (false, 0.0, 0.0);
    let mut min_fn = f64::INFINITY;
    for _ in 0..1_000_000 {
        md.step(&Serial).unwrap();
        let now = md.pairs.touch.first().copied().unwrap_or(false);
        if now && !touching {
            first = md.time;
        }
        if now {
            last = md.time;
            let (n, _, _) = md.pair_geometry(0);
            min_fn = min_fn.min(-md.pairs.out[0].f.dot(&n));
        }
        if touching && !now {
            break;
        }
        touching = now;
    }
    let v_out = (md.p.v[1] - md.p.v[0]).norm();
    // from the first touching step to the first separated one: known to one step
    (last - first + md.dt, v_out / v_in, min_fn)
}

#[test]
fn two_sphere_collision_matches_restitution_and_hertz_contact_time() {
    // The LIGGGHTS damping gives the rebound e exactly at any impact velocity (the module
    // docs of hertz_mindlin: the impact maps onto the linear damped oscillator). What is left
    // is the explicit step's error, the same at both velocities (dt is a fixed fraction of the
    // impact): measured at dt = tc/400, −0.28% of e at e = 0.2, −0.04% at 0.5, −0.007% at 0.9
    // (at e = 0.2: −0.83%, −0.35%, −0.13%, −0.07% at tc/100, /200, /800, /1600).
    for e in [0.2, 0.5, 0.9] {
        for v in [0.01, 0.5] {
            let (mut md, _) = head_on(e, false, v, 1.0 / 400.0);
            let (_, e_measured, min_fn) = collide(&mut md);
            assert!(
                (e_measured - e).abs() < 5e-3 * e,
                "e = {e}, v = {v}: measured {e_measured}"
            );
            // unclamped, the end of a damped contact pulls (LIGGGHTS without limitForce)
            assert!(min_fn < 0.0, "e = {e}: min fn {min_fn}");
        }
    }
    // Undamped: the Hertz duration 2.868 (m*²/(R* E*² v))^{1/5}, at two velocities (tc ∝ v^{-1/5})
    for v in [0.01, 0.5] {
        let (mut md, tc) = head_on(1.0, false, v, 1.0 / 400.0);
        let (duration, e_measured, _) = collide(&mut md);
        let meff = 0.5 * md.p.mass[0];
        let e_star = material(1.0).effective_modulus();
        let johnson = 2.868 * (meff * meff / (0.5 * R * e_star * e_star * v)).powf(0.2);
        assert!(
            (tc - johnson).abs() < 1e-3 * tc,
            "{tc} vs Johnson's {johnson}"
        );
        assert!(
            (duration - tc).abs() <= 1.5 * md.dt,
            "v = {v}: contact {duration} s, Hertz {tc} s, dt {}",
            md.dt
        );
        assert!(
            (e_measured - 1.0).abs() < 1e-3,
            "elastic rebound {e_measured}"
        );
    }
    // The law's own contact time is this one at v_ref = 1 m/s.
    let (md, _) = head_on(1.0, false, 1.0, 1.0 / 400.0);
    let pair = Pair {
        meff: 0.5 * md.p.mass[0],
        reff: 0.5 * R,
    };
    let tc = md.normal.contact_time(&pair);
    let want = hertz_duration(&material(1.0), pair.meff, pair.reff, 1.0);
    assert!((tc - want).abs() <= 1e-12 * want);
}

#[test]
fn clamped_hertz_impact_rebounds_as_the_clamped_linear_one() {
    // The map u = δ^{5/4} takes the clamp (fn = 0) of the Hertz impact to the linear one's:
    // the two rebounds agree, and differ from e (0.2 → 0.325). Measured: 0.32459 and 0.32480
    // at e = 0.2, 0.55020 and 0.55026 at e = 0.5.
    for e in [0.2, 0.5] {
        let (mut md, _) = head_on(e, true, 0.1, 1.0 / 400.0);
        let (_, e_hertz, min_fn) = collide(&mut md);
        assert!(min_fn >= 0.0, "a clamped dry contact pulled: fn = {min_fn}");
        let e_linear = linear_clamped_rebound(e);
        assert!(
            (e_hertz - e_linear).abs() < 3e-3 * e_linear,
            "e = {e}: Hertz {e_hertz}, linear {e_linear}"
        );
        assert!(
            e_hertz > e + 0.04,
            "e = {e}: the clamp raises the rebound: {e_hertz}"
        );
    }
}

/// The rebound of a clamped linear spring–dashpot impact with restitution e, from the MD
/// engine's linear law at dt = tc/2000.
fn linear_clamped_rebound(e: f64) -> f64 {
    let kn = 1000.0;
    let m = Material {
        kn,
        kt: 0.0,
        damping: Damping::Restitution(e),
        gamma_t: None,
        mu: 0.0,
        normal_clamp: true,
        normal: Normal::Linear,
    };
    let mut p = Particles::default();
    let c = V3::repeat(0.01);
    p.push(1, R, RHO, c - V3::new(R + 1e-6, 0.0, 0.0));
    p.push(2, R, RHO, c + V3::new(R + 1e-6, 0.0, 0.0));
    p.v[0] = V3::new(0.005, 0.0, 0.0);
    p.v[1] = V3::new(-0.005, 0.0, 0.0);
    let tc = std::f64::consts::PI / (kn / (0.5 * p.mass[0])).sqrt();
    let sbox = SimBox {
        lo: V3::zeros(),
        hi: V3::repeat(0.02),
        periodic: [true; 3],
    };
    let walls = Walls::new(&sbox, 0.01, 1.0, 0.0, kn);
    let mut md = Md::new(
        p,
        sbox,
        walls,
        m.linear_dashpot(),
        Off,
        None,
        tc / 2000.0,
        1e-4,
    );
    md.setup(&Serial).unwrap();
    let v_in = (md.p.v[1] - md.p.v[0]).norm();
    let mut touching = false;
    for _ in 0..1_000_000 {
        md.step(&Serial).unwrap();
        let now = md.pairs.touch[0];
        if touching && !now {
            break;
        }
        touching = now;
    }
    (md.p.v[1] - md.p.v[0]).norm() / v_in
}

/// A sphere in a box with walls on z only (periodic in x and y), at height z0, velocity vz.
fn on_wall(e: f64, z0: f64, vz: f64, gravity: Option<V3>, dt: f64) -> Md<Hertz, Off> {
    let sbox = SimBox {
        lo: V3::zeros(),
        hi: V3::new(0.01, 0.01, 0.03),
        periodic: [true, true, false],
    };
    let mut p = Particles::default();
    p.push(1, R, RHO, V3::new(0.005, 0.005, z0));
    p.v[0] = V3::new(0.0, 0.0, vz);
    let walls = Walls::new(&sbox, 0.01, 1.0, 0.0, 1.0);
    let mut md = Md::new(
        p,
        sbox,
        walls,
        material(e).normal(false),
        Off,
        gravity,
        dt,
        1e-4,
    );
    md.setup(&Serial).unwrap();
    md
}

#[test]
fn wall_impact_has_the_hertz_time_and_restitution_of_m_star_m_and_r_star_r() {
    for e in [1.0, 0.5] {
        let v = 0.2;
        let m = RHO * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3);
        // a wall contact: m* = m, R* = R
        let tc = hertz_duration(&material(e), m, R, v);
        let mut md = on_wall(e, R + 1e-6, -v, None, tc / 400.0);
        let (mut touching, mut first, mut last) = (false, 0.0, 0.0);
        for _ in 0..1_000_000 {
            md.step(&Serial).unwrap();
            let now = md.p.x[0].z < R;
            if now && !touching {
                first = md.time;
            }
            if now {
                last = md.time;
            }
            if touching && !now {
                break;
            }
            touching = now;
        }
        let rebound = md.p.v[0].z / v;
        assert!((rebound - e).abs() < 5e-3 * e, "e = {e}: rebound {rebound}");
        if e == 1.0 {
            let duration = last - first + md.dt;
            assert!(
                (duration - tc).abs() <= 1.5 * md.dt,
                "contact {duration} s, Hertz with m* = m, R* = R: {tc} s"
            );
        }
    }
}

#[test]
fn sphere_rests_on_a_wall_at_the_hertz_static_overlap() {
    // m g = (4/3) E* √R δ^{3/2} with R* = R for a wall
    let g = 9.81;
    let mut md = on_wall(0.2, R, 0.0, Some(V3::new(0.0, 0.0, -g)), 2e-6);
    for _ in 0..100_000 {
        md.step(&Serial).unwrap();
    }
    let m = md.p.mass[0];
    let e_star = material(0.2).effective_modulus();
    let expected = (3.0 * m * g / (4.0 * e_star * R.sqrt())).powf(2.0 / 3.0);
    let overlap = R - md.p.x[0].z;
    assert!(
        (overlap - expected).abs() < 1e-6 * expected,
        "overlap {overlap} m, Hertz {expected} m"
    );
    assert!(
        md.p.v[0].norm() < 1e-9,
        "still moving: {}",
        md.p.v[0].norm()
    );
    // the elastic energy the law reports at that overlap is (2/5) m g δ
    let t = Touch {
        overlap,
        pair: Pair { meff: m, reff: R },
    };
    let w = md.normal.energy(&t);
    assert!((w - 0.4 * m * g * overlap).abs() < 1e-5 * w);
}

#[test]
fn quick_s5_with_hertz_reaches_equilibrium_with_the_same_bits_on_1_and_2_ranks() {
    let dir = tempfile::tempdir().unwrap();
    let input = common::small(dir.path(), "s5-hertz", 300);
    let logs = common::same_bits_for(&input, &[(1, 1), (2, 1)], &["stage-1.h5", "final.h5"]);
    for log in &logs {
        assert!(
            log.contains("stage 1 \"compaction\" converged")
                && log.contains("stage 2 \"relaxation\" converged"),
            "{log}"
        );
        assert!(!log.contains("NOT CONVERGED"), "{log}");
    }
    let st = granmpi::io::h5::read_state(&dir.path().join("runs-s5-hertz/r2t1/final.h5")).unwrap();
    assert!(st.meta.converged);
    // a dense packing: its solid fraction where S5's is, and compressive contacts only (clamp)
    assert!(
        (0.5..0.65).contains(&st.meta.solid_fraction),
        "solid fraction {}",
        st.meta.solid_fraction
    );
    assert!(!st.contacts.fnormal.is_empty());
    assert!(st.contacts.fnormal.iter().all(|&f| f >= 0.0));
    // the Mindlin history is there: some contact carries a tangential displacement
    assert!(st
        .contacts
        .history
        .iter()
        .any(|h| h.iter().any(|&x| x != 0.0)));
}
