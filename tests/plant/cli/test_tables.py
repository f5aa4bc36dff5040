"""A benchmark script's end: the table on stdout and 0, or one line on stderr and 1."""

from __future__ import annotations

import pytest

from lpre_plant.cli.tables import print_rows


class BenchFailed(RuntimeError):
    pass


def test_the_rows_go_to_stdout(capsys):
    assert print_rows(lambda: ["| a | b |", "|---|---|"]) == 0
    out = capsys.readouterr()
    assert out.out == "| a | b |\n|---|---|\n" and out.err == ""


def test_a_named_error_is_one_line_and_exit_1(capsys):
    def fail() -> list[str]:
        raise BenchFailed("bench: a probe failed")

    assert print_rows(fail, (BenchFailed,)) == 1
    out = capsys.readouterr()
    assert out.out == "" and out.err == "bench: a probe failed\n"


def test_any_other_error_is_not_swallowed():
    def broken() -> list[str]:
        raise KeyError("bug")

    with pytest.raises(KeyError):
        print_rows(broken, (BenchFailed,))
