"""Bumpless hand-over from the start sequencer to every controller (issue #13).

At the hand-over instant the controller is reset on the reference with the
sequencer's last command u_prev and then handed the measured state
(`Controller.hand_over`). Checked here at the plant state of the start
sequence at 1.5 s and at 1.2 s, nominal engine and reference:
* the first command is within one rate-limited step of u_prev, for every
  controller, and stays so when reset was given another command;
* the PID and the LQR continue u_prev exactly (their unclipped first command
  is u_prev), while without the hand-over their first command hits the rate
  limit; the PID's integrators alone match its four paired valves;
* the open loop and the MPC keep their commands; the MPC keeps its integral
  state and disturbance estimate;
* in the closed loop (in process) no command moves by more than one
  rate-limited step over the first 0.1 s and p_CC is within 1 % of its
  reference by 3 s; the PID and the LQR make fewer rate-limited moves there
  than without the hand-over.
"""

from __future__ import annotations

from functools import cache
from typing import Any, cast

import numpy as np
import pytest

from lpre_controller.baselines.pid import HELD, PAIRING, PIDController
from lpre_controller.bench.closed_loop import run_closed_loop
from lpre_controller.bench.tuning import P_CC, point_references
from lpre_controller.errors import ControllerError
from lpre_controller.mpc.robust_mpc import MPCController
from lpre_controller.registry import build_controller
from lpre_plant.model.nlss import build_fs
from lpre_plant.model.run_config import RunConfig, initial_command_sections, plant_at_start

KINDS = ("mpc", "pid", "lqr", "ol")
HANDOVERS_S = (1.5, 1.2)
TOL = 1e-12  # on |du| <= rate dt: the limiter clips exactly, this is rounding only
SETTLE_BAND = 0.01  # p_CC within 1 % of its reference ...
SETTLED_FROM_S = 2.9  # ... over the last 0.1 s of the run (to 3 s)
FIRST_S = 0.1  # the window after the hand-over in which no command may jump


@cache
def _reference() -> Any:
    refs, _ = point_references()
    return refs["nominal"]


def _config(t_s: float, t_end_s: float = 3.0) -> RunConfig:
    """A window starting at the hand-over t_s (the plant as the start sequence left it)."""
    return RunConfig(t_start_s=t_s, handover_s=t_s, t_end_s=t_end_s,
                     start_sections=tuple(_reference().u_r))


