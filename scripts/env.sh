# shellcheck shell=bash
# Shared environment of the scripts in scripts/: sourced, never run.
# It only sets variables for the script that sources it (nothing is written to a profile).

# Repository root (the parent of scripts/).
GRANMPI_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export GRANMPI_ROOT

# Parallel HDF5 built against MPICH, as Debian's libhdf5-mpich-dev installs it
# (amd64; on another architecture replace x86_64-linux-gnu by its multiarch triplet).
# Every `cargo build` / `cargo test` / `cargo install` of granmpi needs it.
export HDF5_DIR=/usr/lib/x86_64-linux-gnu/hdf5/mpich

# rustup's cargo, when the calling shell does not have it on PATH yet.
_granmpi_cargo_bin="${CARGO_HOME:-${HOME:-/root}/.cargo}/bin"
case ":${PATH:-}:" in
    *":${_granmpi_cargo_bin}:"*) ;;
    *) export PATH="${_granmpi_cargo_bin}${PATH:+:${PATH}}" ;;
esac
unset _granmpi_cargo_bin

