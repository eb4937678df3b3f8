# shellcheck shell=bash
# jobs/lib.sh: what every job script in jobs/ shares. Sourced from the repository root
# (the scripts cd to the submit directory first), never run. jobs/README.md, "Time limits",
# says the same in prose.
#
#   job_init SCHED NAME
#       SCHED is slurm or pbs, NAME the script's stem (s5: jobs/s5.slurm). Sets
#       bin (target/release/granmpi, checked), job_dir (the job's directory, stable across
#       requeues: $GRANMPI_OUT, else results/NAME-SCHED-<job id>, "local" outside a
#       scheduler), job_id, job_requeues (how often this job was requeued so far) and
#       job_max (the cap), and sets the traps below. On PBS it also starts the timer that
#       signals this shell ahead of the walltime.
#   job_run [--fresh] [--console FILE] OUT INPUT -- COMMAND...
#       Runs `COMMAND... --out OUT INPUT [--restart OUT/checkpoint.h5]` (COMMAND: the
#       launcher, granmpi and its options) and returns only when the run is done
#       (OUT/final.h5 exists: then it does not run again). It continues from
#       OUT/checkpoint.h5 when there is one, unless --fresh (benchmarks: a resumed run would
#       time only its second part, so an interrupted one starts over). On exit 5 (stopped by
#       a signal, checkpoint written) it requeues the job and ends the script; on any other
#       failure it ends the script with that status. --console FILE: the run's output goes
#       to FILE instead of the job's output, and job_run says nothing when all goes well
#       (a series prints its own table).
#
# The signal. The scheduler signals this shell, not the MPI processes: SLURM with
# `#SBATCH --signal=B:USR1@300`, PBS with the timer started here (PBS itself only sends
# SIGTERM at the walltime, and SIGKILL a few seconds later: the queue's kill_delay). The
# shell then sends one SIGUSR1 to the launcher, which passes it to every rank (srun forwards
# the signals it gets to all tasks, on every node; MPICH's mpiexec and Open MPI's mpirun
# forward SIGUSR1 to their processes). Why the shell and not the steps directly
# (`--signal=USR1@300`): the shell then knows the deadline has come. It can stop before
# starting the next run of a series (scaling, bench), it can tell the deadline (USR1:
# requeue) from a cancel or the hard limit (SIGTERM: no requeue), and SLURM and PBS share
# this one code path. The price: bash runs a trap only once its foreground command ends,
# so the launcher runs in the background and the shell waits for it (job_run does).
#
# The requeue. SLURM: `scontrol requeue $SLURM_JOB_ID` (the script has
# `#SBATCH --requeue`): the job keeps its id (so its directory), its options and its output
# file (`--open-mode=append` keeps the earlier parts in it), and SLURM counts the requeues
# in SLURM_RESTART_COUNT. PBS has no user requeue (qrerun needs an operator): the job
# submits the same script again with `qsub -v GRANMPI_OUT=<dir>,GRANMPI_REQUEUES=<n>`
# (and the select, place, walltime and account `qstat -f` reports for this job).
#
# The cap: at most GRANMPI_MAX_REQUEUES requeues (default 10) per job, counted by the
# scheduler (SLURM_RESTART_COUNT) or by the chain of PBS jobs (GRANMPI_REQUEUES), so that a
# run that keeps stopping cannot requeue forever. A new submission starts counting at 0.
#
# Variables read (sbatch --export=ALL,NAME=VALUE / qsub -v NAME=VALUE):
#   GRANMPI_OUT             the job's directory (to continue an earlier job's run)
#   GRANMPI_MAX_REQUEUES    the cap (default 10)
#   GRANMPI_SIGNAL_MARGIN   PBS: seconds before the walltime the run is told to stop (300)
#   GRANMPI_WALLTIME        PBS: the walltime ([[h:]m:]s); unset, the first of PBS_WALLTIME
#                           (Torque), `qstat -f` and the script's #PBS line that gives it
#   GRANMPI_REQUEUES        PBS: set by the job that resubmitted this one
#   GRANMPI_BIN             the granmpi binary (default target/release/granmpi)

job_stop=""        # the first signal this shell got: USR1 (deadline), or TERM/INT (stop)
_job_pid=""        # the running launcher
_job_forwarded=0   # whether it got its SIGUSR1 already
_job_ntraps=0      # signals trapped so far
_job_fresh=0       # the running series is of timing runs (job_run --fresh)
_job_timer_pid=""
_job_qstat=""

