"""The plant, its start sequence, integration accuracy, dispersions, valves and servo."""

from __future__ import annotations

import numpy as np
import pytest

from lpre_plant.errors import ModelError
from lpre_plant.model.limits import evaluate_limits, mixture_ratio_rows
from lpre_plant.model.open_loop_run import run_open_loop
from lpre_plant.model.plant import _TO_FC, Plant, build_plant
from lpre_plant.model.scaling import mixture_ratios
from lpre_plant.model.servo import ServoParameters, ValveServo
from lpre_plant.model.start_sequence import draw_dispersion
from lpre_plant.model.valves import (
    VALVE_SPECS,
    angle,
    angles_from_sections,
    nominal_angles,
    section,
    section_max,
    sections_from_angles,
)


@pytest.fixture(scope="module")
def nominal_run():
    plant = build_plant()
    return plant, run_open_loop(plant, 3.0)


def test_start_sequence_runs_without_nan(nominal_run):
    _, run = nominal_run
    assert np.all(np.isfinite(run.plant_state))
    assert run.t[-1] == pytest.approx(3.0)


def test_nominal_command_reaches_steady_state_near_nominal(nominal_run):
    plant, run = nominal_run
    x_end = run.x[-1]
    # steady: less than 0.2 % change over the last 0.2 s
    assert np.max(np.abs(run.x[-1] - run.x[-201])) < 2e-3
    # near nominal: p_CC and speeds within 4 %, mixture ratios within 0.5 %
    assert abs(x_end[2] - 1.0) < 0.04
    assert np.all(np.abs(x_end[:2] - 1.0) < 0.04)
    mr = np.array(mixture_ratios(x_end * plant.scaling.x_nominal))
    assert np.allclose(mr, [6.0, 1.0, 5.25], rtol=5e-3)
    # but not exactly the model's equilibrium: the plant differs for real
    assert np.max(np.abs(x_end - 1.0)) > 5e-3


def test_continuous_phase_starts_spun_up_and_lit(nominal_run):
    _, run = nominal_run
    k = int(np.argmin(np.abs(run.t - 1.5)))
    x = run.x[k]
    assert 0.6 < x[2] < 1.3  # chamber lit and near its working range
    assert np.all(x[:2] > 0.6)


@pytest.mark.slow
def test_stiff_integration_matches_explicit_reference():
    """Rosenbrock ticks vs fixed-step RK4 at 1e-5 s over the whole 0-3 s start-up."""
    plant = build_plant()
    run = run_open_loop(plant, 3.0)
    ref_step = plant.reference_step_function(1e-5, 100)
    z = np.r_[plant.initial_state(), 0.0]
    worst = np.zeros(3)
    for k in range(len(run.t)):
        z = np.asarray(ref_step(z, run.alpha[k]))[:, -1]
        x_ref = z[:-1][list(_TO_FC)] / plant.scaling.x_nominal
        worst = np.maximum(worst, np.abs(run.x[k, :3] - x_ref[:3]))
    assert np.all(worst < 1e-3), worst  # 0.1 % of nominal on omega_H, omega_O, p_CC


def test_cvodes_and_rosenbrock_agree_on_a_window():
    a = build_plant()
    b = Plant(method="cvodes")
    ra = run_open_loop(a, 0.8)
    rb = run_open_loop(b, 0.8)
    assert np.max(np.abs(ra.x[:, :3] - rb.x[:, :3])) < 1e-3


def test_dispersions_are_reproducible_and_change_the_state():
    assert draw_dispersion(7) == draw_dispersion(7)
    assert draw_dispersion(7) != draw_dispersion(8)
    x = []
    for seed in (7, 7, 8):
        plant = build_plant(dispersion=draw_dispersion(seed))
        x.append(run_open_loop(plant, 1.5).x[-1])
    assert np.array_equal(x[0], x[1])
    assert np.max(np.abs(x[0] - x[2])) > 1e-3


@pytest.mark.parametrize("seed", [-1, 1.5, "3"], ids=["negative", "float", "str"])
def test_bad_seed_is_refused(seed):
    with pytest.raises(ModelError, match="seed"):
        draw_dispersion(seed)


def test_plant_refuses_bad_inputs():
    plant = build_plant()
    with pytest.raises(ModelError, match="5 finite valve angles"):
        plant.step(np.full(5, np.nan), 1e-3)
    with pytest.raises(ModelError, match="dt must be"):
        plant.step(np.zeros(5), 0.0)
    with pytest.raises(ModelError, match="method"):
        Plant(method="euler")


@pytest.mark.parametrize("spec", VALVE_SPECS, ids=[s.name for s in VALVE_SPECS])
def test_valve_characteristic_is_monotone_with_exact_inverse(spec):
    a = np.linspace(0.0, spec.alpha_max_rad, 2001)
    u = np.asarray(section(spec, a), dtype=float).ravel()
    assert u[0] == pytest.approx(0.0, abs=1e-12)
    assert u[-1] == pytest.approx(spec.u_max, rel=1e-12)
    assert np.all(np.diff(u) > 0.0)
    assert np.max(np.abs(angle(spec, u) - a)) < 1e-9
    assert float(section(spec, spec.alpha_nominal_rad)) == pytest.approx(1.0, rel=1e-12)


