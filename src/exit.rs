//! The exit codes of `granmpi`, the same for every command; `main` ends with one.

/// Success.
pub const OK: i32 = 0;
/// Bad input (file, key or value).
pub const BAD_INPUT: i32 = 2;
/// The run failed (non-finite state, escaped particle).
pub const RUN_FAILED: i32 = 3;
/// An output file could not be written.
pub const IO: i32 = 4;
/// A signal (SIGTERM, SIGUSR1, SIGINT) stopped the run after writing a checkpoint:
/// continue with `--restart`.
pub const STOPPED: i32 = 5;
