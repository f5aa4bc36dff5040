"""Seeded closed-loop runs, one at a time or many at once, and what they add up to.

A `RunSpec` names one in-process run (controller, setpoint, dispersion seed,
window), or a scenario of the library (`RunSpec.scenario`, `bench.scenario`:
faults, sensors, hand-over, window, throttle profile) with the seed replacing
the scenario's and the controller's estimator; `run_one(spec)` builds the
preprocessor reference and the controller, runs `run_closed_loop` (a scenario:
`scenario_run.run_scenario`) and scores it with
`lpre_plant.evaluation.scoring.score_run`,
the function scripts/report.py scores a recording of the ROS graph with
(commanded sections held onto the state samples, their backward-difference
velocities checked, the same limits); a recording differs only in taking the
reference mixture ratios from the flows of x_r (equal up to round-off). The
result is a plain, picklable `RunResult`, so the same function runs in a
process pool or on a Dask cluster (`lpre_controller.bench.executors`):

    with make_executor("process", workers=2) as ex:
        results = run_campaign(specs, ex, on_result=bar.update)
    summary = summarise(results)

Results are ordered by index whatever the completion order, and a run is a
pure function of its spec, so every executor gives the same numbers.
`summarise` gives summary.json: hold rate, KPI distributions, the worst runs.
The preprocessor (lpre_preproc) is imported when first needed.
"""

from __future__ import annotations

import hashlib
import math
import time
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from lpre_controller.bench.closed_loop import run_closed_loop
from lpre_controller.bench.executors import RunExecutor, single_thread_numerics
from lpre_controller.bench.operating_points import (
    HOLD_FROM_S,
    NOMINAL_SETPOINT,
    RUN_END_S,
    RUN_START_S,
    Setpoint4,
)
from lpre_controller.errors import ControllerError
from lpre_controller.protocol import StatusCode
from lpre_plant.evaluation.kpis import STATIC_ERROR_KEYS
from lpre_plant.evaluation.scoring import score_run
from lpre_plant.model.run_config import RunConfig

__all__ = [
    "START_MODES",
    "RunSpec",
    "RunResult",
    "campaign_specs",
    "digest",
    "distribution",
    "holds_from",
    "reference_for",
    "run_one",
    "run_campaign",
    "summarise",
    "sil_command",
]

#: Where a run's start sequence ramps the valves (RunSpec.start).
START_MODES = ("reference", "nominal")
_I_PCC, _I_WH, _I_WO = 2, 0, 1


# --- one run ---------------------------------------------------------------------


@dataclass(frozen=True)
class RunSpec:
    """One in-process closed-loop run.

    controller: registry kind (mpc, pid, lqr, ol); setpoint in DESIGN.md order;
    seed: dispersion seed (negative: the nominal engine); window [s];
    keep_trace: also return the full trajectory (for plots); start: where the
    start sequence ramps the valves, "reference" (the setpoint's u_r, as the
    seed paper's open loop at each point) or "nominal" (u = 1 whatever the
    setpoint). scenario: a library scenario's name or a scenario file's path; then
    the scenario gives the setpoint (or throttle profile), faults, sensors,
    hand-over and window (setpoint, window and start here are not used) and seed
    replaces its seed. estimator: "none" or "kalman" (registry.build_controller).
    """

    controller: str
    setpoint: Setpoint4 = NOMINAL_SETPOINT
    seed: int = -1
    t_start_s: float = RUN_START_S
    t_end_s: float = RUN_END_S
    keep_trace: bool = False
    start: str = "reference"
    scenario: str | None = None
    estimator: str = "none"

    def __post_init__(self) -> None:
        from lpre_controller.estimation import parse_estimator

        parse_estimator(self.estimator)  # ControllerError naming `estimator`
        if self.scenario is not None and (not isinstance(self.scenario, str)
                                          or not self.scenario):
            raise ControllerError(f"scenario must be a scenario's name or path, got "
                                  f"{self.scenario!r}")
        if self.start not in START_MODES:
            raise ControllerError(f"start must be one of {START_MODES}, got {self.start!r}")
        sp = tuple(float(v) for v in self.setpoint)
        if len(sp) != 4 or not all(math.isfinite(v) and v > 0.0 for v in sp):
            raise ControllerError(f"setpoint must be 4 positive numbers (p_CC_r, MR_PI_r, "
                                  f"MR_CC_r, MR_GG_r), got {self.setpoint!r}")
        object.__setattr__(self, "setpoint", sp)
        if not isinstance(self.seed, (int, np.integer)):
            raise ControllerError(f"seed must be an integer, got {self.seed!r}")
        object.__setattr__(self, "seed", int(self.seed))

    def config(self, u_r: Sequence[float] | np.ndarray | None = None) -> RunConfig:
        """The run's RunConfig; u_r (the setpoint's sections) is needed for start
        "reference"."""
        start: tuple[float, ...] | None = None
        if self.start == "reference":
            if u_r is None:
                raise ControllerError("a start towards the reference needs its u_r")
            start = tuple(float(v) for v in u_r)
        return RunConfig(seed=self.seed, t_start_s=self.t_start_s, t_end_s=self.t_end_s,
                         start_sections=start)


