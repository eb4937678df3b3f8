//! Reproducible loose random packings: random sequential addition in a box, seeded.
//!
//! Sizes are drawn first (in id order), then particles are placed largest first, each at
//! the first random position that overlaps no one already placed. The generator is PCG64
//! (`rand_pcg::Pcg64`) seeded from the input; every rank runs it identically, so the
//! particles do not depend on the number of ranks or threads.

use super::{Particles, V3};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

/// Size distribution of generated particles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SizeDistribution {
    /// Uniform in diameter.
    Uniform,
    /// Equal solid volume per size class (pdf ∝ d⁻³).
    UniformVolume,
}

/// Why a packing could not be generated.
#[derive(Debug, Clone, PartialEq)]
pub struct GenerateError(pub String);

/// What to generate.
#[derive(Debug, Clone, Copy)]
pub struct GenSpec {
    /// Number of particles.
    pub count: usize,
    /// Diameter range, m.
    pub d_min: f64,
    /// Largest diameter, m.
    pub d_max: f64,
    /// Size distribution.
    pub distribution: SizeDistribution,
    /// Density, kg/m³.
    pub density: f64,
    /// Seed.
    pub seed: u64,
    /// Solid fraction.
    pub solid_fraction: f64,
    /// Box aspect ratio.
    pub aspect: [f64; 3],
}

/// Draws the diameters (id order).
pub fn diameters(spec: &GenSpec, rng: &mut Pcg64) -> Vec<f64> {
    (0..spec.count)
        .map(|_| {
            let u: f64 = rng.random();
            match spec.distribution {
                SizeDistribution::Uniform => spec.d_min + u * (spec.d_max - spec.d_min),
                SizeDistribution::UniformVolume => {
                    // pdf ∝ d⁻³ on [a, b]: inverse CDF of 1/d² linear in u.
                    let (a, b) = (spec.d_min, spec.d_max);
                    if b == a {
                        a
                    } else {
                        let ia = 1.0 / (a * a);
                        let ib = 1.0 / (b * b);
                        1.0 / (ia + u * (ib - ia)).sqrt()
                    }
                }
            }
        })
        .collect()
}

