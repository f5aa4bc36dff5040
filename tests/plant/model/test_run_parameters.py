"""The run parameters of the compiled plant (lpre_plant.model.run_parameters): a fault
sets the factor of the channel it names, from its onset, and leaves every other
channel at exactly 1; the starter's flow and the ignition times sit where they say."""

import numpy as np
import pytest

from lpre_plant.model.faults import PLANT_FAULT_CHANNELS, Faults
from lpre_plant.model.run_parameters import (
    EVENT_PARAMETER_INDEX,
    RUN_PARAMETER_NAMES,
    fault_factors_function,
    run_parameters,
    starter_flow,
)
from lpre_plant.model.start_sequence import NEVER_S, Dispersion, nominal_sequence


def _factors(faults, t):
    theta = run_parameters(nominal_sequence(), Dispersion(), faults=faults)
    return np.asarray(fault_factors_function()(t, theta)).ravel()


@pytest.mark.parametrize("fault, channels, factor", [
    ({"kind": "turbine_efficiency_loss", "turbine": "O", "t_s": 1.6, "magnitude": 0.2},
     ("turbine_efficiency_o",), 0.8),
    ({"kind": "turbine_efficiency_loss", "turbine": "both", "t_s": 1.6, "magnitude": 0.1},
     ("turbine_efficiency_h", "turbine_efficiency_o"), 0.9),
    ({"kind": "pump_head_loss", "pump": "H", "t_s": 1.6, "magnitude": 0.05},
     ("pump_head_h",), 0.95),
    ({"kind": "line_blockage", "line": "VGO", "t_s": 1.6, "loss_factor": 3.0},
     ("line_loss_vgo",), 3.0),
])
def test_a_fault_sets_the_factor_of_its_channel_only_and_from_its_onset(
        fault, channels, factor):
    f = Faults.from_mapping([fault])
    np.testing.assert_array_equal(_factors(f, 1.599), np.ones(len(PLANT_FAULT_CHANNELS)))
    after = _factors(f, 1.601)  # a step (ramp_s 0) is complete 1 us after its onset
    for i, ch in enumerate(PLANT_FAULT_CHANNELS):
        if ch in channels:
            assert after[i] == pytest.approx(factor, rel=1e-12), ch
        else:
            assert after[i] == 1.0, ch


def test_a_ramped_fault_is_half_way_at_mid_ramp_and_whole_after_it():
    f = Faults.from_mapping([{"kind": "pump_head_loss", "pump": "O", "t_s": 1.6,
                              "magnitude": 0.4, "ramp_s": 0.2}])
    i = PLANT_FAULT_CHANNELS.index("pump_head_o")
    assert _factors(f, 1.6)[i] == 1.0
    assert _factors(f, 1.7)[i] == pytest.approx(0.8, rel=1e-12)
    # a quarter into the ramp the C1 cubic 3 x^2 - 2 x^3 is at 5/32 (a linear ramp: 1/4)
    assert _factors(f, 1.65)[i] == pytest.approx(1.0 - 0.4 * 5 / 32, rel=1e-12)
    assert _factors(f, 1.8)[i] == pytest.approx(0.6, rel=1e-12)
    assert _factors(f, 2.5)[i] == pytest.approx(0.6, rel=1e-12)


def test_without_faults_every_channel_is_never_with_no_gain():
    theta = run_parameters(nominal_sequence(), Dispersion(), faults=Faults())
    assert theta.shape == (len(RUN_PARAMETER_NAMES),)
    np.testing.assert_array_equal(theta, run_parameters(nominal_sequence(), Dispersion()))
    for ch in PLANT_FAULT_CHANNELS:
        i = RUN_PARAMETER_NAMES.index(f"{ch}_fault_t_s")
        assert tuple(theta[i:i + 3]) == (NEVER_S, 0.0, 0.0), ch
    np.testing.assert_array_equal(_factors(None, 2.0), np.ones(len(PLANT_FAULT_CHANNELS)))


def test_the_ignition_times_and_the_dispersion_sit_at_their_names():
    disp = Dispersion(pump_head_scale=(1.01, 0.98), turbine_efficiency_scale=0.97)
    theta = run_parameters(nominal_sequence(), disp, ignition_s=(0.05, 0.3, 0.5))
    np.testing.assert_array_equal(theta[list(EVENT_PARAMETER_INDEX)], [0.05, 0.3, 0.5])
    assert theta[RUN_PARAMETER_NAMES.index("pump_head_scale_o")] == 0.98
    assert theta[RUN_PARAMETER_NAMES.index("turbine_efficiency_scale")] == 0.97


def test_the_starter_burns_at_its_peak_between_its_rise_and_its_tail():
    seq = nominal_sequence()
    theta = run_parameters(seq, Dispersion(), ignition_s=(0.1, NEVER_S, NEVER_S))
    end = 0.1 + seq.starter_burn_s
    assert float(starter_flow(0.099, theta)) == 0.0
    assert float(starter_flow(0.1 + seq.starter_rise_s, theta)) == seq.starter_peak_kg_s
    assert float(starter_flow(end - seq.starter_tail_s, theta)) == seq.starter_peak_kg_s
    assert 0.0 < float(starter_flow(end - 0.5 * seq.starter_tail_s, theta)) < seq.starter_peak_kg_s
    assert float(starter_flow(end + 0.01, theta)) == 0.0
