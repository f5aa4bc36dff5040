"""Scenario files (lpre_controller.bench.scenario): the library loads and lists, a bad
file is refused in one line naming the file and the key, and a scenario's RunConfig
carries its seed, hand-over and faults (the faults' round trip through JSON exact)."""

import json
import math

import pytest
import yaml

from lpre_controller.bench.scenario import (
    library_dir,
    list_scenarios,
    load_scenario,
    scenario_from_mapping,
)
from lpre_controller.errors import LpreControllerError, ScenarioError
from lpre_plant.model.faults import Faults, TurbineEfficiencyLoss
from lpre_plant.model.sensors import SensorSpec

LIBRARY = sorted(p.stem for p in library_dir().glob("*.yaml"))
REQUIRED = {"nominal", "minimum", "maximum", "throttle_up_1_2", "valve_stuck_vgo",
            "servo_slow_vgc", "turbine_loss_h", "pump_cavitation_o", "injector_blockage_lox",
            "gg_ignition_late", "sensors_noisy", "sensors_biased", "dispersed_fault_noisy",
            "fast_throttle_up", "turbine_loss_during_throttle", "mixture_band", "valve_rate"}


def test_the_library_holds_the_required_scenarios():
    assert REQUIRED <= set(LIBRARY)


@pytest.mark.parametrize("name", LIBRARY)
def test_every_library_file_loads_and_says_what_it_is_for(name):
    sc = load_scenario(name)
    assert sc.name == name
    text = (library_dir() / f"{name}.yaml").read_text()
    assert text.startswith("#")  # a comment saying what it is for
    assert sc.description and "\n" not in sc.description
    cfg = sc.run_config(start_sections=[1.0] * 5) if sc.start == "reference" else \
        sc.run_config()
    assert cfg.seed == sc.seed and cfg.handover_s == sc.handover_s
    assert cfg.faults == sc.faults


def test_list_scenarios_gives_a_line_each():
    rows = list_scenarios()
    assert [n for n, _ in rows] == LIBRARY
    for name, desc in rows:
        assert desc and "\n" not in desc, name
        assert desc == load_scenario(name).description


def test_the_fault_scenarios_carry_their_faults():
    assert {f.KIND for f in load_scenario("valve_stuck_vgo").faults} == {"valve_stuck"}
    tl = load_scenario("turbine_loss_h").faults.faults[0]
    assert isinstance(tl, TurbineEfficiencyLoss) and tl.magnitude == 0.10 and tl.t_s == 2.0
    combo = load_scenario("dispersed_fault_noisy")
    assert combo.seed >= 0 and len(combo.faults) == 1 and not combo.sensors.is_ideal
    assert load_scenario("sensors_noisy").sensors == SensorSpec.bench_class(seed=1)
    assert load_scenario("sensors_biased").sensors.bias[2] == 0.01  # p_CC


def test_run_config_carries_seed_handover_window_and_faults():
    sc = scenario_from_mapping({
        "name": "x", "description": "a test", "seed": 11, "point": "maximum",
        "handover_s": 1.2, "t_end_s": 2.5,
        "faults": [{"kind": "line_blockage", "line": "VGH", "t_s": 2.0, "loss_factor": 2.0}]})
    cfg = sc.run_config(start_sections=[1.1, 1.1, 1.2, 1.2, 1.3])
    assert (cfg.seed, cfg.handover_s, cfg.t_start_s, cfg.t_end_s) == (11, 1.2, 1.2, 2.5)
    assert cfg.start_sections == (1.1, 1.1, 1.2, 1.2, 1.3)
    assert cfg.faults == sc.faults and len(cfg.faults) == 1
    assert sc.target_setpoint() == (1.2, 5.25, 6.0, 1.0)
    nominal_start = scenario_from_mapping({"description": "n", "start": "nominal"})
    assert nominal_start.run_config().start_sections is None


def test_the_faults_round_trip_through_json_exactly():
    for name in LIBRARY:
        f = load_scenario(name).faults
        text = json.dumps(f.to_mapping())  # what a node parameter carries
        assert Faults.from_mapping(json.loads(text)) == f
    odd = Faults.from_mapping([{"kind": "turbine_efficiency_loss", "turbine": "O",
                                "t_s": 2.0, "magnitude": 0.1 + 0.2, "ramp_s": 1 / 3}])
    assert Faults.from_mapping(json.loads(json.dumps(odd.to_mapping()))) == odd


def test_a_scenario_round_trips_through_its_mapping():
    for name in ("throttle_up_1_2", "dispersed_fault_noisy", "mixture_band"):
        sc = load_scenario(name)
        assert scenario_from_mapping(sc.to_mapping(), name) == sc


def test_a_throttle_scenario_starts_at_its_profiles_demand():
    sc = load_scenario("throttle_up_1_2")
    assert sc.throttle is not None and sc.throttle.p_range == (1.0, 1.2)
    assert sc.target_setpoint()[0] == 1.0