_job_say() { printf 'job: %s\n' "$*"; }
_job_die() {
    local rc=$1
    shift
    printf 'job: error: %s\n' "$*" >&2
    exit "$rc"
}

# a line of the history kept in the job's directory
_job_note() { printf '%(%F %T)T %s job %s, part %d: %s\n' -1 "$job_sched" "${job_id:-local}" "$((job_requeues + 1))" "$*" >>"$job_dir/job-history.txt" || true; }

job_init() {
    job_sched=$1
    local name=$2
    case "$job_sched" in
        slurm)
            job_id="${SLURM_JOB_ID:-}"
            job_requeues="${SLURM_RESTART_COUNT:-0}"
            ;;
        pbs)
            job_id="${PBS_JOBID:-}"
            job_requeues="${GRANMPI_REQUEUES:-0}"
            ;;
        *) _job_die 1 "job_init: scheduler $job_sched: expected slurm or pbs" ;;
    esac
    job_script="jobs/$name.$job_sched"
    job_dir="${GRANMPI_OUT:-results/$name-$job_sched-${job_id:-local}}"
    job_max="${GRANMPI_MAX_REQUEUES:-10}"
    [[ "$job_requeues" =~ ^[0-9]+$ ]] || job_requeues=0
    [[ "$job_max" =~ ^[0-9]+$ ]] || _job_die 2 "GRANMPI_MAX_REQUEUES=$job_max: expected a number"
    bin="${GRANMPI_BIN:-target/release/granmpi}"
    [[ -x "$bin" ]] || _job_die 1 "$bin not found: build it first with cargo build --release"
    mkdir -p "$job_dir"

    trap '_job_signal USR1' USR1
    trap '_job_signal TERM' TERM
    trap '_job_signal INT' INT
    trap _job_cleanup EXIT
    if [[ -n "$job_id" ]]; then
        _job_say "$job_sched job $job_id, directory $job_dir/, requeues so far: $job_requeues (at most $job_max)"
    else
        _job_say "not under $job_sched: directory $job_dir/ (stopped runs are not requeued: run the script again to continue)"
    fi
    if [[ "$job_sched" == pbs && -n "$job_id" ]]; then
        _job_timer
    fi
}

_job_cleanup() {
    if [[ -n "$_job_timer_pid" ]]; then
        kill "$_job_timer_pid" 2>/dev/null || true
    fi
}

# The trap: remember the signal, pass one SIGTERM to the running launcher (granmpi takes
# SIGTERM, SIGUSR1 and SIGINT alike: checkpoint and stop; SIGTERM is the one every launcher
# forwards and reports faithfully: MPICH's mpiexec, sent SIGUSR1, forwards it but exits 0
# whatever the ranks' status). A TERM or INT after a USR1 still means "stop, do not requeue"
# (the job is being cancelled).
_job_signal() {
    _job_ntraps=$((_job_ntraps + 1))
    case "$1" in
        USR1) job_stop="${job_stop:-USR1}" ;;
        *) job_stop=$1 ;;
    esac
    if [[ -z "$_job_pid" ]]; then
        _job_say "SIG$1 received (no run going on)"
    elif ((_job_forwarded == 0)); then
        _job_say "SIG$1 received: SIGTERM to the run (pid $_job_pid): checkpoint and stop"
        _job_forwarded=1
        kill -TERM "$_job_pid" 2>/dev/null || true
    else
        _job_say "SIG$1 received (the run has been asked to stop already)"
    fi
}

# PBS: SIGUSR1 to this shell GRANMPI_SIGNAL_MARGIN seconds before the walltime.
_job_timer() {
    local wall margin="${GRANMPI_SIGNAL_MARGIN:-300}" delay
    [[ -n "${GRANMPI_WALLTIME:-}${PBS_WALLTIME:-}" ]] || _job_qstat_load
    if ! wall=$(_job_walltime); then
        _job_say "walltime unknown (set GRANMPI_WALLTIME): no signal ahead of it, only PBS's SIGTERM at the walltime (no requeue then)"
        return 0
    fi
    delay=$((wall - margin - SECONDS))
    if ((delay <= 0)); then
        _job_say "walltime ${wall} s is shorter than the margin GRANMPI_SIGNAL_MARGIN=$margin s: no signal ahead of it"
        return 0
    fi
    _job_say "the run will be asked to stop in $delay s (walltime $wall s, margin $margin s)"
    # shellcheck disable=SC2016 # $s is the subshell's, expanded when the trap runs
    (
        trap 'kill "$s" 2>/dev/null; exit 0' TERM
        sleep "$delay" &
        s=$!
        wait "$s" && kill -USR1 "$$"
    ) &
    _job_timer_pid=$!
}

