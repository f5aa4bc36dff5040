"""The MPC far from its reference: the operating-point model (robust_mpc.py).

* off (gate 0, the settings' default) or within the gate, nothing changes;
* the affine term is exact: from (x_o, u_o) the shifted prediction of the
  operating-point model is x_o + Gamma_o f_s(x_o, u_o), the first-order step;
* on those steps the integral state holds and the offset-free estimate keeps
  its value; `reset` drops the model; bad settings are refused by name;
* slow: the 0.7 -> 1.2 throttle step at 5 /s (scenario mixture_band), where the
  reference's model drove MR_CC to 27.7 and MR_PI to 13.6, holds every limit.
"""

from __future__ import annotations

import numpy as np
import pytest

from lpre_controller.errors import ControllerError
from lpre_controller.linear import zoh
from lpre_controller.mpc.robust_mpc import MPCController
from lpre_controller.settings import MPCSettings
from lpre_plant.model.nlss import build_fs


@pytest.fixture(scope="module")
def model():
    return build_fs()


@pytest.fixture(scope="module")
def references():
    """(x_r, u_r) of the preprocessor at p_CC_r 0.7 and 1.2 (nominal mixture ratios)."""
    from lpre_preproc.equilibrium import build_preprocessor

    pre = build_preprocessor()
    out = {}
    for p in (0.7, 1.2):
        ref = pre.solve((p, 5.25, 6.0, 1.0))
        out[p] = (np.asarray(ref.x_r, dtype=float), np.asarray(ref.u_r, dtype=float))
    return out


def test_off_or_within_the_gate_is_the_reference_model(model, references):
    x_lo, u_lo = references[0.7]
    x_hi, u_hi = references[1.2]
    off = MPCController(model, MPCSettings())
    off.reset(x_hi, u_hi, u_lo)
    _, status = off.step(x_lo, 1.8)  # 40 % away, but the setting is off
    assert off.operating_point is None and not status.solver_path.startswith("op+")
    near = MPCController(model, MPCSettings(operating_point_gate=0.2))
    near.reset(x_lo, u_lo)
    _, status = near.step(x_lo, 1.8)  # at the reference
    assert near.operating_point is None and not status.solver_path.startswith("op+")


def test_affine_term_is_the_first_order_step(model, references):
    x_o, u_o = references[0.7]
    x_r, u_r = references[1.2]
    mpc = MPCController(model, MPCSettings(operating_point_gate=0.2, offset_free=True))
    mpc.reset(x_r, u_r, u_o)
    z_before = mpc.integral_state
    d_before = mpc.disturbance_estimate
    _, status = mpc.step(x_o, 1.8)
    op = mpc.operating_point
    assert op is not None and status.solver_path.startswith("op+")
    np.testing.assert_array_equal(op.x_o, x_o)
    np.testing.assert_array_equal(op.u_o, u_o)
    lin = op.problem.lin
    sh = op.shift
    # the steady-state equation of the shift holds whether or not its box cut it
    np.testing.assert_allclose((np.eye(12) - lin.a_d) @ sh.dx_s - lin.b_d @ sh.du_s,
                               (np.eye(12) - lin.a_d) @ (x_o - x_r)
                               - lin.b_d @ (u_o - u_r)
                               + zoh(lin.a_c, model.rhs(x_o, u_o)[:, None], 0.01)[1].ravel(),
                               atol=1e-10)
    x_next = (x_r + sh.dx_s + lin.a_d @ (x_o - x_r - sh.dx_s)
              + lin.b_d @ (u_o - u_r - sh.du_s))
    step = zoh(lin.a_c, np.asarray(model.rhs(x_o, u_o), dtype=float)[:, None], 0.01)[1]
    np.testing.assert_allclose(x_next, x_o + step.ravel(), atol=1e-10)
    # the operating point's gains, the reference's centre
    np.testing.assert_array_equal(lin.x_r, x_r)
    assert abs(lin.b_d[7, 0] - mpc.problem.lin.b_d[7, 0]) > 0.3  # mdot_VCH on A_VCH
    np.testing.assert_array_equal(mpc.integral_state, z_before)
    np.testing.assert_array_equal(mpc.disturbance_estimate, d_before)
    # kept while neither the command nor the tracked quantities moved by the step
    mpc.step(x_o, 1.81)
    assert mpc.operating_point is op
    mpc.reset(x_r, u_r)
    assert mpc.operating_point is None


@pytest.mark.parametrize("field, value", [("operating_point_gate", -0.1),
                                          ("operating_point_step", 0.0)])
def test_bad_settings_are_refused(field, value):
    with pytest.raises(ControllerError, match=field):
        MPCSettings(**{field: value})


@pytest.mark.slow
def test_fast_throttle_step_keeps_mixture_ratios():
    """Scenario mixture_band (0.7 -> 1.2 at 1.8 s, 5 /s), in process, about 20 s."""
    from lpre_controller.bench.scenario import load_scenario
    from lpre_controller.bench.schedule import ReferenceGrid, ReferenceSchedule, run_scheduled
    from lpre_controller.registry import build_controller
    from lpre_plant.evaluation.scoring import score_run
    from lpre_plant.model.nlss import engine_scaling
    from lpre_plant.model.parameters import build_engine
    from lpre_preproc.equilibrium import build_preprocessor

    sc = load_scenario("mixture_band")
    assert sc.throttle is not None
    grid = ReferenceGrid.from_solver(build_preprocessor().solve, np.linspace(0.7, 1.2, 11))
    sched = ReferenceSchedule(grid, sc.throttle, rate_max_per_s=sc.throttle_rate_max_per_s)
    run = run_scheduled(build_controller("mpc"), sched, sc.run_config())
    scaling = engine_scaling(build_engine())
    mr_cc, mr_gg, mr_pi = scaling.mixture_ratios(run.x[run.t >= 1.5])
    # measured 5.55..6.30 and 4.69..5.48 (before the operating-point model:
    # MR_CC up to 27.7, MR_PI up to 13.6); bands (5, 7) and (4.5, 6)
    assert 5.0 < mr_cc.min() and mr_cc.max() < 7.0
    assert 4.5 < mr_pi.min() and mr_pi.max() < 6.0
    assert any(s.solver_path.startswith("op+") for s in run.status)
    assert all(int(s.status) == 0 for s in run.status)
    kpis = score_run(run.t, run.x, run.t_ctrl, run.u_cmd, (1.2, 5.25, 6.0, 1.0),
                     scaling).kpis
    assert kpis.constraints_verified_s is not None
    assert kpis.constraints_verified_s <= 1.5 + 1e-9
