//! Input/output: HDF5 state files, CSV packings, the log.

pub mod csv;
pub mod h5;
