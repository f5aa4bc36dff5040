"""The PID's pairing evidence (lpre_controller.baselines.pairing): the relative gain array
and the integral-controllability check of docs/controllers.md ("The PID's structure"), as
scripts/pairing.py prints them, on the linearised f_s at the preprocessor's reference of
the three points; and the algebra on small matrices."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from lpre_controller.baselines.pairing import (
    VALVES,
    Structure,
    best,
    check_structures,
    ic_eigenvalues,
    in_use,
    relative_gain_array,
    rga_distance,
    structures,
    tracked_gain,
)
from lpre_controller.bench.tuning import point_references
from lpre_controller.errors import ControllerError
from lpre_plant.model.nlss import build_fs

#: docs/controllers.md, "The PID's structure": per point, the RGA diagonal and the real
#: parts of eig G_p diag(1/g_ii) (sorted) of the pairing in use and of the structure with
#: the RGA diagonal closest to one (scripts/pairing.py, 3 decimals).
IN_USE = {
    "nominal": ((0.443, 6.870, 0.448, 6.106), (0.081, 1.043, 1.043, 1.832)),
    "minimum": ((0.413, 6.992, 0.324, 6.415), (0.079, 1.092, 1.092, 1.737)),
    "maximum": ((0.482, 7.009, 0.405, 5.943), (0.081, 1.038, 1.038, 1.843)),
}
CLOSEST = {
    "nominal": ((0.630, 0.901, 1.953, 2.530), (-5.245, 0.175, 3.011, 6.059)),
    "minimum": ((0.395, 1.256, 3.169, 8.010), (-4.893, 0.080, 3.383, 5.431)),
    "maximum": ((0.610, 0.886, 1.627, 1.841), (-6.140, 0.216, 2.771, 7.153)),
}
V = {name: k for k, name in enumerate(VALVES)}


@cache
def _checks():
    refs, _ = point_references()
    fs = build_fs()
    return check_structures({n: tracked_gain(fs, r.x_r, r.u_r) for n, r in refs.items()})


def _of(structure):
    return next(c for c in _checks() if c.structure == structure)


def test_pairing_in_use_is_the_pids_and_has_the_documented_rga_and_eigenvalues():
    use = _of(in_use())
    assert use.structure == Structure(V["VGC"], (V["VGH"], V["VCH"], V["VGO"], V["VCO"]))
    for point, (rga, eig_re) in IN_USE.items():
        assert use.points[point].rga_diagonal == pytest.approx(rga, abs=6e-4)
        assert use.points[point].eigenvalues.real == pytest.approx(eig_re, abs=6e-4)
    assert use.controllable


def test_the_structure_closest_to_one_is_not_integral_controllable():
    top = best(_checks())
    assert top is _checks()[0]
    assert top.structure == Structure(V["VCH"], (V["VCO"], V["VGH"], V["VGC"], V["VGO"]))
    for point, (rga, eig_re) in CLOSEST.items():
        p = top.points[point]
        assert p.rga_diagonal == pytest.approx(rga, abs=6e-4)
        assert p.eigenvalues.real == pytest.approx(eig_re, abs=6e-4)
        assert not p.controllable  # one eigenvalue in the left half plane, at every point
    assert top.distance < _of(in_use()).distance


def test_integral_controllable_structures_as_documented():
    ic = [c for c in _checks() if c.controllable]
    assert len(_checks()) == 120 and len(ic) == 16
    assert [c.structure for c in ic].index(in_use()) == 3  # 4th by the sum of ln^2
    assert best(_checks(), controllable_only=True).structure == Structure(
        V["VGO"], (V["VGH"], V["VCH"], V["VCO"], V["VGC"]))
    # the smallest largest |ln lambda_ii|: a tie of the pairing in use with the one that
    # swaps VGH and VGO (the same MR_CC <- VCH element, 7.009 at 1.2)
    by_log = best(_checks(), controllable_only=True, key="worst_log")
    assert by_log.worst_log == pytest.approx(_of(in_use()).worst_log, rel=1e-12)
    assert by_log.worst_log == pytest.approx(np.log(7.009), abs=2e-4)


def test_rga_algebra():
    rng = np.random.default_rng(3)
    g = rng.normal(size=(4, 4)) + 4 * np.eye(4)
    lam = relative_gain_array(g)
    assert lam.sum(axis=0) == pytest.approx(np.ones(4))
    assert lam.sum(axis=1) == pytest.approx(np.ones(4))
    assert relative_gain_array(np.diag([2.0, -3.0, 0.5, 7.0])) == pytest.approx(np.eye(4))
    # a 2 x 2 gain: lambda_11 = 1 / (1 - g12 g21 / (g11 g22))
    assert relative_gain_array([[1.0, 2.0], [3.0, 4.0]])[0, 0] == pytest.approx(-2.0)
    assert rga_distance([1, 1, 1, 1]) == 0.0 and rga_distance([2.0, 0.5]) == pytest.approx(
        2 * np.log(2.0) ** 2)
    assert rga_distance([1.0, -0.1]) == float("inf")


def test_integral_controllability_algebra():
    assert ic_eigenvalues(np.diag([2.0, -3.0])) == pytest.approx([1.0, 1.0])
    # strong opposite coupling: G diag(1/g_ii) = [[1, 2], [2, 1]], eigenvalues -1 and 3
    ev = ic_eigenvalues([[1.0, 2.0], [2.0, 1.0]])
    assert ev.real == pytest.approx([-1.0, 3.0])
    with pytest.raises(ControllerError, match="no steady-state gain"):
        ic_eigenvalues([[0.0, 1.0], [1.0, 1.0]])
    with pytest.raises(ControllerError, match="square"):
        relative_gain_array(np.ones((2, 3)))
    with pytest.raises(ControllerError, match="shape"):
        check_structures({"x": np.ones((4, 4))})


def test_structures_are_the_120_decentralised_ones():
    s = structures()
    assert len(s) == len(set(s)) == 120
    for st in s:
        assert sorted((st.held, *st.valves)) == list(range(5))
    assert in_use().label() == "VGC held: VGH, VCH, VGO, VCO"
