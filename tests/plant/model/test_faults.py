"""Faults of the plant and the actuators (lpre_plant.model.faults): each acts as its
physical meaning says, from its onset and not before; a run without faults is the
run of a plant built without them; bad fault mappings are refused naming the key."""

import json
import math

import numpy as np
import pytest

from lpre_plant.errors import ModelError
from lpre_plant.model import components as cmp
from lpre_plant.model.faults import (
    Faults,
    LineBlockage,
    PumpHeadLoss,
    ServoDegraded,
    TurbineEfficiencyLoss,
    ValveStuck,
)
from lpre_plant.model.open_loop_run import run_open_loop
from lpre_plant.model.plant import N_PLANT, Plant, build_plant
from lpre_plant.model.run_config import RunConfig, plant_at_start, servo_at_start
from lpre_plant.model.scaling import VALVES
from lpre_plant.model.servo import ValveServo
from lpre_plant.model.start_sequence import Dispersion

I_WH, I_WO, I_PH, I_PO, I_VCO = 0, 1, 2, 3, 7


def _faults(*items) -> Faults:
    return Faults.from_mapping(list(items))


@pytest.fixture(scope="module")
def state_at_1_5():
    """The nominal plant's state at 1.5 s (a live operating state to take derivatives at)."""
    plant = build_plant()
    run_open_loop(plant, 1.5)
    return plant.state.copy()


def _dx(state, t, faults=None, dispersion=None):
    plant = Plant(faults=faults, dispersion=dispersion)
    alpha = plant.sequence.angle_command(t)
    return plant.derivative(alpha, state=state, t=t)


# --- the servo faults ----------------------------------------------------------------

def test_a_stuck_valve_keeps_its_angle_while_its_command_moves():
    i = VALVES.index("VGO")
    servo = ValveServo(faults=_faults({"kind": "valve_stuck", "valve": "VGO", "t_s": 0.1}))
    free = ValveServo()
    cmd = np.full(5, 0.3)
    for _ in range(100):  # to 0.1 s, both follow the command alike
        a, b = servo.step(cmd, 1e-3), free.step(cmd, 1e-3)
    np.testing.assert_array_equal(a, b)
    stuck_at = a[i]
    assert 0.05 < stuck_at < 0.3  # caught moving
    moved = 0.0
    for k in range(300):  # the command goes on moving: up, then down
        cmd = np.full(5, 0.3 + 0.8 * math.sin(k * 0.02))
        a, b = servo.step(cmd, 1e-3), free.step(cmd, 1e-3)
        assert a[i] == stuck_at
        moved = max(moved, abs(b[i] - stuck_at))
    assert servo.rate[i] == 0.0
    others = [j for j in range(5) if j != i]
    np.testing.assert_array_equal(a[others], b[others])  # the other valves unaffected
    assert moved > 0.3  # the free valve did move


def test_a_servo_without_faults_is_stepped_exactly_as_before():
    rng = np.random.default_rng(1)
    cmds = rng.uniform(0.0, 1.5, (200, 5))
    a, b = ValveServo(), ValveServo(faults=Faults())
    for c in cmds:
        np.testing.assert_array_equal(a.step(c, 1e-3), b.step(c, 1e-3))


def test_a_rate_degraded_servo_strokes_slower_by_the_factor():
    i = VALVES.index("VGC")
    f = _faults({"kind": "servo_degraded", "valve": "VGC", "t_s": 0.0, "rate_factor": 0.4})
    slow, nominal = ValveServo(faults=f), ValveServo()
    cmd = np.full(5, 1.5)  # a large step: the rate limit binds on both
    for _ in range(150):
        a, b = slow.step(cmd, 1e-3), nominal.step(cmd, 1e-3)
    r_max = nominal.params.rate_max_rad_s[i]
    assert abs(nominal.rate[i]) == pytest.approx(r_max)
    assert abs(slow.rate[i]) == pytest.approx(0.4 * r_max)
    # rate-limited travel: the slow valve's angle is 0.4 of the nominal one's (2 % for
    # the short acceleration phase at the start)
    assert a[i] / b[i] == pytest.approx(0.4, rel=0.02)


