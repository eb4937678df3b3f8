//! Contact dynamics (physics.md §2): rigid spheres, Moreau–Jean time stepping, nonlinear
//! Gauss–Seidel over the contacts with the exact local Signorini–Coulomb solution.
//!
//! The solver core: the local problem (`local`), the Gauss–Seidel sweep over a contact list
//! (`nlgs`) with its convergence criteria, the Moreau–Jean stepping of spheres in a box with
//! fixed or stress-controlled walls on one rank (`step`), and the state in the HDF5 schema
//! (`output`). The stages, `method = "cd"` inputs and the distributed sweep build on it.

pub mod checkpoint;
pub mod contact;
pub mod local;
pub mod nlgs;
pub mod output;
pub mod step;
