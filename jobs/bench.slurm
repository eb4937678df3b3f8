#!/bin/bash
# SLURM job: the reference MD benchmark inputs/bench/dense-8000.in (8000 spheres, periodic,
# 20,000 steps) on one node, one MPI task, at 1, 2, 4 and 8 rayon threads. Prints the
# stepping-loop time and particle-steps per second of each (see docs/performance.md;
# scripts/bench does the same on a Debian workstation). Runs in results/bench-slurm-<job id>/t<N>/.
#
# Build first, on a login node, from the repository root, with the cluster's MPI and
# parallel HDF5 (the same modules as below):
#   module load mpich hdf5/parallel          # example names: see `module avail`
#   export HDF5_DIR=<prefix of the parallel HDF5>   # the directory holding include/ and lib/
#                                                   # e.g. $HDF5_ROOT or $HDF5_DIR set by the module,
#                                                   # or the parent of the bin/ holding h5pcc
#   cargo build --release
# then submit from the repository root:  sbatch jobs/bench.slurm
#
# On the cluster the launcher is srun; on a Debian workstation it is mpirun.mpich.
#
#SBATCH --job-name=granmpi-bench
#SBATCH --nodes=1
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=8
#SBATCH --time=01:00:00
#SBATCH --output=slurm-%x-%j.out
# For stable timings, ask for the whole node:
##SBATCH --exclusive
# Time limits (jobs/README.md, "Time limits"; the logic is in jobs/lib.sh): 300 s before the
# limit SLURM sends SIGUSR1 to this batch shell only (B:), and the shell sends one SIGUSR1 to
# srun, which forwards it to the task. Signalling the shell rather than the step lets it stop
# between two runs too. The job then requeues itself (scontrol requeue: same id, so the same
# directory; --open-mode=append keeps every part in the output file), at most
# GRANMPI_MAX_REQUEUES (10) times. The next part skips the runs that finished (their logs
# give their rows) and starts the interrupted one over: a timing is not resumed.
#SBATCH --signal=B:USR1@300
#SBATCH --requeue
#SBATCH --open-mode=append
set -euo pipefail

# module load mpich hdf5/parallel          # example: the modules granmpi was built with

cd "${SLURM_SUBMIT_DIR:-.}"
[[ -f jobs/lib.sh ]] || { echo "error: jobs/lib.sh not found: submit from the repository root" >&2; exit 1; }
# shellcheck source=jobs/lib.sh
source jobs/lib.sh
# bin; job_dir: results/bench-slurm-<job id>/ (the same after a requeue) or $GRANMPI_OUT; traps
job_init slurm bench
input=inputs/bench/dense-8000.in
cpus="${SLURM_CPUS_PER_TASK:-8}"
echo "granmpi bench: $("$bin" --version), $input on $(hostname), $cpus CPUs for the task"

rows=()
for t in 1 2 4 8; do
    if ((t > cpus)); then
        echo "skipping --threads $t: only $cpus CPUs per task"
        continue
    fi
    out="$job_dir/t$t"
    # srun does not inherit --cpus-per-task from sbatch on recent SLURM: pass it again.
    # --fresh: never --restart (an interrupted run starts over); a finished one is skipped.
    job_run --fresh --console "$out/console.txt" "$out" "$input" -- \
        srun --ntasks=1 --cpus-per-task="$cpus" "$bin" --threads "$t"
    # closing line of the run stage: # stage 1 "bench" done after N steps, X s: ... virial pressure P Pa, z Z
    line=$(grep -E '^# stage [0-9]+ "bench" [a-z]+ after [0-9]+ steps, ' "$out/log.txt" | tail -n 1)
    n=$(sed -nE 's/^# ([0-9]+) particles,.*/\1/p' "$out/log.txt" | head -n 1)
    rows+=("$(sed -E 's/.* after ([0-9]+) steps, ([0-9.eE+-]+) s: .*virial pressure ([^ ]+) Pa, z ([^ ,]+).*/\1 \2 \3 \4/' <<<"$line" |
        awk -v t="$t" -v n="${n:-8000}" '{ printf "%7d %12.2f %14.2f %8.4f %16.2f", t, $2, n * $1 / $2 / 1e6, $4, $3 }')")
done

printf '%7s %12s %14s %8s %16s\n' threads "loop s" "Mpart-steps/s" z "virial p (Pa)"
printf '%s\n' "${rows[@]}"
echo "reference (same workload, LAMMPS): 1 core 7.75 Mpart-steps/s, 2 MPI ranks 14.8 Mpart-steps/s"
echo "expected physics: z 4.927, mean stress (virial pressure) 148.49 Pa"
