"""The interface every controller shares: reference in, valve sections out.

A controller is reset with a reference (x_r 12, u_r 5, DESIGN.md "Vectors")
and the previous command, then stepped every dt with the measured state:

    ctrl.reset(x_r, u_r, u_prev)          # or ctrl.set_reference(reference17)
    ctrl.hand_over(x, u_prev)             # optional, once: take over from the sequencer
    u, status = ctrl.step(x, t)           # u: 5 non-dimensional sections

`hand_over` is the bumpless transfer from the start sequencer (issue #13):
called once at the hand-over instant, after `reset` and before the first
`step`, with the measured state there and the sequencer's last command. The
controller sets its dynamic states (integrators, filters) so that its first
command continues u_prev instead of jumping; a caller that never calls it
gets exactly the behaviour of a plain `reset`.

`ControllerStatus` carries what /lpre/controller_status publishes (solve time,
status, cost, constraint violation, slack) plus the iteration count and the
solver path that produced the command.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Protocol, runtime_checkable

import numpy as np

from lpre_controller.errors import ControllerError
from lpre_controller.settings import N_U, N_X

__all__ = ["StatusCode", "ControllerStatus", "Controller", "split_reference"]


class StatusCode(IntEnum):
    """Outcome of one controller step (element `status` of the status topic)."""

    OK = 0  # solved to tolerance
    INACCURATE = 1  # solver stopped at an acceptable, less accurate point
    FAILED = 2  # no solution: the previous command is held (rate-limit safe)


@dataclass(frozen=True)
class ControllerStatus:
    """Report of one step.

    solve_time_ms: wall time of the step [ms]; cost: optimal objective (the MPC's
    min-max cost plus slack penalties; 0 for the baselines); max_violation:
    largest violation of the operational state rows at the measured state and of
    the section bounds by the command (non-dimensional, >= 0); slack: sum of
    the MPC's soft-constraint slacks (0 for the baselines); iterations: solver
    iterations (QP active-set iterations summed over cutting-plane rounds, or
    IPOPT iterations); solver_path: e.g. "daqp", "daqp+cuts(2)", "ipopt".
    """

    t_s: float
    solve_time_ms: float
    status: StatusCode
    status_text: str
    cost: float
    max_violation: float
    slack: float
    iterations: int
    solver_path: str


@runtime_checkable
class Controller(Protocol):
    """What the controller node, the campaigns and the tests rely on."""

    def reset(self, x_r: Any, u_r: Any, u_prev: Any | None = None) -> None: ...

    def set_reference(self, reference: Any, u_prev: Any | None = None) -> None: ...

    def hand_over(self, x: Any, u_prev: Any) -> None: ...

    def step(self, x: Any, t: float) -> tuple[np.ndarray, ControllerStatus]: ...


def split_reference(reference: Any) -> tuple[np.ndarray, np.ndarray]:
    """(x_r, u_r) from a 17-element reference vector (x_r then u_r)."""
    r = np.asarray(reference, dtype=float).ravel()
    if r.shape != (N_X + N_U,):
        raise ControllerError(f"reference: expected {N_X + N_U} elements (x_r, u_r), "
                              f"got {r.size}")
    return r[:N_X].copy(), r[N_X:].copy()