def test_a_bandwidth_degraded_servo_is_the_nominal_one_slowed_in_time():
    i = VALVES.index("VCH")
    f = _faults({"kind": "servo_degraded", "valve": "VCH", "t_s": 0.0,
                 "bandwidth_factor": 0.5})
    slow, nominal = ValveServo(faults=f), ValveServo()
    cmd = np.full(5, 0.02)  # a small step: linear, the rate limit never binds
    a_slow = [slow.step(cmd, 1e-3)[i] for _ in range(200)]
    a_nom = [nominal.step(cmd, 1e-3)[i] for _ in range(100)]
    # wn halved: the response at 2 t is the nominal one at t (0.5 % of the step for the
    # semi-implicit Euler substeps: wn h differs by 2 between the two)
    np.testing.assert_allclose(a_slow[1::2], a_nom, atol=1e-4)
    assert a_slow[49] < 0.9 * a_nom[49]


def test_servo_faults_reach_both_the_actuator_and_the_plant_run_alike():
    """servo_at_start (the actuator node) and plant_at_start (the plant node and the
    in-process runner) give the same faulted servo at t_start."""
    f = _faults({"kind": "valve_stuck", "valve": "VCO", "t_s": 0.9},
                {"kind": "servo_degraded", "valve": "VGH", "t_s": 0.5, "rate_factor": 0.5})
    cfg = RunConfig(seed=2, faults=f)
    servo, _ = servo_at_start(cfg)
    _, plant_servo = plant_at_start(cfg)
    np.testing.assert_array_equal(servo.alpha, plant_servo.alpha)
    nominal, _ = servo_at_start(RunConfig(seed=2))
    i = VALVES.index("VCO")
    assert servo.alpha[i] < nominal.alpha[i] - 0.05  # frozen part-way through its opening


# --- the plant faults ----------------------------------------------------------------

def test_a_turbine_loss_lowers_the_power_by_its_magnitude_after_onset_not_before(
        state_at_1_5):
    f = _faults({"kind": "turbine_efficiency_loss", "turbine": "H", "t_s": 1.6,
                 "magnitude": 0.1})
    x = state_at_1_5
    np.testing.assert_array_equal(_dx(x, 1.599, f), _dx(x, 1.599))
    after = _dx(x, 1.601, f)
    # the same as an engine whose H turbine efficiency is 0.9 (the dispersion scales
    # both turbines; the LOX shaft is taken from the unscaled run)
    scaled = _dx(x, 1.601, dispersion=Dispersion(turbine_efficiency_scale=0.9))
    assert after[I_WH] == pytest.approx(scaled[I_WH], rel=1e-12)
    assert after[I_WO] == _dx(x, 1.601)[I_WO]
    assert after[I_WH] < _dx(x, 1.601)[I_WH]
    both = _faults({"kind": "turbine_efficiency_loss", "turbine": "both", "t_s": 1.6,
                    "magnitude": 0.1})
    np.testing.assert_allclose(_dx(x, 1.601, both), scaled, rtol=1e-12, atol=1e-9)


def test_a_turbine_loss_ramp_is_half_way_at_mid_ramp(state_at_1_5):
    f = _faults({"kind": "turbine_efficiency_loss", "turbine": "O", "t_s": 1.6,
                 "magnitude": 0.2, "ramp_s": 0.2})
    x = state_at_1_5
    for t, scale in ((1.6, 1.0), (1.7, 0.9), (1.8, 0.8), (2.5, 0.8)):
        d = _dx(x, t, dispersion=Dispersion(turbine_efficiency_scale=scale))
        assert _dx(x, t, f)[I_WO] == pytest.approx(d[I_WO], rel=1e-12), t
    mid_early = _dx(x, 1.65, f)[I_WO]
    assert _dx(x, 1.7, f)[I_WO] < mid_early < _dx(x, 1.6, f)[I_WO]