@cache
def _at(t_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The measured state of the start sequence at t_s and its last command there."""
    cfg = _config(t_s)
    plant, _ = plant_at_start(cfg)
    return plant.measured_state(), np.asarray(initial_command_sections(cfg), dtype=float)


def _rate_step(ctrl: Any) -> np.ndarray:
    return np.asarray(ctrl.inputs.rate_max_1_s) * ctrl.settings.dt_s


def _first_command(kind: str, t_s: float, hand_over: bool = True,
                   reset_u_prev: bool = True, **attrs: Any) -> tuple[Any, np.ndarray]:
    x, u_prev = _at(t_s)
    ref = _reference()
    ctrl = build_controller(kind)
    for name, value in attrs.items():
        setattr(ctrl, name, value)
    ctrl.reset(ref.x_r, ref.u_r, u_prev if reset_u_prev else None)
    if hand_over:
        ctrl.hand_over(x, u_prev)
    u, _ = ctrl.step(x, t_s)
    return ctrl, u


@pytest.mark.parametrize("t_s", HANDOVERS_S)
@pytest.mark.parametrize("kind", KINDS)
def test_first_command_is_within_one_rate_step_of_the_sequence(kind, t_s):
    _, u_prev = _at(t_s)
    ctrl, u = _first_command(kind, t_s)
    assert np.all(np.abs(u - u_prev) <= _rate_step(ctrl) + TOL)


@pytest.mark.parametrize("t_s", HANDOVERS_S)
@pytest.mark.parametrize("kind", KINDS)
def test_hand_over_sets_the_command_in_force(kind, t_s):
    """Reset with u_r in force; the hand-over's u_prev is what the first step starts from."""
    _, u_prev = _at(t_s)
    ctrl, u = _first_command(kind, t_s, reset_u_prev=False)
    step = _rate_step(ctrl)
    assert np.any(np.abs(u_prev - _reference().u_r) > step)  # else this could not fail
    assert np.all(np.abs(u - u_prev) <= step + TOL)


@pytest.mark.parametrize("t_s", HANDOVERS_S)
@pytest.mark.parametrize("kind", ["pid", "lqr"])
def test_pid_and_lqr_continue_the_sequence_command(kind, t_s):
    """Bumpless: the first command is u_prev, and is not clipped (u_prev is inside the
    section bounds, where a clipped command cannot land on u_prev)."""
    _, u_prev = _at(t_s)
    ctrl, u = _first_command(kind, t_s)
    assert np.all(u_prev > ctrl.inputs.u_min) and np.all(u_prev < ctrl.inputs.u_max)
    np.testing.assert_allclose(u, u_prev, rtol=0.0, atol=1e-9)
    np.testing.assert_array_equal(ctrl.hand_over_gap, np.zeros(5))


@pytest.mark.parametrize("t_s", HANDOVERS_S)
@pytest.mark.parametrize("kind", ["pid", "lqr"])
def test_without_hand_over_pid_and_lqr_first_command_hits_the_rate_limit(kind, t_s):
    _, u_prev = _at(t_s)
    ctrl, u = _first_command(kind, t_s, hand_over=False)
    assert np.max(np.abs(u - u_prev) / _rate_step(ctrl)) >= 1.0 - 1e-9


@pytest.mark.parametrize("t_s", HANDOVERS_S)
def test_pid_integrators_alone_match_the_paired_valves(t_s):
    """Without the bias, the PID's structure leaves only the held valve's gap."""
    _, u_prev = _at(t_s)
    ctrl, u = _first_command("pid", t_s, bias_on_hand_over=False)
    paired = [j for _, j in PAIRING]
    np.testing.assert_allclose(u[paired], u_prev[paired], rtol=0.0, atol=1e-9)
    gap = ctrl.hand_over_gap
    np.testing.assert_array_equal(gap[paired], np.zeros(4))
    assert gap[HELD] == pytest.approx(_reference().u_r[HELD] - u_prev[HELD], abs=1e-12)
    assert abs(gap[HELD]) > 1e-3  # the held valve does start away from u_r
    toward = np.sign(gap[HELD])
    assert toward * (u[HELD] - u_prev[HELD]) > 0.0  # it moves towards u_r


@pytest.mark.parametrize("t_s", HANDOVERS_S)
def test_lqr_hand_over_leaves_its_integral_states_at_zero(t_s):
    ctrl, _ = _first_command("lqr", t_s, bias_on_hand_over=False)
    # the first step integrated once from zero, conditionally (clipped: held)
    z = ctrl.integral_state
    assert np.max(np.abs(z)) < 1e-2


@pytest.mark.parametrize("t_s", HANDOVERS_S)
@pytest.mark.parametrize("kind", ["ol", "mpc"])
def test_open_loop_and_mpc_commands_are_those_of_a_plain_reset(kind, t_s):
    """Both take only u_prev: with the same u_prev at reset, the same first commands."""
    x, _ = _at(t_s)
    with_ho, plain = (_first_command(kind, t_s, hand_over=h) for h in (True, False))
    np.testing.assert_array_equal(with_ho[1], plain[1])
    u_a, u_b = with_ho[1], plain[1]
    for k in range(1, 5):
        u_a, _ = with_ho[0].step(x, t_s + 0.01 * k)
        u_b, _ = plain[0].step(x, t_s + 0.01 * k)
    np.testing.assert_array_equal(u_a, u_b)
    if kind == "mpc":
        np.testing.assert_array_equal(with_ho[0].integral_state, plain[0].integral_state)
        np.testing.assert_array_equal(with_ho[0].disturbance_estimate,
                                      plain[0].disturbance_estimate)


def test_open_loop_hand_over_moves_towards_its_final_command():
    ctrl, u = _first_command("ol", 1.2)
    _, u_prev = _at(1.2)
    u_r = _reference().u_r
    assert np.all(np.abs(u - u_r) < np.abs(u_prev - u_r))


@pytest.mark.parametrize("kind", ["pid", "lqr"])
def test_a_reset_after_a_hand_over_gives_a_plain_controller(kind):
    """The hand-over's states (integrators, bias) do not outlive the next reset."""
    x, u_prev = _at(1.5)
    ref = _reference()
    used = build_controller(kind)
    used.reset(ref.x_r, ref.u_r, u_prev)
    used.hand_over(x, u_prev)
    used.step(x, 1.5)
    used.reset(ref.x_r, ref.u_r, u_prev)
    fresh = build_controller(kind)
    fresh.reset(ref.x_r, ref.u_r, u_prev)
    for k in range(5):
        xk = x + 0.002 * k
        np.testing.assert_array_equal(used.step(xk, 1.5)[0], fresh.step(xk, 1.5)[0])


def test_hand_over_needs_a_reference_and_valid_vectors():
    fs = build_fs()
    x, u_prev = _at(1.5)
    with pytest.raises(ControllerError, match="reset"):
        PIDController(fs).hand_over(x, u_prev)
    with pytest.raises(ControllerError, match="reset"):
        MPCController(fs).hand_over(x, u_prev)
    ctrl = build_controller("lqr")
    with pytest.raises(ControllerError, match="u_prev"):
        ctrl.hand_over(x, u_prev[:4])
    with pytest.raises(ControllerError, match="x"):
        ctrl.hand_over(np.full(12, np.nan), u_prev)


class _TakeOver:
    """Hands `inner` over at its first step after each reset, with the state measured
    there and the command the reset left in force (or never: take=False). It has no
    hand_over of its own, so a runner that hands over itself leaves it to this one."""

    def __init__(self, inner: Any, take: bool = True) -> None:
        self.inner, self.take = inner, take
        self.u_in_force = np.zeros(5)
        self.handed_over_at: list[float] = []
        self._pending = False

    def reset(self, x_r: Any, u_r: Any, u_prev: Any | None = None) -> None:
        self.inner.reset(x_r, u_r, u_prev)
        self.u_in_force = self.inner.u_prev
        self._pending = self.take

    def set_reference(self, reference: Any, u_prev: Any | None = None) -> None:
        self.inner.set_reference(reference, u_prev)

    def step(self, x: Any, t: float) -> tuple[np.ndarray, Any]:
        if self._pending:
            self.inner.hand_over(x, self.u_in_force)
            self.handed_over_at.append(t)
            self._pending = False
        return self.inner.step(x, t)


def _closed_loop(kind: str, t_s: float, take: bool) -> tuple[_TakeOver, Any, np.ndarray]:
    """The run handed over at t_s, and its commands from u_prev over the first 0.1 s
    (u_prev first) in rate-limited steps."""
    ref = _reference()
    wrapper = _TakeOver(build_controller(kind), take)
    # no hand_over of its own (see _TakeOver), hence not a Controller to the type checker
    run = run_closed_loop(cast(Any, wrapper), ref.x_r, ref.u_r, _config(t_s))
    after = (run.t_ctrl >= t_s - 1e-9) & (run.t_ctrl < t_s + FIRST_S - 1e-9)
    cmds = np.vstack([wrapper.u_in_force, run.u_cmd[after]])
    return wrapper, run, np.abs(np.diff(cmds, axis=0)) / _rate_step(wrapper.inner)


@pytest.mark.parametrize("t_s", HANDOVERS_S)
@pytest.mark.parametrize("kind", KINDS)
def test_closed_loop_hand_over_is_continuous_and_settles(kind, t_s):
    wrapper, run, moves = _closed_loop(kind, t_s, take=True)

    assert wrapper.handed_over_at == [pytest.approx(t_s, abs=1e-9)]
    assert moves.shape == (round(FIRST_S / 0.01), 5)
    assert np.all(moves <= 1.0 + 1e-9)
    p_r = _reference().x_r[P_CC]
    late = run.x[run.t >= SETTLED_FROM_S - 1e-9, P_CC]
    assert late.size > 0 and np.all(np.abs(late - p_r) <= SETTLE_BAND * p_r)


@pytest.mark.slow
@pytest.mark.parametrize("t_s", HANDOVERS_S)
@pytest.mark.parametrize("kind", ["pid", "lqr"])
def test_closed_loop_hand_over_removes_rate_limited_moves(kind, t_s):
    """Measured (nominal): PID 0 against 5 (1.5 s) and 4 against 25 (1.2 s), LQR 0
    against 5 and 2 against 7 rate-limited moves in the first 0.1 s."""
    counts = [int(np.sum(_closed_loop(kind, t_s, take)[2] >= 1.0 - 1e-9))
              for take in (True, False)]
    assert counts[0] < counts[1]
