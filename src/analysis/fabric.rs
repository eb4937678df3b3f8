//! Anisotropy of the contact network: the fabric tensor and the force anisotropies
//! (Rothenburg & Bathurst 1989; in 3D as in Azéma, Radjai and co-workers).
//!
//! Over a set of contacts whose normal forces have one sign (the compressive contacts; in
//! a wet file the tensile bonds are a second set), unit normals `n`, normal forces `fn`,
//! tangential forces `ft`, `<fn>` their mean:
//! - fabric `φ = <n ⊗ n>`, `a_c = (5/2)(φ₁ − φ₃)` (eigenvalues, largest first), the
//!   amplitude of `P(n) = (1 + a_c (3 cos²θ − 1)) / 4π` about the major direction;
//! - normal forces `χn = <fn n ⊗ n> / <fn>`, `a_c + a_n = (5/2)(χn₁ − χn₃)`;
//! - all forces `χ = sym <(fn n − ft) ⊗ n> / <fn>` (ft as stored: on i, while `fn n` points
//!   from i to j, so the force of i on j is `fn n − ft`), `a_c + a_n + a_t = (5/2)(χ₁ − χ₃)`;
//! - then, since `σ ≈ 3p χ` (χ has unit trace), `q/p ≈ (6/5)(a_c + a_n + a_t)` with
//!   `q = σ₁ − σ₃` and `p = tr σ / 3` (the often quoted 2/5 is for `q = (σ₁ − σ₃)/3`).
//!
//! The mean force by direction is tabulated against the angle to the major principal
//! direction of the macroscopic stress.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use serde::Serialize;

/// Anisotropy parameters.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Anisotropy {
    /// Fabric tensor (row-major).
    pub fabric: [f64; 9],
    /// Its eigenvalues, largest first.
    pub fabric_eigenvalues: [f64; 3],
    /// Its major direction.
    pub fabric_direction: [f64; 3],
    /// Contact-orientation anisotropy a_c.
    pub a_c: f64,
    /// Normal-force anisotropy a_n.
    pub a_n: f64,
    /// Tangential-force anisotropy a_t.
    pub a_t: f64,
    /// (6/5)(a_c + a_n + a_t), the estimate of q/p with q = σ₁ − σ₃.
    pub q_over_p_estimate: f64,
    /// Contacts used.
    pub contacts: usize,
}

/// Eigenvalues (largest first) and the major eigenvector of a symmetric 3×3 matrix.
pub fn eigen(m: &Matrix3<f64>) -> ([f64; 3], [f64; 3]) {
    let e = SymmetricEigen::new(*m);
    let mut k: Vec<usize> = (0..3).collect();
    k.sort_by(|&a, &b| e.eigenvalues[b].total_cmp(&e.eigenvalues[a]));
    let v = e.eigenvectors.column(k[0]);
    (
        [
            e.eigenvalues[k[0]],
            e.eigenvalues[k[1]],
            e.eigenvalues[k[2]],
        ],
        [v[0], v[1], v[2]],
    )
}

fn to9(m: &Matrix3<f64>) -> [f64; 9] {
    std::array::from_fn(|k| m[(k / 3, k % 3)])
}

/// The anisotropies of contacts with normals `normal`, normal forces `fnormal`, tangential
/// forces `ft`.
pub fn anisotropy(normal: &[[f64; 3]], fnormal: &[f64], ft: &[[f64; 3]]) -> Anisotropy {
    let m = normal.len().max(1) as f64;
    let mut phi = Matrix3::zeros();
    let mut chn = Matrix3::zeros();
    let mut ch = Matrix3::zeros();
    let mean_f = fnormal.iter().sum::<f64>() / m;
    for c in 0..normal.len() {
        let n = Vector3::from(normal[c]);
        let t = Vector3::from(ft[c]);
        let nn = n * n.transpose();
        phi += nn;
        chn += nn * fnormal[c];
        ch += (n * fnormal[c] - t) * n.transpose();
    }
    phi /= m;
    let scale = if mean_f != 0.0 {
        1.0 / (m * mean_f)
    } else {
        0.0
    };
    chn *= scale;
    ch *= scale;
    let ch = 0.5 * (ch + ch.transpose());
    let (ev, dir) = eigen(&phi);
    let a_c = 2.5 * (ev[0] - ev[2]);
    let (en, _) = eigen(&chn);
    let a_n = 2.5 * (en[0] - en[2]) - a_c;
    let (et, _) = eigen(&ch);
    let a_t = 2.5 * (et[0] - et[2]) - a_c - a_n;
    Anisotropy {
        fabric: to9(&phi),
        fabric_eigenvalues: ev,
        fabric_direction: dir,
        a_c,
        a_n,
        a_t,
        q_over_p_estimate: 1.2 * (a_c + a_n + a_t),
        contacts: normal.len(),
    }
}

