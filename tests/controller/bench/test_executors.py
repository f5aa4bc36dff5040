"""Executors of a campaign (lpre_controller.bench.executors): order, indices, the registry's errors.

The campaign on a Dask cluster and on a process pool is run end to end in
tests/controller/bench/test_campaign_report.py.
"""

from __future__ import annotations

import pytest

from lpre_controller.bench.executors import SerialExecutor, make_executor
from lpre_controller.errors import ControllerError


def _square(v: int) -> int:
    return v * v


def test_serial_executor_keeps_order_and_indices():
    with SerialExecutor() as ex:
        got = list(ex.map_unordered(_square, [3, 1, 2]))
    assert got == [(0, 9), (1, 1), (2, 4)]


def test_process_executor_returns_every_index():
    with make_executor("process", workers=2) as ex:
        got = dict(ex.map_unordered(_square, list(range(6))))
    assert got == {i: i * i for i in range(6)}


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"kind": "threads"}, "unknown executor 'threads'"),
    ({"kind": "dask"}, "needs a scheduler address"),
    ({"kind": "process", "workers": 0}, "workers must be >= 1"),
], ids=["unknown-kind", "dask-without-address", "zero-workers"])
def test_make_executor_errors(kwargs, match):
    with pytest.raises(ControllerError, match=match):
        make_executor(**kwargs)
