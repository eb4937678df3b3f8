//! What both methods share of a running system: the global statistics of a state, in the
//! same terms for MD and CD (the log's columns, the stages' equilibrium tests, the stage
//! reports), and the errors that end a step.

use crate::particles::V3;

/// Global statistics of the current state.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Stats {
    /// Number of particles.
    pub n: u64,
    /// Touching particle pairs.
    pub pair_contacts: u64,
    /// Touching wall contacts.
    pub wall_contacts: u64,
    /// Kinetic energy (translation and rotation), J.
    pub ke: f64,
    /// Translational kinetic energy, J.
    pub ke_trans: f64,
    /// Elastic energy, J.
    pub elastic: f64,
    /// Mean |net force| over particles / mean |contact force| over contacts.
    pub unbalanced: f64,
    /// Coordination number 2 Nc / N.
    pub coordination: f64,
    /// Solid fraction.
    pub solid_fraction: f64,
    /// Mean active-wall stress, Pa.
    pub wall_pressure: f64,
    /// Mean stress Σ V_i p_i / V from the contact virial, wall contacts included, Pa.
    pub virial_pressure: f64,
    /// Bonds (interacting pairs: contacts and liquid bridges) with a compressive normal
    /// force (cohesion on; 0 otherwise).
    pub bonds_compressive: u64,
    /// Bonds with a tensile normal force.
    pub bonds_tensile: u64,
    /// Liquid on the pairs (bridges, and broken bridges not yet collected), quanta.
    pub liquid_bridges: u64,
    /// Liquid held by the particles (not in a bridge), quanta.
    pub liquid_held: u64,
    /// Volume of a quantum, m³.
    pub quantum: f64,
}

impl Stats {
    /// Bond coordination (compressive, tensile): bonds per particle, 2 N_b / N each.
    pub fn bond_coordination(&self) -> (f64, f64) {
        let n = self.n.max(1) as f64;
        (
            2.0 * self.bonds_compressive as f64 / n,
            2.0 * self.bonds_tensile as f64 / n,
        )
    }

    /// Total liquid (bridges plus held), m³.
    pub fn liquid_volume(&self) -> f64 {
        (self.liquid_bridges + self.liquid_held) as f64 * self.quantum
    }

    /// Translational kinetic over elastic energy (infinite with no stored energy). Rotation
    /// is left out: a rattler spinning without contacts keeps its energy forever (no rolling
    /// resistance), yet does not disturb the statics.
    pub fn ke_ratio(&self) -> f64 {
        if self.elastic > 0.0 {
            self.ke_trans / self.elastic
        } else if self.ke_trans == 0.0 {
            0.0
        } else {
            f64::INFINITY
        }
    }
}

/// A run-ending condition found during a step.
#[derive(Debug, Clone, PartialEq)]
pub enum StepError {
    /// A particle's state became non-finite.
    NonFinite {
        /// Particle id.
        id: u64,
        /// Step.
        step: u64,
        /// Its position.
        position: V3,
    },
    /// A particle's centre crossed a wall.
    Escaped {
        /// Particle id.
        id: u64,
        /// Step.
        step: u64,
        /// Its position.
        position: V3,
        /// Wall index.
        wall: usize,
    },
    /// The neighbour grid could not be built.
    Grid(String),
    /// The contact-dynamics solver's residual is not finite.
    Solver {
        /// Step.
        step: u64,
    },
    /// Another rank stopped the run (it reports why).
    Remote,
}

impl std::fmt::Display for StepError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StepError::NonFinite { id, step, position } => write!(
                f,
                "particle {id} has a non-finite force or velocity at step {step} (position {:?}); the time step may be too large for the contact stiffness",
                position.as_slice()
            ),
            StepError::Escaped { id, step, position, wall } => write!(
                f,
                "particle {id} escaped through wall {wall} ({}) at step {step}, position {:?}",
                ["x lo", "x hi", "y lo", "y hi", "z lo", "z hi"][*wall],
                position.as_slice()
            ),
            StepError::Grid(m) => write!(f, "{m}"),
            StepError::Solver { step } => {
                write!(f, "step {step}: the solver's residual is not finite")
            }
            StepError::Remote => write!(f, "another rank stopped the run (its message says why)"),
        }
    }
}

/// Declares the state of an engine apart from the engine, as rapier keeps its sets apart
/// from its pipeline: `engine_state!(impl[generics] Engine => State<..> { fields })` defines
/// `State`, the engine's fields that make up its state (particles, box, walls, clock,
/// contact histories and what the state file reads of them), with the engine's
/// `save_state` (a copy), `save_state_into` (a copy into a state's memory) and
/// `swap_state`. The rest of an engine (neighbour grid, scratch buffers, timers, settings)
/// is not copied: a last-good snapshot is the state only.
macro_rules! engine_state {
    (
        $(#[$doc:meta])*
        impl[$($g:tt)*] $engine:ty => $name:ident $(<$($p:ident),*>)? $(where [$($w:tt)*])? {
            $($(#[$fdoc:meta])* $f:ident: $ty:ty,)*
        }
    ) => {
        $(#[$doc])*
        #[derive(Debug, Clone)]
        pub struct $name $(<$($p),*>)? $(where $($w)*)? {
            $($(#[$fdoc])* pub $f: $ty,)*
        }

        impl<$($g)*> $engine {
            /// A copy of the state.
            pub fn save_state(&self) -> $name $(<$($p),*>)? {
                $name { $($f: self.$f.clone(),)* }
            }

            /// Copies the state into `s`, in its memory.
            pub fn save_state_into(&self, s: &mut $name $(<$($p),*>)?) {
                $(s.$f.clone_from(&self.$f);)*
            }

            /// Exchanges the engine's state with `s`.
            pub fn swap_state(&mut self, s: &mut $name $(<$($p),*>)?) {
                $(std::mem::swap(&mut self.$f, &mut s.$f);)*
            }
        }
    };
}
pub(crate) use engine_state;
