#!/usr/bin/env bash
# One closed-loop SIL run of the whole ROS 2 graph (DESIGN.md, "Entry points").
# THIS VERSION DOES NOT RUN THE GRAPH: it checks its arguments, sets up .venv
# and exits with status 2, saying what is missing. See usage() below.
set -euo pipefail

PROG="scripts/run_sil.sh"
EXIT_NOT_IMPLEMENTED=2
EXIT_USAGE=64
NODE_MODULES=(
    lpre_plant.plant_node
    lpre_plant.actuator_node
    lpre_plant.conversion_node
    lpre_preproc.preproc_node
    lpre_controller.controller_node
)

usage() {
    cat <<EOF
usage: $PROG [--controller {mpc,pid,lqr,ol}]
             [--point {nominal,minimum,maximum} | --setpoint P_CC MR_PI MR_CC MR_GG]
             [--seed N] [--realtime] [--out DIR]

One closed-loop software-in-the-loop run of the engine start-up: plant,
actuator, conversion, preprocessor and controller as separate ROS 2
processes, recorded to DIR/run.mcap, with DIR/kpis.json and PNG plots.

NOT IMPLEMENTED YET: this version checks the arguments, sets up .venv and
exits with status $EXIT_NOT_IMPLEMENTED without starting anything.

options:
  --controller C        mpc (default), pid, lqr or ol (open loop)
  --point P             operating point: nominal (default), minimum or maximum
  --setpoint P_CC MR_PI MR_CC MR_GG
                        explicit setpoint instead of --point (p_CC
                        non-dimensional, mixture ratios); positive numbers
  --seed N              random seed, integer 0..4294967295 (default 0)
  --realtime            pace the plant by the wall clock (default: lockstep)
  --out DIR             output directory (default: runs/sil-CONTROLLER-POINT-UTCTIME)
  -h, --help            show this help and exit

Options taking one value also accept --option=value.
ROS_DOMAIN_ID is used when set (0..232); otherwise a free one is to be picked.

exit status: 0 run completed, $EXIT_NOT_IMPLEMENTED SIL graph not implemented yet,
             $EXIT_USAGE bad arguments, other non-zero: set-up or run failure
EOF
}

die_usage() {
    echo "$PROG: error: $*" >&2
    echo "try '$PROG --help'" >&2
    exit "$EXIT_USAGE"
}

is_positive_number() {
    [[ "$1" =~ ^\+?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?$ ]] \
        && awk -v x="$1" 'BEGIN { exit !(x + 0 > 0) }'
}

controller="mpc"
point=""
setpoint=()
seed="0"
realtime=0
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
        --controller | --point | --seed | --out)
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
                    [[ "$value" =~ ^[0-9]{1,10}$ ]] && [ "$value" -le 4294967295 ] \
                        || die_usage "--seed must be an integer 0..4294967295; got '$value'"
                    seed="$value"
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

if [ "${#setpoint[@]}" -gt 0 ]; then
    target="setpoint=${setpoint[*]}"
else
    target="point=$point"
fi
mode="lockstep"
[ "$realtime" -eq 0 ] || mode="realtime"

source "$(dirname "${BASH_SOURCE[0]}")/bootstrap_venv.sh"

echo "$PROG: controller=$controller $target seed=$seed mode=$mode out=$out" >&2

missing="$("$LPRE_PYTHON" - "${NODE_MODULES[@]}" <<'PY'
import importlib.util
import sys

print(" ".join(m for m in sys.argv[1:] if importlib.util.find_spec(m) is None))
PY
)"
if [ -n "$missing" ]; then
    echo "$PROG: the SIL graph is not implemented yet: missing node modules: $missing." >&2
else
    echo "$PROG: the SIL graph is not implemented yet: the node modules exist, but this" \
        "version of run_sil.sh does not start them." >&2
fi
echo "$PROG: nothing was run and nothing was written to $out (exit $EXIT_NOT_IMPLEMENTED)." >&2
exit "$EXIT_NOT_IMPLEMENTED"
