//! What accuracy costs in time: every MD accuracy knob (physics.md §6) measured, time
//! against error, printed as tables. Run with `cargo bench --bench accuracy`.
//!
//! 1. `dt / tc`: two-sphere collision, error on the restitution coefficient and largest
//!    energy error of an undamped collision, and the CPU time per simulated contact time.
//! 2. Equilibrium thresholds (`max_unbalanced`, `max_ke_ratio`): a 600-sphere compaction at
//!    100 Pa, steps and seconds to reach them, and how far the result is from equilibrium
//!    (particle-stress sum against the wall stress, fraction of forces below the mean).
//! 3. Stiffness level `kn / (p <d>)`: the same compaction at three kn, seconds against the
//!    mean overlap and the solid fraction reached.

use std::time::Instant;

use granmpi::app;
use granmpi::config::{Damping, Material, Normal};
use granmpi::domain::{Serial, SimBox};
use granmpi::laws::linear_dashpot::LinearDashpot;
use granmpi::laws::{NormalLaw, Off, Touch};
use granmpi::md::Md;
use granmpi::particles::{Particles, V3};
use granmpi::walls::Walls;

fn collision(e: f64, frac: f64) -> (f64, f64, f64) {
    let r = 1e-3;
    let mut p = Particles::default();
    let c = V3::repeat(0.01);
    p.push(1, r, 2600.0, c - V3::new(r, 0.0, 0.0));
    p.push(2, r, 2600.0, c + V3::new(r, 0.0, 0.0));
    p.v[0] = V3::new(0.01, 0.0, 0.0);
    p.v[1] = V3::new(-0.01, 0.0, 0.0);
    let meff = 0.5 * p.mass[0];
    let kn = 1000.0;
    let tc = std::f64::consts::PI / (kn / meff).sqrt();
    let m = Material {
        kn,
        kt: 0.0,
        damping: Damping::Restitution(e),
        gamma_t: None,
        mu: 0.0,
        normal_clamp: false,
        normal: Normal::Linear,
    };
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
        frac * tc,
        1e-4,
    );
    md.setup(&Serial).unwrap();
    let energy = |md: &Md<LinearDashpot, Off>| {
        let mut s = 0.5 * md.p.mass[0] * md.p.v[0].norm_squared()
            + 0.5 * md.p.mass[1] * md.p.v[1].norm_squared();
        let (_, _, g) = md.pair_geometry(0);
        if g < 0.0 {
            s += md.normal.energy(&Touch {
                overlap: -g,
                ..Default::default()
            });
        }
        s
    };
    let e0 = energy(&md);
    let v_in = 0.02;
    let t = Instant::now();
    let mut err = 0.0f64;
    let mut touched = false;
    loop {
        md.step(&Serial).unwrap();
        let now = md.pairs.touch[0];
        if touched && !now {
            break;
        }
        touched |= now;
        if now {
            err = err.max((energy(&md) - e0).abs() / e0);
        }
    }
    let secs = t.elapsed().as_secs_f64();
    let v_out = (md.p.v[1] - md.p.v[0]).norm();
    ((v_out / v_in - e).abs() / e, err, secs)
}

fn compaction(extra: &str, kn: f64) -> String {
    let dir = tempfile::tempdir().unwrap();
    let text = format!(
        r#"version = 1
method = "md"
[particles]
count = 600
d_min = 1.0e-3
d_max = 2.0e-3
density = 2600.0
seed = 3
solid_fraction = 0.3
[material]
kn = {kn}
restitution = 0.2
mu = 0.4
[walls]
inertial_number = 2e-2
[[stage]]
kind = "compaction"
pressure = 100.0
max_steps = 2000000
{extra}
[output]
save_stages = false
log_every = 100000
"#
    );
    let input = dir.path().join("c.in");
    std::fs::write(&input, text).unwrap();
    let t = Instant::now();
    let run = app::run_serial(&input, &dir.path().join("o")).unwrap();
    let secs = t.elapsed().as_secs_f64();
    let st = &run.final_state;
    let (lo, hi) = (V3::from(st.meta.box_lo), V3::from(st.meta.box_hi));
    let vbox = (hi - lo).product();
    let nu = st.meta.solid_fraction;
    let mut sum = 0.0;
    for i in 0..st.particles.id.len() {
        let v = std::f64::consts::PI * (2.0 * st.particles.radius[i]).powi(3) / (6.0 * nu);
        sum += v * st.particles.pressure[i] / vbox;
    }
    let fs: Vec<f64> = (0..st.contacts.i.len())
        .filter(|&c| st.contacts.j[c] < u64::MAX - 6)
        .map(|c| st.contacts.fnormal[c])
        .collect();
    let mean = fs.iter().sum::<f64>() / fs.len() as f64;
    let weak = fs.iter().filter(|&&f| f < mean).count() as f64 / fs.len() as f64;
    let overlap = -st.contacts.gap.iter().sum::<f64>() / st.contacts.gap.len() as f64 / 1.5e-3;
    format!(
        "{:>8} {:>8.2} {:>9.5} {:>8.3} {:>11.2e} {:>11.4} {:>9.4} {:>10.2e}",
        run.reports[0].steps,
        secs,
        run.stats.solid_fraction,
        run.stats.coordination,
        ((sum - run.stats.wall_pressure) / run.stats.wall_pressure).abs(),
        weak,
        run.stats.unbalanced,
        overlap
    )
}

fn main() {
    println!("# 1. time step dt/tc: two-sphere collision (kn 1000 N/m, d 2 mm, v 0.02 m/s)");
    println!(
        "{:>8} {:>14} {:>16} {:>16}",
        "dt/tc", "|de|/e (e=0.5)", "energy err (e=1)", "s per collision"
    );
    for frac in [
        1.0 / 25.0,
        1.0 / 50.0,
        1.0 / 100.0,
        1.0 / 200.0,
        1.0 / 400.0,
    ] {
        let (de, _, _) = collision(0.5, frac);
        let (_, err, secs) = collision(1.0, frac);
        println!("{frac:>8.4} {de:>14.3e} {err:>16.3e} {secs:>16.3e}");
    }
    let head = format!(
        "{:>8} {:>8} {:>9} {:>8} {:>11} {:>11} {:>9} {:>10}",
        "steps", "seconds", "nu", "z", "|Σσ/V-pw|", "frac<mean", "unbal", "overlap/d"
    );
    println!("\n# 2. equilibrium thresholds: 600 spheres at 100 Pa (kn 1000 N/m), one thread");
    println!("{:>22} {head}", "max_unbal, max_ke");
    for (u, k) in [(1e-2, 1e-1), (3e-3, 3e-2), (1e-3, 1e-2), (3e-4, 1e-3)] {
        let extra = format!("max_unbalanced = {u}\nmax_ke_ratio = {k}");
        println!(
            "{:>22} {}",
            format!("{u:.0e}, {k:.0e}"),
            compaction(&extra, 1000.0)
        );
    }
    println!(
        "\n# 3. stiffness level kn/(p<d>) at p = 100 Pa, <d> = 1.5 mm (thresholds 1e-3, 1e-2)"
    );
    println!("{:>22} {head}", "kn (level)");
    for kn in [300.0, 1000.0, 3000.0, 10000.0] {
        let extra = "max_unbalanced = 1e-3\nmax_ke_ratio = 1e-2";
        println!(
            "{:>22} {}",
            format!("{kn} ({:.1e})", kn / (100.0 * 1.5e-3)),
            compaction(extra, kn)
        );
    }
}
