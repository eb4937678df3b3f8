#!/bin/bash
# SLURM job: sample S7: wet frictional spheres, 8000, S6 then compaction at 100 Pa (MD),
# inputs/s7.in, on one node: 4 MPI tasks (domains) x 2 rayon threads each.
#
# Build first, on a login node, from the repository root, with the cluster's MPI and
# parallel HDF5 (load the same modules as below):
#   module load mpich hdf5/parallel          # example names: see `module avail`
#   export HDF5_DIR=<prefix of the parallel HDF5>   # the directory holding include/ and lib/
#   cargo build --release
# then submit from the repository root:  sbatch jobs/s7.slurm
# Change the layout with sbatch options, e.g. `sbatch --ntasks=8 --cpus-per-task=1 jobs/s7.slurm`.
# The results do not depend on the layout (bit for bit): see docs/parallel.md.
#
#SBATCH --job-name=granmpi-s7
#SBATCH --nodes=1
#SBATCH --ntasks=4
#SBATCH --cpus-per-task=2
#SBATCH --time=04:00:00
#SBATCH --output=slurm-%x-%j.out
# Time limits (jobs/README.md, "Time limits"; the logic is in jobs/lib.sh): 300 s before the
# limit SLURM sends SIGUSR1 to this batch shell only (B:), and the shell sends one SIGUSR1 to
# srun, which forwards it to every task: each rank gets it once. Signalling the shell rather
# than the steps (--signal=USR1@300) lets it tell the deadline from a cancel (SIGTERM: no
# requeue) and stop a series between two runs. The ranks write checkpoint.h5 and exit 5; the
# job requeues itself (scontrol requeue: it keeps its id, so its directory, and its options;
# --open-mode=append keeps every part in the output file), at most GRANMPI_MAX_REQUEUES (10)
# times, and the next part continues with --restart.
#SBATCH --signal=B:USR1@300
#SBATCH --requeue
#SBATCH --open-mode=append
set -euo pipefail

# module load mpich hdf5/parallel          # example: the modules granmpi was built with

cd "${SLURM_SUBMIT_DIR:-.}"
[[ -f jobs/lib.sh ]] || { echo "error: jobs/lib.sh not found: submit from the repository root" >&2; exit 1; }
# shellcheck source=jobs/lib.sh
source jobs/lib.sh
# bin; job_dir: results/s7-slurm-<job id>/ (the same after a requeue) or $GRANMPI_OUT; traps
job_init slurm s7
out="$job_dir"

tasks="${SLURM_NTASKS:-4}"
threads="${SLURM_CPUS_PER_TASK:-1}"
echo "granmpi s7: $("$bin" --version), $tasks tasks x $threads threads on $(hostname), out $out/"

# srun does not inherit --cpus-per-task from sbatch on recent SLURM: pass it again.
# Use the PMI your MPI expects (MPICH: --mpi=pmi2; Open MPI: --mpi=pmix); a mismatch is
# detected and refused by granmpi.
# Start, or continue from $out/checkpoint.h5; returns once $out/final.h5 is there (at once
# when it was already), requeues the job on exit 5, ends the script on any other failure.
job_run "$out" inputs/s7.in -- srun --ntasks="$tasks" --cpus-per-task="$threads" --cpu-bind=cores \
    "$bin" --threads "$threads"
echo "results in $out/ (final.h5, stage-<k>.h5, log.txt)"
# the statistics and figures (serial, a fraction of a second), once the run is done: docs/analysis.md
"$bin" analyze "$out/stage-3.h5" "$out/final.h5" --labels S6,S7 --out "$out/analysis"
