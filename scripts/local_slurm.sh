#!/usr/bin/env bash
# A single-node Slurm on 127.0.0.1 for trying and testing hydra/launcher=slurm on one machine,
# from Debian's packages (apt-get install -y slurm-wlm munge). Everything lives in one folder:
# its own munge key and socket, slurm.conf, state, spool, logs and pid files, and its own ports,
# so it neither needs nor touches /etc/munge, /etc/slurm or a system Slurm.
#
#   scripts/local_slurm.sh start [DIR]   # munged, slurmctld, slurmd; waits until the node is idle
#   scripts/local_slurm.sh env [DIR]     # prints `export SLURM_CONF=DIR/slurm.conf`
#   scripts/local_slurm.sh status [DIR]  # sinfo and squeue of that Slurm
#   scripts/local_slurm.sh stop [DIR]    # cancels its jobs, stops the daemons by their pid files
#
# DIR defaults to $LOCAL_SLURM_DIR, else /tmp/oscar-slurm (keep it short: unix socket paths are
# limited to 107 characters). Ports: $LOCAL_SLURM_CTLD_PORT and $LOCAL_SLURM_D_PORT, else two
# free ones. A requeued job may start again after $LOCAL_SLURM_CRED_EXPIRE s (default 20;
# Slurm's own 120), and the schedulers look at pending jobs every 2 s (Slurm's: 30 s backfill,
# 60 s main loop). Slurm's commands (sbatch, squeue, scontrol) reach it with SLURM_CONF set:
#   eval "$(scripts/local_slurm.sh env)"
#   oscar-train +experiment=fig2a_mountaincar_curves hydra/launcher=slurm hydra.launcher.mem_gb=1
# Controller and node are addressed as 127.0.0.1, but slurmctld and slurmd listen on all
# interfaces (Slurm 22.05 has no bind address); every message needs this folder's munge key.
# The daemons run as the calling user (jobs too), without cgroups (proctrack/linuxproc,
# task/none) and without an accounting database: sacct reports nothing, which submitit
# tolerates (it waits for each job's result file).
# Exit status: 0 done, 1 a daemon did not come up (its log is printed), 3 a command is missing.
set -euo pipefail

ACTION="${1:-}"
DIR="${2:-${LOCAL_SLURM_DIR:-/tmp/oscar-slurm}}"
CONF="$DIR/slurm.conf"
NODE="$(hostname -s)"
DAEMONS=(slurmd slurmctld munged)  # stop order

usage() {
    echo "usage: $0 start|env|status|stop [DIR]" >&2
    exit 2
}

