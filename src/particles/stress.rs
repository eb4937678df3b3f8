//! The stress of a particle from its contact forces (physics.md §5):
//!
//! `σ_i = −(1 / V_i) Σ_c f_c ⊗ r_c`, `f_c` the force on i at contact c, `r_c` the vector from
//! the centre of i to the contact point, `V_i = π d_i³ / (6 ν)`, `p_i = tr(σ_i) / 3`.
//! For a sphere the contact point is the middle of the overlap (or of the gap) on the line of
//! centres: `r_c = (R_i + δn/2) n` for i, `−(R_j + δn/2) n` for j, n from i to j; the same
//! for a wall, whose surface is at `R_i + δn` along n.
//!
//! Sign: granmpi counts compression positive, as for the normal force (fn > 0
//! compressive), hence the minus sign against the paper's `(1/V_i) Σ f ⊗ r`, which counts
//! tension positive. With this choice `Σ_i V_i σ_i / V` is the Cauchy stress with compression
//! positive, and it equals the wall stress of a packing in equilibrium.
//!
//! These are the sums the methods write into their state files and `analysis` recomputes
//! from a file's contact table: one piece of code for both.

/// Which particle of a contact a stress sum is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Particle `i` (the force on it is the contact's force).
    I,
    /// Particle `j` (the opposite force).
    J,
}

/// One contact as the stress sums see it: the unit normal from i to j, the compressive
/// normal force, the tangential force on i and the gap (negative: overlap).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactForce {
    /// Unit normal from i to j.
    pub normal: [f64; 3],
    /// Compressive normal force, N.
    pub fnormal: f64,
    /// Tangential force on i, N.
    pub ft: [f64; 3],
    /// Gap, m.
    pub gap: f64,
}

/// Adds `−f ⊗ r_c` of contact `c` to the (unscaled) stress sum `s` of its sphere on `side`,
/// of radius `radius` (the contact point on the line of centres).
pub fn add_sphere_contact(s: &mut [f64; 9], radius: f64, c: &ContactForce, side: Side) {
    let n = c.normal;
    let fnm = c.fnormal;
    let ft = c.ft;
    let half_gap = 0.5 * c.gap;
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

/// Adds `−f ⊗ r_c` of contact `c` to the (unscaled) stress sum `s` of its particle on `side`,
/// `lever` the vector from that particle's centre to the contact point (a polyhedron: the
/// actual point, off the line of centres).
pub fn add_point_contact(s: &mut [f64; 9], lever: &[f64; 3], c: &ContactForce, side: Side) {
    let (n, fnm, ft) = (c.normal, c.fnormal, c.ft);
    let sign = if side == Side::I { 1.0 } else { -1.0 };
    for a in 0..3 {
        let f = sign * (ft[a] - fnm * n[a]);
        for b in 0..3 {
            s[3 * a + b] -= f * lever[b];
        }
    }
}

/// Divides a stress sum by the particle's volume share `V / ν`, `V` its volume.
pub fn scale_by(s: &mut [f64; 9], volume: f64, nu: f64) {
    let v = volume / nu;
    for e in s.iter_mut() {
        *e /= v;
    }
}

/// Divides a stress sum by the sphere's volume share `V_i = π d³ / (6 ν)`.
pub fn scale_by_volume(s: &mut [f64; 9], radius: f64, nu: f64) {
    // (π d³ / (6ν) in one expression: the bits of every sphere stress written so far)
    let v = std::f64::consts::PI * (2.0 * radius).powi(3) / (6.0 * nu);
    for e in s.iter_mut() {
        *e /= v;
    }
}

/// The volume of a sphere of radius `radius`, `π d³ / 6`.
pub fn sphere_volume(radius: f64) -> f64 {
    std::f64::consts::PI * (2.0 * radius).powi(3) / 6.0
}

/// Pressure tr(σ)/3 of a stress.
pub fn pressure(s: &[f64; 9]) -> f64 {
    (s[0] + s[4] + s[8]) / 3.0
}