/// Generates the packing and returns it with the box corners (lo, hi).
pub fn generate(spec: &GenSpec) -> Result<(Particles, V3, V3), GenerateError> {
    let mut rng = Pcg64::seed_from_u64(spec.seed);
    let d = diameters(spec, &mut rng);
    let vs: f64 = d
        .iter()
        .map(|d| std::f64::consts::PI / 6.0 * d * d * d)
        .sum();
    let volume = vs / spec.solid_fraction;
    let a = spec.aspect;
    let scale = (volume / (a[0] * a[1] * a[2])).cbrt();
    let len = V3::new(a[0] * scale, a[1] * scale, a[2] * scale);
    let dmax = d.iter().copied().fold(0.0, f64::max);
    if !(vs.is_finite() && vs > 0.0 && (0..3).all(|k| len[k].is_finite() && len[k] > 0.0)) {
        return Err(GenerateError(format!(
            "the box of the generated packing cannot be represented: {} spheres of diameters in [{:e}, {:e}] m at solid fraction {} give a solid volume of {vs:e} m³ and box sides {:e} x {:e} x {:e} m (beyond the range of double precision); give the diameters in m, e.g. 1e-3",
            spec.count, spec.d_min, spec.d_max, spec.solid_fraction, len[0], len[1], len[2]
        )));
    }
    for k in 0..3 {
        if len[k] < 2.0 * dmax {
            return Err(GenerateError(format!(
                "the box ({:.3e} m along axis {k}) is smaller than two largest diameters; use more particles or a smaller aspect ratio",
                len[k]
            )));
        }
    }
    let lo = V3::zeros();
    // Placement order: largest first (stable by id).
    let mut order: Vec<usize> = (0..spec.count).collect();
    order.sort_by(|&i, &j| d[j].total_cmp(&d[i]).then(i.cmp(&j)));
    // Cell grid of size dmax over the box, at most about 8 cells per particle: a sparse
    // box (a small solid fraction) gets larger cells, which finds the same overlaps.
    let mut ncf = [0, 1, 2].map(|k| (len[k] / dmax).floor().max(1.0));
    let cap = (8.0 * spec.count as f64).max(64.0);
    while ncf[0] * ncf[1] * ncf[2] > cap {
        let k = (0..3)
            .max_by(|&a, &b| ncf[a].total_cmp(&ncf[b]))
            .unwrap_or(0);
        ncf[k] = (ncf[k] / 2.0).floor().max(1.0);
    }
    let nc = ncf.map(|n| n as usize);
    let cell = [0, 1, 2].map(|k| len[k] / nc[k] as f64);
    let mut cells: Vec<Vec<usize>> = vec![Vec::new(); nc[0] * nc[1] * nc[2]];
    let mut pos = vec![V3::zeros(); spec.count];
    let max_tries = 100_000usize;
    for (placed, &i) in order.iter().enumerate() {
        let r = 0.5 * d[i];
        let mut ok = false;
        for _ in 0..max_tries {
            let p = V3::new(
                r + rng.random::<f64>() * (len[0] - 2.0 * r),
                r + rng.random::<f64>() * (len[1] - 2.0 * r),
                r + rng.random::<f64>() * (len[2] - 2.0 * r),
            );
            let c = [0, 1, 2].map(|k| ((p[k] / cell[k]) as usize).min(nc[k] - 1));
            let mut free = true;
            'search: for cx in c[0].saturating_sub(1)..=(c[0] + 1).min(nc[0] - 1) {
                for cy in c[1].saturating_sub(1)..=(c[1] + 1).min(nc[1] - 1) {
                    for cz in c[2].saturating_sub(1)..=(c[2] + 1).min(nc[2] - 1) {
                        for &j in &cells[(cx * nc[1] + cy) * nc[2] + cz] {
                            let rr = r + 0.5 * d[j];
                            if (pos[j] - p).norm_squared() < rr * rr {
                                free = false;
                                break 'search;
                            }
                        }
                    }
                }
            }
            if free {
                pos[i] = p;
                cells[(c[0] * nc[1] + c[1]) * nc[2] + c[2]].push(i);
                ok = true;
                break;
            }
        }
        if !ok {
            return Err(GenerateError(format!(
                "could not place particle {} of {} after {max_tries} random tries at solid fraction {}; lower particles.solid_fraction",
                placed + 1,
                spec.count,
                spec.solid_fraction
            )));
        }
    }
    let mut p = Particles::default();
    for i in 0..spec.count {
        p.push(i as u64 + 1, 0.5 * d[i], spec.density, pos[i] + lo);
    }
    Ok((p, lo, lo + len))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(seed: u64) -> GenSpec {
        GenSpec {
            count: 300,
            d_min: 1e-3,
            d_max: 2e-3,
            distribution: SizeDistribution::Uniform,
            density: 2600.0,
            seed,
            solid_fraction: 0.3,
            aspect: [1.0, 1.0, 1.0],
        }
    }

    #[test]
    fn a_sparse_or_unrepresentable_box_is_handled() {
        // solid fraction 1e-9: a box of 1e12 particle volumes, which once asked for a
        // cell grid of 4.5 TB; the grid is coarsened and the packing placed
        let mut s = spec(3);
        s.count = 50;
        s.solid_fraction = 1e-9;
        let (p, lo, hi) = generate(&s).unwrap();
        let nu = p.solid_volume() / (hi - lo).product();
        assert!((nu / 1e-9 - 1.0).abs() < 1e-6, "solid fraction {nu}");
        // diameters of 1e300 m: a box beyond double precision, refused (was an overflow)
        let mut s = spec(3);
        s.d_min = 1e300;
        s.d_max = 1e300;
        let e = generate(&s).unwrap_err();
        assert!(e.0.contains("cannot be represented"), "{}", e.0);
    }

    #[test]
    fn generated_packing_has_no_overlap_and_is_reproducible() {
        let (p, lo, hi) = generate(&spec(7)).unwrap();
        assert_eq!(p.len(), 300);
        for i in 0..p.len() {
            for k in 0..3 {
                assert!(
                    p.x[i][k] - p.radius[i] >= lo[k] - 1e-15
                        && p.x[i][k] + p.radius[i] <= hi[k] + 1e-15
                );
            }
            for j in 0..i {
                assert!((p.x[i] - p.x[j]).norm() >= p.radius[i] + p.radius[j]);
            }
        }
        let nu = p.solid_volume() / (hi - lo).product();
        assert!((nu - 0.3).abs() < 1e-9, "solid fraction {nu}");
        let (q, _, _) = generate(&spec(7)).unwrap();
        assert_eq!(p.x, q.x);
        let (r, _, _) = generate(&spec(8)).unwrap();
        assert_ne!(p.x, r.x);
    }

    #[test]
    fn uniform_volume_sizes_stay_in_range() {
        let mut s = spec(1);
        s.distribution = SizeDistribution::UniformVolume;
        let mut rng = Pcg64::seed_from_u64(1);
        let d = diameters(&s, &mut rng);
        assert!(d.iter().all(|&x| (1e-3..=2e-3).contains(&x)));
        let small = d.iter().filter(|&&x| x < 1.5e-3).count();
        assert!(small > d.len() / 2, "pdf ∝ d⁻³ favours small sizes");
    }
}
