#!/bin/bash
# SLURM job: strong and weak scaling of MD on one node (scripts/scaling does the same on a
# workstation). Strong: the reference packing inputs/bench/dense-8000.in (8000 spheres,
# periodic, 20,000 steps) on 1, 2, 4, ... ranks of one thread. Weak: 8000 spheres
# per rank (inputs/bench/weak-*.in, written by scripts/scaling --inputs: weak-1 on one
# rank, weak-2 on two). Prints, per
# run, the ranks, wall time, particle-steps per second and the parallel efficiency. Runs in
# results/scaling-slurm-<job id>/strong-n<N>/ and weak-n<N>/.
#
# Build first, on a login node, from the repository root, with the cluster's MPI and
# parallel HDF5 (load the same modules as below):
#   module load mpich hdf5/parallel          # example names: see `module avail`
#   export HDF5_DIR=<prefix of the parallel HDF5>   # the directory holding include/ and lib/
#   cargo build --release
#   bash scripts/scaling --inputs            # writes the weak-scaling inputs
# then submit from the repository root:  sbatch jobs/scaling.slurm
#
#SBATCH --job-name=granmpi-scaling
#SBATCH --nodes=1
#SBATCH --ntasks=16
#SBATCH --cpus-per-task=1
#SBATCH --time=02:00:00
#SBATCH --exclusive
#SBATCH --output=slurm-%x-%j.out
# Time limits (jobs/README.md, "Time limits"; the logic is in jobs/lib.sh): 300 s before the
# limit SLURM sends SIGUSR1 to this batch shell only (B:), and the shell sends one SIGUSR1 to
# srun, which forwards it to every task. Signalling the shell rather than the steps lets it
# stop between two runs too. The job then requeues itself (scontrol requeue: same id, so the
# same directory; --open-mode=append keeps every part in the output file), at most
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
# bin; job_dir: results/scaling-slurm-<job id>/ (the same after a requeue) or $GRANMPI_OUT; traps
job_init slurm scaling
max="${SLURM_NTASKS:-16}"

# loop seconds and particle count from a run's log
loop() { grep -E '^# stage [0-9]+ .* after [0-9]+ steps, ' "$1" | tail -n 1 | sed -E 's/.* after ([0-9]+) steps, ([0-9.eE+-]+) s: .*/\1 \2/'; }
count() { sed -nE 's/^# ([0-9]+) particles,.*/\1/p' "$1" | head -n 1; }

printf '%-6s %6s %10s %14s %10s\n' study ranks "loop s" "Mpart-st/s" efficiency
base=""
for n in 1 2 4 8 16; do
    ((n <= max)) || break
    out="$job_dir/strong-n$n"
    # --fresh: never --restart (an interrupted run starts over); a finished one is skipped
    job_run --fresh --console "$out/console.txt" "$out" inputs/bench/dense-8000.in -- srun --ntasks="$n" --cpus-per-task=1 --cpu-bind=cores "$bin" --threads 1
    read -r steps secs < <(loop "$out/log.txt")
    np=$(count "$out/log.txt")
    rate=$(awk -v a="$np" -v b="$steps" -v c="$secs" 'BEGIN { print a * b / c }')
    base="${base:-$rate}"
    awk -v n="$n" -v s="$secs" -v r="$rate" -v b="$base" 'BEGIN { printf "%-6s %6d %10.2f %14.2f %10.3f\n", "strong", n, s, r / 1e6, r / (b * n) }'
done
base=""
for n in 1 2 4 8 16; do
    ((n <= max)) || break
    input="inputs/bench/weak-$n.in"
    [[ -f "$input" ]] || { echo "($input missing: run scripts/scaling --inputs)"; continue; }
    out="$job_dir/weak-n$n"
    job_run --fresh --console "$out/console.txt" "$out" "$input" -- srun --ntasks="$n" --cpus-per-task=1 --cpu-bind=cores "$bin" --threads 1
    read -r steps secs < <(loop "$out/log.txt")
    np=$(count "$out/log.txt")
    rate=$(awk -v a="$np" -v b="$steps" -v c="$secs" 'BEGIN { print a * b / c }')
    base="${base:-$rate}"
    awk -v n="$n" -v s="$secs" -v r="$rate" -v b="$base" 'BEGIN { printf "%-6s %6d %10.2f %14.2f %10.3f\n", "weak", n, s, r / 1e6, r / (b * n) }'
done
echo "efficiency: rate / (rate on 1 rank x ranks); per-stage timers in $job_dir/*/log.txt"