@dataclass(frozen=True)
class RunResult:
    """What one run gives back (plain data, cheap to pickle).

    kpis: `Kpis.as_dict()` (None when the run failed, see error); holds: every
    constraint held from `hold_from_s` to the end; digest: SHA-256 of the state
    trajectory (equal digests, equal runs); solver: step counts by status and
    solve times [ms]; wall_s: the whole run including plant set-up [s];
    trace: {"t", "x", "u", "t_ctrl", "u_cmd"} arrays when asked for;
    sampled: p_CC, omega_H, omega_O and the three MRs at the control ticks.
    """

    spec: RunSpec
    kpis: Mapping[str, Any] | None
    holds: bool
    hold_from_s: float
    digest: str
    solver: Mapping[str, Any]
    wall_s: float
    error: str | None = None
    sampled: Mapping[str, list[float]] = field(default_factory=dict)
    trace: Mapping[str, np.ndarray] | None = None

    @property
    def ok(self) -> bool:
        return self.error is None

    def to_dict(self, with_sampled: bool = False) -> dict[str, Any]:
        """JSON-ready dict (without the trace; the sampled series on request)."""
        d: dict[str, Any] = {"spec": asdict(self.spec), "kpis": self.kpis, "holds": self.holds,
             "hold_from_s": self.hold_from_s, "digest": self.digest,
             "solver": dict(self.solver), "wall_s": self.wall_s, "error": self.error}
        d["spec"]["setpoint"] = list(self.spec.setpoint)
        if with_sampled:
            d["sampled"] = {k: list(v) for k, v in self.sampled.items()}
        return d


_PER_PROCESS: dict[str, Any] = {}


def shared_preprocessor():
    """One preprocessor per process (it caches the setpoints it has solved)."""
    if "pre" not in _PER_PROCESS:
        from lpre_preproc.equilibrium import build_preprocessor

        _PER_PROCESS["pre"] = build_preprocessor()
    return _PER_PROCESS["pre"]


def shared_scaling():
    if "scaling" not in _PER_PROCESS:
        from lpre_plant.model.nlss import engine_scaling
        from lpre_plant.model.parameters import build_engine

        _PER_PROCESS["scaling"] = engine_scaling(build_engine())
    return _PER_PROCESS["scaling"]


