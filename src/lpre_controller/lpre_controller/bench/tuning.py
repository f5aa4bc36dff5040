"""Off-line tuning of the MPC weights Q, R and the integral gain K_I (seed paper Sec. 3.2).

The paper chose the diagonals of Q and R (and K_I) by Kriging-based black-box
optimisation of closed-loop static error and overshoot. Here a Gaussian-process
optimiser (scikit-optimize `gp_minimize`, expected improvement) searches a few
log-scale multipliers of the tuning file's diagonals (`SPACE`); each evaluation
runs the in-process closed loop at the three operating points and scores

    J = sum over points of [ 3 * static error of p_CC (%)
                             + static errors of the three MRs (%)
                             + 10 * (constraint verification time - 1.9 s)+
                             + (overshoot - open-loop overshoot)+ (% points) ]

(a run that never verifies its constraints scores as 1.1 s late). Every run
starts where the start sequence towards the point's u_r leaves it (as the
open loop it is compared with), so the overshoot past the open loop's is the
controller's own. `write_tuning` puts the result into the mpc section of
config/controller.yaml, keeping the rest of the file as it is.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from lpre_controller.bench.closed_loop import run_closed_loop
from lpre_controller.bench.operating_points import HOLD_FROM_S, OPERATING_POINTS
from lpre_controller.errors import ControllerError, SolverError
from lpre_controller.registry import build_controller, load_tuning, tuning_file
from lpre_plant.evaluation.kpis import compute_kpis
from lpre_plant.model.run_config import RunConfig
from lpre_plant.model.scaling import STATE_NAMES

__all__ = [
    "SPACE",
    "TUNED_KEYS",
    "Evaluation",
    "SearchResult",
    "settings_for",
    "point_references",
    "kpis_of",
    "score",
    "write_tuning",
    "search_weights",
]

#: Search space: log10 multipliers of (Q speeds, Q pressures, Q flows, R, K_I).
SPACE: list[tuple[float, float]] = [(-3.0, 3.0), (-3.0, 3.0), (-3.0, 3.0), (-3.0, 3.0),
                                    (-2.0, 2.0)]
#: The fields of the mpc section the tuner writes.
TUNED_KEYS = ("q_diag", "r_diag", "k_i_diag_1_s")
SPEED_IDX = [0, 1]
PRESSURE_IDX = [2, 3, 4, 5]
FLOW_IDX = [6, 7, 8, 9, 10, 11]
DEFAULT_K_I = 300.0  # lpre_controller.settings: K_I when the file leaves it out [1/s]
N_Z_PAPER = 5  # the paper's x_z
P_CC = STATE_NAMES.index("p_CC")
#: The score of a run that never verifies its constraints: this late [s].
NEVER_VERIFIED_LATE_S = 1.1


def settings_for(base: Mapping[str, Any], z: Sequence[float]) -> dict[str, Any]:
    """The mpc settings `base` with its diagonals scaled by the log10 multipliers z
    (Q speeds, Q pressures, Q flows, R, K_I)."""
    s = dict(base)
    q = np.array(base["q_diag"], dtype=float)
    q[SPEED_IDX] *= 10.0 ** z[0]
    q[PRESSURE_IDX] *= 10.0 ** z[1]
    q[FLOW_IDX] *= 10.0 ** z[2]
    s["q_diag"] = [float(v) for v in q]
    s["r_diag"] = [float(v) * 10.0 ** z[3] for v in base["r_diag"]]
    k_i = base.get("k_i_diag_1_s") or [DEFAULT_K_I] * N_Z_PAPER
    s["k_i_diag_1_s"] = [float(v) * 10.0 ** z[4] for v in k_i]
    return s


def point_references() -> tuple[dict[str, Any], Any]:
    """The preprocessor's reference at each operating point, and the model's scaling."""
    from lpre_preproc.equilibrium import build_preprocessor

    pre = build_preprocessor()
    return {n: pre.solve(sp) for n, sp in OPERATING_POINTS.items()}, pre.model.scaling


def kpis_of(kind: str, settings: Mapping[str, Any] | None, ref: Any, name: str,
            scaling: Any) -> dict[str, Any]:
    """The run's KPIs, plus its undershoot: the largest dip of p_CC below p_CC_r, % of it."""
    run = run_closed_loop(build_controller(kind, settings), ref.x_r, ref.u_r,
                          RunConfig(start_sections=tuple(ref.u_r)))
    setpoint = OPERATING_POINTS[name]
    k = compute_kpis(run.t, run.x, run.u_samples, scaling, setpoint).as_dict()
    p_r = setpoint[0]
    k["undershoot_pct"] = max(0.0, 100.0 * (p_r - float(run.x[:, P_CC].min())) / p_r)
    return k


