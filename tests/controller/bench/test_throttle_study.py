"""The throttle study (lpre_controller.bench.throttle_study) on a short ramp."""

from __future__ import annotations

import json

from lpre_controller.bench.schedule import ThrottleProfile
from lpre_controller.bench.throttle_study import ThrottleStudy, run_throttle_study


def test_throttle_study_short_ramp(tmp_path):
    """A short ramp 1.0 -> 0.95 right after 1.6 s: the study runs, writes its files,
    the tracked setpoint respects the rate limit and the MPC re-linearises along it."""
    study = ThrottleStudy(controllers=("mpc",),
                          profile=ThrottleProfile(((1.6, 1.0), (1.7, 0.95), (2.0, 0.95))),
                          t_end_s=2.0, grid_step=0.05, rate_per_s=0.5)
    outcome = run_throttle_study(study, tmp_path, "scripts/throttle.py (test)")
    assert outcome.failures == () and outcome.files
    doc = json.loads((tmp_path / "throttle.json").read_text())
    res = doc["results"]["mpc"]
    assert doc["grid_p_CC_r"] == [0.95, 1.0]
    assert res["relinearisations"] >= 5
    assert res["failed_steps"] == 0
    assert [p["p_CC_r"] for p in res["plateaus"]] == [0.95]
    for name in ("throttle_tracking.png", "throttle_constraints.png", "throttle_map.png",
                 "throttle.md"):
        assert (tmp_path / name).stat().st_size > 0
