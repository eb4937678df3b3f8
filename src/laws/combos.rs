//! The one place that lists the compiled law combinations. A scene picks one when it loads;
//! a combination not listed here is refused with a message (the input layer already refuses
//! the effects that no combination provides).
//!
//! Compiled: linear spring–dashpot normal × {Coulomb spring, frictionless} × {capillary
//! bridges, dry}. Each combination is its own instance of the generic kernel, so a dry scene
//! runs no capillary code and a frictionless one no tangential code.

use super::capillary::Capillary;
use super::coulomb_spring::CoulombSpring;
use super::{linear_dashpot::LinearDashpot, CohesionLaw, DampingCoef, Off, TangentialLaw};
use crate::config::Scene;

/// Calls `f` with the law set the scene asks for.
pub trait WithLaws {
    /// The result.
    type Out;
    /// Runs with concrete laws.
    fn call<T: TangentialLaw, C: CohesionLaw>(
        self,
        normal: LinearDashpot,
        tangential: T,
        cohesion: C,
    ) -> Self::Out;
}

/// Dispatches on the scene's effects: friction on → [`CoulombSpring`], off → [`Off`];
/// cohesion on → [`Capillary`], off → [`Off`].
pub fn dispatch<W: WithLaws>(scene: &Scene, w: W) -> W::Out {
    let normal = LinearDashpot::new(&scene.material);
    let friction = (scene.friction && scene.material.mu > 0.0).then(|| {
        let m = &scene.material;
        let damping = match m.gamma_t {
            Some(g) => DampingCoef::Rate(g),
            None => normal.damping_coef().scaled(0.5),
        };
        CoulombSpring {
            kt: m.kt,
            damping,
            mu: m.mu,
        }
    });
    let cohesion = scene
        .cohesion
        .map(|l| Capillary::new(l.surface_tension, l.contact_angle, l.lambda_c));
    match (friction, cohesion) {
        (Some(t), Some(c)) => w.call(normal, t, c),
        (Some(t), None) => w.call(normal, t, Off),
        (None, Some(c)) => w.call(normal, Off, c),
        (None, None) => w.call(normal, Off, Off),
    }
}
