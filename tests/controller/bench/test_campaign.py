"""Campaign runs (lpre_controller.bench.campaign): specs, holding, summary, and one run
scored both ways.

The last test runs one short nominal closed loop in process, writes the same
run's messages into an MCAP file laid out as the recorder lays them out, scores
that file through the recording path (scripts/report.py's
`lpre_plant.evaluation.report.report_recording`) and checks that the KPIs are
those of the in-process scoring, exactly. The campaign on Dask, a process pool
and in this process is in test_campaign_report.py.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from lpre_controller.bench.campaign import (
    RunResult,
    RunSpec,
    campaign_specs,
    digest,
    distribution,
    holds_from,
    reference_for,
    run_campaign,
    run_one,
    sil_command,
    summarise,
)
from lpre_controller.bench.closed_loop import ClosedLoopRun, run_closed_loop
from lpre_controller.bench.executors import SerialExecutor
from lpre_controller.errors import ControllerError
from lpre_controller.registry import build_controller
from lpre_plant.evaluation.report import report_recording
from lpre_plant.graph import contract as itf
from lpre_plant.model.nlss import engine_scaling
from lpre_plant.model.parameters import build_engine
from lpre_plant.recording.layout import msgtype_for
from lpre_plant.recording.qos import OfferedQos
from lpre_plant.recording.writer import BagWriter

# --- pieces ----------------------------------------------------------------------


@pytest.mark.parametrize(("args", "match"), [
    ((0, "mpc"), "at least one run"),
    ((3, "mpc", -1), "seed0 must be >= 0"),
], ids=["no-runs", "negative-seed0"])
def test_campaign_specs_errors(args, match):
    with pytest.raises(ControllerError, match=match):
        campaign_specs(*args)


def test_campaign_specs_seeds_and_window():
    specs = campaign_specs(3, "pid", seed0=10, t_end_s=2.0)
    assert [s.seed for s in specs] == [10, 11, 12]
    assert all(s.controller == "pid" and s.t_end_s == 2.0 for s in specs)


@pytest.mark.parametrize("setpoint", [(1.0, 5.25, 6.0), (1.0, 5.25, 6.0, -1.0)],
                         ids=["three-values", "negative"])
def test_run_spec_rejects_bad_setpoint(setpoint):
    with pytest.raises(ControllerError, match="setpoint must be 4 positive numbers"):
        RunSpec("mpc", setpoint=setpoint)


@pytest.mark.parametrize(("verified", "expected"), [
    (1.5, True), (1.9, True), (1.9000001, False), (None, False),
], ids=["early", "at-1.9", "just-after", "violated-at-end"])
def test_holds_from(verified, expected):
    assert holds_from({"constraints_verified_s": verified}) is expected


def test_sil_command_rebuilds_the_run():
    cmd = sil_command(RunSpec("lqr", setpoint=(1.2, 5.25, 6.0, 1.0), seed=42))
    assert cmd == ("scripts/sil.py --controller lqr --setpoint 1.2 5.25 6 1 --seed 42 "
                   "--out runs/lqr_seed42")


def test_distribution_counts_undefined_and_percentiles():
    d = distribution([1.0, None, 3.0, 2.0])
    assert (d["n"], d["n_undefined"]) == (3, 1)
    assert d["mean"] == pytest.approx(2.0) and d["p50"] == pytest.approx(2.0)
    assert d["std"] == pytest.approx(1.0)
    assert distribution([None]) == {"n": 0, "n_undefined": 1}


def _fake(seed: int, verified, errors=(0.1, 0.1, 0.1, 0.1), error: str | None = None):
    spec = RunSpec("mpc", seed=seed)
    if error is not None:
        return RunResult(spec, None, False, 1.9, "", {}, 1.0, error=error)
    names = ("p_CC", "MR_CC", "MR_GG", "MR_PI")
    kpis = {"settling_time_s": 2.0, "overshoot_pct": 1.0, "constraints_verified_s": verified,
            "static_error_pct": dict(zip(names, errors, strict=True)), "settled": True,
            "constraints_always_held": verified == 1.5, "settling_time_final_value_s": 2.0,
            "iae_p_CC_s": 0.01, "max_omega_H": 1.0, "max_omega_O": 1.0,
            "worst_violation": {"MR_CC": 0.0 if verified is not None else 0.2},
            "time_violated_s": {"MR_CC": 0.0 if verified is not None else 0.5}}
    return RunResult(spec, kpis, holds_from(kpis), 1.9, f"d{seed}", {"failed": 0}, 1.0)


def test_summary_rate_worst_runs_and_failures():
    results = [_fake(0, 1.5), _fake(1, None), _fake(2, 1.8, (2.0, 0.1, 0.1, 0.1)),
               _fake(3, 2.2), _fake(4, None, error="SolverError: boom\ntrace")]
    s = summarise(results, worst=3)
    assert s["constraint_hold_rate"] == pytest.approx(2 / 5)
    assert s["n_failed_runs"] == 1
    assert s["seeds_not_holding"] == [1, 3, 4]
    # failed first, then violated at the end, then verified late
    assert [r["seed"] for r in s["worst_runs"]] == [4, 1, 3]
    assert s["worst_runs"][0]["error"] == "SolverError: boom"
    assert s["violated_limits"]["MR_CC"]["seeds"] == [1]
    assert s["kpis"]["constraints_verified_s"]["n_undefined"] == 1
    assert "--seed 1 " in s["worst_runs"][1]["sil_command"]


def test_summary_of_nothing_is_an_error():
    with pytest.raises(ControllerError, match="no results"):
        summarise([])


def test_run_campaign_puts_results_in_spec_order():
    class Reversed(SerialExecutor):
        def map_unordered(self, fn, items):
            yield from reversed(list(super().map_unordered(fn, items)))

    specs = campaign_specs(3, "no-such-controller")
    results = run_campaign(specs, Reversed())
    assert [r.spec.seed for r in results] == [0, 1, 2]
    assert all(not r.ok and "no-such-controller" in r.error for r in results)


# --- one run, scored in process and from its recording ---------------------------


def _write_recording(path: Path, run: ClosedLoopRun, x_r, u_r) -> Path:
    """The run's messages as the recorder writes them: each vector packed by the graph
    contract, logged at its simulation time (data[0]); the reference latched first."""
    topics = (itf.TOPIC_REFERENCE, itf.TOPIC_STATE, itf.TOPIC_SECTIONS_CMD, itf.TOPIC_ANGLES)

    def put(writer: BagWriter, topic: str, t: float, values) -> None:
        msg = itf.pack(t, values, itf.VECTOR_TOPICS[topic].names)
        writer.write(topic, round(t * 1e9), serialize_message(msg))

    with BagWriter(path) as writer:
        for topic in topics:
            writer.add_topic(topic, msgtype_for(topic), [OfferedQos.from_spec(itf.qos_for(topic))])
        put(writer, itf.TOPIC_REFERENCE, 0.0, np.concatenate([x_r, u_r]))
        commands = dict(zip(run.t_ctrl.tolist(), run.u_cmd, strict=True))
        for k, t in enumerate(run.t.tolist()):
            if t in commands:  # the controller's command of this tick, then the state
                put(writer, itf.TOPIC_SECTIONS_CMD, t, commands[t])
            put(writer, itf.TOPIC_STATE, t, run.x[k])
            if k < len(run.alpha):
                put(writer, itf.TOPIC_ANGLES, t, run.alpha[k])
    return path


def test_a_run_scored_in_process_and_from_its_recording_gives_identical_kpis(tmp_path):
    spec = RunSpec("mpc", t_end_s=1.7)
    in_process = run_one(spec)
    assert in_process.ok, in_process.error
    x_r, u_r = reference_for(spec.setpoint)
    run = run_closed_loop(build_controller(spec.controller), x_r, u_r, spec.config(u_r))
    assert digest(run.x) == in_process.digest  # the same run, bit for bit
    path = _write_recording(tmp_path / "run.mcap", run, x_r, u_r)
    report = report_recording(path, engine_scaling(build_engine()), tmp_path / "report")
    recorded = json.loads((tmp_path / "report" / "kpis.json").read_text())
    assert recorded.pop("source")["u_topic"] == itf.TOPIC_SECTIONS_CMD
    # exact: the recording holds the same floats, and the reference's x_r flows give
    # the nominal mixture ratios to the last bit
    assert report.kpis.as_dict() == in_process.kpis
    assert recorded == in_process.kpis
