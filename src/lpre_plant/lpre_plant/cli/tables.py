"""How a benchmark script ends: its markdown table on stdout, or its one-line error."""

from __future__ import annotations

import sys
from collections.abc import Callable

__all__ = ["print_rows"]


def print_rows(make_rows: Callable[[], list[str]],
               errors: tuple[type[Exception], ...] = (RuntimeError,)) -> int:
    """Print the rows `make_rows()` returns (exit code 0), or the message of one of
    `errors` on stderr (exit code 1)."""
    try:
        rows = make_rows()
    except errors as err:
        print(err, file=sys.stderr)
        return 1
    print("\n".join(rows))
    return 0
