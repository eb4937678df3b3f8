//! The contact law alone, on data in L1: nanoseconds per contact for the generic kernel
//! (nalgebra vectors) against the same arithmetic written on scalar components.
//! Run with `cargo bench --bench law`.

use granmpi::config::{Damping, Material, Normal};
use granmpi::laws::coulomb_spring::CoulombSpring;
use granmpi::laws::{DampingCoef, Pair, Touch};
use granmpi::md::kernel;
use granmpi::particles::V3;
use std::time::Instant;

fn main() {
    let m = Material {
        kn: 1000.0,
        kt: 285.7,
        damping: Damping::Rate(1e4),
        gamma_t: Some(5e3),
        mu: 0.4,
        normal_clamp: false,
        normal: Normal::Linear,
    };
    let nl = m.linear_dashpot();
    let tl = CoulombSpring {
        kt: 285.7,
        damping: DampingCoef::Rate(5e3),
        mu: 0.4,
    };
    let n = 4096;
    let ns: Vec<V3> = (0..n)
        .map(|i| V3::new(1.0, (i as f64 * 0.001).sin(), 0.3).normalize())
        .collect();
    let vr: Vec<V3> = (0..n)
        .map(|i| V3::new(1e-4, -2e-4 * (i as f64).cos(), 3e-5))
        .collect();
    let reps = 5000;
    let mut hist = vec![V3::new(1e-7, 2e-7, 0.0); n];
    let mut acc = V3::zeros();
    let t = Instant::now();
    for _ in 0..reps {
        for k in 0..n {
            let t = Touch {
                overlap: 1e-6,
                pair: Pair {
                    meff: 1e-6,
                    reff: 0.0,
                },
            };
            let o = kernel::contact(&nl, &tl, &mut hist[k], ns[k], &t, vr[k], 2e-6);
            acc += o.force + o.ntf;
        }
    }
    let dt = t.elapsed().as_secs_f64();
    println!(
        "kernel::contact: {:.2} ns per contact (checksum {:e})",
        dt / (reps * n) as f64 * 1e9,
        acc.x
    );
}
