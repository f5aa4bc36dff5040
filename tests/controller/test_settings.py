"""Bad settings, references and states raise ControllerError with a clear message."""

from __future__ import annotations

import numpy as np
import pytest

from lpre_controller.baselines.open_loop import build_open_loop
from lpre_controller.errors import ControllerError
from lpre_controller.mpc.robust_mpc import MPCController, build_mpc
from lpre_controller.settings import LQRSettings, MPCSettings, OpenLoopSettings, PIDSettings
from lpre_plant.model.nlss import build_fs

MPC_BAD = [
    ({"dt_s": 0.0}, r"dt_s: expected a finite value in \(0"),
    ({"dt_s": float("nan")}, "dt_s"),
    ({"n_p": 2.5}, "n_p: expected an integer"),
    ({"n_u": 0}, "n_u: expected an integer >= 1"),
    ({"n_u": 11}, "n_u must not exceed n_p"),
    ({"q_diag": (1.0,) * 11}, "q_diag: expected 12 elements, got 11"),
    ({"q_diag": "ones"}, "q_diag: expected a sequence"),
    ({"q_diag": (0.0,) * 12}, "q_k_diag defaults to q_diag"),
    ({"r_diag": (1.0, 1.0, 0.0, 1.0, 1.0)}, r"r_diag: every element must be > 0"),
    ({"s_diag": (1.0, -0.1, 0.1, 0.1, 0.1)}, r"s_diag: every element must be >= 0"),
    ({"k_i_diag_1_s": (1.0, 1.0, float("inf"), 1.0, 1.0)}, "k_i_diag_1_s: elements must be fin"),
    ({"kappa_fraction": 1.0}, r"kappa_fraction: expected a finite value in \(0.0, 1.0\)"),
    ({"n_scenarios": 13}, "at most 12 modes"),
    ({"disturbance_modulus": -0.1}, "disturbance_modulus"),
    ({"disturbance_profile": "sometimes"}, "disturbance_profile: expected one of constant, "),
    ({"terminal_scope": "all"}, "terminal_scope: expected one of"),
    ({"solver": "osqp"}, "solver: expected one of daqp, ipopt"),
    ({"mirror_scenarios": "yes"}, "mirror_scenarios: expected a bool"),
    ({"state_slack_penalty": 0.0}, "state_slack_penalty"),
    ({"ipopt_tol": 0.1}, "ipopt_tol"),
    ({"max_cuts": -1}, "max_cuts: expected an integer >= 0"),
    ({"integral_states": "flows"}, "integral_states: expected one of x_z, setpoints"),
    ({"integral_states": "setpoints", "s_diag": (1.0,) * 5}, "s_diag: expected 4 elements"),
]


@pytest.mark.parametrize(("kwargs", "match"), MPC_BAD, ids=[next(iter(k)) + "-" + str(i)
                                                          for i, (k, _) in enumerate(MPC_BAD)])
def test_bad_mpc_settings_raise(kwargs, match):
    with pytest.raises(ControllerError, match=match):
        MPCSettings(**kwargs)


@pytest.mark.parametrize(
    ("cls", "kwargs", "match"),
    [
        (PIDSettings, {"ti_s": (0.1, 0.1, 0.0, 0.1)}, "ti_s: every element must be > 0"),
        (PIDSettings, {"loop_gain": (1.0, 1.0)}, "loop_gain: expected 4 elements, got 2"),
        (PIDSettings, {"td_s": (0.0, 0.0, -1.0, 0.0)}, "td_s: every element must be >= 0"),
        (LQRSettings, {"s_diag": (1.0,) * 5}, "s_diag: expected 4 elements, got 5"),
        (LQRSettings, {"r_diag": (1.0,) * 4}, "r_diag: expected 5 elements"),
        (OpenLoopSettings, {"rate_limited": 1}, "rate_limited: expected a bool"),
    ],
    ids=["pid-ti", "pid-gain-len", "pid-td", "lqr-s-len", "lqr-r-len", "ol-flag"],
)
def test_bad_baseline_settings_raise(cls, kwargs, match):
    with pytest.raises(ControllerError, match=match):
        cls(**kwargs)


@pytest.mark.parametrize("cls", [MPCSettings, PIDSettings, LQRSettings, OpenLoopSettings],
                         ids=lambda c: c.__name__)
def test_from_dict_rejects_unknown_keys_and_accepts_known(cls):
    with pytest.raises(ControllerError, match=r"unrecognised settings \['bogus'\]"):
        cls.from_dict({"bogus": 1})
    assert cls.from_dict({"dt_s": 0.01}) == cls()


def test_settings_are_frozen():
    with pytest.raises(AttributeError):
        MPCSettings().n_p = 3  # type: ignore[misc]


@pytest.fixture(scope="module")
def fs():
    return build_fs()


@pytest.mark.parametrize(
    ("x_r", "u_r", "match"),
    [
        (np.ones(11), np.ones(5), "x_r: expected 12 elements, got 11"),
        (np.ones(12), np.ones(6), "u_r: expected 5 elements, got 6"),
        (np.r_[np.ones(11), np.nan], np.ones(5), "x_r: elements must be finite"),
        (np.r_[np.ones(11), -1.0], np.ones(5), "x_r: a reference state must be positive"),
        (np.ones(12), np.zeros(5), "u_r: reference sections must be positive"),
    ],
    ids=["x-len", "u-len", "x-nan", "x-neg", "u-zero"],
)
def test_bad_reference_raises(fs, x_r, u_r, match):
    mpc = MPCController(fs)
    with pytest.raises(ControllerError, match=match):
        mpc.reset(x_r, u_r)
    ol = build_open_loop(fs)
    with pytest.raises(ControllerError, match=match):
        ol.reset(x_r, u_r)


def test_step_checks_state_and_needs_a_reference(fs):
    with pytest.raises(ControllerError, match="no reference"):
        MPCController(fs).step(np.ones(12), 0.0)
    mpc = build_mpc(fs)
    with pytest.raises(ControllerError, match="x: expected 12 elements, got 3"):
        mpc.step(np.ones(3), 0.0)
    with pytest.raises(ControllerError, match="reference: expected 17 elements"):
        mpc.set_reference(np.ones(12))
    with pytest.raises(ControllerError, match="settings: expected MPCSettings"):
        MPCController(fs, PIDSettings())  # type: ignore[arg-type]
