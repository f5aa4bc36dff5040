"""Frozen, validated settings of the controllers (every tunable lives here).

Weights are non-dimensional (states and sections are non-dimensional by the
nominal equilibrium, seed paper Sec. 2); times carry their unit in the field
name. Each dataclass checks itself at construction and raises
`ControllerError` with a message that says what was expected and what came.
Enumerated choices are `StrEnum`s so that YAML strings map onto them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from enum import StrEnum
from typing import Any

from lpre_controller.errors import ControllerError

__all__ = [
    "N_X",
    "N_U",
    "N_Z",
    "DisturbanceProfile",
    "TerminalScope",
    "SlackGranularity",
    "SolverPath",
    "IntegralStates",
    "MPCSettings",
    "LQRSettings",
    "PIDSettings",
    "OpenLoopSettings",
]

N_X = 12  # states (seed paper Sec. 2)
N_U = 5  # valve sections
N_Z = 5  # tracked states x_z = (p_CC, mdot_VCH, mdot_VCO, mdot_VGH, mdot_VGO)


class DisturbanceProfile(StrEnum):
    """How the scenario disturbance w_i enters the predictions (Sec. 3.2, eq. of x_i).

    CONSTANT: w_i is added at every prediction step (x_{i,k+1} = A x + B u + w_i).
    INITIAL: w_i is added at the first step only (a perturbation of the state).
    """

    CONSTANT = "constant"
    INITIAL = "initial"


class TerminalScope(StrEnum):
    """Which predicted terminal states must lie in the ellipsoid x'Px <= alpha_P.

    SCENARIOS: every disturbance scenario (the paper's "for all i").
    NOMINAL: the undisturbed prediction only.
    """

    SCENARIOS = "scenarios"
    NOMINAL = "nominal"


class SlackGranularity(StrEnum):
    """One slack per constraint family (shared over steps and scenarios) or per row."""

    FAMILY = "family"
    ROW = "row"


class IntegralStates(StrEnum):
    """What the MPC's integral action integrates (Sec. 3.2).

    X_Z: the paper's x_z = (p_CC, mdot_VCH, mdot_VCO, mdot_VGH, mdot_VGO), 5 states.
    SETPOINTS: the four tracked quantities p_CC, MR_CC, MR_GG, MR_PI, written
    linearly in the flows (`linear.setpoint_rows`), 4 states.
    """

    X_Z = "x_z"
    SETPOINTS = "setpoints"


class SolverPath(StrEnum):
    """The MPC solver path used by `step` (both solve the same problem)."""

    DAQP = "daqp"  # condensed exact QP reformulation (+ cutting planes on ellipsoids)
    IPOPT = "ipopt"  # the paper's formulation, every scenario trajectory a variable


def _vector(name: str, value: Any, size: int, *, positive: bool, allow_zero: bool = False
            ) -> tuple[float, ...]:
    """Check a weight vector and return it as a tuple of floats."""
    if isinstance(value, str) or not isinstance(value, Sequence):
        raise ControllerError(f"{name}: expected a sequence of {size} numbers, got "
                              f"{type(value).__name__}")
    if len(value) != size:
        raise ControllerError(f"{name}: expected {size} elements, got {len(value)}")
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError) as err:
        raise ControllerError(f"{name}: elements must be numbers, got {value!r}") from err
    if not all(math.isfinite(v) for v in out):
        raise ControllerError(f"{name}: elements must be finite, got {out}")
    if positive:
        bad = [v for v in out if (v < 0.0 if allow_zero else v <= 0.0)]
        if bad:
            need = ">= 0" if allow_zero else "> 0"
            raise ControllerError(f"{name}: every element must be {need}, got {out}")
    return out


def _scalar(name: str, value: Any, *, lo: float = 0.0, lo_open: bool = True,
            hi: float = math.inf, hi_open: bool = False) -> float:
    if isinstance(value, bool):
        raise ControllerError(f"{name}: expected a number, got a bool")
    try:
        v = float(value)
    except (TypeError, ValueError) as err:
        raise ControllerError(f"{name}: expected a number, got {value!r}") from err
    below = v <= lo if lo_open else v < lo
    above = v >= hi if hi_open else v > hi
    if not math.isfinite(v) or below or above:
        lo_s = "(" if lo_open else "["
        hi_s = ")" if hi_open else "]"
        raise ControllerError(f"{name}: expected a finite value in {lo_s}{lo}, {hi}{hi_s}, "
                              f"got {value!r}")
    return v


def _integer(name: str, value: Any, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ControllerError(f"{name}: expected an integer, got {value!r}")
    if value < lo:
        raise ControllerError(f"{name}: expected an integer >= {lo}, got {value}")
    return value


def _choice(name: str, value: Any, enum: type[StrEnum]) -> StrEnum:
    try:
        return enum(value)
    except ValueError as err:
        allowed = ", ".join(e.value for e in enum)
        raise ControllerError(f"{name}: expected one of {allowed}, got {value!r}") from err


def _check_known(cls: type, kwargs: dict[str, Any]) -> None:
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(kwargs) - known)
    if unknown:
        raise ControllerError(f"{cls.__name__}: unrecognised settings {unknown}; known: "
                              f"{sorted(known)}")


def _set(obj: object, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


def _check_offset_free(obj: Any) -> None:
    """Check and normalise the offset-free fields that MPCSettings and LQRSettings share
    (the same correction, mpc/offset_free.py)."""
    if not isinstance(obj.offset_free, bool):
        raise ControllerError(f"offset_free: expected a bool, got {obj.offset_free!r}")
    _set(obj, "offset_free_gain", _scalar("offset_free_gain", obj.offset_free_gain, hi=1.0))
    _set(obj, "offset_free_max_shift", _scalar("offset_free_max_shift",
                                               obj.offset_free_max_shift))
    _set(obj, "offset_free_gate", _scalar("offset_free_gate", obj.offset_free_gate))
    _set(obj, "offset_free_gate_s", _scalar("offset_free_gate_s", obj.offset_free_gate_s,
                                            lo_open=False))


class _FromDict:
    """`from_dict`: settings from a plain mapping (YAML, ROS parameters); unknown keys raise."""

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Any:
        _check_known(cls, values)
        return cls(**values)


# Hand-tuned starting weights (a GP tuning script comes later). Order of the
# state weights: omega_H, omega_O, p_CC, p_GG, p_LTH, p_VGC, mdot_LTH,
# mdot_VCH, mdot_VCO, mdot_VGH, mdot_VGO, mdot_VGC.
_Q_DEFAULT = (1.0, 1.0, 20.0, 1.0, 0.1, 0.1, 0.1, 5.0, 5.0, 5.0, 5.0, 0.1)
_R_DEFAULT = (1.0, 1.0, 1.0, 1.0, 1.0)
_S_PAPER = (1.0, 0.1, 0.1, 0.1, 0.1)  # Sec. 3.2: diag(S) = [1, 0.1, 0.1, 0.1, 0.1]
_KI_DEFAULT = (300.0, 300.0, 300.0, 300.0, 300.0)


@dataclass(frozen=True)
class MPCSettings(_FromDict):
    """Tunables of the robust quasi-infinite-horizon linear MPC (seed paper Sec. 3.2).

    Cost J = (sum_{k=1..Np} x_k'Q x_k + sum_{k=1..Nu} u_k'R u_k
    + sum_{k=1..Np} z_k'S z_k) dt + x_{Np+1}'P x_{Np+1}, in deviation variables.
    """

    dt_s: float = 0.01  # controller period and ZOH discretisation step [s]
    n_p: int = 10  # prediction horizon N_p [steps]
    n_u: int = 5  # control horizon N_u [steps]; u_{N_u} is held afterwards
    q_diag: tuple[float, ...] = _Q_DEFAULT  # Q (12), >= 0
    r_diag: tuple[float, ...] = _R_DEFAULT  # R (5), > 0
    integral_states: IntegralStates = IntegralStates.X_Z
    s_diag: tuple[float, ...] | None = None  # S on z, >= 0 (None: paper's / ones(4))
    k_i_diag_1_s: tuple[float, ...] | None = None  # K_I [1/s]: z' = K_I x_z (None: 300)
    q_k_diag: tuple[float, ...] | None = None  # Q_K of the terminal LQR (None: Q)
    r_k_diag: tuple[float, ...] | None = None  # R_K of the terminal LQR (None: R)
    kappa_fraction: float = 0.5  # kappa = fraction * (-max Re eig(A_K)), in (0, 1)
    n_scenarios: int = 3  # disturbance scenarios along the slowest modes of A_c
    disturbance_modulus: float = 0.1  # 2-norm of each w_i (non-dimensional)
    disturbance_profile: DisturbanceProfile = DisturbanceProfile.INITIAL
    mirror_scenarios: bool = True  # also the opposite sign of each w_i (2 n_scenarios)
    terminal_scope: TerminalScope = TerminalScope.NOMINAL
    slack_granularity: SlackGranularity = SlackGranularity.FAMILY
    state_slack_penalty: float = 1.0e3  # linear (L1) price of a state-row slack
    terminal_slack_penalty: float = 1.0e3  # linear price of the terminal slack
    solver: SolverPath = SolverPath.DAQP  # the path `step` uses
    ipopt_tol: float = 1.0e-12  # IPOPT convergence tolerance (1e-10 left 5e-4 errors)
    ipopt_max_iter: int = 1000
    ellipsoid_tol: float = 1.0e-8  # accepted x'Px - alpha_P - slack, relative to alpha_P
    max_cuts: int = 30  # cutting-plane rounds before the exact IPOPT fallback
    daqp_primal_tol: float = 1.0e-9
    # Offset-free correction (offset_free.py, docs/controllers.md). Off by
    # default so that the plain MPC of the paper stays the reference behaviour.
    offset_free: bool = False  # regulate to the disturbance-corrected target
    offset_free_gain: float = 0.05  # beta in (0, 1]: filter time constant ~dt/beta = 0.2 s
    offset_free_max_shift: float = 1.0  # largest |du_s| per section: one nominal section
    offset_free_gate: float = 0.1  # correction starts when max |C_y dx| <= this (10 %) ...
    offset_free_gate_s: float = 0.1  # ... has held this long [s] (rounded to steps, >= 1)
    # Operating-point model (robust_mpc.py; docs/controllers.md, "Far from the
    # reference"). 0 (the default) keeps the reference's linearisation everywhere.
    operating_point_gate: float = 0.0  # > 0: linearise at (x, u_prev) when max |C_y dx| > this
    operating_point_step: float = 0.1  # ... again once u_prev moved this far (max section)

    def __post_init__(self) -> None:
        _set(self, "dt_s", _scalar("dt_s", self.dt_s, hi=1.0))
        _set(self, "n_p", _integer("n_p", self.n_p, 1))
        _set(self, "n_u", _integer("n_u", self.n_u, 1))
        if self.n_u > self.n_p:
            raise ControllerError(f"n_u must not exceed n_p, got n_u={self.n_u} > "
                                  f"n_p={self.n_p}")
        _set(self, "q_diag", _vector("q_diag", self.q_diag, N_X, positive=True,
                                     allow_zero=True))
        _set(self, "r_diag", _vector("r_diag", self.r_diag, N_U, positive=True))
        _set(self, "integral_states", _choice("integral_states", self.integral_states,
                                              IntegralStates))
        n_z = self.n_z
        if self.s_diag is None:
            _set(self, "s_diag", _S_PAPER if n_z == N_Z else (1.0,) * n_z)
        if self.k_i_diag_1_s is None:
            _set(self, "k_i_diag_1_s", (_KI_DEFAULT[0],) * n_z)
        _set(self, "s_diag", _vector("s_diag", self.s_diag, n_z, positive=True,
                                     allow_zero=True))
        _set(self, "k_i_diag_1_s", _vector("k_i_diag_1_s", self.k_i_diag_1_s, n_z,
                                           positive=True, allow_zero=True))
        if self.q_k_diag is not None:
            _set(self, "q_k_diag", _vector("q_k_diag", self.q_k_diag, N_X, positive=True))
        elif min(self.q_diag) <= 0.0:
            raise ControllerError("q_k_diag defaults to q_diag, which must then be > 0 "
                                  f"(Q_K positive definite), got {self.q_diag}")
        if self.r_k_diag is not None:
            _set(self, "r_k_diag", _vector("r_k_diag", self.r_k_diag, N_U, positive=True))
        _set(self, "kappa_fraction", _scalar("kappa_fraction", self.kappa_fraction, hi=1.0,
                                             hi_open=True))
        _set(self, "n_scenarios", _integer("n_scenarios", self.n_scenarios, 1))
        if self.n_scenarios > N_X:
            raise ControllerError(f"n_scenarios: at most {N_X} modes exist, got "
                                  f"{self.n_scenarios}")
        _set(self, "disturbance_modulus", _scalar("disturbance_modulus",
                                                  self.disturbance_modulus, lo_open=False))
        _set(self, "disturbance_profile", _choice("disturbance_profile",
                                                  self.disturbance_profile,
                                                  DisturbanceProfile))
        if not isinstance(self.mirror_scenarios, bool):
            raise ControllerError(f"mirror_scenarios: expected a bool, got "
                                  f"{self.mirror_scenarios!r}")
        _set(self, "terminal_scope", _choice("terminal_scope", self.terminal_scope,
                                             TerminalScope))
        _set(self, "slack_granularity", _choice("slack_granularity", self.slack_granularity,
                                                SlackGranularity))
        _set(self, "state_slack_penalty", _scalar("state_slack_penalty",
                                                  self.state_slack_penalty))
        _set(self, "terminal_slack_penalty", _scalar("terminal_slack_penalty",
                                                     self.terminal_slack_penalty))
        _set(self, "solver", _choice("solver", self.solver, SolverPath))
        _set(self, "ipopt_tol", _scalar("ipopt_tol", self.ipopt_tol, hi=1e-3))
        _set(self, "ipopt_max_iter", _integer("ipopt_max_iter", self.ipopt_max_iter, 1))
        _set(self, "ellipsoid_tol", _scalar("ellipsoid_tol", self.ellipsoid_tol, hi=1e-2))
        _set(self, "max_cuts", _integer("max_cuts", self.max_cuts, 0))
        _set(self, "daqp_primal_tol", _scalar("daqp_primal_tol", self.daqp_primal_tol,
                                              hi=1e-3))
        _check_offset_free(self)
        _set(self, "operating_point_gate", _scalar("operating_point_gate",
                                                   self.operating_point_gate, lo_open=False))
        _set(self, "operating_point_step", _scalar("operating_point_step",
                                                   self.operating_point_step))

    @property
    def n_z(self) -> int:
        """Number of integral states (5 for x_z, 4 for the setpoint quantities)."""
        return N_Z if self.integral_states == IntegralStates.X_Z else 4

    @property
    def q_k(self) -> tuple[float, ...]:
        return self.q_diag if self.q_k_diag is None else self.q_k_diag

    @property
    def r_k(self) -> tuple[float, ...]:
        return self.r_diag if self.r_k_diag is None else self.r_k_diag


@dataclass(frozen=True)
class LQRSettings(_FromDict):
    """Discrete LQR with integral action on the MPC's linearisation (baseline, Sec. 4.1).

    The augmented state is (dx, z) with z_{k+1} = z_k + dt K_I (y_k - y_r) for the
    four tracked quantities y = (p_CC, MR_CC, MR_GG, MR_PI) written linearly in
    the flows (`lqr.py`); the cost is sum (dx'Q dx + z'S z + du'R du) dt.
    With `offset_free` it regulates to the MPC's disturbance-corrected target.
    Constraints are unknown to it: its command is only clipped to the section
    bounds and the rate limits.
    """

    dt_s: float = 0.01
    q_diag: tuple[float, ...] = _Q_DEFAULT
    r_diag: tuple[float, ...] = _R_DEFAULT
    s_diag: tuple[float, ...] = (100.0, 100.0, 100.0, 100.0)  # on (p_CC, MR_CC, MR_GG, MR_PI)
    k_i_diag_1_s: tuple[float, ...] = (5.0, 5.0, 5.0, 5.0)
    # The MPC's offset-free correction (mpc/offset_free.py), same fields and
    # defaults as MPCSettings; off by default (the LQR as before).
    offset_free: bool = False
    offset_free_gain: float = 0.05
    offset_free_max_shift: float = 1.0
    offset_free_gate: float = 0.1
    offset_free_gate_s: float = 0.1

    def __post_init__(self) -> None:
        _set(self, "dt_s", _scalar("dt_s", self.dt_s, hi=1.0))
        _set(self, "q_diag", _vector("q_diag", self.q_diag, N_X, positive=True,
                                     allow_zero=True))
        _set(self, "r_diag", _vector("r_diag", self.r_diag, N_U, positive=True))
        _set(self, "s_diag", _vector("s_diag", self.s_diag, 4, positive=True))
        _set(self, "k_i_diag_1_s", _vector("k_i_diag_1_s", self.k_i_diag_1_s, 4,
                                           positive=True))
        _check_offset_free(self)



@dataclass(frozen=True)
class PIDSettings(_FromDict):
    """Decentralised PID loops (baseline, Sec. 4.1); pairing in `pid.py`.

    Loop order: p_CC <- VGH, MR_CC <- VCH, MR_GG <- VGO, MR_PI <- VCO. Each
    proportional gain is `loop_gain / |g_jj|`, with g_jj the steady-state gain
    of the paired channel of the linearisation at the reference, so the gains
    follow the operating point; integral time, derivative time and the
    derivative filter are per loop [s].
    """

    dt_s: float = 0.01
    loop_gain: tuple[float, ...] = (0.3, 0.3, 0.3, 0.3)
    ti_s: tuple[float, ...] = (0.08, 0.08, 0.08, 0.08)
    td_s: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    derivative_filter_s: float = 0.02  # first-order filter time constant of the D term
    antiwindup_s: float = 0.05  # back-calculation time constant T_t
    # Static decoupler D = G^-1 diag(G) of the paired 4 x 4 steady-state gain G,
    # between the loops and the valves (pid.py): each loop sees only its own
    # steady-state gain. False: the plain decentralised loops.
    decoupler: bool = False

    def __post_init__(self) -> None:
        _set(self, "dt_s", _scalar("dt_s", self.dt_s, hi=1.0))
        _set(self, "loop_gain", _vector("loop_gain", self.loop_gain, 4, positive=True))
        _set(self, "ti_s", _vector("ti_s", self.ti_s, 4, positive=True))
        _set(self, "td_s", _vector("td_s", self.td_s, 4, positive=True, allow_zero=True))
        _set(self, "derivative_filter_s", _scalar("derivative_filter_s",
                                                  self.derivative_filter_s))
        _set(self, "antiwindup_s", _scalar("antiwindup_s", self.antiwindup_s))
        if not isinstance(self.decoupler, bool):
            raise ControllerError(f"decoupler: expected a bool, got {self.decoupler!r}")



@dataclass(frozen=True)
class OpenLoopSettings(_FromDict):
    """Open-loop command: hold the reference sections u_r (u = 1 at the nominal point).

    With `rate_limited`, the command moves from the previous command towards
    u_r no faster than the sectional-velocity limits.
    """

    dt_s: float = 0.01
    rate_limited: bool = True

    def __post_init__(self) -> None:
        _set(self, "dt_s", _scalar("dt_s", self.dt_s, hi=1.0))
        if not isinstance(self.rate_limited, bool):
            raise ControllerError(f"rate_limited: expected a bool, got {self.rate_limited!r}")

