"""The operating envelope of f_c: equilibria from p_CC_r 0.7 to 1.2, their
stability (Hurwitz A_c of f_s), their limit margins, and the level mismatch."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from lpre_plant.model import thermo
from lpre_plant.model.limits import evaluate_limits
from lpre_plant.model.mismatch import gap, simulate_nlss
from lpre_plant.model.nlss import build_fc, build_fs
from lpre_plant.model.open_loop_run import run_open_loop
from lpre_plant.model.plant import build_plant
from lpre_plant.model.valves import section_max

FIXED = (2, 7, 8, 9, 10)  # p_CC and the four valve flows follow from the setpoint


@pytest.fixture(scope="module")
def fc():
    return build_fc()


def envelope_equilibrium(fc, p_cc: float, mr_cc=6.0, mr_gg=1.0, mr_pi=5.25):
    """An f_c equilibrium for the setpoint (bounded least squares, model layer only)."""
    xn = fc.scaling.x_nominal
    m_cc = p_cc * xn[2] * fc.engine.cal.throat_area_m2 / float(thermo.cstar(mr_cc))
    m_vch = m_cc / (1 + mr_cc)
    m_vco = m_cc - m_vch
    g = (m_vco - mr_pi * m_vch) / (mr_pi - mr_gg)
    fixed = np.array([p_cc, m_vch / xn[7], m_vco / xn[8], g / xn[9], mr_gg * g / xn[10]])
    free = [i for i in range(12) if i not in FIXED]

    def unpack(z):
        x = np.empty(12)
        x[list(FIXED)] = fixed
        x[free] = z[:7]
        return x, z[7:]

    def res(z):
        x, u = unpack(z)
        return np.delete(fc.rhs(x, u), 2)

    lb = np.r_[np.full(7, 0.1), np.zeros(5)]
    ub = np.r_[np.full(7, 3.0), 0.9 * section_max()]
    sol = least_squares(res, np.ones(12), bounds=(lb, ub), xtol=1e-15, ftol=1e-15, gtol=1e-15)
    x, u = unpack(sol.x)
    return x, u, np.max(np.abs(res(sol.x)))


@pytest.mark.parametrize("p_cc", [0.7, 0.8, 0.9, 1.0, 1.1, 1.2], ids=lambda v: f"pCC{v}")
def test_envelope_equilibria_are_stable_and_within_limits(fc, p_cc):
    fs = build_fs(fc.engine)
    x, u, residual = envelope_equilibrium(fc, p_cc)
    assert residual < 1e-6  # the preprocessor's own tests hold it to 1e-8
    a_s, _ = fs.jacobians(x, u)
    assert np.max(np.linalg.eigvals(a_s).real) < 0.0  # the paper: A_d stable for GG cycles
    rep = evaluate_limits(x, u, fc.scaling)
    assert rep.ok, rep.violated()
    # stated margins (docs/model.md): speeds >= 3 % below their bound
    speed = [rep.names.index("omega_H"), rep.names.index("omega_O")]
    assert np.all(rep.margin[speed] > 0.03)


def test_level_mismatch_is_real_and_of_the_papers_order():
    plant = build_plant()
    run = run_open_loop(plant, 3.0)
    k15 = int(np.argmin(np.abs(run.t - 1.5)))
    sel = slice(k15 + 10, len(run.t), 10)
    t = run.t[sel]
    u = run.u[k15 + 1 :: 10][: len(t)]
    fc = build_fc(plant.engine)
    fs = build_fs(plant.engine)
    x_fc = simulate_nlss(fc, run.x[k15], t, u, 0.01)
    x_fs = simulate_nlss(fs, run.x[k15], t, u, 0.01)
    for g in (gap(run.x[sel], x_fc), gap(x_fc, x_fs)):
        assert 1e-3 < g.flows < 0.25
        assert 1e-3 < g.others < 0.25
