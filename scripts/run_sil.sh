#!/usr/bin/env bash
# One closed-loop SIL run of the whole ROS 2 graph (DESIGN.md, "Entry points").
# Checks its arguments, sets up .venv, then scripts/sil.py starts every node as
# its own process, runs the whole start-up (0 to 3 s by default), stops them by
# PID and reports.
set -euo pipefail

PROG="scripts/run_sil.sh"
EXIT_USAGE=64

usage() {
    cat <<EOF
usage: $PROG [--controller {mpc,pid,lqr,ol}]
             [--point {nominal,minimum,maximum} | --setpoint P_CC MR_PI MR_CC MR_GG
              | --scenario NAME|FILE.yaml]
             [--seed N] [--start {reference,nominal}] [--throttle] [--realtime]
             [--from T] [--handover S] [--estimator {none,kalman}] [--live [PORT]]
             [--out DIR [--overwrite]] [--allow-foreign-publishers]
       $PROG --list-scenarios

One closed-loop software-in-the-loop run of the engine start-up: plant,
actuator, conversion, preprocessor and controller as separate ROS 2
processes, from the start command (t = 0: the start sequence commanded by
the controller side, the hand-over at 1.5 s, the closed loop to 3 s),
recorded to DIR/run.mcap, with DIR/kpis.json and PNG plots.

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
  --scenario NAME|FILE  a scenario of the library (--list-scenarios) or a YAML
                        file: its setpoint or throttle profile, seed, hand-over,
                        faults and sensors (docs/scenarios.md)
  --list-scenarios      list the scenario library, a line each, and exit
  --from T              start the run at T s (default 0, the whole start-up;
                        1.5: the continuous window alone, from the sequence
                        replayed in process); on the 10 ms grid, at most the
                        hand-over
  --handover S          the start sequencer hands over to the controller at S s
                        (default 1.5; after the last ignition command, 0.45 s)
  --estimator E         none (default: the controller steps on /lpre/state) or
                        kalman (a steady-state Kalman estimate of it)
  --live [PORT]         serve the run live to Foxglove on ws://127.0.0.1:PORT
                        (default 8765; docs/foxglove/README.md)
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

is_non_negative_number() {
    [[ "$1" =~ ^\+?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?$ ]]
}

is_positive_number() {
    [[ "$1" =~ ^\+?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?$ ]] \
        && awk -v x="$1" 'BEGIN { exit !(x + 0 > 0) }'
}

controller="mpc"
point=""
setpoint=()
scenario=""
seed=""
start=""
t_start=""
handover=""
estimator=""
live=""
list_scenarios=0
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
        --controller | --point | --seed | --start | --out | --scenario | --from | --handover \
            | --estimator)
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
                --scenario)
                    [ -n "$value" ] || die_usage "--scenario needs a name or a file"
                    scenario="$value"
                    ;;
                --from)
                    is_non_negative_number "$value" \
                        || die_usage "--from must be a number of seconds >= 0; got '$value'"
                    t_start="$value"
                    ;;
                --handover)
                    is_positive_number "$value" \
                        || die_usage "--handover must be a positive number of seconds; got '$value'"
                    handover="$value"
                    ;;
                --estimator)
                    case "$value" in
                        none | kalman) estimator="$value" ;;
                        *) die_usage "--estimator must be none or kalman; got '$value'" ;;
                    esac
                    ;;
            esac
            ;;
        --live)
            live="8765"
            if [ "$#" -ge 1 ] && [[ "$1" =~ ^[0-9]+$ ]]; then
                [ "$1" -ge 1 ] && [ "$1" -le 65535 ] \
                    || die_usage "--live PORT must be 1..65535; got '$1'"
                live="$1"
                shift
            fi
            ;;
        --list-scenarios)
            list_scenarios=1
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

if [ "$list_scenarios" -eq 1 ]; then
    source "$(dirname "${BASH_SOURCE[0]}")/bootstrap_venv.sh"
    exec "$LPRE_PYTHON" "$LPRE_ROOT/scripts/sil.py" --list-scenarios
fi
given=0
[ -z "$point" ] || given=$((given + 1))
[ "${#setpoint[@]}" -eq 0 ] || given=$((given + 1))
[ -z "$scenario" ] || given=$((given + 1))
if [ "$given" -gt 1 ]; then
    die_usage "give one of --point, --setpoint and --scenario"
fi
if [ "$given" -eq 0 ]; then
    point="nominal"
fi
if [ -n "${ROS_DOMAIN_ID:-}" ]; then
    [[ "$ROS_DOMAIN_ID" =~ ^[0-9]{1,3}$ ]] && [ "$ROS_DOMAIN_ID" -le 232 ] \
        || die_usage "ROS_DOMAIN_ID must be an integer 0..232; got '$ROS_DOMAIN_ID'"
fi
if [ -z "$out" ]; then
    what="${point:-setpoint}"
    [ -z "$scenario" ] || what="$(basename "${scenario%.yaml}")"
    out="runs/sil-$controller-$what-$(date -u +%Y%m%dT%H%M%SZ)"
fi
if [ -e "$out" ] && [ ! -d "$out" ]; then
    die_usage "--out '$out' exists and is not a directory"
fi

mode_args=()
[ "$realtime" -eq 0 ] || mode_args=(--realtime)
[ "$throttle" -eq 0 ] || mode_args+=(--throttle)
[ "$overwrite" -eq 0 ] || mode_args+=(--overwrite)
[ "$allow_foreign" -eq 0 ] || mode_args+=(--allow-foreign-publishers)
[ -z "$seed" ] || mode_args+=(--seed "$seed")
[ -z "$start" ] || mode_args+=(--start "$start")
[ -z "$t_start" ] || mode_args+=(--from "$t_start")
[ -z "$handover" ] || mode_args+=(--handover "$handover")
[ -z "$estimator" ] || mode_args+=(--estimator "$estimator")
[ -z "$live" ] || mode_args+=(--live "$live")
if [ "${#setpoint[@]}" -gt 0 ]; then
    target_args=(--setpoint "${setpoint[@]}")
elif [ -n "$scenario" ]; then
    target_args=(--scenario "$scenario")
else
    target_args=(--point "$point")
fi

source "$(dirname "${BASH_SOURCE[0]}")/bootstrap_venv.sh"

exec "$LPRE_PYTHON" "$LPRE_ROOT/scripts/sil.py" --controller "$controller" "${target_args[@]}" \
    "${mode_args[@]}" --out "$out"
