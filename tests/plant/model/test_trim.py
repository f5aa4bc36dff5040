"""The plant's turbine-efficiency trim (lpre_plant.model.trim): under the nominal
command the trimmed plant settles at the nominal chamber pressure, and the
kept value is the one the solver finds."""

from __future__ import annotations

import numpy as np
import pytest

from lpre_plant.errors import ModelError
from lpre_plant.model.parameters import nominal_plant_extras
from lpre_plant.model.scaling import STATE_NAMES, mixture_ratios
from lpre_plant.model.trim import SETTLE_S, settled_nominal_state, solve_turbine_trim

P_CC = STATE_NAMES.index("p_CC")


@pytest.fixture(scope="module")
def settled():
    return settled_nominal_state()


def test_nominal_command_settles_at_nominal_chamber_pressure(settled):
    assert settled[P_CC] == pytest.approx(1.0, abs=2e-4)
    # the trim closes the power balance only: the mixture ratios and speeds stay
    # where the plant's own losses put them, near but not at nominal
    from lpre_plant.model.plant import build_plant
    mr = np.array(mixture_ratios(settled * build_plant().scaling.x_nominal))
    assert np.allclose(mr, [6.0, 1.0, 5.25], rtol=5e-3)
    assert np.max(np.abs(mr / [6.0, 1.0, 5.25] - 1.0)) > 1e-3
    assert np.all(np.abs(settled[:2] - 1.0) < 5e-3)


def test_untrimmed_plant_is_low_and_trim_moves_it(settled):
    untrimmed = settled_nominal_state(1.0)
    assert 0.95 < untrimmed[P_CC] < 0.98  # the losses cost about 3 % of p_CC
    assert untrimmed[P_CC] < settled[P_CC] < settled_nominal_state(1.03)[P_CC]


@pytest.mark.slow
def test_kept_trim_is_the_solved_one():
    kept = nominal_plant_extras().turbine_efficiency_trim
    assert solve_turbine_trim(xtol=1e-7) == pytest.approx(kept, abs=2e-6)


def test_settled_means_settled():
    a = settled_nominal_state(settle_s=SETTLE_S)
    b = settled_nominal_state(settle_s=SETTLE_S + 1.0)
    assert np.max(np.abs(a - b)) < 1e-5


@pytest.mark.parametrize("trim", [0.0, 2.0, float("nan")])
def test_bad_trim_is_refused(trim):
    with pytest.raises(ModelError, match="trim"):
        settled_nominal_state(trim)
