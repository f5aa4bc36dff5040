"""The preprocessor (lpre_preproc): equilibrium references of f_c from setpoints.

Checks the seed paper's Sec. 3.1 construction against the model itself:
f_c vanishes at the reference, the flows give the requested mixture ratios,
the least-change rule picks a minimum, bad setpoints are refused with a
reason and leave the reference in force, warm and cold starts agree.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from lpre_plant.graph import contract
from lpre_plant.model import thermo
from lpre_plant.model.limits import evaluate_limits
from lpre_plant.model.scaling import mixture_ratios
from lpre_plant.model.smooth import safe_ratio
from lpre_plant.model.valves import section_max
from lpre_preproc.equilibrium import (
    REFERENCE_NAMES,
    Preprocessor,
    PreprocSettings,
    StartMode,
    equilibrium_residuals,
)
from lpre_preproc.errors import InfeasibleSetpoint, SetpointError
from lpre_preproc.flows import fixed_states, gg_flow_share, mr_pi_for_gg_share
from lpre_preproc.kkt import solve_kkt
from lpre_preproc.setpoint import NOMINAL_SETPOINT, SETPOINT_NAMES, Setpoint

RESIDUAL_MAX = 1e-8
MR_TOL = 1e-9
NOMINAL_SHARE = gg_flow_share(5.25, 6.0, 1.0)


def setpoint_with_share(p_cc: float, mr_cc: float, mr_gg: float, share_factor: float):
    """A setpoint whose MR_PI gives the GG `share_factor` times its nominal share of the flow."""
    return (p_cc, mr_pi_for_gg_share(share_factor * NOMINAL_SHARE, mr_cc, mr_gg), mr_cc, mr_gg)


def _envelope_grid():
    """The supported envelope of docs/preprocessor.md, as test cases."""
    cases = []
    for p_cc in (0.7, 0.8, 0.9, 1.0, 1.1, 1.2):
        cases.append(pytest.param((p_cc, 5.25, 6.0, 1.0), id=f"p{p_cc}-nominal-MR"))
    for p_cc in (0.7, 0.85, 1.0):
        for mr_cc in (5.5, 6.0, 6.5):
            for mr_gg in (0.85, 1.0, 1.15):
                for q in (1.0, 1.05, 1.1):
                    cases.append(pytest.param(
                        setpoint_with_share(p_cc, mr_cc, mr_gg, q),
                        id=f"p{p_cc}-cc{mr_cc}-gg{mr_gg}-q{q}",
                    ))
    for p_cc in (1.1, 1.2):
        for mr_cc in (6.0, 6.5):
            for q in (0.97, 0.99):
                cases.append(pytest.param(
                    setpoint_with_share(p_cc, mr_cc, 1.0, q), id=f"p{p_cc}-cc{mr_cc}-gg1.0-q{q}"
                ))
    return cases


@pytest.fixture(scope="module")
def preproc() -> Preprocessor:
    """One preprocessor for the read-only queries (equilibrium, open_loop_command)."""
    return Preprocessor()


def test_names_follow_the_topic_contract():
    assert SETPOINT_NAMES == contract.SETPOINT_NAMES
    assert REFERENCE_NAMES == contract.REFERENCE_NAMES


def test_nominal_setpoint_gives_the_unit_reference(preproc):
    ref = preproc.equilibrium(NOMINAL_SETPOINT)

    np.testing.assert_allclose(ref.x_r, 1.0, rtol=0, atol=1e-8)
    np.testing.assert_allclose(ref.u_r, 1.0, rtol=0, atol=1e-8)
    assert ref.residual_norm < RESIDUAL_MAX
    assert ref.active_bounds == ()
    assert ref.as_vector().shape == (17,)


def test_the_nominal_reference_is_in_force_from_the_start():
    pre = Preprocessor()
    assert pre.reference.setpoint == NOMINAL_SETPOINT
    np.testing.assert_allclose(pre.reference.as_vector(), 1.0, atol=1e-8)


@pytest.mark.parametrize("setpoint", _envelope_grid())
def test_envelope_point_is_an_exact_equilibrium_with_the_requested_ratios(preproc, setpoint):
    ref = preproc.equilibrium(setpoint)
    model = preproc.model
    x_si = model.scaling.state_to_si(ref.x_r)

    # f_c itself (all 12 rows, dp_CC/dt included) vanishes at the reference
    assert np.max(np.abs(model.rhs(ref.x_r, ref.u_r))) < RESIDUAL_MAX
    assert ref.residual_norm < RESIDUAL_MAX
    # the plain quotients of the dimensional flows are the requested ratios
    mr_cc, mr_gg, mr_pi = mixture_ratios(x_si)
    assert mr_cc == pytest.approx(setpoint[2], abs=MR_TOL)
    assert mr_gg == pytest.approx(setpoint[3], abs=MR_TOL)
    assert mr_pi == pytest.approx(setpoint[1], abs=MR_TOL)
    assert ref.x_r[2] == pytest.approx(setpoint[0], abs=1e-15)
    # GG flow balance (the paper's extra equation)
    m_lth, m_vgh, m_vgo, m_vgc = x_si[6], x_si[9], x_si[10], x_si[11]
    assert (m_vgh + m_vgo) == pytest.approx(m_lth + m_vgc, rel=1e-12)
    # a physical, admissible point
    assert np.all(ref.x_r > 0.0) and np.all(ref.u_r > 0.0)
    assert np.all(ref.u_r <= section_max())
    report = evaluate_limits(ref.x_r, ref.u_r, model.scaling)
    assert all(v <= 1e-9 for _, v in report.violated())
    assert set(ref.margins) == set(report.names)


@pytest.mark.parametrize("setpoint", _envelope_grid()[::7])
def test_model_regularised_ratios_differ_from_the_request_by_the_regularisation_only(
    preproc, setpoint
):
    """f_c sees MR through safe_ratio; its error is set by eps and the flows, not the solver.

    The analytic error of safe_ratio(n, d) against n/d is about
    eps^2 (1/(4 n^2) - 3/(4 d^2)) relative: ~1.4e-8 for the GG (flows ~6 kg/s,
    eps = 1e-3 kg/s), ~4e-10 for the chamber. The solver honours the plain
    quotients (DESIGN.md); the regularised ones agree within that bound.
    """
    ref = preproc.equilibrium(setpoint)
    x_si = preproc.model.scaling.state_to_si(ref.x_r)
    eps = preproc.model.engine.design.reg.ratio_kg_s
    pairs = {
        "MR_CC": (x_si[8], x_si[7], setpoint[2]),
        "MR_GG": (x_si[10], x_si[9], setpoint[3]),
        "MR_PI": (x_si[8] + x_si[10], x_si[7] + x_si[9], setpoint[1]),
    }
    for name, (num, den, requested) in pairs.items():
        model_mr = float(safe_ratio(num, den, eps))
        bound = eps**2 * (1.0 / (4.0 * num**2) + 3.0 / (4.0 * den**2)) * requested
        assert abs(model_mr - requested) <= 1.01 * bound + 1e-15, name


@pytest.mark.parametrize("setpoint", _envelope_grid()[::9])
def test_chamber_flow_is_the_choked_throat_flow(preproc, setpoint):
    """mdot_VCH + mdot_VCO = p_CC A_t / C*(MR_CC), with C* at the model's own ratio."""
    ref = preproc.equilibrium(setpoint)
    model = preproc.model
    x_si = model.scaling.state_to_si(ref.x_r)
    eps = model.engine.design.reg.ratio_kg_s
    cstar = float(thermo.cstar(safe_ratio(x_si[8], x_si[7], eps)))
    throat = x_si[2] * model.engine.cal.throat_area_m2 / cstar
    assert x_si[7] + x_si[8] == pytest.approx(throat, rel=1e-13)


