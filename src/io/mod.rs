//! Input/output: HDF5 state files, CSV packings, the room a run's files need.

pub mod csv;
pub mod h5;
pub mod room;