def score(settings: Mapping[str, Any], refs: Mapping[str, Any], scaling: Any,
          ol_overshoot: Mapping[str, float],
          undershoot_weight: float = 0.0) -> tuple[float, dict[str, Any]]:
    """J of the mpc `settings` over the points of `refs` (module docstring), and its parts."""
    total, parts = 0.0, {}
    for name, ref in refs.items():
        k = kpis_of("mpc", settings, ref, name, scaling)
        err = k["static_error_pct"]
        static = 3.0 * err["p_CC"] + err["MR_CC"] + err["MR_GG"] + err["MR_PI"]
        over = k["overshoot_pct"] or 0.0
        ver = k["constraints_verified_s"]
        late = NEVER_VERIFIED_LATE_S if ver is None else max(0.0, ver - HOLD_FROM_S)
        j = (static + 10.0 * late + max(0.0, over - ol_overshoot[name])
             + undershoot_weight * k["undershoot_pct"])
        parts[name] = {"static_sum_pct": static, "overshoot_pct": over, "verified_s": ver,
                       "undershoot_pct": k["undershoot_pct"]}
        total += j
    return total, parts


def write_tuning(settings: Mapping[str, Any], path: Path | None = None) -> None:
    """Replace the three tuned fields' values in the mpc section of `path` (the
    package's controller.yaml by default), in place: the rest of the file, comments
    included, stays as it is. ControllerError when the section does not have each
    field once or the result does not read back as written."""
    path = tuning_file() if path is None else Path(path)
    text = path.read_text()
    mpc = text.index("\n    mpc:\n")
    end = re.compile(r"\n    \S").search(text, mpc + 1)  # the next controller's section
    stop = end.start() if end else len(text)
    section = text[mpc:stop]
    for key in TUNED_KEYS:
        # repr of the rounded float keeps a decimal point (385452.0, not 385452):
        # rcl's parameter-file parser refuses a list mixing integers and doubles
        values = ", ".join(repr(float(f"{float(v):.6g}")) for v in settings[key])
        section, n = re.subn(rf"(\n\s+{key}: )\[[^\]]*\]", rf"\g<1>[{values}]", section)
        if n != 1:
            raise ControllerError(f"{path}: expected one {key} in the mpc section, found {n}")
    new = text[:mpc] + section + text[stop:]
    loaded = yaml.safe_load(new)["lpre_controller"]["ros__parameters"]["mpc"]
    for key in TUNED_KEYS:  # the file still reads back the same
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

    best_z: list[float]
    best_j: float
    baseline_j: float
    best_settings: dict[str, Any]
    wall_s: float
    history: list[Evaluation]


def search_weights(calls: int, seed: int, undershoot_weight: float = 0.0,
                   on_evaluation: Callable[[Evaluation], None] | None = None) -> SearchResult:
    """The GP search over SPACE from the tuning file's mpc section: the file's own
    weights first (z = 0), then `calls` evaluations (8 initial points) by expected
    improvement; a weight set the design refuses scores inf (1e6 to the optimiser)."""
    from skopt import gp_minimize

    refs, scaling = point_references()
    base = load_tuning("mpc")
    t0 = time.perf_counter()
    history: list[Evaluation] = []
    ol_overshoot = {n: kpis_of("ol", None, ref, n, scaling)["overshoot_pct"] or 0.0
                    for n, ref in refs.items()}

    def objective(z: Sequence[float]) -> float:
        try:
            j, parts = score(settings_for(base, z), refs, scaling, ol_overshoot,
                             undershoot_weight)
        except (ControllerError, SolverError) as err:  # weights the design cannot take
            j, parts = math.inf, {"error": str(err)}
        evaluation = Evaluation(len(history) + 1, list(map(float, z)), j, parts)
        history.append(evaluation)
        if on_evaluation is not None:
            on_evaluation(evaluation)
        return j if math.isfinite(j) else 1e6

    baseline = objective([0.0] * len(SPACE))
    res = gp_minimize(objective, SPACE, n_calls=calls, n_initial_points=8,
                      x0=[[0.0] * len(SPACE)], y0=[baseline], acq_func="EI",
                      random_state=seed)
    return SearchResult(best_z=list(res.x), best_j=float(res.fun), baseline_j=baseline,
                        best_settings=settings_for(base, res.x),
                        wall_s=time.perf_counter() - t0, history=history)
