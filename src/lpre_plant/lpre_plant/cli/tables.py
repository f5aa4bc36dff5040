"""How a benchmark script ends: its markdown table on stdout, or its one-line error; the
main of a script whose only option is --repeat."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable

__all__ = ["print_rows", "repeat_table_main"]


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


def repeat_table_main(description: str, rows: Callable[[int], Iterable[str]]) -> None:
    """A benchmark script's main with one option, ``--repeat N`` (default 3): print the
    lines of `rows(N)` as each is measured."""
    from lpre_plant.cli import arg_types

    ap = arg_types.ArgumentParser(description=description)
    ap.add_argument("--repeat", type=arg_types.positive_int, default=3)
    args = ap.parse_args()
    for line in rows(args.repeat):
        print(line, flush=True)