def test_a_pump_head_loss_scales_the_head_map_after_onset(state_at_1_5):
    f = _faults({"kind": "pump_head_loss", "pump": "O", "t_s": 1.6, "magnitude": 0.05})
    x = state_at_1_5
    np.testing.assert_array_equal(_dx(x, 1.59, f), _dx(x, 1.59))
    scaled = _dx(x, 1.61, dispersion=Dispersion(pump_head_scale=(1.0, 0.95)))
    np.testing.assert_allclose(_dx(x, 1.61, f), scaled, rtol=1e-12, atol=1e-9)
    # the LOX pump's flow decelerates: its head has fallen
    assert _dx(x, 1.61, f)[I_PO] < _dx(x, 1.61)[I_PO]


def test_a_blockage_multiplies_the_lines_fixed_loss_by_its_factor(state_at_1_5):
    f = _faults({"kind": "line_blockage", "line": "VCO", "t_s": 1.6, "loss_factor": 3.0})
    x = state_at_1_5
    plant = Plant()
    cal, d = plant.engine.cal, plant.engine.design
    nominal, blocked = _dx(x, 1.61), _dx(x, 1.61, f)
    # I dmdot/dt = p_up - p_down - loss: the loss rises by (3 - 1) k_fixed mdot|mdot|
    extra = float(cmp.quadratic_loss(2.0 * cal.k_fixed["VCO"], x[I_VCO], d.reg.mdot_kg_s))
    drop = d.inertance_vco_1_m * (nominal[I_VCO] - blocked[I_VCO])
    assert drop == pytest.approx(extra, rel=1e-9)
    assert extra > 5e5  # a real change: several bar
    others = [i for i in range(N_PLANT) if i != I_VCO]
    np.testing.assert_array_equal(blocked[others], nominal[others])
    np.testing.assert_array_equal(_dx(x, 1.59, f), _dx(x, 1.59))


def test_a_late_gg_ignition_lights_the_gg_later_by_the_delay():
    for seed in (-1, 4):
        cfg_nom = RunConfig(seed=seed, t_start_s=0.5)
        cfg_late = RunConfig(seed=seed, t_start_s=0.5, faults=_faults(
            {"kind": "gg_ignition_delay", "extra_delay_s": 0.06}))
        p_nom, _ = plant_at_start(cfg_nom)
        p_late, _ = plant_at_start(cfg_late)
        t_nom, t_late = p_nom.ignition_times(), p_late.ignition_times()
        assert t_late[1] == pytest.approx(t_nom[1] + 0.06, abs=1e-12)
        assert t_late[0] == t_nom[0] and t_late[2] == t_nom[2]
        assert p_late.state[13] < p_nom.state[13]  # the GG pressure lags at 0.5 s


def test_a_run_without_faults_is_the_run_of_a_plant_built_without_them():
    runs = []
    for faults in (None, Faults()):
        plant = Plant(faults=faults) if faults is not None else Plant()
        runs.append(run_open_loop(plant, 0.8).plant_state)
    np.testing.assert_array_equal(runs[0], runs[1])


def test_a_fault_has_exactly_no_effect_before_its_onset():
    f = _faults({"kind": "turbine_efficiency_loss", "turbine": "both", "t_s": 0.6,
                 "magnitude": 0.1},
                {"kind": "line_blockage", "line": "VGO", "t_s": 0.6, "loss_factor": 2.0},
                {"kind": "pump_head_loss", "pump": "H", "t_s": 0.6, "magnitude": 0.05})
    a = run_open_loop(build_plant(), 0.8)
    b = run_open_loop(build_plant(faults=f), 0.8)
    n = int(round(0.6 / 1e-3))
    np.testing.assert_array_equal(a.plant_state[:n], b.plant_state[:n])
    assert np.max(np.abs(a.plant_state[-1] - b.plant_state[-1]) / Plant().state_scale()) > 1e-3


def test_a_faulted_closed_window_differs_from_the_nominal_one():
    f = _faults({"kind": "turbine_efficiency_loss", "turbine": "H", "t_s": 1.0,
                 "magnitude": 0.15})
    p_nom, _ = plant_at_start(RunConfig())
    p_f, _ = plant_at_start(RunConfig(faults=f))
    assert p_f.state[I_WH] < 0.97 * p_nom.state[I_WH]


# --- the mapping form and its refusals -------------------------------------------------

