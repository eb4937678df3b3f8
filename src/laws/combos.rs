//! The one place that lists the compiled law combinations. A scene picks one when it loads;
//! a combination not listed here is refused with a message (the input layer already refuses
//! the effects that no combination provides).

use super::coulomb_spring::CoulombSpring;
use super::{linear_dashpot::LinearDashpot, DampingCoef, Off, TangentialLaw};
use crate::config::Scene;

/// Calls `f` with the law set the scene asks for.
pub trait WithLaws {
    /// The result.
    type Out;
    /// Runs with concrete laws.
    fn call<T: TangentialLaw>(self, normal: LinearDashpot, tangential: T) -> Self::Out;
}

/// Dispatches on the scene's effects: friction on → [`CoulombSpring`], off → [`Off`].
pub fn dispatch<W: WithLaws>(scene: &Scene, w: W) -> W::Out {
    let normal = LinearDashpot::new(&scene.material);
    if scene.friction && scene.material.mu > 0.0 {
        let m = &scene.material;
        let damping = match m.gamma_t {
            Some(g) => DampingCoef::Rate(g),
            None => normal.damping_coef().scaled(0.5),
        };
        w.call(
            normal,
            CoulombSpring {
                kt: m.kt,
                damping,
                mu: m.mu,
            },
        )
    } else {
        w.call(normal, Off)
    }
}
