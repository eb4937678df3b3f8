#!/bin/bash
# SLURM job: the paper-size dry sample S5 (inputs/s5.in, 8000 spheres, MD) on one node,
# one MPI task with --cpus-per-task rayon threads.
#
# Build first, on a login node, from the repository root, with the cluster's MPI and
# parallel HDF5 (the same modules as below):
#   module load mpich hdf5/parallel          # example names: see `module avail`
#   export HDF5_DIR=<prefix of the parallel HDF5>   # the directory holding include/ and lib/
#                                                   # e.g. $HDF5_ROOT or $HDF5_DIR set by the module,
#                                                   # or the parent of the bin/ holding h5pcc
#   cargo build --release
# then submit from the repository root:  sbatch jobs/s5.slurm
#
# One task only: this version refuses more than one MPI rank (domain decomposition comes
# later). On the cluster the launcher is srun; on a Debian workstation it is mpirun.mpich
# (see scripts/demo), the launcher of the MPICH granmpi is built against there.
#
#SBATCH --job-name=granmpi-s5
#SBATCH --nodes=1
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=8
#SBATCH --time=04:00:00
#SBATCH --output=slurm-%x-%j.out
set -euo pipefail

# module load mpich hdf5/parallel          # example: the modules granmpi was built with
# export HDF5_DIR=/path/to/parallel/hdf5   # only needed to build, not to run

cd "${SLURM_SUBMIT_DIR:-.}"
bin=target/release/granmpi
[[ -x "$bin" ]] || { echo "error: $bin not found: build it first with cargo build --release" >&2; exit 1; }

threads="${SLURM_CPUS_PER_TASK:-1}"
out="results/s5-slurm-${SLURM_JOB_ID:-local}"
echo "granmpi S5: $("$bin" --version), 1 task x $threads threads on $(hostname), out $out/"

# srun does not inherit --cpus-per-task from sbatch on recent SLURM: pass it again.
start=$(date +%s)
srun --ntasks=1 --cpus-per-task="$threads" "$bin" --threads "$threads" --out "$out" inputs/s5.in
echo "whole run: $(($(date +%s) - start)) s; results in $out/ (final.h5, stage-<k>.h5, log.txt)"