def test_the_least_change_rule_picks_a_minimum_along_the_free_direction(preproc):
    """Holding A_VCO a little off its reference value costs more section change, both ways."""
    sp = Setpoint(1.1, 5.25, 6.0, 1.0)
    ref = preproc.equilibrium(sp)
    fixed = fixed_states(sp, preproc.model)
    anchor, weight = np.ones(5), np.ones(5)
    z0 = np.concatenate([ref.x_r[[0, 1, 3, 4, 5, 6, 11]], ref.u_r])

    def cost(u):
        return 0.5 * float(np.sum((u - anchor) ** 2))

    for delta in (-0.02, 0.02):
        held = solve_kkt(preproc.problem, fixed, z0, np.zeros(11), anchor, weight,
                         ((1, ref.u_r[1] + delta),))
        assert held.converged
        assert cost(held.z[7:]) > cost(ref.u_r)


def test_problem_jacobian_matches_finite_differences(preproc):
    sp = Setpoint(0.9, 5.2, 6.2, 0.95)
    ref = preproc.equilibrium(sp)
    fixed = fixed_states(sp, preproc.model)
    z = np.concatenate([ref.x_r[[0, 1, 3, 4, 5, 6, 11]], ref.u_r]) * 1.01
    args = (fixed, np.zeros(11), np.ones(5), np.ones(5))
    g0, jac, _, _ = preproc.problem.evaluate(z, *args)
    fd = np.empty_like(jac)
    for k in range(z.size):
        h = 1e-6 * max(1.0, abs(z[k]))
        dz = np.zeros_like(z)
        dz[k] = h
        fd[:, k] = (preproc.problem.evaluate(z + dz, *args)[0]
                    - preproc.problem.evaluate(z - dz, *args)[0]) / (2 * h)
    np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(jac)))


