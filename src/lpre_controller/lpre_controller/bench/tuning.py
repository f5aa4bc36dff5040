"""Off-line tuning of the bench's controllers (seed paper Sec. 3.2): one search, one cost.

The paper chose the diagonals of Q and R (and K_I) of its MPC by Kriging-based
black-box optimisation of closed-loop static error and overshoot. Here a
Gaussian-process optimiser (scikit-optimize `gp_minimize`, expected
improvement) searches a few log10 multipliers of the tuning file's values for
any tunable controller of the registry (`SPACES`: the MPC, the PID and the
LQR, each with its own space); each evaluation runs the in-process closed loop
at the three operating points and scores

    J = sum over points of [ 3 * static error of p_CC (%)
                             + static errors of the three MRs (%)
                             + 10 * (constraint verification time - 1.9 s)+
                             + (overshoot - open-loop overshoot)+ (% points)
                             + W * undershoot of p_CC below p_CC_r (%) ]

(a run that never verifies its constraints scores as 1.1 s late). Every run
starts where the start sequence towards the point's u_r leaves it (as the
open loop it is compared with), so the overshoot past the open loop's is the
controller's own. Runs are scored by the one scoring path,
`lpre_plant.evaluation.scoring.score_run` (commands held onto the state
samples, their sectional velocities checked), as the comparison and the
campaigns score them. `write_tuning` puts the result into the controller's
section of config/controller.yaml, keeping the rest of the file as it is.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import yaml

from lpre_controller.bench.closed_loop import run_closed_loop
from lpre_controller.bench.operating_points import HOLD_FROM_S, OPERATING_POINTS
from lpre_controller.errors import ControllerError, SolverError
from lpre_controller.registry import ControllerKind, build_controller, load_tuning, tuning_file
from lpre_plant.evaluation.scoring import score_run
from lpre_plant.model.run_config import RunConfig
from lpre_plant.model.scaling import STATE_NAMES

__all__ = [
    "SPACES",
    "SearchSpace",
    "search_space",
    "Evaluation",
    "SearchResult",
    "settings_for",
    "point_references",
    "kpis_of",
    "score",
    "write_tuning",
    "search_weights",
]

SPEED_IDX = [0, 1]
PRESSURE_IDX = [2, 3, 4, 5]
FLOW_IDX = [6, 7, 8, 9, 10, 11]
DEFAULT_K_I = 300.0  # lpre_controller.settings: the MPC's K_I when the file leaves it out [1/s]
N_Z_PAPER = 5  # the paper's x_z
P_CC = STATE_NAMES.index("p_CC")
#: The score of a run that never verifies its constraints: this late [s].
NEVER_VERIFIED_LATE_S = 1.1


def _scaled(values: Sequence[float], factor: float) -> list[float]:
    return [float(v) * factor for v in values]


def _weights(base: Mapping[str, Any], z: Sequence[float], k_i_default: float | None,
             n_k_i: int) -> dict[str, Any]:
    """Q by groups (speeds, pressures, flows), R and K_I scaled by 10**z[0..4]."""
    s = dict(base)
    q = np.array(base["q_diag"], dtype=float)
    q[SPEED_IDX] *= 10.0 ** z[0]
    q[PRESSURE_IDX] *= 10.0 ** z[1]
    q[FLOW_IDX] *= 10.0 ** z[2]
    s["q_diag"] = [float(v) for v in q]
    s["r_diag"] = _scaled(base["r_diag"], 10.0 ** z[3])
    k_i = base.get("k_i_diag_1_s") or [k_i_default] * n_k_i
    s["k_i_diag_1_s"] = _scaled(k_i, 10.0 ** z[4])
    return s


def _mpc(base: Mapping[str, Any], z: Sequence[float]) -> dict[str, Any]:
    return _weights(base, z, DEFAULT_K_I, N_Z_PAPER)


def _lqr(base: Mapping[str, Any], z: Sequence[float]) -> dict[str, Any]:
    return _weights(base, z, None, 4)


def _pid(base: Mapping[str, Any], z: Sequence[float]) -> dict[str, Any]:
    """Per-loop loop_gain (z[0..3]) and ti_s (z[4..7]) multipliers, loop order of pid.py."""
    s = dict(base)
    s["loop_gain"] = [float(v) * 10.0 ** zi for v, zi in zip(base["loop_gain"], z[:4],
                                                                strict=True)]
    s["ti_s"] = [float(v) * 10.0 ** zi for v, zi in zip(base["ti_s"], z[4:8], strict=True)]
    return s


@dataclass(frozen=True)
class SearchSpace:
    """What the search varies for one controller: log10 multipliers of the file's values.

    bounds per multiplier, their names, the section fields the tuner writes, and
    `apply(base, z)`, the settings mapping `base` with the multipliers z applied
    (z = 0 gives `base` back).
    """

    bounds: tuple[tuple[float, float], ...]
    names: tuple[str, ...]
    keys: tuple[str, ...]
    apply: Callable[[Mapping[str, Any], Sequence[float]], dict[str, Any]]


_WEIGHT_NAMES = ("Q speeds", "Q pressures", "Q flows", "R", "K_I")
_LOOPS = ("p_CC", "MR_CC", "MR_GG", "MR_PI")

#: The search space of each tunable controller kind.
SPACES: Mapping[ControllerKind, SearchSpace] = MappingProxyType({
    ControllerKind.MPC: SearchSpace(((-3.0, 3.0),) * 4 + ((-2.0, 2.0),), _WEIGHT_NAMES,
                                    ("q_diag", "r_diag", "k_i_diag_1_s"), _mpc),
    ControllerKind.PID: SearchSpace(
        ((-1.5, 1.5),) * 4 + ((-1.5, 1.5),) * 4,
        tuple(f"loop_gain {n}" for n in _LOOPS) + tuple(f"ti_s {n}" for n in _LOOPS),
        ("loop_gain", "ti_s"), _pid),
    ControllerKind.LQR: SearchSpace(((-3.0, 3.0),) * 4 + ((-2.0, 2.0),), _WEIGHT_NAMES,
                                    ("q_diag", "r_diag", "k_i_diag_1_s"), _lqr),
})


def search_space(kind: str) -> SearchSpace:
    """The space of a tunable kind; ControllerError (one line) naming the tunable ones."""
    try:
        return SPACES[ControllerKind(kind)]
    except (ValueError, KeyError):
        known = ", ".join(k.value for k in SPACES)
        raise ControllerError(f"cannot tune controller {kind!r}; tunable: {known}") from None


def settings_for(kind: str, base: Mapping[str, Any], z: Sequence[float]) -> dict[str, Any]:
    """The `kind` settings `base` with the log10 multipliers z of its space applied."""
    space = search_space(kind)
    if len(z) != len(space.bounds):
        raise ControllerError(f"{kind}: expected {len(space.bounds)} multipliers, got {len(z)}")
    return space.apply(base, z)


def point_references() -> tuple[dict[str, Any], Any]:
    """The preprocessor's reference at each operating point, and the model's scaling."""
    from lpre_preproc.equilibrium import build_preprocessor

    pre = build_preprocessor()
    return {n: pre.solve(sp) for n, sp in OPERATING_POINTS.items()}, pre.model.scaling


def kpis_of(kind: str, settings: Mapping[str, Any] | None, ref: Any, name: str,
            scaling: Any) -> dict[str, Any]:
    """The run's KPIs (`score_run`), plus its undershoot: the largest dip of p_CC below
    p_CC_r, % of it."""
    run = run_closed_loop(build_controller(kind, settings), ref.x_r, ref.u_r,
                          RunConfig(start_sections=tuple(ref.u_r)))
    setpoint = OPERATING_POINTS[name]
    k = score_run(run.t, run.x, run.t_ctrl, run.u_cmd, setpoint, scaling).kpis.as_dict()
    p_r = setpoint[0]
    k["undershoot_pct"] = max(0.0, 100.0 * (p_r - float(run.x[:, P_CC].min())) / p_r)
    return k


def score(kind: str, settings: Mapping[str, Any], refs: Mapping[str, Any], scaling: Any,
          ol_overshoot: Mapping[str, float],
          undershoot_weight: float = 0.0) -> tuple[float, dict[str, Any]]:
    """J of the `kind` `settings` over the points of `refs` (module docstring), and its parts."""
    total, parts = 0.0, {}
    for name, ref in refs.items():
        k = kpis_of(kind, settings, ref, name, scaling)
        err = k["static_error_pct"]
        static = 3.0 * err["p_CC"] + err["MR_CC"] + err["MR_GG"] + err["MR_PI"]
        over = k["overshoot_pct"] or 0.0
        ver = k["constraints_verified_s"]
        late = NEVER_VERIFIED_LATE_S if ver is None else max(0.0, ver - HOLD_FROM_S)
        j = (static + 10.0 * late + max(0.0, over - ol_overshoot[name])
             + undershoot_weight * k["undershoot_pct"])
        parts[name] = {"static_sum_pct": static, "static_error_pct": dict(err),
                       "overshoot_pct": over, "verified_s": ver,
                       "undershoot_pct": k["undershoot_pct"]}
        total += j
    return total, parts


def write_tuning(kind: str, settings: Mapping[str, Any], path: Path | None = None) -> None:
    """Replace the tuned fields' values (`SPACES[kind].keys`) in the `kind` section of
    `path` (the package's controller.yaml by default), in place: the rest of the file,
    comments included, stays as it is. ControllerError when the section does not have
    each field once or the result does not read back as written."""
    keys = search_space(kind).keys
    path = tuning_file() if path is None else Path(path)
    text = path.read_text()
    head = f"\n    {kind}:\n"
    if head not in text:
        raise ControllerError(f"{path}: no {kind} section")
    start = text.index(head)
    end = re.compile(r"\n    \S").search(text, start + 1)  # the next controller's section
    stop = end.start() if end else len(text)
    section = text[start:stop]
    for key in keys:
        # repr of the rounded float keeps a decimal point (385452.0, not 385452):
        # rcl's parameter-file parser refuses a list mixing integers and doubles
        values = ", ".join(repr(float(f"{float(v):.6g}")) for v in settings[key])
        section, n = re.subn(rf"(\n\s+{key}: )\[[^\]]*\]", rf"\g<1>[{values}]", section)
        if n != 1:
            raise ControllerError(f"{path}: expected one {key} in the {kind} section, "
                                  f"found {n}")
    new = text[:start] + section + text[stop:]
    loaded = yaml.safe_load(new)["lpre_controller"]["ros__parameters"][kind]
    for key in keys:  # the file still reads back the same
        if not np.allclose(loaded[key], settings[key], rtol=1e-5):
            raise ControllerError(f"{path}: {key} did not read back as written")
    path.write_text(new)


@dataclass(frozen=True)
class Evaluation:
    """One closed-loop evaluation of the search: multipliers, J and its parts."""

    number: int
    z: list[float]
    j: float
    parts: dict[str, Any]


@dataclass(frozen=True)
class SearchResult:
    """The best multipliers found, their J against the file's own (z = 0), the settings."""

    kind: str
    best_z: list[float]
    best_j: float
    baseline_j: float
    best_settings: dict[str, Any]
    wall_s: float
    history: list[Evaluation]


def search_weights(kind: str, calls: int, seed: int, undershoot_weight: float = 0.0,
                   on_evaluation: Callable[[Evaluation], None] | None = None) -> SearchResult:
    """The GP search over the space of `kind` from the tuning file's section: the
    file's own values first (z = 0), then `calls` evaluations (8 initial points) by
    expected improvement; settings the design refuses score inf (1e6 to the optimiser)."""
    from skopt import gp_minimize

    space = search_space(kind)
    bounds = list(space.bounds)
    refs, scaling = point_references()
    base = load_tuning(kind)
    t0 = time.perf_counter()
    history: list[Evaluation] = []
    ol_overshoot = {n: kpis_of("ol", None, ref, n, scaling)["overshoot_pct"] or 0.0
                    for n, ref in refs.items()}

    def objective(z: Sequence[float]) -> float:
        try:
            j, parts = score(kind, space.apply(base, z), refs, scaling, ol_overshoot,
                             undershoot_weight)
        except (ControllerError, SolverError) as err:  # settings the design cannot take
            j, parts = math.inf, {"error": str(err)}
        evaluation = Evaluation(len(history) + 1, list(map(float, z)), j, parts)
        history.append(evaluation)
        if on_evaluation is not None:
            on_evaluation(evaluation)
        return j if math.isfinite(j) else 1e6

    zero = [0.0] * len(bounds)
    baseline = objective(zero)
    res = gp_minimize(objective, bounds, n_calls=calls, n_initial_points=8,
                      x0=[zero], y0=[baseline], acq_func="EI", random_state=seed)
    return SearchResult(kind=kind, best_z=list(res.x), best_j=float(res.fun),
                        baseline_j=baseline, best_settings=space.apply(base, res.x),
                        wall_s=time.perf_counter() - t0, history=history)
