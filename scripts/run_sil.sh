#!/usr/bin/env bash
# One closed-loop SIL run of the whole ROS 2 graph (DESIGN.md, "Entry points").
# Checks its arguments, sets up .venv, then scripts/sil.py starts every node as
# its own process, runs the continuous phase, stops them by PID and reports.
set -euo pipefail

PROG="scripts/run_sil.sh"
EXIT_USAGE=64

usage() {
    cat <<EOF
usage: $PROG [--controller {mpc,pid,lqr,ol}]
             [--point {nominal,minimum,maximum} | --setpoint P_CC MR_PI MR_CC MR_GG]
             [--seed N] [--start {reference,nominal}] [--throttle] [--realtime]
             [--out DIR [--overwrite]] [--allow-foreign-publishers]

One closed-loop software-in-the-loop run of the engine start-up: plant,
actuator, conversion, preprocessor and controller as separate ROS 2
processes, recorded to DIR/run.mcap, with DIR/kpis.json and PNG plots.

Writes: DIR/run.mcap (every topic, rosbag2 MCAP layout), DIR/kpis.json
(settling time, overshoot, constraint verification time, static errors),
DIR/*.png (p_CC, mixture ratios, speeds, sections) and DIR/logs/ (one log
per node). The KPI table is printed at the end.

options:
  --controller C        mpc (default), pid, lqr or ol (open loop)
  --point P             operating point: nominal (default), minimum or maximum
  --setpoint P_CC MR_PI MR_CC MR_GG
                        explicit setpoint instead of --point (p_CC
                        non-dimensional, mixture ratios); positive numbers
  --seed N              dispersion seed, an int64 integer (default -1; a
                        negative seed: the nominal engine and sequence, no
                        dispersion)
  --start S             where the start sequence ramps the valves: reference
                        (default: the setpoint's open-loop command u_r, as the
                        seed paper's open loop) or nominal (u = 1 whatever the
                        setpoint)
  --throttle            after the start-up, follow the default throttle profile
                        (1.0 -> 0.7 -> 1.2 -> 1.0, to 8.6 s) played on
                        /lpre/setpoint by lpre_controller.throttle_node
  --realtime            pace the plant by the wall clock (default: lockstep)
  --out DIR             output directory, new or empty (default:
                        runs/sil-CONTROLLER-POINT-UTCTIME)
  --overwrite           DIR may hold an old run: its files (run.mcap,
                        kpis.json, plots, logs/, pids.json) are removed first;
                        a DIR holding anything else is still refused
  --allow-foreign-publishers
                        go on when a node that is not the topic's owner
                        publishes on an input topic (it is named; the nodes
                        drop its messages, which carry no valid code);
                        default: a lockstep run fails naming it
  -h, --help            show this help and exit

Options taking one value also accept --option=value.
ROS_DOMAIN_ID is used when set (0..232); otherwise a free one is reserved.

A node that ends before the end of the run fails the run, naming the node
and its log (DIR/logs/NODE.log). SIGINT, SIGTERM or SIGHUP stops every node,
keeps what was recorded and exits 130, 143 or 129.

exit status: 0 run completed, $EXIT_USAGE bad arguments, 2 a refused setpoint or
             output folder (nothing written), 1 a failed run or report (the
             message says which node and where its log is), 128 + N stopped
             by signal N
EOF
}

die_usage() {
    echo "$PROG: error: $*" >&2
    echo "try '$PROG --help'" >&2
    exit "$EXIT_USAGE"
}

# An integer that fits int64 (a ROS integer parameter), compared digit-wise.
is_int64() {
    [[ "$1" =~ ^(-?)0*([0-9]{1,19})$ ]] || return 1
    local digits="${BASH_REMATCH[2]:-0}" limit="9223372036854775807"
    [ -n "${BASH_REMATCH[1]}" ] && limit="9223372036854775808"
    [ "${#digits}" -lt 19 ] || [[ ! "$digits" > "$limit" ]]
}

is_positive_number() {
    [[ "$1" =~ ^\+?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?$ ]] \
        && awk -v x="$1" 'BEGIN { exit !(x + 0 > 0) }'
}

controller="mpc"
point=""
setpoint=()
seed="-1"
start="reference"
throttle=0
realtime=0
overwrite=0
allow_foreign=0
out=""

while [ "$#" -gt 0 ]; do
    arg="$1"
    shift
    # --option=value -> --option value
    if [[ "$arg" == --*=* ]]; then
        set -- "${arg#*=}" "$@"
        arg="${arg%%=*}"
    fi
    case "$arg" in
        -h | --help)
            usage
            exit 0
            ;;
        --controller | --point | --seed | --start | --out)
            [ "$#" -ge 1 ] || die_usage "$arg needs a value"
            value="$1"
            shift
            case "$arg" in
                --controller)
                    case "$value" in
                        mpc | pid | lqr | ol) controller="$value" ;;
                        *) die_usage "--controller must be one of mpc, pid, lqr, ol; got '$value'" ;;
                    esac
                    ;;
                --point)
                    case "$value" in
                        nominal | minimum | maximum) point="$value" ;;
                        *) die_usage "--point must be nominal, minimum or maximum; got '$value'" ;;
                    esac
                    ;;
                --seed)
                    is_int64 "$value" \
                        || die_usage "--seed must be an int64 integer; got '$value'"
                    seed="$value"
                    ;;
                --start)
                    case "$value" in
                        reference | nominal) start="$value" ;;
                        *) die_usage "--start must be reference or nominal; got '$value'" ;;
                    esac
                    ;;
                --out)
                    [ -n "$value" ] || die_usage "--out needs a directory"
                    out="$value"
                    ;;
            esac
            ;;
        --setpoint)
            [ "$#" -ge 4 ] || die_usage "--setpoint needs 4 numbers: P_CC MR_PI MR_CC MR_GG"
            setpoint=("$1" "$2" "$3" "$4")
            shift 4
            names=(P_CC MR_PI MR_CC MR_GG)
            for i in 0 1 2 3; do
                is_positive_number "${setpoint[$i]}" \
                    || die_usage "--setpoint ${names[$i]} must be a positive number; got '${setpoint[$i]}'"
            done
            ;;
        --realtime)
            realtime=1
            ;;
        --throttle)
            throttle=1
            ;;
        --overwrite)
            overwrite=1
            ;;
        --allow-foreign-publishers)
            allow_foreign=1
            ;;
        *)
            die_usage "unrecognised argument '$arg'"
            ;;
    esac
done

if [ -n "$point" ] && [ "${#setpoint[@]}" -gt 0 ]; then
    die_usage "give either --point or --setpoint, not both"
fi
if [ "${#setpoint[@]}" -eq 0 ] && [ -z "$point" ]; then
    point="nominal"
fi
if [ -n "${ROS_DOMAIN_ID:-}" ]; then
    [[ "$ROS_DOMAIN_ID" =~ ^[0-9]{1,3}$ ]] && [ "$ROS_DOMAIN_ID" -le 232 ] \
        || die_usage "ROS_DOMAIN_ID must be an integer 0..232; got '$ROS_DOMAIN_ID'"
fi
if [ -z "$out" ]; then
    out="runs/sil-$controller-${point:-setpoint}-$(date -u +%Y%m%dT%H%M%SZ)"
fi
if [ -e "$out" ] && [ ! -d "$out" ]; then
    die_usage "--out '$out' exists and is not a directory"
fi

mode_args=()
[ "$realtime" -eq 0 ] || mode_args=(--realtime)
[ "$throttle" -eq 0 ] || mode_args+=(--throttle)
[ "$overwrite" -eq 0 ] || mode_args+=(--overwrite)
[ "$allow_foreign" -eq 0 ] || mode_args+=(--allow-foreign-publishers)
if [ "${#setpoint[@]}" -gt 0 ]; then
    target_args=(--setpoint "${setpoint[@]}")
else
    target_args=(--point "$point")
fi

source "$(dirname "${BASH_SOURCE[0]}")/bootstrap_venv.sh"

exec "$LPRE_PYTHON" "$LPRE_ROOT/scripts/sil.py" --controller "$controller" "${target_args[@]}" \
    --seed "$seed" --start "$start" "${mode_args[@]}" --out "$out"