def reference_for(setpoint: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """(x_r, u_r) of the preprocessor at setpoint (DESIGN.md order)."""
    ref = shared_preprocessor().solve(tuple(float(v) for v in setpoint))
    return np.array(ref.x_r), np.array(ref.u_r)


def holds_from(kpis: Mapping[str, Any], hold_from_s: float = HOLD_FROM_S) -> bool:
    """Every constraint holds from hold_from_s to the end of the run."""
    v = kpis.get("constraints_verified_s")
    return v is not None and v <= hold_from_s + 1e-9


def _solver_stats(run: Any) -> dict[str, Any]:
    # the closed loop's steps: the sequencer solves nothing (a scheduled run's statuses
    # carry the sequencer's too, with no solve and no time)
    steps = getattr(run, "closed_loop_status", run.status)
    codes = [s.status for s in steps]
    times = np.array([s.solve_time_ms for s in steps]) if steps else np.zeros(1)
    paths: dict[str, int] = {}
    for s in steps:
        paths[s.solver_path] = paths.get(s.solver_path, 0) + 1
    return {
        "steps": len(codes),
        "ok": sum(c == StatusCode.OK for c in codes),
        "inaccurate": sum(c == StatusCode.INACCURATE for c in codes),
        "failed": sum(c == StatusCode.FAILED for c in codes),
        "fallbacks": sum(n for p, n in paths.items() if "fallback" in p),
        "mean_solve_ms": float(np.mean(times)),
        "max_solve_ms": float(np.max(times)),
        "loop_wall_s": run.wall_s,
    }


def _sampled(run: Any) -> dict[str, list[float]]:
    """p_CC, speeds and MRs at the control ticks (a light trace for envelope plots)."""
    step = run.config.ticks_per_control
    x = run.x[::step]
    mr_cc, mr_gg, mr_pi = (np.asarray(m, dtype=float) for m in shared_scaling().mixture_ratios(x))
    return {"t": run.t[::step].tolist(), "p_CC": x[:, _I_PCC].tolist(),
            "omega_H": x[:, _I_WH].tolist(), "omega_O": x[:, _I_WO].tolist(),
            "MR_CC": mr_cc.tolist(), "MR_GG": mr_gg.tolist(), "MR_PI": mr_pi.tolist()}


def digest(x: np.ndarray) -> str:
    """SHA-256 of a trajectory's float64 bytes (little-endian): equal digests, equal runs."""
    return hashlib.sha256(np.ascontiguousarray(x, dtype="<f8").tobytes()).hexdigest()


def run_one(spec: RunSpec, hold_from_s: float = HOLD_FROM_S) -> RunResult:
    """Run spec in this process and score it; a failure is returned, not raised.

    The process is switched to one BLAS thread first (`single_thread_numerics`),
    so the numbers are the same in this process, a pool worker or a Dask worker.
    """
    from lpre_controller.registry import build_controller

    single_thread_numerics()
    t0 = time.perf_counter()
    try:
        run: Any
        if spec.scenario is not None:
            from lpre_controller.bench.scenario_run import run_scenario

            run, kpis = run_scenario(spec.scenario, spec.controller, spec.estimator,
                                     seed=spec.seed)
        else:
            x_r, u_r = reference_for(spec.setpoint)
            controller = build_controller(spec.controller, estimator=spec.estimator)
            run = run_closed_loop(controller, x_r, u_r, spec.config(u_r))
            kpis = score_run(run.t, run.x, run.t_ctrl, run.u_cmd, spec.setpoint,
                             shared_scaling()).kpis.as_dict()
    except Exception as err:  # noqa: BLE001 - one bad run must not end a campaign
        text = "".join(traceback.format_exception_only(type(err), err)).strip()
        return RunResult(spec=spec, kpis=None, holds=False, hold_from_s=hold_from_s,
                         digest="", solver={}, wall_s=time.perf_counter() - t0,
                         error=f"{text}\n{traceback.format_exc(limit=-3)}")
    trace = None
    if spec.keep_trace:
        trace = {"t": run.t, "x": run.x, "u": run.u, "t_ctrl": run.t_ctrl,
                 "u_cmd": run.u_cmd}
        if getattr(run, "y", None) is not None:
            trace["y"] = run.y  # what the sensors gave the controller
        if getattr(run, "p_cc_r", None) is not None:
            trace["p_cc_r"] = run.p_cc_r  # a throttle run's tracked setpoint (t_ctrl)
    return RunResult(spec=spec, kpis=kpis, holds=holds_from(kpis, hold_from_s),
                     hold_from_s=hold_from_s, digest=digest(run.x), solver=_solver_stats(run),
                     wall_s=time.perf_counter() - t0, sampled=_sampled(run), trace=trace)


# --- a campaign ------------------------------------------------------------------


def campaign_specs(n: int, controller: str, seed0: int = 0,
                   setpoint: Sequence[float] = NOMINAL_SETPOINT,
                   t_start_s: float = RUN_START_S, t_end_s: float = RUN_END_S,
                   start: str = "reference", scenario: str | None = None,
                   estimator: str = "none") -> list[RunSpec]:
    """n runs of one controller on seeds seed0 .. seed0 + n - 1 (start, scenario and
    estimator: RunSpec's)."""
    if n < 1:
        raise ControllerError(f"a campaign needs at least one run, got n = {n}")
    if seed0 < 0:
        raise ControllerError(f"seed0 must be >= 0 (negative seeds mean the nominal engine), "
                              f"got {seed0}")
    sp = tuple(float(v) for v in setpoint)
    return [RunSpec(controller=controller, setpoint=sp, seed=seed0 + i,  # type: ignore[arg-type]
                    t_start_s=t_start_s, t_end_s=t_end_s, start=start, scenario=scenario,
                    estimator=estimator) for i in range(n)]


def run_campaign(specs: Sequence[RunSpec], executor: RunExecutor,
                 on_result: Callable[[RunResult], None] | None = None) -> list[RunResult]:
    """Run every spec on executor; the results in the order of specs."""
    out: list[RunResult | None] = [None] * len(specs)
    for i, result in executor.map_unordered(run_one, list(specs)):
        out[i] = result
        if on_result is not None:
            on_result(result)
    missing = [i for i, r in enumerate(out) if r is None]
    if missing:
        raise ControllerError(f"the executor returned no result for runs {missing}")
    return out  # type: ignore[return-value]


def sil_command(spec: RunSpec, out_dir: str | None = None) -> str:
    """The scripts/sil.py command that re-runs spec in the full ROS graph, recorded."""
    est = "" if spec.estimator == "none" else f" --estimator {spec.estimator}"
    if spec.scenario is not None:
        stem = spec.scenario.rsplit("/", 1)[-1].removesuffix(".yaml").removesuffix(".yml")
        out = out_dir or f"runs/{stem}_{spec.controller}_seed{spec.seed}"
        return (f"scripts/sil.py --controller {spec.controller} --scenario {spec.scenario} "
                f"--seed {spec.seed}{est} --out {out}")
    sp = " ".join(f"{v:g}" for v in spec.setpoint)
    out = out_dir or f"runs/{spec.controller}_seed{spec.seed}"
    start = "" if spec.start == "reference" else f" --start {spec.start}"
    return (f"scripts/sil.py --controller {spec.controller} --setpoint {sp} "
            f"--seed {spec.seed}{start}{est} --out {out}")


_DIST_KEYS = ("settling_time_s", "overshoot_pct", "constraints_verified_s",
              "settling_time_final_value_s", "iae_p_CC_s", "max_omega_H", "max_omega_O")


def _kpi_value(kpis: Mapping[str, Any], key: str) -> float | None:
    if key.startswith("static_error_pct."):
        return kpis["static_error_pct"][key.split(".", 1)[1]]
    return kpis[key]


def distribution(values: Iterable[float | None]) -> dict[str, Any]:
    """mean, std, min, p5, p50, p95, max of the defined values; n and n_undefined."""
    vals = list(values)
    v = np.array([x for x in vals if x is not None], dtype=float)
    d: dict[str, Any] = {"n": int(v.size), "n_undefined": len(vals) - int(v.size)}
    if v.size:
        p5, p50, p95 = np.percentile(v, [5, 50, 95])
        d.update(mean=float(v.mean()), std=float(v.std(ddof=1)) if v.size > 1 else 0.0,
                 min=float(v.min()), p5=float(p5), p50=float(p50), p95=float(p95),
                 max=float(v.max()))
    return d


def _violation_after(kpis: Mapping[str, Any]) -> float:
    v = kpis.get("constraints_verified_s")
    return math.inf if v is None else float(v)


def _badness(r: RunResult) -> tuple:
    """Sort key, worst first: failed, then not holding (latest verification), then
    the largest static error."""
    if r.kpis is None:
        return (0, 0.0, 0.0)
    errs = [e for e in r.kpis["static_error_pct"].values() if e is not None]
    worst_err = max(errs) if errs else math.inf
    if not r.holds:
        return (1, -_violation_after(r.kpis), -worst_err)
    return (2, -worst_err, -_violation_after(r.kpis))


def _run_row(r: RunResult) -> dict[str, Any]:
    row: dict[str, Any] = {"seed": r.spec.seed, "holds": r.holds,
                           "sil_command": sil_command(r.spec)}
    if r.kpis is None:
        row["error"] = (r.error or "").splitlines()[0]
        return row
    k = r.kpis
    row.update(constraints_verified_s=k["constraints_verified_s"],
               settling_time_s=k["settling_time_s"], overshoot_pct=k["overshoot_pct"],
               static_error_pct=dict(k["static_error_pct"]),
               violated={n: {"worst": v, "time_s": k["time_violated_s"][n]}
                         for n, v in k["worst_violation"].items() if v > 0.0},
               solver_failed_steps=r.solver.get("failed", 0))
    return row


def summarise(results: Sequence[RunResult], worst: int = 5,
              meta: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The campaign summary (summary.json): hold rate, KPI distributions, worst runs."""
    if not results:
        raise ControllerError("no results to summarise")
    done = [r for r in results if r.ok]
    done_kpis = [r.kpis for r in done if r.kpis is not None]  # a run that is ok has KPIs
    hold_from = results[0].hold_from_s
    n_hold = sum(r.holds for r in results)
    dists = {key: distribution(_kpi_value(k, key) for k in done_kpis) for key in _DIST_KEYS}
    for key in STATIC_ERROR_KEYS:
        name = f"static_error_pct.{key}"
        dists[name] = distribution(_kpi_value(k, name) for k in done_kpis)
    limits: dict[str, dict[str, Any]] = {}
    for r in done:
        assert r.kpis is not None
        for name, v in r.kpis["worst_violation"].items():
            if v > 0.0:
                e = limits.setdefault(name, {"runs": 0, "worst": 0.0, "seeds": []})
                e["runs"] += 1
                e["worst"] = max(e["worst"], v)
                e["seeds"].append(r.spec.seed)
    ranked = sorted(results, key=_badness)
    solver = {
        "failed_steps": sum(r.solver.get("failed", 0) for r in done),
        "inaccurate_steps": sum(r.solver.get("inaccurate", 0) for r in done),
        "fallback_steps": sum(r.solver.get("fallbacks", 0) for r in done),
        "max_solve_ms": max((r.solver.get("max_solve_ms", 0.0) for r in done), default=0.0),
        "mean_solve_ms": float(np.mean([r.solver.get("mean_solve_ms", 0.0) for r in done]))
        if done else None,
    }
    return {
        **(dict(meta) if meta else {}),
        "n_runs": len(results),
        "n_failed_runs": len(results) - len(done),
        "hold_from_s": hold_from,
        "constraint_hold_rate": n_hold / len(results),
        "n_holding": n_hold,
        "constraints_always_held_rate": sum(bool(k["constraints_always_held"])
                                            for k in done_kpis) / len(results),
        "settled_rate": sum(bool(k["settled"]) for k in done_kpis) / len(results),
        "seeds_not_holding": [r.spec.seed for r in results if not r.holds],
        "kpis": dists,
        "violated_limits": limits,
        "worst_runs": [_run_row(r) for r in ranked[:worst]],
        "solver": solver,
        "run_wall_s": distribution(r.wall_s for r in results),
        "runs": [{"seed": r.spec.seed, "holds": r.holds, "digest": r.digest,
                  "error": None if r.ok else (r.error or "").splitlines()[0],
                  **({} if r.kpis is None else
                     {"constraints_verified_s": r.kpis["constraints_verified_s"],
                      "settling_time_s": r.kpis["settling_time_s"],
                      "overshoot_pct": r.kpis["overshoot_pct"],
                      "static_error_pct": dict(r.kpis["static_error_pct"])})}
                 for r in results],
    }
