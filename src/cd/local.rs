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
//! parameter.
//!
//! **A full block** (a polyhedron contact, §4: lever arms off the normal couple the normal
//! and tangential impulses) has no closed form. [`solve_full`] solves it to round-off by
//! enumerating the three regimes in the same order: open (`q_n ≥ 0`), sticking
//! (`r = −W⁻¹ q` inside the cone), else sliding, where the unknown is the angle φ of the
//! sliding direction `s = (cos φ, sin φ)`: the impulse is `r = ρ (1, −μ s)` with ρ from
//! `u_n = 0`, and φ a root of the part of `u_t` across s, with `u_t · s ≥ 0` (a 1-D problem:
//! Newton from the previous direction, then a scan of the circle with bisection when Newton
//! does not land). On a diagonal isotropic block it gives `solve`'s answer. Checked to
//! round-off on two million random blocks with couplings up to the diagonal's size and
//! μ ≤ 1; beyond (μ ≈ 2, couplings twice the diagonal) about one block in 200,000 has its
//! valid sliding directions in a range narrower than the fine scan, and gets the sticking
//! impulse projected on the cone, which is no solution (measured, not yet met in a packing). The same file holds the projection on the Coulomb cone and the natural-map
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

/// A full symmetric Delassus block in the local frame `(n, t1, t2)` and its inverse.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Full {
    /// W.
    pub w: [[f64; 3]; 3],
    /// W⁻¹.
    pub inv: [[f64; 3]; 3],
}

impl Full {
    /// The block W (symmetric positive definite) with its inverse.
    pub fn new(w: [[f64; 3]; 3]) -> Full {
        let m = nalgebra::Matrix3::from_fn(|i, j| w[i][j]);
        let inv = m.try_inverse().unwrap_or_else(nalgebra::Matrix3::zeros);
        Full {
            w,
            inv: std::array::from_fn(|i| std::array::from_fn(|j| inv[(i, j)])),
        }
    }

    /// `W r`.
    #[inline]
    pub fn times(&self, r: [f64; 3]) -> [f64; 3] {
        mul(&self.w, r)
    }
}

#[inline(always)]
fn mul(m: &[[f64; 3]; 3], r: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| m[i][0] * r[0] + m[i][1] * r[1] + m[i][2] * r[2])
}

/// The solution of the local problem with a full block `w`, for the velocity without the
/// impulse `q` and friction `mu`; `guess` (the contact's current impulse) gives the sliding
/// direction to start from.
pub fn solve_full(q: [f64; 3], w: &Full, mu: f64, guess: [f64; 3]) -> [f64; 3] {
    if q[0] >= 0.0 {
        return [0.0; 3];
    }
    let r = mul(&w.inv, [-q[0], -q[1], -q[2]]);
    let rt = (r[1] * r[1] + r[2] * r[2]).sqrt();
    if r[0] > 0.0 && rt <= mu * r[0] {
        return r;
    }
    if mu == 0.0 {
        // frictionless: the normal impulse alone, with u_t free
        return [-q[0] / w.w[0][0], 0.0, 0.0];
    }
    // sliding: start from the direction the current impulse opposes, else the sticking one's
    let gt = (guess[1] * guess[1] + guess[2] * guess[2]).sqrt();
    let start = if gt > 0.0 && guess[0] > 0.0 {
        [-guess[1] / gt, -guess[2] / gt]
    } else {
        let st = (r[1] * r[1] + r[2] * r[2]).sqrt();
        if st > 0.0 {
            [-r[1] / st, -r[2] / st]
        } else {
            [1.0, 0.0]
        }
    };
    slide(q, &w.w, mu, start).unwrap_or_else(|| project(r, mu))
}

/// The sliding solution in the direction `s = (c, s)` (unit): `(f, g, ρ, f')`, f the part
/// of u_t across s, g along it, f' the derivative of f with s's angle, or None where the
/// normal impulse would not be positive.
#[inline]
fn sliding_at(
    q: [f64; 3],
    w: &[[f64; 3]; 3],
    mu: f64,
    [c, s]: [f64; 2],
) -> Option<(f64, f64, f64, f64)> {
    let d = [1.0, -mu * c, -mu * s];
    let dd = [0.0, mu * s, -mu * c];
    let a = w[0][0] * d[0] + w[0][1] * d[1] + w[0][2] * d[2];
    if a <= 0.0 {
        return None;
    }
    let da = w[0][1] * dd[1] + w[0][2] * dd[2];
    let rho = -q[0] / a;
    let drho = q[0] * da / (a * a);
    let wd = mul(w, d);
    let wdd = mul(w, dd);
    let (u1, u2) = (q[1] + rho * wd[1], q[2] + rho * wd[2]);
    let (du1, du2) = (drho * wd[1] + rho * wdd[1], drho * wd[2] + rho * wdd[2]);
    let f = -s * u1 + c * u2;
    let g = c * u1 + s * u2;
    let df = -g - s * du1 + c * du2;
    Some((f, g, rho, df))
}

