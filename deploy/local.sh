#!/usr/bin/env bash
# deploy/local.sh — the distributed service as separate processes on loopback.
#
#   deploy/local.sh [--config FILE] [--actors N] [--run-dir DIR] [--threads T]
#                   [--learner-listen ADDR] [--coordinator-listen ADDR] [--token TOKEN]
#                   [--status-every S] [--bin PATH] [--train]
#
# Builds the release binary once (cargo build --release --locked -p bootfly; --bin PATH skips the
# build and runs PATH instead), then starts, each as its own process:
#
#   bootfly learner     --config FILE --listen 127.0.0.1:0 --run-dir DIR/learner --addr-file DIR/learner.addr
#   bootfly coordinator --config FILE --learner <learner address> --listen 127.0.0.1:0 --run-dir DIR
#                       --addr-file DIR/coordinator.addr
#   bootfly actor       --coordinator <coordinator address> --name actor-I --threads T     (N of them)
#
# Port 0 lets the OS pick free ports; the bound addresses are read back from the address files.
# Each process logs to DIR/<name>.log (learner, coordinator, actor-0, ...); DIR/local.pids lists
# "name pid". The run directory ends up as `bootfly train` leaves it: run.toml (a copy of the
# config), run.mcap (the coordinator's log), learner/ (config.toml, checkpoint/, policy.bin).
#
# The script ends when the coordinator finishes the run (its exit status is the script's); the
# learner and the actors stop by themselves then. Ctrl-C (SIGINT) or SIGTERM stops every process
# it started: SIGINT first, which the services handle (the learner keeps its checkpoint, the
# coordinator finishes run.mcap), SIGKILL for any still running 10 s later.
#
# A listen address other than loopback needs a shared token: --token TOKEN, or BOOTFLY_TOKEN in
# the environment (exported to every process, never passed to one as a flag).
#
# --train delegates to one `bootfly train --config FILE --actors N [--run-dir DIR]` process
# instead, which does the same thing on OS-picked loopback ports (its logs go to the run
# directory too).
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
config="$root/configs/quick.toml"
actors=2
run_dir=""
threads=1
learner_listen="127.0.0.1:0"
coordinator_listen="127.0.0.1:0"
status_every=10
bin=""
train=0

usage() {
    sed -n '2,/^set -euo/{/^set -euo/d;s/^# \{0,1\}//;p}' "${BASH_SOURCE[0]}"
}

die() {
    echo "local.sh: $*" >&2
    exit 64
}

while (($#)); do
    case "$1" in
        --config) config="${2:?--config needs a file}"; shift 2 ;;
        --actors) actors="${2:?--actors needs a number}"; shift 2 ;;
        --run-dir) run_dir="${2:?--run-dir needs a directory}"; shift 2 ;;
        --threads) threads="${2:?--threads needs a number}"; shift 2 ;;
        --learner-listen) learner_listen="${2:?--learner-listen needs host:port}"; shift 2 ;;
        --coordinator-listen) coordinator_listen="${2:?--coordinator-listen needs host:port}"; shift 2 ;;
        --token) export BOOTFLY_TOKEN="${2:?--token needs a value}"; shift 2 ;;
        --status-every) status_every="${2:?--status-every needs seconds}"; shift 2 ;;
        --bin) bin="${2:?--bin needs a path}"; shift 2 ;;
        --train) train=1; shift ;;
        -h | --help) usage; exit 0 ;;
        *) die "unknown option \`$1\` (see --help)" ;;
    esac
done

[[ -f "$config" ]] || die "config \`$config\` is not a file"
[[ "$actors" =~ ^[1-9][0-9]*$ ]] || die "--actors must be a positive number"
[[ "$threads" =~ ^[1-9][0-9]*$ ]] || die "--threads must be a positive number"
[[ "$status_every" =~ ^[0-9]+$ ]] || die "--status-every must be whole seconds (0: off)"

if [[ -z "$bin" ]]; then
    echo "== cargo build --release --locked -p bootfly" >&2
    cargo build --release --locked -p bootfly --manifest-path "$root/Cargo.toml"
    bin="${CARGO_TARGET_DIR:-$root/target}/release/bootfly"
fi
[[ -x "$bin" ]] || die "no executable at \`$bin\`"

pids=()

# start NAME COMMAND...: runs COMMAND in the background, in a process group of its own, with its
# output in RUN_DIR/NAME.log (NAME "-": on this script's stdout and stderr).
start() {
    local name="$1"
    shift
    set -m
    if [[ "$name" == - ]]; then
        "$@" </dev/null &
    else
        "$@" </dev/null >"$run_dir/$name.log" 2>&1 &
    fi
    pids+=("$!")
    set +m
    if [[ "$name" != - ]]; then echo "$name $!" >>"$run_dir/local.pids"; fi
}

alive() { kill -0 "$1" 2>/dev/null; }
group_alive() { kill -0 -- "-$1" 2>/dev/null; }