/// One row of the mean force by direction.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DirectionRow {
    /// Angle range to the major stress direction, degrees.
    pub theta_from: f64,
    /// Upper end.
    pub theta_to: f64,
    /// Contacts in the range.
    pub contacts: usize,
    /// Density of normals per solid angle, times 4π (1 for isotropic contacts).
    pub density: f64,
    /// Mean normal force over `<fn>`.
    pub mean_fn: f64,
}

/// Mean normal force and contact density against the angle θ ∈ [0°, 90°] between the
/// normal and `axis`, in `bins` bins of equal solid angle (equal steps of cos θ).
pub fn by_direction(
    normal: &[[f64; 3]],
    fnormal: &[f64],
    axis: [f64; 3],
    bins: usize,
) -> Vec<DirectionRow> {
    let ax = Vector3::from(axis).normalize();
    let mut count = vec![0usize; bins];
    let mut sum = vec![0.0f64; bins];
    for c in 0..normal.len() {
        let u = Vector3::from(normal[c]).dot(&ax).abs().min(1.0);
        // equal steps of cos θ from 1 (θ = 0) to 0 (θ = 90°)
        let k = (((1.0 - u) * bins as f64) as usize).min(bins - 1);
        count[k] += 1;
        sum[k] += fnormal[c];
    }
    let m = normal.len().max(1) as f64;
    let mean_f = fnormal.iter().sum::<f64>() / m;
    (0..bins)
        .map(|k| {
            let c_hi = 1.0 - k as f64 / bins as f64;
            let c_lo = 1.0 - (k + 1) as f64 / bins as f64;
            DirectionRow {
                theta_from: c_hi.acos().to_degrees(),
                theta_to: c_lo.acos().to_degrees(),
                contacts: count[k],
                density: count[k] as f64 / m * bins as f64,
                mean_fn: if count[k] == 0 || mean_f == 0.0 {
                    f64::NAN
                } else {
                    sum[k] / count[k] as f64 / mean_f
                },
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64;

    fn sphere_point(rng: &mut Pcg64) -> [f64; 3] {
        loop {
            let v: [f64; 3] = std::array::from_fn(|_| 2.0 * rng.random::<f64>() - 1.0);
            let r2: f64 = v.iter().map(|x| x * x).sum();
            if r2 > 1e-6 && r2 <= 1.0 {
                let r = r2.sqrt();
                return [v[0] / r, v[1] / r, v[2] / r];
            }
        }
    }

    #[test]
    fn isotropic_contacts_have_no_anisotropy() {
        let mut rng = Pcg64::seed_from_u64(1);
        let n: Vec<[f64; 3]> = (0..200_000).map(|_| sphere_point(&mut rng)).collect();
        let f = vec![1.0; n.len()];
        let t = vec![[0.0; 3]; n.len()];
        let a = anisotropy(&n, &f, &t);
        assert!(
            a.a_c.abs() < 0.02 && a.a_n.abs() < 0.02 && a.a_t.abs() < 0.02,
            "{a:?}"
        );
        for row in by_direction(&n, &f, [0.0, 0.0, 1.0], 6) {
            assert!((row.density - 1.0).abs() < 0.03, "{row:?}");
        }
    }

    #[test]
    fn known_orientation_and_force_anisotropies_come_back() {
        // P(n) ∝ 1 + a(3cos²θ − 1) sampled by rejection, fn = 1 + b(3cos²θ − 1)
        let (a, b) = (0.3, 0.2);
        let mut rng = Pcg64::seed_from_u64(2);
        let mut n = Vec::new();
        while n.len() < 200_000 {
            let v = sphere_point(&mut rng);
            let p = 1.0 + a * (3.0 * v[2] * v[2] - 1.0);
            if rng.random::<f64>() * (1.0 + 2.0 * a) < p {
                n.push(v);
            }
        }
        let f: Vec<f64> = n
            .iter()
            .map(|v| 1.0 + b * (3.0 * v[2] * v[2] - 1.0))
            .collect();
        let t = vec![[0.0; 3]; n.len()];
        let r = anisotropy(&n, &f, &t);
        assert!((r.a_c - a).abs() < 0.02, "{r:?}");
        // to first order a_n = b (the sum is exact only to first order in a, b)
        assert!((r.a_n - b).abs() < 0.05, "{r:?}");
        assert!(r.a_t.abs() < 0.02, "{r:?}");
        assert!(r.fabric_direction[2].abs() > 0.99);
    }
}
