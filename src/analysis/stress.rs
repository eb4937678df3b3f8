//! Particle stress and pressure (physics.md §5):
//!
//! `σ_i = −(1 / V_i) Σ_c f_c ⊗ r_c`, `f_c` the force on i at contact c, `r_c` the vector from
//! the centre of i to the contact point, `V_i = π d_i³ / (6 ν)`, `p_i = tr(σ_i) / 3`.
//! The contact point is the middle of the overlap (or of the gap) on the line of centres:
//! `r_c = (R_i + δn/2) n` for i, `−(R_j + δn/2) n` for j, n from i to j; the same for a
//! wall, whose surface is at `R_i + δn` along n.
//!
//! Sign: granmpi counts compression positive, as for the normal force (fn > 0
//! compressive), hence the minus sign against the paper's `(1/V_i) Σ f ⊗ r`, which counts
//! tension positive. With this choice `Σ_i V_i σ_i / V` is the Cauchy stress with compression
//! positive, and it equals the wall stress of a packing in equilibrium.

use crate::io::h5::ContactRows;
use std::collections::HashMap;

/// Particle stresses (row-major 3×3) of the particles `ids` (radii `radius`), from a contact
/// table, at solid fraction `nu`. Contacts whose particles are not in `ids` are skipped.
pub fn particle_stress(
    ids: &[u64],
    radius: &[f64],
    contacts: &ContactRows,
    nu: f64,
) -> Vec<[f64; 9]> {
    let index: HashMap<u64, usize> = ids.iter().enumerate().map(|(k, &id)| (id, k)).collect();
    let mut s = vec![[0.0f64; 9]; ids.len()];
    for c in 0..contacts.i.len() {
        for (pid, side) in [(contacts.i[c], Side::I), (contacts.j[c], Side::J)] {
            let Some(&k) = index.get(&pid) else { continue };
            add_contact(&mut s[k], radius[k], contacts, c, side);
        }
    }
    for (k, row) in s.iter_mut().enumerate() {
        scale_by_volume(row, radius[k], nu);
    }
    s
}

/// Which particle of a contact row a stress sum is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Particle `i` (the force on it is the row's force).
    I,
    /// Particle `j` (the opposite force).
    J,
}

/// Adds `−f ⊗ r_c` of contact row `c` to the (unscaled) stress sum `s` of its particle on
/// `side`, of radius `radius`.
pub fn add_contact(s: &mut [f64; 9], radius: f64, contacts: &ContactRows, c: usize, side: Side) {
    let n = contacts.normal[c];
    let fnm = contacts.fnormal[c];
    let ft = contacts.ft[c];
    let half_gap = 0.5 * contacts.gap[c];
    // force on i: −fn n + ft; on j the opposite
    let fi = [ft[0] - fnm * n[0], ft[1] - fnm * n[1], ft[2] - fnm * n[2]];
    let sign = if side == Side::I { 1.0 } else { -1.0 };
    let arm = sign * (radius + half_gap);
    // (sign fi) ⊗ (arm n): both signs multiply to fi ⊗ n (R + δn/2)
    for a in 0..3 {
        for b in 0..3 {
            s[3 * a + b] -= sign * fi[a] * arm * n[b];
        }
    }
}

/// Divides a stress sum by the particle's volume share `V_i = π d³ / (6 ν)`.
pub fn scale_by_volume(s: &mut [f64; 9], radius: f64, nu: f64) {
    let v = std::f64::consts::PI * (2.0 * radius).powi(3) / (6.0 * nu);
    for e in s.iter_mut() {
        *e /= v;
    }
}

/// Pressure tr(σ)/3 of a stress.
pub fn pressure(s: &[f64; 9]) -> f64 {
    (s[0] + s[4] + s[8]) / 3.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_spheres_pressed_together_have_positive_pressure() {
        // i at origin, j along +x, compressive fn = 2 N, overlap 1e-3.
        let c = ContactRows {
            i: vec![1],
            j: vec![2],
            point: vec![[0.0; 3]],
            normal: vec![[1.0, 0.0, 0.0]],
            fnormal: vec![2.0],
            ft: vec![[0.0; 3]],
            gap: vec![-1e-3],
            history: vec![[0.0; 3]],
            ..Default::default()
        };
        let s = particle_stress(&[1, 2], &[0.5, 0.5], &c, 1.0);
        let v = std::f64::consts::PI / 6.0;
        for k in 0..2 {
            assert!((s[k][0] - 2.0 * (0.5 - 0.5e-3) / v).abs() < 1e-12);
            assert!(pressure(&s[k]) > 0.0);
            assert_eq!(s[k][4], 0.0);
        }
    }
}
