//! The local Signorini–Coulomb problem of one sphere contact, solved exactly.
//!
//! In the local frame (n, t1, t2) of a contact between two spheres, the contact point lies
//! on the line of centres, so a normal impulse makes no torque and the local Delassus block
//! is diagonal: `W = diag(w_n, w_t, w_t)`, `w_n = 1/m_a + 1/m_b`,
//! `w_t = w_n + R_a²/I_a + R_b²/I_b` (walls: infinite mass). With the other contacts held
//! fixed, the local velocity is `u = q + W r` (q: the velocity without this contact's
//! impulse, its normal part including the anticipated gap), and Coulomb's law with
//! Signorini's condition (physics.md §2; Jean 1999, Comput. Methods Appl. Mech. Engrg. 177,
//! 235) has the closed-form solution:
//! - `q_n ≥ 0`: the contact opens, `r = 0`;
//! - else `r_n = −q_n / w_n` (`u_n = 0`), and the sticking trial `r_t = −q_t / w_t`;
//!   if `|r_t| > μ r_n` the contact slides: `r_t = −μ r_n q_t / |q_t|`, and `u_t` is a
//!   positive multiple of `q_t`, opposite to `r_t`.
//!
//! Exact because W is diagonal and isotropic in the tangent plane: no inner iteration, no
//! parameter. (For polyhedra, §4, the block is full and a projected or Newton local solver
//! is needed.) The same file holds the projection on the Coulomb cone and the natural-map
//! residual used as the convergence criterion (De Saxcé's modified velocity
//! `û = u + μ |u_t| n`; Acary & Brogliato 2008, §13.2).

/// Exact solution of the local problem: the impulse `[r_n, r_t1, r_t2]` for the velocity
/// without it `q`, the inverse diagonal of W (`1/w_n`, `1/w_t`) and friction `mu`.
#[inline]
pub fn solve(q: [f64; 3], inv_wn: f64, inv_wt: f64, mu: f64) -> [f64; 3] {
    if q[0] >= 0.0 {
        return [0.0; 3];
    }
    let rn = -q[0] * inv_wn;
    let (t1, t2) = (-q[1] * inv_wt, -q[2] * inv_wt);
    let lim = mu * rn;
    let t2sq = t1 * t1 + t2 * t2;
    if t2sq <= lim * lim {
        return [rn, t1, t2];
    }
    let s = lim / t2sq.sqrt();
    [rn, t1 * s, t2 * s]
}

/// Projection on the Coulomb cone `K = {|r_t| ≤ μ r_n}`.
#[inline]
pub fn project(x: [f64; 3], mu: f64) -> [f64; 3] {
    let xt = (x[1] * x[1] + x[2] * x[2]).sqrt();
    // (x_n >= 0: with mu = 0 the test xt <= mu x_n would otherwise accept x_t = 0, x_n < 0)
    if xt <= mu * x[0] && x[0] >= 0.0 {
        return x;
    }
    if mu * xt <= -x[0] {
        return [0.0; 3];
    }
    let l = (x[0] + mu * xt) / (1.0 + mu * mu);
    let s = mu * l / xt;
    [l, x[1] * s, x[2] * s]
}