_job_qstat_load() { # `qstat -f` of this job, asked once (not from a $(...): it caches)
    if [[ -z "$_job_qstat" ]]; then
        _job_qstat=$(qstat -f "$job_id" 2>/dev/null) || _job_qstat=" "
    fi
}
_job_attr() { # an attribute of `qstat -f` for this job (one line), empty when unknown
    _job_qstat_load
    sed -n "s/^ *$1 = //p" <<<"$_job_qstat" | head -n 1
}

_job_seconds() { # [[h:]m:]s -> seconds
    local IFS=: parts p s=0
    read -ra parts <<<"$1"
    ((${#parts[@]} > 0)) || return 1
    for p in "${parts[@]}"; do
        [[ "$p" =~ ^[0-9]+$ ]] || return 1
        s=$((s * 60 + 10#$p))
    done
    echo "$s"
}

_job_walltime() {
    local w="${GRANMPI_WALLTIME:-${PBS_WALLTIME:-}}"
    [[ -n "$w" ]] || w=$(_job_attr Resource_List.walltime)
    [[ -n "$w" ]] || w=$(sed -nE 's/^#PBS +-l +walltime=([0-9:]+).*/\1/p' "$job_script" 2>/dev/null | head -n 1)
    [[ -n "$w" ]] && _job_seconds "$w"
}

# Wait for the launcher. A trapped signal cuts `wait` short (status > 128) while the run is
# still writing its checkpoint: then wait again, for its own status (bash keeps the status
# of a background process that ended while the trap ran).
_job_wait() {
    local rc n
    while :; do
        n=$_job_ntraps
        wait "$_job_pid" && rc=0 || rc=$?
        if ((rc > 128 && _job_ntraps != n)); then
            continue
        fi
        break
    done
    _job_rc=$rc
}

job_run() {
    local fresh=0 console=""
    while (($# > 0)); do
        case "$1" in
            --fresh) fresh=1 && shift ;;
            --console) console=$2 && shift 2 ;;
            *) break ;;
        esac
    done
    local out=$1 input=$2
    _job_fresh=$fresh
    shift 2
    [[ "${1:-}" == -- ]] && shift
    (($# > 0)) || _job_die 1 "job_run: no command"
    local ck="$out/checkpoint.h5"

    local say=_job_say
    [[ -z "$console" ]] || say=:
    if [[ -f "$out/final.h5" ]]; then
        $say "$out/final.h5 exists: $input is done, not run again"
        return 0
    fi
    [[ -d "$out" ]] || mkdir -p "$out"
    if [[ -n "$job_stop" ]]; then
        # the signal came between two runs: do not start one
        _job_stopped "$out" "$input" "SIG$job_stop came before the run started"
    fi
    local args=(--out "$out" "$input")
    if ((fresh == 0)) && [[ -f "$ck" ]]; then
        args+=(--restart "$ck")
        _job_say "continuing $input from $ck"
    elif [[ -f "$ck" ]]; then
        _job_say "starting $input over in $out/ (a timing run is not resumed)"
    else
        $say "starting $input"
    fi

    local start=$SECONDS
    _job_forwarded=0
    if [[ -n "$console" ]]; then
        "$@" "${args[@]}" >"$console" 2>&1 &
    else
        "$@" "${args[@]}" &
    fi
    _job_pid=$!
    if [[ -n "$job_stop" ]] && ((_job_forwarded == 0)); then
        # a signal that came while the run was being started
        _job_forwarded=1
        kill -TERM "$_job_pid" 2>/dev/null || true
    fi
    _job_wait
    _job_pid=""
    local rc=$_job_rc
    # Launchers that do not pass on the ranks' status after a signal (Open MPI's mpirun
    # reports a job it sent SIGTERM as 1, MPICH's mpiexec one it sent SIGUSR1 as 0): the
    # log's last line says granmpi stopped with its checkpoint written.
    if ((rc != 5)) && [[ ! -f "$out/final.h5" && -f "$ck" && -f "$out/log.txt" ]] &&
        tail -n 1 "$out/log.txt" | grep -q '^# stopped by '; then
        _job_say "$input: the launcher said $rc, granmpi's log says it stopped with its checkpoint: taken as 5"
        rc=5
    fi
    if ((rc == 0)); then
        $say "$input: done after $((SECONDS - start)) s"
    else
        _job_say "$input: exit $rc after $((SECONDS - start)) s${console:+ (its output: $console)}"
    fi

    case "$rc" in
        0)
            [[ -f "$out/final.h5" ]] || _job_die 3 "exit 0 but no $out/final.h5"
            _job_note "$input done"
            return 0
            ;;
        5)
            [[ -f "$ck" ]] || { _job_note "$input: exit 5 without a checkpoint"; _job_die 5 "exit 5 but no $ck: not requeued"; }
            _job_stopped "$out" "$input" "stopped by a signal, checkpoint written"
            ;;
        2) _job_note "$input: exit 2" && _job_die 2 "bad input or launcher (exit 2): not requeued" ;;
        3) _job_note "$input: exit 3" && _job_die 3 "the run failed (exit 3, the state is in $out/last_good.h5): not requeued" ;;
        4) _job_note "$input: exit 4" && _job_die 4 "output error (exit 4): not requeued" ;;
        *) _job_note "$input: exit $rc" && _job_die "$rc" "exit $rc (not one of granmpi's: the launcher failed, or a rank was killed): not requeued" ;;
    esac
}

