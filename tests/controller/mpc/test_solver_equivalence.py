"""The two MPC solver paths agree: same first move, same cost, same active set.

Reference path: the seed paper's problem (Sec. 3.2, (algo)) with every
scenario trajectory a decision variable, solved by IPOPT. Fast path: the
exact condensed QP (DAQP) with the terminal ellipsoid met by the multiplier
search. Samples: references across the envelope from the preprocessor
(equilibria of f_c for random setpoints; perturbed f_s points when the
preprocessor is not available) and random states, integral states and
previous commands around them, from near the reference (ellipsoid inactive)
to far (slacks active).
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from lpre_controller.mpc.robust_mpc import MPCController
from lpre_controller.mpc.solution import active_set, constraint_margins
from lpre_controller.settings import MPCSettings
from lpre_plant.model.nlss import build_fs

SCALES = (0.002, 0.01, 0.05, 0.15)  # relative state perturbations around x_r
ACTIVE_TOL = 1e-6  # margin below which an inequality counts as active
DEGENERATE_TOL = 1e-5  # margins in between: weakly active, resolved to ~sqrt(ipopt_tol)


def _references(n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    refs = [(np.ones(12), np.ones(5))]
    try:
        from lpre_preproc.equilibrium import build_preprocessor
    except ImportError:
        build_preprocessor = None
    if build_preprocessor is not None:
        pp = build_preprocessor()
        tries = 0
        while len(refs) < n and tries < 20 * n:
            tries += 1
            sp = [rng.uniform(0.7, 1.2), rng.uniform(5.0, 5.5), rng.uniform(5.7, 6.3),
                  rng.uniform(0.9, 1.1)]
            try:
                ref = pp.solve(sp)
            except ValueError:  # SetpointError / InfeasibleSetpoint: draw again
                continue
            refs.append((np.array(ref.x_r), np.array(ref.u_r)))
    while len(refs) < n:
        refs.append((1.0 + 0.05 * rng.uniform(-1, 1, 12), 1.0 + 0.1 * rng.uniform(-1, 1, 5)))
    return refs


def _samples(n_refs: int, per_ref: int, seed: int):
    rng = np.random.default_rng(seed + 1)
    for x_r, u_r in _references(n_refs, seed):
        for _ in range(per_ref):
            scale = SCALES[rng.integers(len(SCALES))]
            x = x_r * (1.0 + scale * rng.uniform(-1, 1, 12))
            z0 = 0.02 * rng.standard_normal(5)
            u_prev = u_r + 0.05 * rng.standard_normal(5)
            yield x_r, u_r, x, z0, u_prev


@pytest.fixture(scope="module")
def mpc():
    return MPCController(build_fs())


def _compare(mpc: MPCController, samples) -> Counter:
    paths: Counter = Counter()
    current = None
    for i, (x_r, u_r, x, z0, u_prev) in enumerate(samples):
        if current is None or current[0] is not x_r:
            mpc.reset(x_r, u_r)
            current = (x_r,)
        p = mpc.problem
        z0 = z0[:mpc.settings.n_z]  # 5 integral states of x_z, 4 of the setpoints
        up = np.clip(u_prev, p.inputs.u_min, p.inputs.u_max)
        fast = mpc.solve(x, "daqp", z0=z0, u_prev=up)
        ref = mpc.solve(x, "ipopt", z0=z0, u_prev=up)
        assert fast.success and ref.success, (i, fast.status_text, ref.status_text)
        paths[fast.path.split("(")[0]] += 1
        scale = max(float(np.max(np.abs(ref.first_move))), 1e-3)
        err = float(np.max(np.abs(fast.first_move - ref.first_move)))
        assert err <= 1e-4 * scale, (i, err, scale, fast.path)
        assert fast.cost == pytest.approx(ref.cost, rel=1e-5, abs=1e-12), (i, fast.path)
        dx0 = x - x_r
        a_fast = active_set(p, dx0, z0, up, fast, ACTIVE_TOL)
        a_ref = active_set(p, dx0, z0, up, ref, ACTIVE_TOL)
        if a_fast != a_ref:
            # an interior-point solution meets a weakly active inequality (zero
            # multiplier) only to about sqrt(tol): accept a difference only where
            # both margins are below DEGENERATE_TOL, and count it
            m_fast = constraint_margins(p, dx0, z0, up, fast)
            m_ref = constraint_margins(p, dx0, z0, up, ref)
            for key in a_fast ^ a_ref:
                worst = max(m_fast[key], m_ref[key])
                lim = DEGENERATE_TOL * (1e3 if key[0].startswith("terminal") else 1.0)
                assert worst <= lim, (i, fast.path, key, m_fast[key], m_ref[key])
            paths["weakly active difference"] += 1
    return paths


@pytest.mark.slow
def test_paths_agree_on_a_few_samples(mpc):
    paths = _compare(mpc, _samples(n_refs=3, per_ref=4, seed=3))
    assert sum(v for k, v in paths.items() if k.startswith("daqp") or k == "ipopt") == 12


@pytest.mark.slow
def test_paths_agree_on_200_samples_across_the_envelope(mpc):
    paths = _compare(mpc, _samples(n_refs=40, per_ref=5, seed=11))
    print(f"fast-path regimes over 200 samples: {dict(paths)}")
    assert sum(v for k, v in paths.items() if k.startswith("daqp") or k == "ipopt") == 200
    assert paths["weakly active difference"] <= 10, paths
    # every regime of the fast path was exercised, and the IPOPT fallback was rare
    assert {"daqp", "daqp+mu", "daqp+slack"} <= set(paths), paths
    assert paths["ipopt"] <= 4, paths


VARIANTS = {
    "constant-disturbance": {"disturbance_profile": "constant", "disturbance_modulus": 0.01},
    "three-scenarios": {"mirror_scenarios": False},
    "row-slacks": {"slack_granularity": "row"},
    "terminal-per-scenario": {"terminal_scope": "scenarios", "disturbance_modulus": 0.001},
    "setpoint-integrators": {"integral_states": "setpoints"},
}


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.slow
def test_paths_agree_for_the_formulation_options(variant):
    """Each option changes both paths alike (scenario ellipsoids: cutting planes)."""
    mpc = MPCController(build_fs(), MPCSettings(**VARIANTS[variant]))
    paths = _compare(mpc, _samples(n_refs=1, per_ref=3, seed=5))
    assert sum(v for k, v in paths.items() if k.startswith("daqp") or k == "ipopt") == 3
