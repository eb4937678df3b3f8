//! Contact dynamics (physics.md §2): rigid spheres, Moreau–Jean time stepping, nonlinear
//! Gauss–Seidel over the contacts with the exact local Signorini–Coulomb solution.
//!
//! This is the solver core: the local problem (`local`) and the Gauss–Seidel sweep over a
//! contact list (`nlgs`), with their convergence criteria. The time stepping, walls, stages
//! and the distributed sweep build on it.

pub mod local;
pub mod nlgs;