_GOOD = {"description": "d", "seed": -1, "point": "nominal", "handover_s": 1.5,
         "t_end_s": 3.0}


@pytest.mark.parametrize("change, key, reason", [
    ({"colour": "red"}, "colour", "unknown key"),
    ({"seed": 1.5}, "seed", "expected an integer"),
    ({"seed": True}, "seed", "expected an integer"),
    ({"description": ["a"]}, "description", "one line"),
    ({"point": "medium"}, "point", "unknown operating point"),
    ({"setpoint": [1.0, 5.25, 6.0]}, "setpoint", "4 numbers"),
    ({"point": None, "setpoint": [1.0, 5.25, -6.0, 1.0]}, "setpoint[2]", "> 0"),
    ({"setpoint": [1.0, 5.25, 6.0, 1.0]}, "setpoint", "one of point, setpoint"),
    ({"start": "late"}, "start", "expected one of"),
    ({"t_end_s": "3"}, "t_end_s", "expected a number"),
    ({"handover_s": -1.0}, "handover_s", ">= 0"),
    ({"handover_s": 3.5}, "handover_s", "before t_end_s"),
    ({"handover_s": 0.3, "t_start_s": 0.3}, "handover_s", "last command"),
    ({"t_start_s": 2.0}, "t_start_s", "[0, handover_s"),
    ({"t_end_s": math.inf}, "t_end_s", "finite"),
    ({"faults": [{"kind": "valve_stuck", "valve": "VGO", "t_s": 3.2}]}, "faults[0].t_s",
     "outside the run"),
    ({"faults": [{"kind": "valve_stuck", "valve": "VGO", "t_s": 0.0}]}, "faults[0].t_s",
     "failed start"),
    ({"faults": [{"kind": "valve_stuck", "valve": "VZZ", "t_s": 2.0}]}, "faults[0].valve",
     "unknown name"),
    ({"faults": [{"kind": "turbine_efficiency_loss", "turbine": "H", "t_s": 2.0,
                  "magnitude": 1.5}]}, "faults[0].magnitude", "(0, 1)"),
    ({"faults": [{"kind": "pump_head_loss", "pump": "O", "t_s": 2.0, "magnitude": 0.05,
                  "ramp_s": "fast"}]}, "faults[0].ramp_s", "expected a number"),
    ({"faults": [{"kind": "line_blockage", "line": "VCO", "t_s": 2.0005,
                  "loss_factor": 2}]}, "faults[0].t_s", "tick grid"),
    ({"faults": {"kind": "bad"}}, "faults[0].kind", "unknown fault kind"),
    ({"sensors": {"sigma": {"p_XX": 0.1}}}, "sensors.sigma.p_XX", "unknown channel"),
    ({"sensors": {"noise": 1}}, "sensors.noise", "unknown key"),
    ({"sensors": {"sigma": {"p_CC": -0.1}}}, "sensors.sigma.p_CC", ">= 0"),
    ({"point": None, "throttle": {"points": [[1.5, 1.0], [2.0, 1.3]]}},
     "throttle.points[1]", "envelope"),
    ({"point": None, "throttle": {"points": [[1.5, 1.0], [4.0, 1.1]]}},
     "throttle.points[1]", "outside the run"),
    ({"point": None, "throttle": {"points": [[2.0, 1.0], [1.5, 1.1]]}},
     "throttle.points", "must not decrease"),
    ({"point": None, "throttle": {"points": [[1.5, 1.0]], "rate": 1}}, "throttle.rate",
     "unknown key"),
    ({"point": None, "throttle": {"points": [[1.5, 1.0]], "rate_max_per_s": 0}},
     "throttle.rate_max_per_s", "> 0"),
])
def test_a_bad_file_is_refused_in_one_line_naming_the_file_and_the_key(tmp_path, change, key,
                                                                      reason):
    doc = {**_GOOD, **change}
    doc = {k: v for k, v in doc.items() if v is not None}
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert msg.startswith(f"scenario {path}: {key}"), msg
    assert reason in msg, msg
    assert "\n" not in msg
    assert isinstance(err.value, LpreControllerError) and isinstance(err.value, ValueError)


def test_a_name_not_in_the_library_and_unreadable_files_are_refused(tmp_path):
    with pytest.raises(ScenarioError, match=r"^scenario no_such: not in the library; known: "):
        load_scenario("no_such")
    with pytest.raises(ScenarioError, match=r"cannot be read"):
        load_scenario(tmp_path / "missing.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("description: [unclosed\n")
    with pytest.raises(ScenarioError, match=r"not valid YAML"):
        load_scenario(broken)
    listy = tmp_path / "listy.yaml"
    listy.write_text("- 1\n- 2\n")
    with pytest.raises(ScenarioError, match=r"expected a mapping of keys"):
        load_scenario(listy)
