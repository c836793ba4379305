#!/usr/bin/env bash
# A one-node SLURM cluster on 127.0.0.1 for trying `capflow sweep --slurm` and for its test
# (Debian 12: `apt-get install --no-install-recommends slurm-wlm munge`). Everything — munge
# key and socket, slurm.conf, state, spool, logs, pid files — lives under one scratch
# directory, on free ports, so it neither needs nor touches a system-wide SLURM or munge.
#
#   scripts/slurm_cluster.sh start DIR    # start munged, slurmctld, slurmd; wait for the node
#   scripts/slurm_cluster.sh stop DIR     # cancel its jobs, stop the daemons by their pid files
#   export SLURM_CONF=DIR/slurm.conf      # then sbatch, squeue, sinfo use this cluster
#
# `start` prints the SLURM_CONF line; on any failure it stops what it started and prints the
# daemons' logs. The partition is `debug` (default), one node with the machine's CPUs. No
# accounting database: accounts are not enforced, so any `--account` is accepted (the test's
# `account = "capflow-test"` reaches the job as SLURM_JOB_ACCOUNT). MpiDefault=none, as on many
# centres: Open MPI's ranks need `srun --mpi=pmix` (`[slurm] mpi = "pmix"`).
set -Eeuo pipefail

usage() {
    echo "usage: $0 start|stop DIR" >&2
    exit 2
}

[[ $# -eq 2 ]] || usage
action=$1
dir=$(mkdir -p "$2" && cd "$2" && pwd)

# A TCP port nobody listens on, from a range above the usual services.
free_port() {
    local used p
    used=$(ss -Htan 2>/dev/null | awk '{print $4}' | sed 's/.*://' | sort -u)
    for _ in $(seq 200); do
        p=$((20000 + RANDOM % 20000))
        if ! grep -qx "$p" <<<"$used" && [[ $p != "${1:-}" ]]; then
            echo "$p"
            return
        fi
    done
    echo "no free port found" >&2
    return 1
}

# Stop the daemon whose pid file is $1 (if it runs), waiting until it is gone.
stop_pidfile() {
    local f=$1 pid
    [[ -s $f ]] || return 0
    pid=$(cat "$f")
    if kill -0 "$pid" 2>/dev/null; then
        kill -TERM "$pid" 2>/dev/null || true
        for _ in $(seq 100); do
            kill -0 "$pid" 2>/dev/null || break
            sleep 0.1
        done
        kill -KILL "$pid" 2>/dev/null || true
    fi
    rm -f "$f"
}

# Cancel this cluster's jobs and wait (up to 20 s) until they have left the queue.
cancel_jobs() {
    [[ -s $dir/slurmctld.pid && -f $dir/slurm.conf ]] || return 0
    kill -0 "$(cat "$dir/slurmctld.pid")" 2>/dev/null || return 0
    SLURM_CONF="$dir/slurm.conf" scancel --quiet --user="$(id -un)" 2>/dev/null || true
    for _ in $(seq 100); do
        [[ -z $(SLURM_CONF="$dir/slurm.conf" squeue -h -o %i 2>/dev/null) ]] && return 0
        sleep 0.2
    done
}

stop_all() {
    cancel_jobs
    stop_pidfile "$dir/slurmd.pid"
    stop_pidfile "$dir/slurmctld.pid"
    stop_pidfile "$dir/munge/munged.pid"
}

write_conf() {
    local host cpus mem user ctld_port slurmd_port
    host=$(hostname -s)
    # slurmd -C: what the node has (nproc would honour OMP_NUM_THREADS)
    cpus=$(slurmd -C | sed -n 's/.* CPUs=\([0-9]*\).*/\1/p')
    [[ -n $cpus ]] || cpus=$(getconf _NPROCESSORS_ONLN)
    mem=$(( $(awk '/MemTotal/ {print int($2 / 1024)}' /proc/meminfo) / 2 ))
    user=$(id -un)
    ctld_port=$(free_port)
    slurmd_port=$(free_port "$ctld_port")
    cat >"$dir/slurm.conf" <<EOF
ClusterName=capflow
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=$user
SlurmdUser=$user
AuthType=auth/munge
CredType=cred/munge
AuthInfo="socket=$dir/munge/munge.socket"
StateSaveLocation="$dir/state"
SlurmdSpoolDir="$dir/spool"
SlurmctldPidFile="$dir/slurmctld.pid"
SlurmdPidFile="$dir/slurmd.pid"
SlurmctldLogFile="$dir/log/slurmctld.log"
SlurmdLogFile="$dir/log/slurmd.log"
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
ReturnToService=2
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SchedulerParameters=sched_interval=1
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
}

start_munge() {
    mkdir -p "$dir/munge"
    chmod 755 "$dir/munge"
    if [[ ! -s $dir/munge/munge.key ]]; then
        dd if=/dev/urandom of="$dir/munge/munge.key" bs=1024 count=1 status=none
    fi
    chmod 600 "$dir/munge/munge.key"
    munged --force --socket="$dir/munge/munge.socket" --key-file="$dir/munge/munge.key" \
        --pid-file="$dir/munge/munged.pid" --log-file="$dir/munge/munged.log" \
        --seed-file="$dir/munge/munged.seed" 2>>"$dir/log/munged.stderr"
}

# Start a daemon in the foreground mode (-D) in the background and wait for its pid file.
start_daemon() {
    local name=$1 pidfile=$2
    setsid "$name" -D -f "$dir/slurm.conf" >>"$dir/log/$name.stderr" 2>&1 &
    for _ in $(seq 300); do
        [[ -s $pidfile ]] && return 0
        kill -0 $! 2>/dev/null || { echo "$name exited at start" >&2; return 1; }
        sleep 0.1
    done
    echo "$name wrote no pid file" >&2
    return 1
}

wait_for_node() {
    local state
    for _ in $(seq 300); do
        state=$(SLURM_CONF="$dir/slurm.conf" sinfo -h -o %T 2>/dev/null || true)
        if [[ $state == idle* ]]; then
            return 0
        fi
        sleep 0.2
    done
    echo "the node did not become idle (state: ${state:-none})" >&2
    return 1
}

fail() {
    echo "slurm_cluster.sh: start failed; logs:" >&2
    tail -n 20 "$dir"/log/* "$dir"/munge/munged.log 2>/dev/null >&2 || true
    stop_all
    exit 1
}

case $action in
    start)
        stop_all
        rm -rf "$dir/state" "$dir/spool" "$dir/log"
        mkdir -p "$dir/state" "$dir/spool" "$dir/log"
        write_conf
        trap fail ERR
        start_munge
        start_daemon slurmctld "$dir/slurmctld.pid"
        start_daemon slurmd "$dir/slurmd.pid"
        wait_for_node
        trap - ERR
        echo "export SLURM_CONF=$(printf %q "$dir/slurm.conf")"
        ;;
    stop)
        stop_all
        ;;
    *)
        usage
        ;;
esac
