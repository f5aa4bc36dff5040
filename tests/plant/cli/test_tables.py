"""A benchmark script's end: the table on stdout and 0, or one line on stderr and 1; a
--repeat script's main."""

from __future__ import annotations

import sys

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


def test_repeat_table_main_passes_the_repeat_and_prints_each_line(monkeypatch, capsys):
    from lpre_plant.cli.tables import repeat_table_main

    monkeypatch.setattr(sys, "argv", ["bench", "--repeat", "4"])
    repeat_table_main("a bench", lambda n: (f"| row {i} of {n} |" for i in range(2)))
    assert capsys.readouterr().out == "| row 0 of 4 |\n| row 1 of 4 |\n"


def test_repeat_table_main_refuses_a_repeat_below_one(monkeypatch, capsys):
    from lpre_plant.cli.tables import repeat_table_main

    monkeypatch.setattr(sys, "argv", ["bench", "--repeat", "0"])
    with pytest.raises(SystemExit) as err:
        repeat_table_main("a bench", lambda n: iter(()))
    assert err.value.code == 2 and "--repeat" in capsys.readouterr().err
