//! The generic contact kernel: one sphere–sphere or sphere–wall contact, generic over the
//! law slots so that a disabled slot compiles to nothing (design.md).

use crate::laws::{NormalLaw, TangentialLaw};
use crate::particles::V3;

/// Output of one contact: the force on `a` and `n × ft` (torques are `R_a` and `R_b`
/// times it, for a and b alike), and the compressive normal force.
#[derive(Debug, Clone, Copy)]
pub struct ContactOut {
    /// Force on a, N.
    pub force: V3,
    /// n × ft.
    pub ntf: V3,
    /// Compressive normal force, N.
    pub fnormal: f64,
}

/// Evaluates a touching contact.
///
/// `n`: unit normal from a to b; `overlap = −δn > 0`; `vrel`: velocity of b relative to a
/// at the contact point, `v_b − v_a − (R_a ω_a + R_b ω_b) × n`; `meff`: reduced mass.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn contact<N: NormalLaw, T: TangentialLaw>(
    normal: &N,
    tangential: &T,
    hist: &mut T::History,
    n: V3,
    overlap: f64,
    vrel: V3,
    meff: f64,
    dt: f64,
) -> ContactOut {
    let vn = vrel.dot(&n);
    let fnormal = normal.force(overlap, vn, meff);
    if T::ACTIVE {
        let vt = vrel - n * vn;
        let ft = tangential.force(hist, &n, &vt, fnormal, meff, dt);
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
