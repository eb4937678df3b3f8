#!/bin/bash
# SLURM job: sample S5: dry frictional spheres, 8000, isotropic compaction at 100 Pa (MD),
# inputs/s5.in, on one node: 4 MPI tasks (domains) x 2 rayon threads each.
#
# Build first, on a login node, from the repository root, with the cluster's MPI and
# parallel HDF5 (load the same modules as below):
#   module load mpich hdf5/parallel          # example names: see `module avail`
#   export HDF5_DIR=<prefix of the parallel HDF5>   # the directory holding include/ and lib/
#   cargo build --release
# then submit from the repository root:  sbatch jobs/s5.slurm
# Change the layout with sbatch options, e.g. `sbatch --ntasks=8 --cpus-per-task=1 jobs/s5.slurm`.
# The results do not depend on the layout (bit for bit): see docs/parallel.md.
#
#SBATCH --job-name=granmpi-s5
#SBATCH --nodes=1
#SBATCH --ntasks=4
#SBATCH --cpus-per-task=2
#SBATCH --time=04:00:00
#SBATCH --output=slurm-%x-%j.out
set -euo pipefail

# module load mpich hdf5/parallel          # example: the modules granmpi was built with

cd "${SLURM_SUBMIT_DIR:-.}"
bin=target/release/granmpi
[[ -x "$bin" ]] || { echo "error: $bin not found: build it first with cargo build --release" >&2; exit 1; }

tasks="${SLURM_NTASKS:-4}"
threads="${SLURM_CPUS_PER_TASK:-1}"
out="results/s5-slurm-${SLURM_JOB_ID:-local}"
echo "granmpi s5: $("$bin" --version), $tasks tasks x $threads threads on $(hostname), out $out/"

# srun does not inherit --cpus-per-task from sbatch on recent SLURM: pass it again.
# Use the PMI your MPI expects (MPICH: --mpi=pmi2; Open MPI: --mpi=pmix); a mismatch is
# detected and refused by granmpi.
start=$(date +%s)
srun --ntasks="$tasks" --cpus-per-task="$threads" --cpu-bind=cores \
    "$bin" --threads "$threads" --out "$out" inputs/s5.in
echo "whole run: $(($(date +%s) - start)) s; results in $out/ (final.h5, stage-<k>.h5, log.txt)"
# the statistics and figures (serial, a fraction of a second): docs/analysis.md
"$bin" analyze "$out/final.h5" --labels S5 --out "$out/analysis"
