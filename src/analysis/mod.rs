//! Analysis of states: particle stresses now; force statistics and percolation later.

pub mod stress;