need() {
    local missing=()
    for cmd in "$@"; do command -v "$cmd" >/dev/null 2>&1 || missing+=("$cmd"); done
    if ((${#missing[@]})); then
        echo "local_slurm: missing ${missing[*]} (Debian: apt-get install -y slurm-wlm munge)" >&2
        exit 3
    fi
}

free_port() {
    python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}

pid_of() {  # the pid a daemon's pid file names, if that process is alive
    local file="$DIR/$1.pid"
    [[ -s "$file" ]] || return 1
    local pid
    pid="$(tr -dc '0-9' <"$file")"
    [[ -n "$pid" ]] && kill -0 "$pid" 2>/dev/null && echo "$pid"
}

wait_for() {  # wait_for SECONDS DESCRIPTION COMMAND...: poll until COMMAND succeeds
    local seconds="$1" what="$2"
    shift 2
    local deadline=$((SECONDS + seconds))
    until "$@" >/dev/null 2>&1; do
        if ((SECONDS >= deadline)); then
            echo "local_slurm: $what did not happen within ${seconds}s; logs in $DIR/log" >&2
            tail -n 20 "$DIR"/log/*.log >&2 || true
            return 1
        fi
        sleep 0.5
    done
}

write_conf() {
    local ctld_port="${LOCAL_SLURM_CTLD_PORT:-$(free_port)}"
    local d_port="${LOCAL_SLURM_D_PORT:-$(free_port)}"
    # a requeued job waits cred_expire seconds before it may start again (Slurm's default: 120)
    local cred_expire="${LOCAL_SLURM_CRED_EXPIRE:-20}"
    local user cpus mem_mb
    user="$(id -un)"
    cpus="$(nproc)"
    mem_mb=$(($(awk '/^MemTotal:/ {print $2}' /proc/meminfo) * 9 / 10 / 1024))
    cat >"$CONF" <<EOF
# written by scripts/local_slurm.sh: a single-node Slurm on 127.0.0.1 in $DIR
ClusterName=oscar-local
SlurmctldHost=$NODE(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$d_port
SlurmUser=$user
SlurmdUser=$user
AuthType=auth/munge
AuthInfo=socket=$DIR/munge/munge.socket.2,cred_expire=$cred_expire
CredType=cred/munge
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
SchedulerParameters=bf_interval=2,sched_interval=2
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
ReturnToService=2
KillWait=30
MinJobAge=300
InactiveLimit=0
NodeName=$NODE NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=local Nodes=$NODE Default=YES MaxTime=INFINITE State=UP
EOF
}

start() {
    need munged mungekey slurmctld slurmd sbatch scontrol sinfo python3
    if pid_of slurmctld >/dev/null || pid_of slurmd >/dev/null || pid_of munged >/dev/null; then
        echo "local_slurm: already running in $DIR (stop it first: $0 stop $DIR)" >&2
        exit 1
    fi
    mkdir -p "$DIR"/{munge,state,spool,log}
    chmod 700 "$DIR/munge"
    [[ -s "$DIR/munge/munge.key" ]] || mungekey --create --keyfile="$DIR/munge/munge.key"
    chmod 600 "$DIR/munge/munge.key"
    write_conf
    export SLURM_CONF="$CONF"
    # --force: munged refuses a key or socket outside its own /etc and /run folders otherwise
    munged --force --key-file="$DIR/munge/munge.key" --socket="$DIR/munge/munge.socket.2" \
        --pid-file="$DIR/munged.pid" --log-file="$DIR/log/munged.log" \
        --seed-file="$DIR/munge/munged.seed"
    wait_for 20 "munged start" test -S "$DIR/munge/munge.socket.2"
    slurmctld -f "$CONF"
    wait_for 60 "slurmctld answering" scontrol ping
    slurmd -f "$CONF" -N "$NODE"
    wait_for 60 "node $NODE idle" bash -c "sinfo -h -n '$NODE' -o %T | grep -qx idle"
    echo "local_slurm: up in $DIR (SLURM_CONF=$CONF); node $NODE, $(nproc) CPUs"
}

stop() {
    local pid
    # jobs first: their slurmstepd and processes outlive slurmd, so cancel them while it runs
    if pid_of slurmctld >/dev/null && [[ -f "$CONF" ]]; then
        export SLURM_CONF="$CONF"
        if [[ -n "$(squeue -h -o %A 2>/dev/null)" ]]; then
            scancel --user="$(id -un)" 2>/dev/null || true
            wait_for 60 "every job ending" bash -c '[[ -z "$(squeue -h -o %A)" ]]' || true
        fi
    fi
    for daemon in "${DAEMONS[@]}"; do
        if pid="$(pid_of "$daemon")"; then
            kill -TERM "$pid"
            local deadline=$((SECONDS + 30))
            while kill -0 "$pid" 2>/dev/null; do
                if ((SECONDS >= deadline)); then
                    echo "local_slurm: $daemon ($pid) ignored SIGTERM for 30s; SIGKILL" >&2
                    kill -KILL "$pid" 2>/dev/null || true
                    break
                fi
                sleep 0.2
            done
            echo "local_slurm: stopped $daemon ($pid)"
        fi
        rm -f "$DIR/$daemon.pid"
    done
}

case "$ACTION" in
start) start ;;
stop) stop ;;
env) echo "export SLURM_CONF=$CONF" ;;
status)
    export SLURM_CONF="$CONF"
    sinfo
    squeue
    ;;
*) usage ;;
esac
