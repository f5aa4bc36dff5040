"""The one scoring path (lpre_plant.evaluation.scoring): commands held onto the state times,
their rates checked, on runs whose states and commands come on their own time bases."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from kpi_signals import DT, commanded_run, toy_scaling
from lpre_plant.errors import KpiError
from lpre_plant.evaluation.recorded_run import RunArrays
from lpre_plant.evaluation.scoring import (
    RATE_TOLERANCE,
    ScoredRun,
    command_rates,
    hold,
    score_run,
    scoring_limits,
)
from lpre_plant.model.limits import nominal_limits
from lpre_plant.model.scaling import Scaling


@pytest.fixture(scope="module")
def scaling() -> Scaling:
    return toy_scaling()


def score(run: RunArrays, scaling: Scaling, **kwargs) -> ScoredRun:
    return score_run(run.t_x_s, run.x, run.t_u_s, run.u, run.setpoint, scaling, **kwargs)


def test_commands_are_held_onto_the_state_times(scaling):
    # rates off: the 1.6 -> 1.0 step at 1.9 s would also break the A_VGC rate limit
    r = score(commanded_run(), scaling, check_rates=False)
    t, u = r.aligned.t_s, r.aligned.u
    assert t[0] == pytest.approx(1.5)  # states before the first command are dropped
    assert u.shape == (len(t), 5)
    i = int(np.searchsorted(t, 1.895))
    assert u[i, 4] == 1.6 and u[i + 5, 4] == 1.0  # 1.895 holds 1.89, 1.900 holds 1.90
    assert 1.9 - DT <= r.kpis.constraints_verified_s <= 1.9
    assert r.kpis.time_violated_s["A_VGC"] == pytest.approx(0.4, abs=1e-9)
    assert r.aligned.u_rate is None


def test_command_rates_are_checked_unless_told_not_to(scaling):
    # A_VGC commanded 1.0 -> 1.3 (inside its bound) in one 10 ms step at 2 s: 30 /s,
    # ten times its 3.014 /s sectional velocity limit
    step = commanded_run(u_max_until=0.0)
    step.u[step.t_u_s >= 2.0, 4] = 1.3
    plain = score(step, scaling, check_rates=False)
    rated = score(step, scaling)
    assert plain.kpis.constraints_always_held
    assert rated.kpis.worst_violation["rate_VGC"] == pytest.approx(30.0 - 3.01406584, rel=1e-6)
    assert rated.kpis.time_violated_s["rate_VGC"] == pytest.approx(0.01, abs=1e-9)
    assert 2.0 < rated.kpis.constraints_verified_s <= 2.01


@pytest.mark.parametrize(
    ("change", "match"),
    [
        pytest.param({"u": np.ones((151, 4))}, r"sections must be \(M, 5\)", id="u-4-columns"),
        pytest.param({"t_x_s": np.linspace(0.0, 1.0, 1601)}, "fewer than 2 state samples",
                     id="states-before-commands"),
        pytest.param({"x": np.ones((1601, 11))}, r"states must be \(N, 12\)", id="x-11-columns"),
        pytest.param({"t_u_s": np.linspace(3.0, 1.5, 151)}, "must not decrease",
                     id="commands-backwards"),
    ],
)
def test_bad_arrays_are_rejected(scaling, change, match):
    bad = dataclasses.replace(commanded_run(), **change)
    with pytest.raises(KpiError, match=match):
        score(bad, scaling)


def test_the_last_of_commands_sharing_a_stamp_counts(scaling):
    # a command re-sent for the same tick supersedes the first, and gives no rate
    run_ = commanded_run(u_max_until=0.0)
    t_u = np.insert(run_.t_u_s, 50, run_.t_u_s[50])
    u = np.insert(run_.u, 50, 1.4, axis=0)  # first copy at 2.0 s: 1.4, second: 1.0
    r = score(dataclasses.replace(run_, t_u_s=t_u, u=u), scaling)
    assert r.kpis.constraints_always_held
    np.testing.assert_allclose(r.aligned.u, 1.0)


def test_rates_are_backward_differences_and_hold_refuses_earlier_times():
    t = np.array([0.0, 0.01, 0.03])
    u = np.array([[1.0] * 5, [1.02] * 5, [1.0] * 5])
    np.testing.assert_allclose(command_rates(t, u)[:, 0], [0.0, 2.0, -1.0])
    np.testing.assert_array_equal(hold(t, u, [0.0, 0.02, 0.03])[:, 0], [1.0, 1.02, 1.0])
    with pytest.raises(KpiError, match="before the first source sample"):
        hold(t, u, [-0.001])


def test_scoring_limits_widen_only_the_rate_bounds():
    nominal, scoring = nominal_limits(), scoring_limits()
    np.testing.assert_array_equal(scoring.u_rate_max,
                                  nominal.u_rate_max * (1.0 + RATE_TOLERANCE))
    np.testing.assert_array_equal(scoring.u_max, nominal.u_max)
    assert (scoring.mr_cc, scoring.omega_max) == (nominal.mr_cc, nominal.omega_max)
