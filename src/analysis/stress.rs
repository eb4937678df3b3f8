//! Particle stresses recomputed from a file's contact table (physics.md §5; the sums are
//! `particles::stress`'s, the ones the methods write).

use crate::io::h5::ContactRows;
pub use crate::particles::stress::{pressure, scale_by_volume, Side};
use std::collections::HashMap;

/// Particle stresses (row-major 3×3) of the particles `ids` (radii `radius`), from a contact
/// table, at solid fraction `nu`. Contacts whose particles are not in `ids` are skipped.
pub fn particle_stress(
    ids: &[u64],
    radius: &[f64],
    contacts: &ContactRows,
    nu: f64,
) -> Vec<[f64; 9]> {
    summed(
        ids,
        contacts,
        |s, k, c, side| add_contact(s, radius[k], contacts, c, side),
        |s, k| scale_by_volume(s, radius[k], nu),
    )
}

/// Particle stresses of polyhedra (row-major 3×3), from a contact table of points: each
/// point's lever runs from the particle's centre (`position`) to the point, the nearest
/// image on the periodic axes of a box of lengths `len`, and the sum is divided by the
/// volume share `V/ν` (`volume` each particle's). Contacts whose particles are not in `ids`
/// are skipped.
pub fn particle_stress_points(
    ids: &[u64],
    position: &[[f64; 3]],
    volume: &[f64],
    contacts: &ContactRows,
    nu: f64,
    periodic: [bool; 3],
    len: [f64; 3],
) -> Vec<[f64; 9]> {
    let add = |s: &mut [f64; 9], k: usize, c: usize, side: Side| {
        let lever: [f64; 3] = std::array::from_fn(|a| {
            let d = contacts.point[c][a] - position[k][a];
            if periodic[a] {
                d - (d / len[a]).round() * len[a]
            } else {
                d
            }
        });
        crate::particles::stress::add_point_contact(s, &lever, &contacts.force(c), side);
    };
    summed(ids, contacts, add, |s, k| {
        crate::particles::stress::scale_by(s, volume[k], nu)
    })
}

/// The stress sums of the particles `ids` over the rows of `contacts` (`add` adds row c's
/// share to particle k's on its side), each then scaled by `scale`.
fn summed(
    ids: &[u64],
    contacts: &ContactRows,
    add: impl Fn(&mut [f64; 9], usize, usize, Side),
    scale: impl Fn(&mut [f64; 9], usize),
) -> Vec<[f64; 9]> {
    let index: HashMap<u64, usize> = ids.iter().enumerate().map(|(k, &id)| (id, k)).collect();
    let mut s = vec![[0.0f64; 9]; ids.len()];
    for c in 0..contacts.i.len() {
        for (pid, side) in [(contacts.i[c], Side::I), (contacts.j[c], Side::J)] {
            let Some(&k) = index.get(&pid) else { continue };
            add(&mut s[k], k, c, side);
        }
    }
    for (k, row) in s.iter_mut().enumerate() {
        scale(row, k);
    }
    s
}

/// Adds `−f ⊗ r_c` of contact row `c` to the (unscaled) stress sum `s` of its particle on
/// `side`, of radius `radius`.
pub fn add_contact(s: &mut [f64; 9], radius: f64, contacts: &ContactRows, c: usize, side: Side) {
    contacts.add_to_stress(c, s, radius, side);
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
