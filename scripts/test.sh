#!/usr/bin/env bash
# Run the test suite: scripts/test.sh [pytest arguments...]
#
# Sets up .venv on first use (see scripts/bootstrap_venv.sh), then runs pytest
# with the configuration in pyproject.toml (tests/ by default, strict markers).
# Extra arguments go to pytest unchanged, e.g.
#   scripts/test.sh -m "not slow"
#   scripts/test.sh tests/test_interfaces.py -k unpack
# The exit status is pytest's: non-zero for failures, errors, bad usage and
# for a run that collected no test (pytest's 5).
set -euo pipefail

source "$(dirname "${BASH_SOURCE[0]}")/bootstrap_venv.sh"
cd "$LPRE_ROOT"

status=0
"$LPRE_PYTHON" -m pytest --strict-markers "$@" || status=$?
if [ "$status" -eq 5 ]; then
    echo "test.sh: pytest collected no tests; that counts as a failure" >&2
fi
exit "$status"