_ALL = [
    {"kind": "valve_stuck", "valve": "VGO", "t_s": 2.0},
    {"kind": "servo_degraded", "valve": "VGC", "t_s": 1.8, "bandwidth_factor": 0.25},
    {"kind": "turbine_efficiency_loss", "turbine": "both", "t_s": 1.9, "magnitude": 0.1,
     "ramp_s": 0.3},
    {"kind": "pump_head_loss", "pump": "O", "t_s": 2.1, "magnitude": 0.04},
    {"kind": "line_blockage", "line": "VCO", "t_s": 2.0, "loss_factor": 1.7},
    {"kind": "gg_ignition_delay", "extra_delay_s": 0.04},
]


def test_the_mapping_round_trip_is_exact_through_json():
    f = Faults.from_mapping(_ALL)
    assert len(f) == 6
    back = Faults.from_mapping(json.loads(json.dumps(f.to_mapping())))
    assert back == f
    assert back.to_mapping() == f.to_mapping()
    assert Faults.from_mapping(None) == Faults() and Faults().to_mapping() == []
    one = Faults.from_mapping(_ALL[0])  # a single mapping is a set of one
    assert one.faults == (ValveStuck("VGO", 2.0),)


def test_records_are_validated_when_built_directly_too():
    assert TurbineEfficiencyLoss("H", 1.0, 0.1).ramp_s == 0.0
    with pytest.raises(ModelError, match=r"^magnitude: must be in \(0, 1\)"):
        TurbineEfficiencyLoss("H", 1.0, 1.0)
    with pytest.raises(ModelError, match=r"^rate_factor"):
        ServoDegraded("VCH", 1.0, rate_factor=1.5)
    with pytest.raises(ModelError, match=r"^pump: unknown name 'X'"):
        PumpHeadLoss("X", 1.0, 0.1)
    with pytest.raises(ModelError, match=r"^loss_factor"):
        LineBlockage("VCH", 1.0, 1.0)


@pytest.mark.parametrize("entry, key, reason", [
    ({"kind": "valve_jammed", "valve": "VGO", "t_s": 1}, "faults[2].kind", "unknown fault kind"),
    ({"valve": "VGO", "t_s": 1}, "faults[2].kind", "missing"),
    ({"kind": "valve_stuck", "valve": "VGO"}, "faults[2].t_s", "missing"),
    ({"kind": "valve_stuck", "valve": "VGO", "t_s": 1, "angle": 3}, "faults[2].angle",
     "unknown key"),
    ({"kind": "valve_stuck", "valve": "VXX", "t_s": 1}, "faults[2].valve", "unknown name"),
    ({"kind": "valve_stuck", "valve": 3, "t_s": 1}, "faults[2].valve", "expected one of"),
    ({"kind": "valve_stuck", "valve": "VGO", "t_s": "2"}, "faults[2].t_s", "expected a number"),
    ({"kind": "valve_stuck", "valve": "VGO", "t_s": True}, "faults[2].t_s",
     "expected a number"),
    ({"kind": "valve_stuck", "valve": "VGO", "t_s": -0.1}, "faults[2].t_s", ">= 0"),
    ({"kind": "valve_stuck", "valve": "VGO", "t_s": float("nan")}, "faults[2].t_s", "finite"),
    ({"kind": "turbine_efficiency_loss", "turbine": "H", "t_s": 2, "magnitude": 1.0},
     "faults[2].magnitude", "without power"),
    ({"kind": "turbine_efficiency_loss", "turbine": "H", "t_s": 2, "magnitude": -0.1},
     "faults[2].magnitude", "(0, 1)"),
    ({"kind": "turbine_efficiency_loss", "turbine": "X", "t_s": 2, "magnitude": 0.1},
     "faults[2].turbine", "unknown name"),
    ({"kind": "turbine_efficiency_loss", "turbine": "H", "t_s": 2, "magnitude": 0.1,
      "ramp_s": -1}, "faults[2].ramp_s", ">= 0"),
    ({"kind": "pump_head_loss", "pump": "O", "t_s": 2, "magnitude": 0.6},
     "faults[2].magnitude", "breakdown"),
    ({"kind": "line_blockage", "line": "VCO", "t_s": 2, "loss_factor": 0.8},
     "faults[2].loss_factor", "only adds loss"),
    ({"kind": "line_blockage", "line": "VCO", "t_s": 2, "loss_factor": 500},
     "faults[2].loss_factor", "shut"),
    ({"kind": "line_blockage", "line": "LTH", "t_s": 2, "loss_factor": 2},
     "faults[2].line", "unknown name"),
    ({"kind": "servo_degraded", "valve": "VGC", "t_s": 2, "rate_factor": 0.0},
     "faults[2].rate_factor", "(0, 1]"),
    ({"kind": "servo_degraded", "valve": "VGC", "t_s": 2}, "faults[2].bandwidth_factor",
     "no fault"),
    ({"kind": "gg_ignition_delay", "extra_delay_s": -0.01}, "faults[2].extra_delay_s",
     "(0, 1]"),
    ({"kind": "turbine_efficiency_loss", "turbine": "H", "t_s": 2, "magnitude": 0.1},
     "faults[2]", "one fault per channel"),
    ("valve_stuck", "faults[2]", "expected a mapping"),
])
def test_bad_fault_mappings_are_refused_in_one_line_naming_the_key(entry, key, reason):
    head = [{"kind": "turbine_efficiency_loss", "turbine": "both", "t_s": 2.0,
             "magnitude": 0.1}, {"kind": "valve_stuck", "valve": "VCH", "t_s": 2.0}]
    with pytest.raises(ModelError) as err:
        Faults.from_mapping([*head, entry])
    msg = str(err.value)
    assert msg.startswith(key + ":") or msg.startswith(key + " "), msg
    assert reason in msg and "\n" not in msg


