"""Open-loop baseline: the reference sections u_r (u = 1 at the nominal point).

Seed paper Sec. 4.1: the nominal open loop is the engine's original command;
off-nominal commands come from the preprocessor (u_r of the reference). The
command moves from the previous one towards u_r within the sectional-velocity
limits (`OpenLoopSettings.rate_limited`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lpre_controller.baselines.base import BaselineBase
from lpre_controller.settings import OpenLoopSettings

__all__ = ["OpenLoopController", "build_open_loop"]


class OpenLoopController(BaselineBase):
    """Holds u_r; ignores the measured state."""

    settings_type = OpenLoopSettings
    name = "open_loop"

    def _command(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        return self.u_r.copy()

    def _limit(self, u: np.ndarray) -> np.ndarray:
        if self.settings.rate_limited:
            return super()._limit(u)
        return np.clip(u, self.inputs.u_min, self.inputs.u_max)


def build_open_loop(model: Any, settings: OpenLoopSettings | None = None,
                    limits: Any | None = None, x_r: Any | None = None,
                    u_r: Any | None = None) -> OpenLoopController:
    """An open-loop controller, reset at (x_r, u_r) (default: the nominal point)."""
    ctrl = OpenLoopController(model, settings, limits)
    ctrl.reset(np.ones(12) if x_r is None else x_r, np.ones(5) if u_r is None else u_r)
    return ctrl
