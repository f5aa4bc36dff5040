"""The plant's turbine-efficiency trim: under the nominal command the plant
settles at the nominal chamber pressure (`PlantExtras.turbine_efficiency_trim`).

The plant has losses f_c has not (parameters.PlantExtras); untrimmed, the
nominal command leaves it 3.3 % low in p_CC. A real engine's nominal command
is tuned on that engine, so the bench tunes the plant instead: one efficiency
factor on both turbines, found by Brent's method on p_CC after `settle_s` of
the nominal open-loop run. `solve_turbine_trim()` recomputes the value kept
in parameters.py; tests/plant/model/test_trim.py checks the kept value.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from lpre_plant.errors import ModelError
from lpre_plant.model.open_loop_run import run_open_loop
from lpre_plant.model.parameters import nominal_plant_extras
from lpre_plant.model.plant import build_plant
from lpre_plant.model.scaling import STATE_NAMES
from lpre_plant.model.start_sequence import Dispersion

__all__ = ["settled_nominal_state", "solve_turbine_trim", "SETTLE_S"]

SETTLE_S = 5.0  # the nominal open-loop run has settled to 1e-5 by 5 s (same state at 8 s)
_P_CC = STATE_NAMES.index("p_CC")


def settled_nominal_state(trim: float | None = None, settle_s: float = SETTLE_S) -> np.ndarray:
    """Measured state (12,) after settle_s of the nominal start and command; trim None:
    the kept `PlantExtras.turbine_efficiency_trim`.

    Another trim is applied through the run parameter `turbine_efficiency_scale`
    (trim / kept: the turbines see the same product), so the compiled plant of
    the kept engine serves every iterate of the solve; a trim in the engine
    itself would compile and cache a plant per value.
    """
    kept = nominal_plant_extras().turbine_efficiency_trim
    if trim is not None and not (np.isfinite(trim) and 0.5 < trim < 1.5):
        raise ModelError(f"turbine efficiency trim must be in (0.5, 1.5), got {trim!r}")
    scale = 1.0 if trim is None else float(trim) / kept
    plant = build_plant(dispersion=Dispersion(turbine_efficiency_scale=scale))
    return run_open_loop(plant, settle_s).x[-1]


def solve_turbine_trim(bracket: tuple[float, float] = (1.0, 1.05), xtol: float = 1e-7) -> float:
    """The trim for which the nominal command settles at p_CC = 1."""
    return float(brentq(lambda k: settled_nominal_state(k)[_P_CC] - 1.0, *bracket, xtol=xtol))


if __name__ == "__main__":
    print(f"turbine efficiency trim: {solve_turbine_trim():.6f}")