@pytest.mark.parametrize(
    ("setpoint", "error", "match"),
    [
        pytest.param([1.0, 5.25, 6.0], SetpointError, r"must have 4 elements .* got 3",
                     id="three-elements"),
        pytest.param([[1.0, 5.25], [6.0, 1.0]], SetpointError, r"must have 4 elements",
                     id="matrix"),
        pytest.param("1 5.25 6 1", SetpointError, r"must be 4 numbers", id="string"),
        pytest.param([1.0, 5.25, math.nan, 1.0], SetpointError, r"finite, got MR_CC_r=nan",
                     id="nan"),
        pytest.param([math.inf, 5.25, 6.0, 1.0], SetpointError, r"finite, got p_CC_r=inf",
                     id="inf"),
        pytest.param([1.0, 5.25, 6.0, 2.5], SetpointError, r"MR_GG_r 2.5 is outside 0.8..1.2",
                     id="mr-gg-outside"),
        pytest.param([1.6, 5.25, 6.0, 1.0], SetpointError, r"p_CC_r 1.6 is outside 0.6..1.3",
                     id="p-cc-outside"),
        pytest.param([1.0, 6.0, 6.0, 1.0], InfeasibleSetpoint,
                     r"MR_PI_r 6 must lie strictly between MR_GG_r 1 and MR_CC_r 6",
                     id="no-gg-flow"),
        pytest.param([1.3, 5.25, 6.0, 1.0], InfeasibleSetpoint,
                     r"needs A_VGH open to 176 % of its full section", id="valve-beyond-full"),
        pytest.param([1.0, 5.0, 6.0, 1.0], InfeasibleSetpoint,
                     r"breaks operational limits: omega_H 1.2\d* above 1.13", id="overspeed"),
        pytest.param([1.0, 5.6, 6.0, 1.0], InfeasibleSetpoint,
                     r"no equilibrium of the engine model .* need A_VCH past full opening",
                     id="gg-share-too-small"),
    ],
)
def test_bad_setpoint_is_refused_with_a_reason(setpoint, error, match):
    pre = Preprocessor()
    before = pre.reference
    with pytest.raises(error, match=match):
        pre.solve(setpoint)
    assert pre.reference is before


def test_a_refusal_keeps_the_last_good_reference():
    pre = Preprocessor()
    good = pre.solve((0.8, 5.25, 6.0, 1.0))
    with pytest.raises(InfeasibleSetpoint):
        pre.solve((1.3, 5.25, 6.0, 1.0))
    with pytest.raises(SetpointError):
        pre.solve((0.8, 5.25, 6.0, math.nan))
    assert pre.reference is good
    assert pre.reference.setpoint == Setpoint(0.8, 5.25, 6.0, 1.0)


@pytest.mark.parametrize(
    "setpoint",
    [
        pytest.param((1.2, 5.25, 6.0, 1.0), id="p1.2"),
        pytest.param((0.7, 5.25, 6.0, 1.0), id="p0.7"),
        pytest.param(setpoint_with_share(0.85, 6.5, 0.85, 1.05), id="p0.85-cc6.5-gg0.85"),
        pytest.param((1.25, 5.25, 6.0, 1.0), id="p1.25-bound-active"),
    ],
)
def test_warm_and_cold_starts_give_the_same_reference(setpoint):
    cold = Preprocessor(settings=PreprocSettings(start=StartMode.COLD)).equilibrium(setpoint)
    warm_pre = Preprocessor()
    neighbour = np.array(setpoint) * np.array([0.98, 1.0, 1.0, 1.0])
    warm_pre.equilibrium(neighbour)
    warm = warm_pre.equilibrium(setpoint)

    assert not cold.warm_start and warm.warm_start
    assert warm.active_bounds == cold.active_bounds
    np.testing.assert_allclose(warm.as_vector(), cold.as_vector(), rtol=0, atol=1e-9)


