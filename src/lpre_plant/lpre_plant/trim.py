"""The plant's turbine-efficiency trim: under the nominal command the plant
settles at the nominal chamber pressure (`PlantExtras.turbine_efficiency_trim`).

The plant has losses f_c has not (parameters.PlantExtras); untrimmed, the
nominal command leaves it 3.3 % low in p_CC. A real engine's nominal command
is tuned on that engine, so the bench tunes the plant instead: one efficiency
factor on both turbines, found by Brent's method on p_CC after `settle_s` of
the nominal open-loop run. `solve_turbine_trim()` recomputes the value kept
in parameters.py; tests/test_plant_trim.py checks the kept value.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.optimize import brentq

from .errors import ModelError
from .open_loop import run_open_loop
from .parameters import build_engine, nominal_plant_extras
from .plant import Plant
from .scaling import STATE_NAMES

__all__ = ["settled_nominal_state", "solve_turbine_trim", "SETTLE_S"]

SETTLE_S = 5.0  # the nominal open-loop run has settled to 1e-5 by 5 s (same state at 8 s)
_P_CC = STATE_NAMES.index("p_CC")


def settled_nominal_state(trim: float | None = None, settle_s: float = SETTLE_S) -> np.ndarray:
    """Measured state (12,) after settle_s of the nominal start and command; trim None:
    the kept `PlantExtras.turbine_efficiency_trim`."""
    extras = nominal_plant_extras()
    if trim is not None:
        if not (np.isfinite(trim) and 0.5 < trim < 1.5):
            raise ModelError(f"turbine efficiency trim must be in (0.5, 1.5), got {trim!r}")
        extras = replace(extras, turbine_efficiency_trim=float(trim))
    plant = Plant(engine=build_engine(extras=extras))
    return run_open_loop(plant, settle_s).x[-1]


def solve_turbine_trim(bracket: tuple[float, float] = (1.0, 1.05), xtol: float = 1e-7) -> float:
    """The trim for which the nominal command settles at p_CC = 1."""
    return float(brentq(lambda k: settled_nominal_state(k)[_P_CC] - 1.0, *bracket, xtol=xtol))


if __name__ == "__main__":
    print(f"turbine efficiency trim: {solve_turbine_trim():.6f}")