# Signals whole process groups, so that whatever a process started goes with it.
stop_all() {
    local live=() pid i any
    for pid in "${pids[@]}"; do
        if group_alive "$pid"; then live+=("$pid"); fi
    done
    ((${#live[@]})) || return 0
    echo "local.sh: stopping ${#live[@]} process(es): ${live[*]}" >&2
    for pid in "${live[@]}"; do kill -INT -- "-$pid" 2>/dev/null || true; done
    for ((i = 0; i < 100; i++)); do
        any=0
        for pid in "${live[@]}"; do
            if group_alive "$pid"; then any=1; fi
        done
        ((any)) || break
        sleep 0.1
    done
    for pid in "${live[@]}"; do
        if group_alive "$pid"; then
            echo "local.sh: killing process group $pid (still running 10 s after SIGINT)" >&2
            kill -KILL -- "-$pid" 2>/dev/null || true
        fi
    done
    wait 2>/dev/null || true
}

trap stop_all EXIT
trap 'echo "local.sh: interrupted" >&2; exit 130' INT
trap 'echo "local.sh: terminated" >&2; exit 143' TERM

if ((train)); then
    start - "$bin" train --config "$config" --actors "$actors" ${run_dir:+--run-dir "$run_dir"}
    rc=0
    wait "${pids[0]}" || rc=$?
    exit "$rc"
fi

if [[ -z "$run_dir" ]]; then
    # `bootfly train`'s default: runs/<plan.name>-<unix time>.
    name="$(awk '/^[[:space:]]*\[/ { t = $0; gsub(/[[:space:]]/, "", t) }
                 t == "[plan]" && /^[[:space:]]*name[[:space:]]*=/ {
                     sub(/^[^=]*=[[:space:]]*"/, ""); sub(/".*/, ""); print; exit }' "$config")"
    run_dir="$root/runs/${name:-run}-$(date +%s)"
fi
mkdir -p "$run_dir"
run_dir="$(cd "$run_dir" && pwd)"
cp "$config" "$run_dir/run.toml"
rm -f "$run_dir/learner.addr" "$run_dir/coordinator.addr" "$run_dir/local.pids"

# wait_addr FILE PID WHAT: the address PID writes to FILE once it listens.
wait_addr() {
    local file="$1" pid="$2" what="$3" i
    for ((i = 0; i < 600; i++)); do
        if [[ -s "$file" ]]; then
            cat "$file"
            return 0
        fi
        alive "$pid" || {
            echo "local.sh: the $what exited before listening; $run_dir/$what.log:" >&2
            tail -n 20 "$run_dir/$what.log" >&2
            return 1
        }
        sleep 0.1
    done
    echo "local.sh: the $what did not listen within 60 s; see $run_dir/$what.log" >&2
    return 1
}

# Single-threaded rayon in the learner and the actors, as `bootfly train` runs them.
start learner env RAYON_NUM_THREADS=1 "$bin" learner \
    --config "$config" \
    --listen "$learner_listen" \
    --run-dir "$run_dir/learner" \
    --addr-file "$run_dir/learner.addr"
learner_pid="${pids[0]}"
learner_addr="$(wait_addr "$run_dir/learner.addr" "$learner_pid" learner)"

start coordinator "$bin" coordinator \
    --config "$config" \
    --learner "$learner_addr" \
    --listen "$coordinator_listen" \
    --run-dir "$run_dir" \
    --addr-file "$run_dir/coordinator.addr"
coord_pid="${pids[1]}"
coord_addr="$(wait_addr "$run_dir/coordinator.addr" "$coord_pid" coordinator)"

for ((i = 0; i < actors; i++)); do
    start "actor-$i" "$bin" actor \
        --coordinator "$coord_addr" \
        --name "actor-$i" \
        --threads "$threads"
done

echo "learner $learner_addr  coordinator $coord_addr  $actors actor(s)  run directory $run_dir"
echo "status: $bin status --addr $coord_addr    logs: $run_dir/*.log    stop: Ctrl-C"

last_status=$SECONDS
learner_checked=0
while alive "$coord_pid"; do
    if ((!learner_checked)) && ! alive "$learner_pid"; then
        learner_checked=1
        learner_rc=0
        wait "$learner_pid" || learner_rc=$?
        # The learner exits 0 once the coordinator has stopped it at the end of the run.
        if ((learner_rc != 0)); then
            echo "local.sh: the learner exited ($learner_rc); $run_dir/learner.log:" >&2
            tail -n 20 "$run_dir/learner.log" >&2
            exit 1
        fi
    fi
    if ((status_every > 0 && SECONDS - last_status >= status_every)); then
        last_status=$SECONDS
        "$bin" status --addr "$coord_addr" 2>/dev/null || true
    fi
    sleep 0.2
done
coord_rc=0
wait "$coord_pid" || coord_rc=$?
if ((coord_rc != 0)); then
    echo "local.sh: the coordinator exited ($coord_rc); $run_dir/coordinator.log:" >&2
    tail -n 20 "$run_dir/coordinator.log" >&2
    exit "$coord_rc"
fi

# The learner exits on the coordinator's stop, the actors on their STOP heartbeat.
for ((i = 0; i < 100; i++)); do
    any=0
    for pid in "${pids[@]}"; do
        if alive "$pid"; then any=1; fi
    done
    ((any)) || break
    sleep 0.1
done
grep -h "run finished" "$run_dir/coordinator.log" || true
echo "run directory $run_dir: run.mcap, learner/checkpoint/, learner/policy.bin, *.log"
