//! The generic contact kernel: one sphere–sphere or sphere–wall contact, generic over the
//! law slots so that a disabled slot compiles to nothing (design.md).

use crate::laws::{CohesionLaw, NormalLaw, PairHist, TangentialLaw, Touch};
use crate::particles::V3;

/// Output of one contact: the force on `a` and `n × ft` (torques are `R_a` and `R_b`
/// times it, for a and b alike), and the compressive normal force.
#[derive(Debug, Clone, Copy)]
pub struct ContactOut {
    /// Force on a, N.
    pub force: V3,
    /// n × ft.
    pub ntf: V3,
    /// Normal force, N: compressive positive (tensile negative with cohesion).
    pub fnormal: f64,
}

/// Evaluates a touching contact.
///
/// `n`: unit normal from a to b; `t`: the overlap `−δn > 0` and the pair; `vrel`: velocity
/// of b relative to a at the contact point, `v_b − v_a − (R_a ω_a + R_b ω_b) × n`.
#[inline(always)]
pub fn contact<N: NormalLaw, T: TangentialLaw>(
    normal: &N,
    tangential: &T,
    hist: &mut T::History,
    n: V3,
    t: &Touch,
    vrel: V3,
    dt: f64,
) -> ContactOut {
    attracted_contact(normal, tangential, hist, n, t, vrel, dt, 0.0)
}

/// The effective radius `R* = Ra Rb / (Ra + Rb)` of a pair when one of the laws reads it,
/// 0 otherwise (no division in the kernel of a law that does not need it).
#[inline(always)]
pub fn effective_radius<N: NormalLaw, T: TangentialLaw>(ra: f64, rb: f64) -> f64 {
    if N::USES_RADIUS || T::USES_RADIUS {
        ra * rb / (ra + rb)
    } else {
        0.0
    }
}

/// A touching contact with an attraction `fc` ≥ 0 added to the repulsion `fn_r`:
/// `fn = fn_r − fc`, friction capped by `μ fn_r` (`fc = 0` is a dry contact, the same bits).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn attracted_contact<N: NormalLaw, T: TangentialLaw>(
    normal: &N,
    tangential: &T,
    hist: &mut T::History,
    n: V3,
    t: &Touch,
    vrel: V3,
    dt: f64,
    fc: f64,
) -> ContactOut {
    let vn = vrel.dot(&n);
    let fr = normal.force(t, vn);
    let fnormal = fr - fc;
    if T::ACTIVE {
        let vt = vrel - n * vn;
        let ft = tangential.force(hist, &n, &vt, fr, t, dt);
        ContactOut {
            force: ft - n * fnormal,
            ntf: n.cross(&ft),
            fnormal,
        }
    } else {
        ContactOut {
            force: -(n * fnormal),
            ntf: V3::zeros(),
            fnormal,
        }
    }
}

/// Evaluates an interacting pair with a cohesion slot: in contact (`overlap > 0`) the bond
/// forms and `fn = fn_r − f_c` (repulsion minus the attraction), with friction capped by
/// `μ fn_r`, the repulsive part (physics.md §1 and §3); across a gap the bond acts,
/// `fn = −f_c − c vn`, and the tangential spring is reset (no contact, no friction).
///
/// The normal dashpot `−c vn` of the contact law also acts on a bond across a gap (a viscous
/// bridge): without it a particle held by bridges alone would oscillate in its capillary well
/// for ever and a wet packing at zero confinement could not come to rest. It vanishes at
/// rest, so the static forces are the law's.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn bonded_contact<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    normal: &N,
    tangential: &T,
    cohesion: &C,
    hist: &mut PairHist<T::History, C::History>,
    n: V3,
    t: &Touch,
    vrel: V3,
    dt: f64,
    radii: (f64, f64),
) -> ContactOut {
    let overlap = t.overlap;
    if overlap > 0.0 {
        cohesion.bond(&mut hist.c);
        let fc = cohesion.force(&hist.c, -overlap, radii.0, radii.1);
        attracted_contact(normal, tangential, &mut hist.t, n, t, vrel, dt, fc)
    } else {
        hist.t = T::History::default();
        let fc = cohesion.force(&hist.c, -overlap, radii.0, radii.1);
        // the normal dashpot acts through the liquid too (see the doc comment)
        let fnormal = normal.damping_force(vrel.dot(&n), &t.pair) - fc;
        ContactOut {
            force: -(n * fnormal),
            ntf: V3::zeros(),
            fnormal,
        }
    }
}