# The run stopped with its checkpoint written (or the deadline came between runs): requeue
# the job unless it is being stopped, is not under a scheduler, or has reached the cap.
_job_stopped() {
    local out=$1 input=$2 why=$3 again
    local by_hand="continue by hand: $bin --out $out $input --restart $out/checkpoint.h5 (under the launcher), or submit again with the same directory: "
    ((_job_fresh == 0)) || by_hand="to continue, submit again with the same directory (the finished runs are kept): "
    case "$job_sched" in
        slurm) again="sbatch --export=ALL,GRANMPI_OUT=$job_dir $job_script" ;;
        pbs) again="qsub -v GRANMPI_OUT=$job_dir $job_script" ;;
    esac
    if [[ "$job_stop" == TERM || "$job_stop" == INT ]]; then
        _job_note "$input: $why; SIG$job_stop: not requeued"
        _job_say "$why; SIG$job_stop (a cancel, or the hard limit): not requeued; $by_hand$again"
        exit 5
    fi
    if [[ -z "$job_id" ]]; then
        _job_note "$input: $why"
        _job_say "$why; not under $job_sched: run the script again to continue"
        exit 5
    fi
    if ((job_requeues >= job_max)); then
        _job_note "$input: $why; the cap ($job_max requeues) is reached: not requeued"
        _job_say "$why; requeued $job_requeues times already (GRANMPI_MAX_REQUEUES=$job_max): not requeued; $by_hand$again"
        exit 5
    fi
    trap - USR1 TERM INT
    case "$job_sched" in
        slurm)
            _job_say "$why: scontrol requeue $job_id (requeue $((job_requeues + 1)) of at most $job_max)"
            if ! scontrol requeue "$job_id"; then
                _job_note "$input: $why; scontrol requeue failed"
                _job_die 5 "scontrol requeue failed; $by_hand$again"
            fi
            ;;
        pbs)
            [[ "$job_dir" != *,* ]] || _job_die 5 "the directory $job_dir has a comma, which qsub -v cannot pass; $by_hand"
            local vars="GRANMPI_OUT=$job_dir,GRANMPI_REQUEUES=$((job_requeues + 1))" v r val res=()
            _job_qstat_load
            for v in GRANMPI_THREADS GRANMPI_MAX_REQUEUES GRANMPI_SIGNAL_MARGIN GRANMPI_WALLTIME; do
                [[ -z "${!v:-}" || "${!v}" == *,* ]] || vars+=",$v=${!v}"
            done
            for r in select place walltime; do
                val=$(_job_attr "Resource_List.$r")
                [[ -z "$val" ]] || res+=(-l "$r=$val")
            done
            val=$(_job_attr Account_Name)
            [[ -z "$val" ]] || res+=(-A "$val")
            _job_say "$why: qsub ${res[*]:+${res[*]} }-v $vars $job_script (requeue $((job_requeues + 1)) of at most $job_max)"
            if ! qsub "${res[@]}" -v "$vars" "$job_script"; then
                _job_note "$input: $why; qsub failed"
                _job_die 5 "qsub failed; $by_hand$again"
            fi
            ;;
    esac
    _job_note "$input: $why; requeued ($((job_requeues + 1)) of at most $job_max)"
    exit 0
}
