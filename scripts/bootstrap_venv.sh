# Source this file (bash): it makes sure <repo>/.venv matches requirements.lock
# and has the three packages under src/ installed in editable mode.
#
#   source scripts/bootstrap_venv.sh
#
# Afterwards LPRE_ROOT is the repository root and LPRE_PYTHON the venv's python.
# A stamp file (.venv/.lpre-stamp) records a hash of requirements.lock and the
# packages' setup.py/setup.cfg; when it matches, no pip command runs at all. Set LPRE_BASE_PYTHON to choose the interpreter a
# new venv is made from (default: python3.11 on PATH).

LPRE_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
LPRE_VENV="$LPRE_ROOT/.venv"
LPRE_PYTHON="$LPRE_VENV/bin/python"
LPRE_PACKAGES=(lpre_plant lpre_preproc lpre_controller)
LPRE_REQUIRED_PY="3.11"

_lpre_say() { echo "bootstrap: $*" >&2; }

# pip, minus the warnings this machine's pip configuration prints for every
# package that its extra local indexes do not carry.
_lpre_pip() {
    "$LPRE_PYTHON" -m pip "$@" --quiet --progress-bar off \
        2> >(grep -v "^WARNING: Location 'file:.*' is ignored: it is neither a file nor a directory" >&2)
}

# Hash of everything that decides what the venv must contain.
_lpre_fingerprint() {
    local files=("$LPRE_ROOT/requirements.lock") pkg
    for pkg in "${LPRE_PACKAGES[@]}"; do
        files+=("$LPRE_ROOT/src/$pkg/setup.py" "$LPRE_ROOT/src/$pkg/setup.cfg")
    done
    sha256sum "${files[@]/#$LPRE_ROOT\//}" | sha256sum | cut -d' ' -f1
}

_lpre_venv_python_ok() {
    [ -x "$LPRE_PYTHON" ] && "$LPRE_PYTHON" -c \
        "import sys; sys.exit(sys.version_info[:2] != tuple(map(int, '$LPRE_REQUIRED_PY'.split('.'))))" \
        2>/dev/null
}

_lpre_base_python() {
    local candidate
    for candidate in "${LPRE_BASE_PYTHON:-}" "python$LPRE_REQUIRED_PY" python3; do
        [ -n "$candidate" ] || continue
        command -v "$candidate" >/dev/null 2>&1 || continue
        if "$candidate" -c "import sys, venv; sys.exit(sys.version_info[:2] != tuple(map(int, '$LPRE_REQUIRED_PY'.split('.'))))" 2>/dev/null; then
            echo "$candidate"
            return 0
        fi
    done
    _lpre_say "no Python $LPRE_REQUIRED_PY with the venv module found (requirements.lock pins" \
        "cp311 wheels); install it or set LPRE_BASE_PYTHON=/path/to/python$LPRE_REQUIRED_PY"
    return 1
}

_lpre_install() {
    local wanted="$1" started="$SECONDS" base pkg editable=()
    if ! _lpre_venv_python_ok; then
        if [ -e "$LPRE_VENV" ]; then
            _lpre_say "$LPRE_VENV has no working Python $LPRE_REQUIRED_PY; recreating it"
            rm -rf "$LPRE_VENV"
        fi
        base="$(_lpre_base_python)" || return 1
        _lpre_say "creating $LPRE_VENV with $base ($("$base" --version 2>&1))"
        "$base" -m venv "$LPRE_VENV" || return 1
    fi
    rm -f "$LPRE_VENV/.lpre-stamp"
    _lpre_say "installing requirements.lock into .venv (1-2 minutes on a fresh venv)"
    (cd "$LPRE_ROOT" && _lpre_pip install -r requirements.lock) || return 1
    for pkg in "${LPRE_PACKAGES[@]}"; do
        editable+=(-e "src/$pkg")
    done
    _lpre_say "installing ${LPRE_PACKAGES[*]} (editable)"
    # --no-deps: requirements.lock already holds every dependency, pinned;
    # --no-build-isolation: build with the pinned setuptools, offline.
    (cd "$LPRE_ROOT" && _lpre_pip install --no-deps --no-build-isolation "${editable[@]}") \
        || return 1
    echo "$wanted" > "$LPRE_VENV/.lpre-stamp"
    _lpre_say "ready: $LPRE_VENV ($((SECONDS - started)) s)"
}

_lpre_stamp_matches() {
    [ -f "$LPRE_VENV/.lpre-stamp" ] && [ "$(cat "$LPRE_VENV/.lpre-stamp")" = "$1" ] \
        && [ -x "$LPRE_PYTHON" ]
}

lpre_bootstrap() {
    local wanted rc=0
    wanted="$(cd "$LPRE_ROOT" && _lpre_fingerprint)" || return 1
    if _lpre_stamp_matches "$wanted"; then
        _lpre_say "reusing .venv (requirements.lock and setup files unchanged)"
        return 0
    fi
    # Serialise concurrent bootstraps (e.g. test.sh and run_sil.sh started together).
    exec {_lpre_lock_fd}>"$LPRE_ROOT/.venv.bootstrap.lock"
    flock "$_lpre_lock_fd"
    if _lpre_stamp_matches "$wanted"; then
        _lpre_say "reusing .venv (another bootstrap just finished it)"
    else
        _lpre_install "$wanted" || rc=$?
    fi
    flock -u "$_lpre_lock_fd"
    exec {_lpre_lock_fd}>&-
    if [ "$rc" -ne 0 ]; then
        _lpre_say "FAILED (exit $rc); .venv left without a stamp, the next run retries"
    fi
    return "$rc"
}

lpre_bootstrap || return 1 2>/dev/null || exit 1
export LPRE_ROOT LPRE_PYTHON
