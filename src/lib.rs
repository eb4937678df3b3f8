//! granmpi: discrete-element simulation of dry and wet granular packings (molecular
//! dynamics now, contact dynamics later), distributed over MPI.
//!
//! Layers: `config` (input format) → `app` (builds a run) → `protocol` (stages) → `md`
//! (stepping, generic over the `laws`) on `particles`, `neighbor`, `walls`; `domain` hides
//! MPI behind a small interface; `io` writes and reads HDF5 and CSV; `analysis` computes
//! particle stresses.
#![warn(missing_docs)]

pub mod analysis;
pub mod app;
pub mod cd;
pub mod config;
pub mod domain;
pub mod exact;
pub mod exit;
pub mod geometry;
pub mod io;
pub mod laws;
pub mod md;
pub mod neighbor;
pub mod particles;
pub mod protocol;
pub mod system;
pub mod walls;
