"""The transport benchmark's roles refuse a way of sending they do not know, before they
touch ROS; its table names every way (the figures come from scripts/bench_transport.py)."""

from __future__ import annotations

import pytest

from lpre_plant.graph import transport_benchmark as tb


@pytest.mark.parametrize("role", [tb.publisher, tb.subscriber])
def test_an_unknown_mode_is_refused(role):
    with pytest.raises(ValueError, match="mode must be one of executor, pump, wire"):
        role("carrier pigeon", 10)


def test_the_table_has_a_row_per_mode_and_the_ratios(monkeypatch):
    cost = {"executor": (400.0, 160.0), "pump": (200.0, 160.0), "wire": (150.0, 110.0)}
    seen = []

    def fake_pair(_cmd, mode, n):
        seen.append(mode)
        sub, pub = cost[mode]
        return {"cpu_us_per_msg": sub, "cpu_us_per_publish": pub, "received": n}

    monkeypatch.setattr(tb, "one_pair", fake_pair)
    rows = tb.transport_rows(["x"], 100, 2)
    assert seen == list(tb.MODES) * 2  # interleaved
    assert "| serialized bytes (graph.wire), InputPump | 150 us | 110 us |" in rows
    assert rows[-1] == ("| executor / pump, pump / wire (subscriber) | 2.0, 1.33 | "
                        "pump / wire 1.45 |")
