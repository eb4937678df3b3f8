//! The one place that lists the compiled law combinations. A scene's laws are values
//! ([`Laws`], built by the input layer); [`dispatch`] turns them into types, so that each
//! combination is its own instance of the generic kernel: a dry scene runs no capillary
//! code and a frictionless one no tangential code. A combination not listed here is refused
//! by the input layer when the scene loads, with a message that says so.
//!
//! Compiled: linear spring–dashpot normal × {Coulomb spring, frictionless} × {capillary
//! bridges, dry}; Hertz normal × {Mindlin spring, frictionless} × dry. Hertz with capillary
//! bridges is not compiled (the bridge's viscous part is the normal law's dashpot across the
//! gap, which the Hertz dashpot, vanishing with the overlap, does not define): the input layer
//! refuses it.

use super::capillary::Capillary;
use super::coulomb_spring::CoulombSpring;
use super::hertz_mindlin::Hertz;
use super::linear_dashpot::LinearDashpot;
use super::mindlin::Mindlin;
use super::{CohesionLaw, NormalLaw, Off, TangentialLaw};

/// The contact model: a normal law with the tangential law that goes with it (None:
/// frictionless).
#[derive(Debug, Clone, Copy)]
pub enum Model {
    /// Linear spring–dashpot normal force, tangential spring with a Coulomb cap.
    Linear {
        /// Normal law.
        normal: LinearDashpot,
        /// Tangential law (None: frictionless).
        tangential: Option<CoulombSpring>,
    },
    /// Hertz normal force with viscoelastic damping, Mindlin tangential spring with a Coulomb
    /// cap (dry only).
    HertzMindlin {
        /// Normal law.
        normal: Hertz,
        /// Tangential law (None: frictionless).
        tangential: Option<Mindlin>,
    },
}

/// The laws of a scene, as values.
#[derive(Debug, Clone, Copy)]
pub struct Laws {
    /// Normal and tangential.
    pub model: Model,
    /// Cohesion between particles (None: dry; walls are always dry).
    pub cohesion: Option<Capillary>,
}

/// Calls `f` with the law set the scene asks for.
pub trait WithLaws {
    /// The result.
    type Out;
    /// Runs with concrete laws.
    fn call<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
        self,
        normal: N,
        tangential: T,
        cohesion: C,
    ) -> Self::Out;
}

/// Dispatches on the laws: each slot that is on gets its law's type, each that is off [`Off`].
pub fn dispatch<W: WithLaws>(laws: &Laws, w: W) -> W::Out {
    match laws.model {
        Model::Linear { normal, tangential } => with_cohesion(normal, tangential, laws.cohesion, w),
        Model::HertzMindlin { normal, tangential } => {
            assert!(
                laws.cohesion.is_none(),
                "Hertz with capillary cohesion is not compiled (the input layer refuses it)"
            );
            dry(normal, tangential, w)
        }
    }
}

fn dry<N: NormalLaw, T: TangentialLaw, W: WithLaws>(
    normal: N,
    tangential: Option<T>,
    w: W,
) -> W::Out {
    match tangential {
        Some(t) => w.call(normal, t, Off),
        None => w.call(normal, Off, Off),
    }
}

fn with_cohesion<N: NormalLaw, T: TangentialLaw, W: WithLaws>(
    normal: N,
    tangential: Option<T>,
    cohesion: Option<Capillary>,
    w: W,
) -> W::Out {
    match (tangential, cohesion) {
        (Some(t), Some(c)) => w.call(normal, t, c),
        (Some(t), None) => w.call(normal, t, Off),
        (None, Some(c)) => w.call(normal, Off, c),
        (None, None) => w.call(normal, Off, Off),
    }
}