/// The sliding root nearest the unit direction `start` (Newton, then a scan with
/// bisection), as the impulse.
///
/// Newton turns the direction without trigonometry: the step δ = f / f' (at most 0.5) moves
/// `s` along its tangent, `s ← (s − δ s⊥) / |s − δ s⊥|`, a turn by atan δ rather than δ,
/// which is Newton's step to third order: still quadratic, and the root is the same (f = 0
/// does not depend on the path). Measured on quick S3: the sine, cosine and arctangent of the
/// angle form were 15 % of the run.
fn slide(q: [f64; 3], w: &[[f64; 3]; 3], mu: f64, start: [f64; 2]) -> Option<[f64; 3]> {
    let scale = q[1].abs() + q[2].abs() + q[0].abs();
    let tol = 1e-14 * scale;
    let impulse = |[c, s]: [f64; 2], rho: f64| [rho, -mu * rho * c, -mu * rho * s];
    // Newton
    let mut dir = start;
    for _ in 0..12 {
        let Some((f, g, rho, df)) = sliding_at(q, w, mu, dir) else {
            break;
        };
        if f.abs() <= tol {
            if g >= -tol {
                return Some(impulse(dir, rho));
            }
            break;
        }
        if df == 0.0 {
            break;
        }
        let step = (f / df).clamp(-0.5, 0.5);
        let (c, s) = (dir[0] + step * dir[1], dir[1] - step * dir[0]);
        let l = (c * c + s * s).sqrt();
        dir = [c / l, s / l];
    }
    // a scan of the circle from the start, the first valid bracket either way; a fine one
    // when the coarse one misses (a narrow range of valid directions, under strong coupling)
    let phi0 = start[1].atan2(start[0]);
    scan(q, w, mu, phi0, 24, tol)
        .or_else(|| scan(q, w, mu, phi0, 720, tol))
        .map(|(phi, rho)| impulse(unit(phi), rho))
}

/// The unit direction at angle φ.
#[inline]
fn unit(phi: f64) -> [f64; 2] {
    let (s, c) = phi.sin_cos();
    [c, s]
}

/// The root of the sliding condition in the first bracket of `n` around the circle from
/// `phi0` (alternately after and before it), by bisection: `(φ, ρ)`.
fn scan(
    q: [f64; 3],
    w: &[[f64; 3]; 3],
    mu: f64,
    phi0: f64,
    n: usize,
    tol: f64,
) -> Option<(f64, f64)> {
    let at = |k: usize| phi0 + std::f64::consts::TAU * k as f64 / n as f64;
    let f_at = |k: usize| sliding_at(q, w, mu, unit(at(k))).map(|x| x.0);
    for j in 0..n {
        // intervals k, k + 1 in the order 0, n − 1, 1, n − 2, ...
        let k = if j % 2 == 0 { j / 2 } else { n - 1 - j / 2 };
        let (Some(fa), Some(fb)) = (f_at(k), f_at(k + 1)) else {
            continue;
        };
        if fa * fb > 0.0 {
            continue;
        }
        let (mut lo, mut hi, mut flo) = (at(k), at(k + 1), fa);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            let Some((fm, ..)) = sliding_at(q, w, mu, unit(mid)) else {
                break;
            };
            if (fm <= 0.0) == (flo <= 0.0) {
                lo = mid;
                flo = fm;
            } else {
                hi = mid;
            }
        }
        let phi = 0.5 * (lo + hi);
        if let Some((_, g, rho, _)) = sliding_at(q, w, mu, unit(phi)) {
            if g >= -tol {
                return Some((phi, rho));
            }
        }
    }
    None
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

    /// A random symmetric positive definite block: the diagonal isotropic part plus a
    /// coupling of size `c`.
    fn block(x: &[f64; 9], c: f64) -> [[f64; 3]; 3] {
        let a = nalgebra::Matrix3::from_fn(|i, j| x[3 * i + j]);
        let m = nalgebra::Matrix3::identity() * (1.0 + x[0].abs()) + a * a.transpose() * c;
        std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
    }

    #[test]
    fn a_diagonal_full_block_gives_the_closed_form() {
        for (q, wn, wt, mu) in [
            ([1.0, 5.0, 0.0], 1.0, 1.0, 0.4),
            ([-1.0, 0.1, -0.1], 0.5, 2.0, 0.4),
            ([-1.0, 3.0, 4.0], 1.0, 1.0, 0.5),
            ([-0.3, -2.0, 0.7], 0.7, 1.9, 0.3),
            ([-0.3, -2.0, 0.7], 0.7, 1.9, 0.0),
        ] {
            let w = Full::new([[wn, 0.0, 0.0], [0.0, wt, 0.0], [0.0, 0.0, wt]]);
            let want = solve(q, 1.0 / wn, 1.0 / wt, mu);
            for guess in [[0.0; 3], want, [1.0, 0.3, -0.2]] {
                let got = solve_full(q, &w, mu, guess);
                for k in 0..3 {
                    assert!((got[k] - want[k]).abs() < 1e-13, "{got:?} {want:?}");
                }
            }
        }
    }

    proptest! {
        /// With a coupled block the solution still satisfies Signorini–Coulomb to round-off.
        #[test]
        fn a_full_block_solution_has_a_zero_natural_map_residual(
            qn in -2.0f64..2.0, q1 in -2.0f64..2.0, q2 in -2.0f64..2.0,
            x in proptest::array::uniform9(-1.0f64..1.0), c in 0.0f64..1.0, mu in 0.0f64..1.0,
            g in proptest::array::uniform3(-1.0f64..1.0),
        ) {
            let w = Full::new(block(&x, c));
            let q = [qn, q1, q2];
            let r = solve_full(q, &w, mu, g);
            let wr = w.times(r);
            let u = [q[0] + wr[0], q[1] + wr[1], q[2] + wr[2]];
            let scale = 1.0 + q.iter().map(|v| v.abs()).sum::<f64>();
            prop_assert!(residual2(r, u, mu).sqrt() < 1e-10 * scale, "r {:?} u {:?}", r, u);
        }
    }

    #[test]
    fn a_wrong_impulse_has_a_positive_residual() {
        // pushing on an opening contact, or sticking beyond the cone
        assert!(residual2([1.0, 0.0, 0.0], [1.0, 0.0, 0.0], 0.4) > 0.1);
        assert!(residual2([1.0, 1.0, 0.0], [0.0, 0.0, 0.0], 0.4) > 0.1);
    }
}
