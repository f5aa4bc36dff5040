"""The in-process closed loop: the SIL graph's core objects wired directly.

Same objects, same order, same numbers as the multi-process lockstep graph
(plant -> controller -> conversion -> actuator -> plant at control ticks,
actuator -> plant in between), so both give the same trajectories; this one
runs without ROS and is what campaigns, tuning and most tests use.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from lpre_controller.protocol import Controller, ControllerStatus
from lpre_plant.model.run_config import (
    RunConfig,
    initial_command_sections,
    plant_at_start,
    servo_at_start,
)
from lpre_plant.model.valves import angles_from_sections, sections_from_angles

__all__ = ["ClosedLoopRun", "run_closed_loop"]


@dataclass(frozen=True)
class ClosedLoopRun:
    """Samples of one run. Ticks: t, x (measured, non-dim), alpha (actual angles held
    over the tick), u (their sections). Control ticks: t_ctrl, u_cmd, statuses."""

    config: RunConfig
    t: np.ndarray
    x: np.ndarray
    alpha: np.ndarray
    u: np.ndarray
    t_ctrl: np.ndarray
    u_cmd: np.ndarray
    status: tuple[ControllerStatus, ...]
    outputs: np.ndarray
    wall_s: float

    @property
    def u_samples(self) -> np.ndarray:
        """Sections in force at each sample time t (the last tick's held at t_end)."""
        return np.vstack([self.u, self.u[-1:]])


def run_closed_loop(controller: Controller, x_r, u_r, config: RunConfig | None = None,
                    before_step: Callable[[int, float], None] | None = None
                    ) -> ClosedLoopRun:
    """Run the continuous phase of config (seed, window) with controller tracking (x_r, u_r).

    before_step(k, t), when given, is called at every control tick just before
    the controller steps (a reference schedule re-linearises it there).
    """
    cfg = RunConfig() if config is None else config
    plant, servo = plant_at_start(cfg)
    _, alpha_cmd = servo_at_start(cfg)
    controller.reset(np.asarray(x_r, dtype=float), np.asarray(u_r, dtype=float),
                     initial_command_sections(cfg))
    n = cfg.n_ticks
    ts, xs, outs = np.empty(n + 1), np.empty((n + 1, 12)), []
    als = np.empty((n, 5))
    t_ctrl, u_cmd, statuses = [], [], []
    wall0 = time.perf_counter()
    for k in range(n + 1):
        t = cfg.tick_time(k)
        ts[k], xs[k] = t, plant.measured_state()
        outs.append(plant.outputs())
        if k == n:
            break
        if cfg.is_control_tick(k):
            if before_step is not None:
                before_step(k, t)
            u, status = controller.step(xs[k], t)
            t_ctrl.append(t)
            u_cmd.append(u)
            statuses.append(status)
            alpha_cmd = angles_from_sections(u, clamp=True)
        als[k] = servo.step(alpha_cmd, cfg.tick_s)
        plant.t = t
        plant.step(als[k], cfg.tick_s)
    return ClosedLoopRun(
        config=cfg, t=ts, x=xs, alpha=als, u=sections_from_angles(als),
        t_ctrl=np.array(t_ctrl), u_cmd=np.array(u_cmd), status=tuple(statuses),
        outputs=np.array(outs), wall_s=time.perf_counter() - wall0,
    )