def test_a_held_section_bound_is_met_exactly():
    """At p_CC_r 1.25 the least-change point needs A_VGH at 106 %; it is held at 100 %."""
    ref = Preprocessor().equilibrium((1.25, 5.25, 6.0, 1.0))
    assert ref.active_bounds == ("A_VGH",)
    assert ref.u_r[2] == pytest.approx(section_max()[2], rel=1e-12)
    assert ref.margins["A_VGH"] == pytest.approx(0.0, abs=1e-10)
    assert ref.residual_norm < RESIDUAL_MAX


def test_max_opening_fraction_tightens_the_section_bounds():
    pre = Preprocessor(settings=PreprocSettings(max_opening_fraction=0.78))
    ref = pre.equilibrium((1.2, 5.25, 6.0, 1.0))
    assert ref.active_bounds == ("A_VGH",)
    assert np.all(ref.u_r <= 0.78 * section_max() * (1 + 1e-12))
    with pytest.raises(InfeasibleSetpoint, match=r"at most 75 % allowed"):
        Preprocessor(settings=PreprocSettings(max_opening_fraction=0.75)).equilibrium(
            (1.2, 5.25, 6.0, 1.0)
        )


def test_solving_is_deterministic():
    setpoint = setpoint_with_share(1.05, 6.1, 1.05, 1.02)
    a = Preprocessor().equilibrium(setpoint)
    b = Preprocessor().equilibrium(setpoint)
    np.testing.assert_array_equal(a.as_vector(), b.as_vector())
    assert a.iterations == b.iterations


def test_open_loop_command_is_u_r_and_leaves_the_reference_in_force():
    pre = Preprocessor()
    command = pre.open_loop_command((0.9, 5.25, 6.0, 1.0))
    assert pre.reference.setpoint == NOMINAL_SETPOINT
    np.testing.assert_array_equal(command, pre.equilibrium((0.9, 5.25, 6.0, 1.0)).u_r)


def test_reference_is_read_only():
    ref = Preprocessor().reference
    with pytest.raises(ValueError):
        ref.x_r[0] = 2.0
    with pytest.raises(TypeError):
        ref.margins["MR_CC"] = 0.0  # type: ignore[index]


def test_residuals_flag_a_wrong_reference(preproc):
    ref = preproc.equilibrium((0.9, 5.25, 6.0, 1.0))
    x = ref.x_r.copy()
    x[0] *= 1.001
    assert np.linalg.norm(equilibrium_residuals(preproc.model, x, ref.u_r, ref.setpoint)) > 1e-4


def test_gg_share_and_mr_pi_are_inverse():
    share = gg_flow_share(5.25, 6.0, 1.0)
    assert share == pytest.approx(0.0504, abs=1e-4)
    assert mr_pi_for_gg_share(share, 6.0, 1.0) == pytest.approx(5.25, abs=1e-14)


@pytest.mark.parametrize(
    ("settings", "match"),
    [
        pytest.param({"max_opening_fraction": 1.5}, r"max_opening_fraction", id="opening"),
        pytest.param({"section_weights": (1.0,) * 4}, r"section_weights must be 5", id="weights"),
        pytest.param({"section_weights": (1.0, 1.0, 0.0, 1.0, 1.0)}, r"must be > 0",
                     id="zero-weight"),
        pytest.param({"cache_size": 0}, r"cache_size", id="cache"),
    ],
)
def test_bad_settings_are_refused(settings, match):
    with pytest.raises(SetpointError, match=match):
        PreprocSettings(**settings)


def test_benchmark_script_rewrites_only_its_own_section(repo_root, tmp_path):
    doc = tmp_path / "benchmarks.md"
    doc.write_text("# Benchmarks\n\n## Plant\n\nplant figures\n\n## Preprocessor\n\nold\n\n"
                   "## Controllers\n\ncontroller figures\n")
    result = subprocess.run(
        [sys.executable, "scripts/bench_preproc.py", "--repeat", "1", "--write", str(doc)],
        cwd=repo_root, capture_output=True, text=True, timeout=300,
    )
    assert result.returncode == 0, result.stderr
    text = doc.read_text()
    assert "plant figures" in text and "controller figures" in text
    assert "\nold\n" not in text
    assert text.count("## Preprocessor") == 1
    assert "| cold |" in text and "| warm |" in text
    assert text.index("## Plant") < text.index("## Preprocessor") < text.index("## Controllers")
