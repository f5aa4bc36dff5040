"""The in-process closed loop: the SIL graph's core objects wired directly.

Same objects, same order, same numbers as the multi-process lockstep graph
(plant -> controller -> conversion -> actuator -> plant at control ticks,
actuator -> plant in between), so both give the same trajectories; this one
runs without ROS and is what campaigns, tuning and most tests use.

The controller sees the run's sensors (`RunConfig.sensors`,
`lpre_plant.model.sensors`): at every tick k of the window the measurement
y = `SensorModel.measure(first_tick + k, t, x)` of the true state x, the model
stepped through the ticks before t_start by `run_start`, so a run from
t_start measures what a run from t = 0 measures from there on. The sequencer
and the controller get y; `ClosedLoopRun.x` is the true state (what the KPIs
score) and `ClosedLoopRun.y` the measurements. With ideal sensors y is x bit
for bit.

A run from t_start before the hand-over carries the start sequence too: the
same `StartSequencer` the controller node runs commands the valves and the
igniters until `handover_s`; then the controller is reset with the
sequencer's last command as u_prev and handed over (`hand_over`), exactly as
in the node. A run from the hand-over (the default window, 1.5 s to 3 s)
starts from the sequence replayed in process and gives the same trajectory.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from lpre_controller.protocol import Controller, ControllerStatus, StatusCode
from lpre_controller.sequencer import StartSequencer
from lpre_plant.model.run_config import (
    RunConfig,
    initial_command_sections,
    run_start,
    servo_at_start,
)
from lpre_plant.model.valves import angles_from_sections, sections_from_angles

__all__ = ["ClosedLoopRun", "run_closed_loop", "sequence_status", "hand_over"]


@dataclass(frozen=True)
class ClosedLoopRun:
    """Samples of one run. Ticks: t, x (the true state, non-dim), y (what the sensors
    gave the controller; x itself with ideal sensors), alpha (actual angles held over
    the tick), u (their sections). Control ticks: t_ctrl, u_cmd, statuses and closed
    (False while the start sequence commanded, True from the hand-over)."""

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
    closed: np.ndarray | None = None
    y: np.ndarray | None = None

    @property
    def closed_loop_status(self) -> tuple[ControllerStatus, ...]:
        """The statuses of the closed-loop steps only (from the hand-over)."""
        if self.closed is None:
            return self.status
        return tuple(s for s, c in zip(self.status, self.closed, strict=True) if c)

    @property
    def u_samples(self) -> np.ndarray:
        """Sections in force at each sample time t (the last tick's held at t_end)."""
        return np.vstack([self.u, self.u[-1:]])


def sequence_status(t: float) -> ControllerStatus:
    """The status of a control step the start sequencer commanded (no solve)."""
    return ControllerStatus(t_s=float(t), solve_time_ms=0.0, status=StatusCode.OK,
                            status_text="start sequence", cost=0.0, max_violation=0.0,
                            slack=0.0, iterations=0, solver_path="sequence")


def hand_over(controller: Controller, x_r, u_r, u_prev, x) -> None:
    """The hand-over from the sequencer: reset on the reference with the sequencer's last
    command as u_prev, then let the controller initialise its states at the measured
    state x (`hand_over`, where the controller has one)."""
    controller.reset(x_r, u_r, u_prev)
    take = getattr(controller, "hand_over", None)
    if take is not None:
        take(x, u_prev)


def run_closed_loop(controller: Controller, x_r, u_r, config: RunConfig | None = None,
                    before_step: Callable[[int, float], None] | None = None
                    ) -> ClosedLoopRun:
    """Run the window of config (seed, t_start to t_end) with controller tracking (x_r, u_r)
    from the hand-over on, the start sequencer before it.

    before_step(k, t), when given, is called at every closed-loop control tick just
    before the controller steps (a reference schedule re-linearises it there).
    """
    cfg = RunConfig() if config is None else config
    x_r, u_r = np.asarray(x_r, dtype=float), np.asarray(u_r, dtype=float)
    sequencer = StartSequencer(cfg)
    plant, servo, sensors = run_start(cfg)
    _, alpha_cmd = servo_at_start(cfg)
    u_prev = initial_command_sections(cfg)
    controller.reset(x_r, u_r, u_prev)
    n = cfg.n_ticks
    ts, xs, ys, outs = np.empty(n + 1), np.empty((n + 1, 12)), np.empty((n + 1, 12)), []
    als = np.empty((n, 5))
    t_ctrl, u_cmd, statuses, closed = [], [], [], []
    wall0 = time.perf_counter()
    for k in range(n + 1):
        t = cfg.tick_time(k)
        ts[k], xs[k] = t, plant.measured_state()
        ys[k] = sensors.measure(cfg.first_tick + k, t, xs[k])
        outs.append(plant.outputs())
        if k == n:
            break
        if cfg.is_control_tick(k):
            plant.apply_events(t, sequencer.events(t))
            if sequencer.commands(t):
                u, status = sequencer.sections(t), sequence_status(t)
            else:
                if sequencer.is_handover(t):
                    hand_over(controller, x_r, u_r, u_prev, ys[k])
                if before_step is not None:
                    before_step(k, t)
                u, status = controller.step(ys[k], t)
            t_ctrl.append(t)
            u_cmd.append(u)
            statuses.append(status)
            closed.append(not sequencer.commands(t))
            u_prev = np.asarray(u, dtype=float)
            alpha_cmd = angles_from_sections(u, clamp=True)
        als[k] = servo.step(alpha_cmd, cfg.tick_s)
        plant.t = t
        plant.step(als[k], cfg.tick_s)
    return ClosedLoopRun(
        config=cfg, t=ts, x=xs, alpha=als, u=sections_from_angles(als),
        t_ctrl=np.array(t_ctrl), u_cmd=np.array(u_cmd), status=tuple(statuses),
        outputs=np.array(outs), wall_s=time.perf_counter() - wall0,
        closed=np.array(closed, dtype=bool), y=ys,
    )