def test_a_faults_section_that_is_not_a_list_is_refused():
    with pytest.raises(ModelError, match=r"^faults: expected a list"):
        Faults.from_mapping("valve_stuck")
    with pytest.raises(ModelError, match=r"^faults must be a Faults set"):
        Plant(faults=[{"kind": "valve_stuck"}])  # type: ignore[arg-type]


# --- RunConfig ---------------------------------------------------------------------

def test_run_config_carries_the_faults_and_checks_their_times():
    f = Faults.from_mapping(_ALL)
    assert RunConfig(faults=f).faults == f
    assert RunConfig().faults == Faults()
    with pytest.raises(ModelError, match=r"^faults\[0\]\.t_s: 2\.0005 s is not on the plant tick"):
        RunConfig(faults=_faults({"kind": "valve_stuck", "valve": "VGO", "t_s": 2.0005}))
    with pytest.raises(ModelError, match=r"^faults\[0\]\.t_s: 3\.0 s is not before the run's end"):
        RunConfig(faults=_faults({"kind": "valve_stuck", "valve": "VGO", "t_s": 3.0}))
    late = _faults({"kind": "gg_ignition_delay", "extra_delay_s": 0.8})
    assert RunConfig(faults=late).faults == late  # lit at 1.08 s, before 1.5 s
    with pytest.raises(ModelError, match=r"^faults\[0\]\.extra_delay_s: the GG would light at "
                                         r"1\.080 s, not before the hand-over at 1\.0 s"):
        RunConfig(t_start_s=1.0, handover_s=1.0, faults=late)
    with pytest.raises(ModelError, match=r"^faults must be a Faults set"):
        RunConfig(faults=_ALL)  # type: ignore[arg-type]


def test_the_faults_events_are_their_onsets_in_time_order_with_what_and_where():
    from lpre_plant.model.faults import Faults

    faults = Faults.from_mapping([
        {"kind": "servo_degraded", "valve": "VGO", "t_s": 2.2, "bandwidth_factor": 0.5},
        {"kind": "pump_head_loss", "pump": "O", "t_s": 2.0, "magnitude": 0.05},
        {"kind": "gg_ignition_delay", "extra_delay_s": 0.05},
    ])
    assert faults.events() == ((2.0, "pump_head_loss O"), (2.2, "servo_degraded VGO"))
    assert Faults().events() == ()
