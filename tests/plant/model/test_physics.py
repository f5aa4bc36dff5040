"""Physics checks of the engine model: balances, equilibria, fits, regularisation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lpre_plant.errors import ModelError
from lpre_plant.model import components as cmp
from lpre_plant.model import thermo
from lpre_plant.model.mismatch import equilibrium_for_sections
from lpre_plant.model.nlss import build_fc, build_fs
from lpre_plant.model.parameters import EngineDesign, build_engine
from lpre_plant.model.smooth import safe_ratio, signed_square, smooth_sqrt


@pytest.fixture(scope="module")
def fc():
    return build_fc()


@pytest.fixture(scope="module")
def fs():
    return build_fs()


def test_fc_nominal_is_an_equilibrium(fc):
    assert np.max(np.abs(fc.rhs(np.ones(12), np.ones(5)))) < 1e-9


def test_fs_shares_the_nominal_equilibrium(fs):
    assert np.max(np.abs(fs.rhs(np.ones(12), np.ones(5)))) < 1e-9


def test_shaft_power_balance_at_nominal():
    e = build_engine()
    d, c = e.design, e.cal
    # pump power from the torque map equals hydraulic power / efficiency
    q_h = (c.mdot_vch_kg_s + c.mdot_vgh_kg_s) / d.rho_h_kg_m3
    assert c.pump_power_h_w == pytest.approx(q_h * d.dp_pump_h_pa / d.eta_pump_h, rel=1e-12)
    # turbine power = mdot * eta(nu) * dh on each shaft equals pump power
    for m, dh, w, r, p_pump in (
        (c.mdot_lth_kg_s, c.dh_h_j_kg, d.omega_h_rad_s, d.turbine_radius_h_m, c.pump_power_h_w),
        (c.mdot_vgc_kg_s, c.dh_o_j_kg, d.omega_o_rad_s, d.turbine_radius_o_m, c.pump_power_o_w),
    ):
        nu = w * r / math.sqrt(2.0 * dh)
        x = nu / d.turbine_nu_opt
        eta = c.turbine_eta_max * (2 * x - x * x)
        # textbook form, up to the sqrt regularisation of the spouting velocity
        assert m * eta * dh == pytest.approx(p_pump, rel=1e-3)
        tau = cmp.turbine_torque(m, dh, w, r, c.turbine_eta_max, d.turbine_nu_opt,
                                 d.reg.enthalpy_j_kg)
        assert float(tau) * w == pytest.approx(p_pump, rel=1e-12)
    assert 0.3 < c.turbine_eta_max < 0.9


def test_mass_balances_at_nominal():
    c = build_engine().cal
    assert c.mdot_vgh_kg_s + c.mdot_vgo_kg_s == pytest.approx(
        c.mdot_lth_kg_s + c.mdot_vgc_kg_s, rel=1e-12)
    assert c.mdot_vco_kg_s / c.mdot_vch_kg_s == pytest.approx(6.0, rel=1e-12)
    mr_pi = (c.mdot_vco_kg_s + c.mdot_vgo_kg_s) / (c.mdot_vch_kg_s + c.mdot_vgh_kg_s)
    assert mr_pi == pytest.approx(5.25, rel=1e-12)
    total = c.mdot_vch_kg_s + c.mdot_vco_kg_s + c.mdot_vgh_kg_s + c.mdot_vgo_kg_s
    assert 235.0 < total < 255.0  # data-sheet range


@pytest.mark.parametrize("mr, r, cp, gamma", [(0.9, 2170.0, 8100.0, 1.37)], ids=["MR0.9"])
def test_gg_gas_fits_match_engine_data(mr, r, cp, gamma):
    assert float(thermo.gg_gas_constant(mr)) == pytest.approx(r, rel=0.01)
    assert float(thermo.gg_cp(mr)) == pytest.approx(cp, rel=0.01)
    assert float(thermo.gg_gamma(mr)) == pytest.approx(gamma, abs=0.01)
    assert float(thermo.gg_temperature(mr)) == pytest.approx(875.0, abs=1.0)


def test_property_fits_are_finite_and_clamped_outside_their_range():
    mrs = np.array([0.0, 1e-9, 0.3, 1.0, 5.0, 50.0, 1e9])
    for fn in (thermo.gg_temperature, thermo.gg_gas_constant, thermo.gg_gamma, thermo.cstar):
        v = np.array([float(fn(m)) for m in mrs])
        assert np.all(np.isfinite(v)) and np.all(v > 0)
    assert float(thermo.cstar(1e9)) == pytest.approx(float(thermo.cstar(50.0)), rel=1e-6)


def test_regularised_forms_are_finite_and_smooth_at_zero():
    import casadi as ca

    x = ca.SX.sym("x")
    for expr in (signed_square(x, 1e-3), smooth_sqrt(x, 1e-3), safe_ratio(x, x, 1e-3)):
        f = ca.Function("f", [x], [expr, ca.jacobian(expr, x)])
        for v in (0.0, -1e-12, 1e-12, -1.0, 1.0):
            val, der = f(v)
            assert np.isfinite(float(val)) and np.isfinite(float(der))


def test_model_is_finite_at_zero_flow_and_speed(fc, fs):
    x = np.zeros(12)
    x[2:6] = 0.01  # ambient-like pressures
    for model in (fc, fs):
        a, b = model.jacobians(x, np.zeros(5))
        assert np.all(np.isfinite(model.rhs(x, np.zeros(5))))
        assert np.all(np.isfinite(a)) and np.all(np.isfinite(b))


def _throttle_sections(level: float) -> np.ndarray:
    """Sections on the throttling line between the nominal and a wider opening."""
    return 1.0 + (level - 1.0) * np.array([2.0, 2.0, 2.5, 2.0, 0.3])


@pytest.mark.parametrize("level", [0.85, 0.92, 1.0, 1.08, 1.15], ids=lambda v: f"u{v}")
def test_fs_jacobian_is_hurwitz_at_equilibria(fs, fc, level):
    u = _throttle_sections(level)
    x = equilibrium_for_sections(fc, u)
    a, _ = fs.jacobians(x, u)
    assert np.max(np.linalg.eigvals(a).real) < 0.0
    a_c, _ = fc.jacobians(x, u)
    assert np.max(np.linalg.eigvals(a_c).real) < 0.0


def test_linearisation_matches_finite_differences(fs):
    rng = np.random.default_rng(3)
    x = 1.0 + 0.05 * rng.standard_normal(12)
    u = 1.0 + 0.05 * rng.standard_normal(5)
    a, b = fs.jacobians(x, u)
    h = 1e-6
    a_fd = np.column_stack([(fs.rhs(x + h * e, u) - fs.rhs(x - h * e, u)) / (2 * h)
                            for e in np.eye(12)])
    b_fd = np.column_stack([(fs.rhs(x, u + h * e) - fs.rhs(x, u - h * e)) / (2 * h)
                            for e in np.eye(5)])
    assert np.allclose(a, a_fd, rtol=1e-5, atol=1e-4 * np.abs(a).max())
    assert np.allclose(b, b_fd, rtol=1e-5, atol=1e-4 * np.abs(b).max())


def test_fs_differs_from_fc_off_nominal(fs, fc):
    x = np.ones(12)
    x[10] = 1.2  # GG LOX-rich: MR_GG 1.2, a hotter gas
    assert np.max(np.abs(fc.rhs(x, np.ones(5)) - fs.rhs(x, np.ones(5)))) > 1e-2


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("p_cc_pa", float("nan"), "finite"),
        ("volume_gg_m3", -1.0, "must be > 0"),
        ("valve_drop_share_vch", 1.5, r"in \(0, 1\)"),
        ("p_gg_pa", 120e5, "p_lth < p_gg < p_cc"),
    ],
    ids=["nan", "negative-volume", "share>1", "gg-above-chamber"],
)
def test_bad_design_is_refused(field, value, match):
    with pytest.raises(ModelError, match=match):
        EngineDesign(**{field: value})


def test_bad_model_inputs_are_refused(fc):
    with pytest.raises(ModelError, match="12 elements"):
        fc.rhs(np.ones(11), np.ones(5))
    with pytest.raises(ModelError, match="finite"):
        fc.rhs(np.full(12, np.nan), np.ones(5))
