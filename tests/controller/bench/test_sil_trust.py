"""The launcher's trust checks without a graph: the verdict on foreign publishers
(lockstep and input topics fail, unless allowed) and the nodes' drop counts read from
their last log lines into kpis.json."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from lpre_controller.bench import sil_graph
from lpre_controller.bench.graph_processes import (
    FOREIGN_CHECK_S,
    ForeignCheck,
    GraphProcesses,
    StopSignals,
)
from lpre_controller.bench.sil_graph import SilRun
from lpre_plant.graph.publishers import DISCOVERY_SETTLE_S, ForeignPublisher

ON_STATE = ForeignPublisher("/lpre/state", "intruder", "/")
ON_OUTPUTS = ForeignPublisher("/lpre/outputs", "spy", "/ns")


class FakeWatch:
    def __init__(self, found: list[ForeignPublisher], age_s: float = 1e9) -> None:
        self.found, self.looks = found, 0
        self.created_s = time.monotonic() - age_s

    def age_s(self) -> float:
        return time.monotonic() - self.created_s

    def foreign(self) -> list[ForeignPublisher]:
        self.looks += 1
        return list(self.found)


def _check(watch: FakeWatch, fatal: bool = True) -> ForeignCheck:
    return ForeignCheck(watch, fatal, lambda text: print(f"sil: {text}", file=sys.stderr))  # type: ignore[arg-type]


def test_a_foreign_publisher_on_an_input_topic_fails_a_lockstep_run(tmp_path, capsys):
    check = _check(FakeWatch([ON_OUTPUTS, ON_STATE]))
    why = check()
    assert why is not None and "/intruder publishes /lpre/state" in why
    assert "spy" not in why and "--allow-foreign-publishers" in why
    err = capsys.readouterr().err.splitlines()
    assert err == ["sil: foreign publisher: /ns/spy publishes /lpre/outputs",
                   "sil: foreign publisher: /intruder publishes /lpre/state"]
    check()
    assert capsys.readouterr().err == ""  # each one named once


@pytest.mark.parametrize("options", [{"allow_foreign": True}, {"realtime": True}, {}])
def test_allowed_or_realtime_runs_go_on_naming_them(tmp_path, capsys, options):
    run = SilRun(controller="lqr", setpoint=(1.0, 5.25, 6.0, 1.0), out=tmp_path, **options)
    assert sil_graph.foreign_is_fatal(run) is not bool(options)
    check = _check(FakeWatch([ON_STATE]), sil_graph.foreign_is_fatal(run))
    assert (check() is None) is bool(options)
    assert "intruder publishes /lpre/state" in capsys.readouterr().err


def test_a_foreign_publisher_on_an_output_only_is_named_not_fatal(tmp_path, capsys):
    assert _check(FakeWatch([ON_OUTPUTS]))() is None
    assert "spy publishes /lpre/outputs" in capsys.readouterr().err


def test_the_run_looks_again_every_check_period(tmp_path):
    watch = FakeWatch([])
    check = _check(watch)
    assert check(100.0) is None and watch.looks == 1
    assert check(100.0 + FOREIGN_CHECK_S / 2) is None and watch.looks == 1
    watch.found = [ON_STATE]
    assert check(100.0 + FOREIGN_CHECK_S) is not None and watch.looks == 2


def test_drop_counts_come_from_each_nodes_last_line(tmp_path):
    graph = GraphProcesses({}, tmp_path / "logs", tmp_path)
    lines = {
        "controller": ['[lpre_controller] dropped 1 message(s) {"/lpre/state": {"past": 1}}',
                       "noise",
                       '[lpre_controller] dropped 3 message(s) {"/lpre/state": {"unsigned": 3}}'],
        "plant": ["[lpre_plant] dropped 0 message(s) {}"],
        "actuator": ["killed before its last line"],
        "conversion": ["[lpre_conversion] dropped 2 message(s) {not json"],
    }
    for name, text in lines.items():
        graph.log_path(name).write_text("\n".join(text) + "\n")
        graph.procs[name] = None  # type: ignore[assignment]  # only the names are read
    assert graph.drop_counts() == {"lpre_controller": {"/lpre/state": {"unsigned": 3}}}


def test_drop_counts_go_into_kpis_json(tmp_path):
    kpis = tmp_path / "kpis.json"
    kpis.write_text(json.dumps({"overshoot_pct": 1.0, "source": {}}))
    drops = {"lpre_controller": {"/lpre/state": {"unsigned": 3, "bad code": 1}}}
    sil_graph._record_drops(kpis, drops)
    assert json.loads(kpis.read_text()) == {"overshoot_pct": 1.0, "source": {},
                                           "dropped_messages": drops}
    assert (sil_graph._describe_drops(drops)
            == "lpre_controller: /lpre/state 1 bad code, 3 unsigned")


def _graph_with(tmp_path, **procs: subprocess.Popen) -> GraphProcesses:
    graph = GraphProcesses({}, tmp_path / "logs", tmp_path)
    graph.procs.update(procs)
    return graph


def test_the_plant_starts_only_once_the_watch_has_seen_the_graph_long_enough(tmp_path):
    """A publisher that was on the domain before the launch is found by a new participant
    within one periodic announcement: the gate waits for the watch's age, then looks."""
    watch = FakeWatch([ON_STATE], age_s=DISCOVERY_SETTLE_S - 0.3)
    check = _check(watch)
    assert 0.2 < check.settle_left_s() <= 0.3
    t0 = time.monotonic()
    why = sil_graph._settle_discovery(_graph_with(tmp_path), StopSignals(), check)
    assert time.monotonic() - t0 >= 0.25 and watch.looks == 1
    assert why is not None and "/intruder publishes /lpre/state" in why
    old = FakeWatch([], age_s=DISCOVERY_SETTLE_S + 1.0)
    t0 = time.monotonic()
    assert sil_graph._settle_discovery(_graph_with(tmp_path), StopSignals(), _check(old)) is None
    assert time.monotonic() - t0 < 0.1 and old.looks == 1  # old enough: no wait


def test_a_node_that_ends_while_discovery_settles_fails_the_run(tmp_path):
    done = subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"])
    done.wait()
    why = sil_graph._settle_discovery(_graph_with(tmp_path, controller=done), StopSignals(),
                                      _check(FakeWatch([], age_s=0.0)))
    assert why is not None and "controller exited with code 3 before the run began" in why


def test_a_foreign_publisher_found_only_when_the_plant_has_ended_still_fails_the_run(
        tmp_path):
    plant = subprocess.Popen([sys.executable, "-c", "pass"])
    plant.wait()
    watch = FakeWatch([ON_STATE])
    check = _check(watch)
    check.next_s = time.monotonic() + 1e6  # no periodic look is due
    run = SilRun(controller="lqr", setpoint=(1.0, 5.25, 6.0, 1.0), out=tmp_path)
    why = sil_graph._watch(_graph_with(tmp_path, plant=plant), run, StopSignals(),
                           time.monotonic(), check)
    assert why is not None and "/intruder publishes /lpre/state" in why and watch.looks == 1
