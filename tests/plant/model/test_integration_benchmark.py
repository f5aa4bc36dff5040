"""The plant-integration benchmark's replay: the same angles give the same states."""

from __future__ import annotations

import numpy as np

from lpre_plant.model.integration_benchmark import replay
from lpre_plant.model.open_loop_run import run_open_loop
from lpre_plant.model.plant import build_plant


def test_replay_resets_the_plant_and_repeats_the_open_loop_run():
    plant = build_plant()
    run = run_open_loop(plant, 0.2)

    lit = plant.ignition_times()
    assert lit[0] < 0.2  # the starter was lit in the run, so the replay must light it too

    wall_a, x_a = replay(plant, run.alpha, lit)
    wall_b, x_b = replay(plant, run.alpha, lit)

    assert x_a.shape == (len(run.alpha), 12)
    assert wall_a > 0.0 and wall_b > 0.0
    assert np.array_equal(x_a, x_b)
    # the replay is the run: same angles, same ignition, same states (to the rounding of t)
    assert np.allclose(x_a, run.x, rtol=1e-9, atol=1e-12)