/// Squared natural-map residual of one contact, `|r − P_K(r − û)|²`, for its impulse r and
/// local velocity u (normal part with the anticipated gap).
#[inline]
pub fn residual2(r: [f64; 3], u: [f64; 3], mu: f64) -> f64 {
    let ut = (u[1] * u[1] + u[2] * u[2]).sqrt();
    let uh = [u[0] + mu * ut, u[1], u[2]];
    let p = project([r[0] - uh[0], r[1] - uh[1], r[2] - uh[2]], mu);
    (r[0] - p[0]).powi(2) + (r[1] - p[1]).powi(2) + (r[2] - p[2]).powi(2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn u_of(q: [f64; 3], r: [f64; 3], wn: f64, wt: f64) -> [f64; 3] {
        [q[0] + wn * r[0], q[1] + wt * r[1], q[2] + wt * r[2]]
    }

    #[test]
    fn frictionless_projection_and_an_open_frictionless_contact() {
        // mu = 0: the cone is the half-line r_t = 0, r_n >= 0
        assert_eq!(project([-2.0, 0.0, 0.0], 0.0), [0.0; 3]);
        assert_eq!(project([-2.0, 1.0, 0.0], 0.0), [0.0; 3]);
        assert_eq!(project([2.0, 1.0, -1.0], 0.0), [2.0, 0.0, 0.0]);
        // an open contact (separating, no impulse) solves the problem: zero residual
        assert_eq!(residual2([0.0; 3], [1e-3, 0.0, 0.0], 0.0), 0.0);
        assert_eq!(residual2([0.0; 3], [1e-3, 2e-3, 0.0], 0.0), 0.0);
        assert_eq!(residual2([0.0; 3], [1e-3, 2e-3, 0.0], 0.4), 0.0);
    }

    #[test]
    fn the_three_regimes() {
        // opening
        assert_eq!(solve([1.0, 5.0, 0.0], 1.0, 1.0, 0.4), [0.0; 3]);
        // sticking: the whole tangential velocity is cancelled
        let r = solve([-1.0, 0.1, -0.1], 2.0, 0.5, 0.4);
        assert_eq!(r, [2.0, -0.05, 0.05]);
        // sliding: on the cone, opposite to q_t
        let r = solve([-1.0, 3.0, 4.0], 1.0, 1.0, 0.5);
        assert!((r[0] - 1.0).abs() < 1e-15);
        assert!(((r[1] * r[1] + r[2] * r[2]).sqrt() - 0.5).abs() < 1e-15);
        assert!((r[1] / r[2] - 0.75).abs() < 1e-12 && r[1] < 0.0);
    }

    proptest! {
        /// The exact solution satisfies Signorini–Coulomb: the natural-map residual is zero,
        /// r in the cone, u_n ≥ 0, r_n u_n = 0, and a sliding contact's u_t opposes r_t.
        #[test]
        fn the_solution_has_a_zero_natural_map_residual(
            qn in -2.0f64..2.0, q1 in -2.0f64..2.0, q2 in -2.0f64..2.0,
            wn in 0.1f64..10.0, extra in 0.0f64..10.0, mu in 0.0f64..1.5,
        ) {
            let wt = wn + extra;
            let q = [qn, q1, q2];
            let r = solve(q, 1.0 / wn, 1.0 / wt, mu);
            let u = u_of(q, r, wn, wt);
            let scale = 1.0 + q.iter().map(|v| v.abs()).sum::<f64>();
            prop_assert!(residual2(r, u, mu).sqrt() < 1e-12 * scale);
            prop_assert!(r[0] >= 0.0 && u[0] >= -1e-12 * scale);
            prop_assert!((r[0] * u[0]).abs() < 1e-12 * scale * scale);
            prop_assert!((r[1] * r[1] + r[2] * r[2]).sqrt() <= mu * r[0] * (1.0 + 1e-12) + 1e-300);
            let ut = (u[1] * u[1] + u[2] * u[2]).sqrt();
            if ut > 1e-12 * scale {
                prop_assert!(r[1] * u[1] + r[2] * u[2] <= 1e-12 * scale * scale);
            }
        }

        /// The projection lands in the cone and is idempotent.
        #[test]
        fn projection_is_onto_the_cone(x0 in -3.0f64..3.0, x1 in -3.0f64..3.0, x2 in -3.0f64..3.0, mu in 0.0f64..2.0) {
            let p = project([x0, x1, x2], mu);
            prop_assert!((p[1] * p[1] + p[2] * p[2]).sqrt() <= mu * p[0] * (1.0 + 1e-12) + 1e-12);
            let pp = project(p, mu);
            for k in 0..3 {
                prop_assert!((pp[k] - p[k]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn a_wrong_impulse_has_a_positive_residual() {
        // pushing on an opening contact, or sticking beyond the cone
        assert!(residual2([1.0, 0.0, 0.0], [1.0, 0.0, 0.0], 0.4) > 0.1);
        assert!(residual2([1.0, 1.0, 0.0], [0.0, 0.0, 0.0], 0.4) > 0.1);
    }
}
