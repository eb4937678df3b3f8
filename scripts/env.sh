# shellcheck shell=bash
# Shared environment of the scripts in scripts/: sourced, never run.
# It only sets variables for the script that sources it (nothing is written to a profile).
#
# The MPI flavour: GRANMPI_MPI=mpich (the default) or GRANMPI_MPI=openmpi, Debian's two
# MPIs (packages mpich/libhdf5-mpich-dev, openmpi-bin/libhdf5-openmpi-dev). Unset, it is
# mpich when MPICH's compiler wrapper is installed, else openmpi when Open MPI's is. The
# flavour sets, for the script that sources this file:
#   HDF5_DIR          Debian's parallel HDF5 built against that MPI
#   MPICC             that MPI's compiler wrapper, which rsmpi's build probe asks for the
#                     MPI flags (plain `mpicc` is whatever Debian's alternatives point at:
#                     installing Open MPI switches it and `mpirun` to Open MPI)
#   GRANMPI_MPIRUN    that MPI's launcher (mpirun.mpich or mpirun.openmpi); the scripts and
#                     the tests launch with it, never with plain `mpirun`
#   CARGO_TARGET_DIR  unset for mpich (target/), target/openmpi for openmpi: rsmpi's build
#                     script does not rerun when MPICC changes, so the two builds must never
#                     share a target directory
# and, for openmpi, OMPI_MCA_rmaps_base_oversubscribe=1 (more ranks than cores, as the tests
# and 2-rank runs on small machines need) and, when running as root, Open MPI's consent to it
# (OMPI_ALLOW_RUN_AS_ROOT, OMPI_ALLOW_RUN_AS_ROOT_CONFIRM).

# Repository root (the parent of scripts/).
GRANMPI_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export GRANMPI_ROOT

if [[ -z "${GRANMPI_MPI:-}" ]]; then
    if ! command -v mpicc.mpich >/dev/null 2>&1 && command -v mpicc.openmpi >/dev/null 2>&1; then
        GRANMPI_MPI=openmpi
    else
        GRANMPI_MPI=mpich
    fi
fi
export GRANMPI_MPI

# Debian's paths are amd64's; on another architecture replace x86_64-linux-gnu by its
# multiarch triplet. Every `cargo build` / `cargo test` / `cargo install` of granmpi needs them.
case "$GRANMPI_MPI" in
    mpich)
        export HDF5_DIR=/usr/lib/x86_64-linux-gnu/hdf5/mpich
        export MPICC=mpicc.mpich
        export GRANMPI_MPIRUN=mpirun.mpich
        # back to the default target directory when a previous flavour set this file's one
        if [[ "${CARGO_TARGET_DIR:-}" == "$GRANMPI_ROOT/target/openmpi" ]]; then
            unset CARGO_TARGET_DIR
        fi
        ;;
    openmpi)
        export HDF5_DIR=/usr/lib/x86_64-linux-gnu/hdf5/openmpi
        export MPICC=mpicc.openmpi
        export GRANMPI_MPIRUN=mpirun.openmpi
        export CARGO_TARGET_DIR="$GRANMPI_ROOT/target/openmpi"
        export OMPI_MCA_rmaps_base_oversubscribe=1
        if [[ "$(id -u)" -eq 0 ]]; then
            export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
        fi
        ;;
    *)
        printf 'env.sh: error: GRANMPI_MPI=%s: expected mpich or openmpi\n' "$GRANMPI_MPI" >&2
        return 2
        ;;
esac
# rsmpi's probe tries these before MPICC: they would override the flavour
unset MPI_PKG_CONFIG CRAY_MPICH_DIR

# rustup's cargo, when the calling shell does not have it on PATH yet.
_granmpi_cargo_bin="${CARGO_HOME:-${HOME:-/root}/.cargo}/bin"
case ":${PATH:-}:" in
    *":${_granmpi_cargo_bin}:"*) ;;
    *) export PATH="${_granmpi_cargo_bin}${PATH:+:${PATH}}" ;;
esac
unset _granmpi_cargo_bin