def test_conversion_round_trip_and_bounds():
    rng = np.random.default_rng(0)
    u = rng.uniform(0.0, 1.0, (500, 5)) * section_max()
    assert np.max(np.abs(sections_from_angles(angles_from_sections(u)) - u)) < 1e-12
    assert np.allclose(angles_from_sections(np.ones(5)), nominal_angles())
    with pytest.raises(ModelError, match="outside"):
        angles_from_sections(section_max() * 1.1)
    clamped = angles_from_sections(np.r_[-0.2, section_max()[1:] * 2.0], clamp=True)
    full = [s.alpha_max_rad for s in VALVE_SPECS[1:]]
    assert clamped[0] == 0.0 and np.allclose(clamped[1:], full)


def test_servo_step_response_is_second_order_and_rate_limited():
    params = ServoParameters()
    servo = ValveServo(params)
    cmd = np.full(5, 0.05)  # small step: linear second-order regime
    dt = 1e-3
    traj = np.array([servo.step(cmd, dt) for _ in range(400)])
    wn, z = params.natural_frequency_rad_s, params.damping
    t = dt * np.arange(1, 401)
    wd = wn * np.sqrt(1 - z * z)
    ideal = 0.05 * (1 - np.exp(-z * wn * t) * (np.cos(wd * t) + z / np.sqrt(1 - z * z)
                                                * np.sin(wd * t)))
    assert np.max(np.abs(traj[:, 0] - ideal)) < 0.02 * 0.05
    # big step: the rate limit binds and is never exceeded
    servo = ValveServo(params)
    big = np.array([s.alpha_max_rad for s in VALVE_SPECS])
    traj = np.array([servo.step(big, dt) for _ in range(800)])
    rates = np.diff(np.vstack([np.zeros(5), traj]), axis=0) / dt
    assert np.all(rates <= params.rate_max_rad_s * (1 + 1e-9))
    assert np.max(rates[:, 0]) == pytest.approx(params.rate_max_rad_s[0], rel=1e-6)
    assert np.all(traj <= big + 1e-12)


def test_limits_hold_at_nominal_and_catch_violations(nominal_run):
    plant, _ = nominal_run
    rep = evaluate_limits(np.ones(12), np.ones(5), plant.scaling)
    assert rep.ok and rep.violated() == []
    x = np.ones(12)
    x[0] = 1.2  # over-speed LH2 turbopump
    x[10] = 1.3  # GG LOX-rich
    rep = evaluate_limits(x, np.ones(5), plant.scaling)
    names = dict(rep.violated())
    assert names["omega_H"] == pytest.approx(1.2 - 1.13)
    assert names["MR_GG"] == pytest.approx(1.3 - 1.2)
    assert not rep.ok


def test_mixture_ratio_rows_agree_with_quotients(nominal_run):
    plant, _ = nominal_run
    g, h, names = mixture_ratio_rows(plant.scaling)
    rng = np.random.default_rng(1)
    for _ in range(200):
        x = rng.uniform(0.5, 1.5, 12)
        rep = evaluate_limits(x, np.ones(5), plant.scaling)
        mr_ok = all(v == 0.0 for n, v in zip(rep.names, rep.violation, strict=True)
                    if n.startswith("MR"))
        assert mr_ok == bool(np.all(g @ x <= h + 1e-12)), names


def test_start_sequence_towards_an_operating_point():
    from lpre_plant.model.start_sequence import nominal_sequence

    seq = nominal_sequence()
    assert np.allclose(seq.towards(np.ones(5)).angle_command(1.2), seq.angle_command(1.2),
                       rtol=0, atol=1e-12)
    u = np.array([0.58, 0.94, 0.58, 0.92, 0.71])
    low = seq.towards(u)
    # after the schedule the command is the point's angles, before it the same fractions
    assert np.allclose(sections_from_angles(low.angle_command(5.0)), u, atol=1e-12)
    frac = seq.angle_command(0.7) / nominal_angles()
    assert np.allclose(low.angle_command(0.7), frac * angles_from_sections(u), atol=1e-12)
    for bad in (np.ones(4), np.r_[np.ones(4), np.nan], np.r_[np.ones(4), 0.0],
                np.r_[np.ones(4), 10.0]):
        with pytest.raises(ModelError):
            seq.towards(bad)


def test_run_config_start_sections_move_the_state_at_start():
    from lpre_plant.model.run_config import RunConfig, initial_command_sections, plant_at_start

    u = (0.58, 0.94, 0.58, 0.92, 0.71)
    nominal, _ = plant_at_start(RunConfig())
    low, _ = plant_at_start(RunConfig(start_sections=u))
    assert low.measured_state()[2] < nominal.measured_state()[2] - 0.1  # p_CC lower
    # the command in force at 1.5 s is the schedule's fraction of the point's sections
    cmd = initial_command_sections(RunConfig(start_sections=u))
    assert np.all(cmd <= np.array(u) + 1e-12) and np.all(cmd > 0.9 * np.array(u) - 1e-12)
    with pytest.raises(ModelError, match="start sections"):
        RunConfig(start_sections=(1.0, 1.0, 1.0, 1.0, -1.0))
