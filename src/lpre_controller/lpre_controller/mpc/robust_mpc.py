"""The robust quasi-infinite-horizon linear MPC with integral action (seed paper Sec. 3.2).

    mpc = build_mpc(build_fs(), MPCSettings())
    mpc.reset(x_r, u_r, u_prev)
    u, status = mpc.step(x, t)        # every dt_s = 10 ms

At `reset` the model is linearised at the reference and discretised (ZOH),
the terminal ingredients (K, P, alpha_P) and the disturbance scenarios are
computed and the condensed QP is set up. At each `step` the measured
deviation x - x_r and the carried integral state z_0 enter the problem, the
configured solver path (`SolverPath`, a registry, not an if-chain) solves it,
the first move u_1 is returned as u_r + du_1, and the measured tracking error
is integrated: z_0 <- z_0 + dt K_I x_z.

With `offset_free` (offset_free.py) a filtered constant-disturbance estimate
gives each step a steady-state target (dx_s, du_s) at which the tracked
quantities are at their references on the disturbed model; the QP then
regulates x - x_r - dx_s and u - u_r - du_s (a change of variables: costs,
z dynamics and terminal set unchanged, bounds shifted), the command is
u_r + du_s + first move, and the integral state integrates C_z (dx - dx_s).
The DAQP path falls back to the
IPOPT path when DAQP fails or its cutting planes do not meet the terminal
ellipsoids within `max_cuts` rounds; a failure of the IPOPT path holds the
previous command and says so in the status.

Far from the reference (`operating_point_gate` > 0 and a tracked error
max |C_y dx| above it) the reference's linearisation is not used: a throttle
step from p_CC_r 0.7 to 1.2 re-linearises at 1.2 while the engine is still at
0.7, where the gain of mdot_VCH on A_VCH is 0.11 against 0.77 at 0.7, and the
MPC then predicted MR_CC near 5 while the plant's reached 27.7. f_s is then
linearised at the operating point, the measured state and the command in
force (x_o, u_o), and the exact affine term of that linearisation,

    dx_{k+1} = A_o dx_k + B_o du_k + d_o,
    d_o = (I - A_o)(x_o - x_r) - B_o (u_o - u_r) + Gamma_o f_s(x_o, u_o),

enters as a known constant disturbance through the same target shift as the
offset-free correction ((I - A_o) dx_s - B_o du_s = d_o, C_y dx_s = 0), so
the prediction, the state rows and the terminal set use the engine's local
gains while the cost still aims at the reference's tracked quantities. It is
re-linearised once the command or the tracked quantities have moved by
`operating_point_step` from where it was built; the integral state holds and
the offset-free estimate does not learn on those steps (what they would
integrate is the transient, not the offset near the reference). The status
path is then prefixed "op+".
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from lpre_controller.errors import ControllerError
from lpre_controller.linear import LinearModel, check_vector, linearise, setpoint_rows, zoh
from lpre_controller.mpc.constraints import input_limits, measured_violation, state_rows
from lpre_controller.mpc.offset_free import OffsetFreeEstimator, TargetShift
from lpre_controller.mpc.problem import MPCProblem, build_problem
from lpre_controller.mpc.solution import MPCSolution
from lpre_controller.mpc.solvers.daqp_solver import FastSolver
from lpre_controller.mpc.solvers.ipopt_solver import ReferenceSolver
from lpre_controller.protocol import ControllerStatus, StatusCode, split_reference
from lpre_controller.settings import N_U, N_X, MPCSettings, SolverPath

__all__ = ["MPCController", "OperatingPointModel", "build_mpc"]


@dataclass(frozen=True)
class OperatingPointModel:
    """The MPC problem on f_s linearised at an operating point (x_o, u_o) away from the
    reference, with the target shift that carries its affine term (module docstring)."""

    problem: MPCProblem
    fast: FastSolver
    shift: TargetShift
    x_o: np.ndarray
    u_o: np.ndarray


class MPCController:
    """Robust linear MPC on the linearisation of `model` (an NLSS, e.g. f_s)."""

    def __init__(self, model: Any, settings: MPCSettings | None = None,
                 limits: Any | None = None) -> None:
        from lpre_plant.model.limits import nominal_limits

        self.model = model
        self.settings = MPCSettings() if settings is None else settings
        if not isinstance(self.settings, MPCSettings):
            raise ControllerError(f"settings: expected MPCSettings, got "
                                  f"{type(self.settings).__name__}")
        self.limits = nominal_limits() if limits is None else limits
        self.rows = state_rows(self.limits, model.scaling)
        self.inputs = input_limits(self.limits)
        self._reference: ReferenceSolver | None = None
        self._fast: FastSolver | None = None
        self.problem: MPCProblem | None = None
        self._z = np.zeros(self.settings.n_z)
        self._u_prev = np.ones(N_U)
        self.last_solution: MPCSolution | None = None
        self._estimator: OffsetFreeEstimator | None = None
        self.last_target: TargetShift | None = None
        self._c_y = np.zeros((4, N_X))  # tracked rows at the reference (set by reset)
        self.operating_point: OperatingPointModel | None = None  # in use far from x_r
        self._paths: dict[SolverPath, Callable[[np.ndarray, np.ndarray, np.ndarray,
                                                TargetShift | None], MPCSolution]] = {
            SolverPath.DAQP: self._solve_fast,
            SolverPath.IPOPT: self._solve_reference,
        }

    # -- reference ------------------------------------------------------------------
    def reset(self, x_r: Any, u_r: Any, u_prev: Any | None = None,
              z0: Any | None = None, keep_disturbance: bool = False) -> None:
        """Linearise at (x_r, u_r), rebuild the problem, zero the integral state.

        u_prev: the command in force (default u_r); it is clipped to the section
        bounds, since the first move is limited to u_prev +- rate dt. The
        offset-free disturbance estimate restarts at zero unless
        keep_disturbance (`set_reference`).
        """
        lin = linearise(self.model, x_r, u_r, self.settings.dt_s)
        self.problem = build_problem(lin, self.settings, self.rows, self.inputs,
                                     self.model.scaling)
        self._fast = FastSolver(self.problem)
        u_p = lin.u_r if u_prev is None else check_vector("u_prev", u_prev, N_U)
        self._u_prev = np.clip(u_p, self.inputs.u_min, self.inputs.u_max)
        n_z = self.settings.n_z
        self._z = np.zeros(n_z) if z0 is None else check_vector("z0", z0, n_z)
        self.last_solution = None
        self.last_target = None
        self.operating_point = None
        c_y = setpoint_rows(self.model.scaling, lin.x_r)
        self._c_y = c_y
        if self.settings.offset_free:
            old = self._estimator if keep_disturbance else None
            if old is None:
                st = self.settings
                self._estimator = OffsetFreeEstimator(
                    lin, c_y, st.offset_free_gain, st.offset_free_max_shift,
                    st.offset_free_gate, self.inputs.u_min, self.inputs.u_max,
                    max(1, round(st.offset_free_gate_s / st.dt_s)))
            else:
                self._estimator = old.rebase(lin, c_y, self.inputs.u_min, self.inputs.u_max)
        else:
            self._estimator = None

    def set_reference(self, reference: Any, u_prev: Any | None = None) -> None:
        """`reset` from a 17-element reference (x_r, u_r), keeping the command in force.

        The integral state restarts at zero: it carried the offset of the old
        linearisation, which does not apply at the new one. The offset-free
        disturbance estimate is kept: it stands for the plant/model mismatch,
        a smooth function of the operating point, so the old value is a better
        start than zero (which would bring back the full offset for ~1/beta
        steps); the filter then moves it to the new point's value."""
        x_r, u_r = split_reference(reference)
        self.reset(x_r, u_r, self._u_prev if u_prev is None else u_prev,
                   keep_disturbance=True)

    def hand_over(self, x: Any, u_prev: Any) -> None:
        """Take over from the start sequencer at the measured state x with u_prev in force.

        Called once, after `reset` and before the first `step`. Only the command in
        force is taken (clipped to the section bounds): the first move is limited
        to u_prev +- rate dt by the QP itself, so it continues the sequence's last
        command within one rate-limited step. The integral state and the
        offset-free estimate are left as `reset` made them, on evidence
        (in-process runs from 1.5 s and 1.2 s, first 0.3 s):
        * the first move is nearly insensitive to z_0 (nominal point: singular
          values of the unconstrained map z_0 -> du_1 from 1.5e-4 down to
          1.1e-6), so the z_0 that would hold u_prev is 4e3 to 7e4 in size; with
          it the constrained first move still hits the rate limit and p_CC is
          5.8 % (1.5 s) and 6.0 % (1.2 s) off its reference at 3 s, against
          0.004 % and 0.005 % with z_0 = 0; a Gauss-Newton fit on the solver's
          first move diverged (z_0 ~ 1e10, a non-finite plant);
        * d initialised so that (x, u_prev) is a steady state of the disturbed
          model, d = (I - A_d) dx - B_d du_prev, leaves the first move as it is
          (the gate is still closed) and changes the integrated tracking error
          of the first 0.3 s by -21 % / +65 % (nominal, 1.5 s / 1.2 s), +7 % /
          0 % (p_CC 0.7), -16 % / +42 % (1.2); from 1.2 s p_CC settles within
          1 % later at all three points (1.98 s, 2.42 s, 1.87 s against 1.65 s,
          1.98 s, 1.49 s): the state there is far from steady.
        Without this call nothing changes (a plain `reset`).
        """
        self._require_problem()
        check_vector("x", x, N_X)
        self._u_prev = np.clip(check_vector("u_prev", u_prev, N_U), self.inputs.u_min,
                               self.inputs.u_max)

    @property
    def integral_state(self) -> np.ndarray:
        return self._z.copy()

    @property
    def u_prev(self) -> np.ndarray:
        return self._u_prev.copy()

    @property
    def disturbance_estimate(self) -> np.ndarray:
        """The filtered disturbance d (zeros without `offset_free`)."""
        return np.zeros(N_X) if self._estimator is None else self._estimator.d.copy()

    # -- solving --------------------------------------------------------------------
    def _require_problem(self) -> MPCProblem:
        if self.problem is None:
            raise ControllerError("MPC has no reference: call reset(x_r, u_r) first")
        return self.problem

    def reference_solver(self) -> ReferenceSolver:
        """The IPOPT path's NLP, built on first use (once per settings and limits)."""
        if self._reference is None:
            self._reference = ReferenceSolver(self.settings, self.rows)
        return self._reference

    def _solve_fast(self, dx0: np.ndarray, z0: np.ndarray, u_prev: np.ndarray,
                    shift: TargetShift | None = None,
                    op: OperatingPointModel | None = None) -> MPCSolution:
        fast = self._fast if op is None else op.fast
        if fast is None:
            raise ControllerError("MPC has no reference: call reset(x_r, u_r) first")
        sol = fast.solve(dx0, z0, u_prev, shift)
        if not sol.success:
            ref = self._solve_reference(dx0, z0, u_prev, shift, op)
            return MPCSolution(u=ref.u, slack=ref.slack, term_slack=ref.term_slack,
                               cost=ref.cost, iterations=sol.iterations + ref.iterations,
                               success=ref.success, accurate=ref.accurate,
                               status_text=ref.status_text, path="ipopt(fallback)",
                               n_cuts=sol.n_cuts)
        return sol

    def _solve_reference(self, dx0: np.ndarray, z0: np.ndarray, u_prev: np.ndarray,
                         shift: TargetShift | None = None,
                         op: OperatingPointModel | None = None) -> MPCSolution:
        problem = self._require_problem() if op is None else op.problem
        return self.reference_solver().solve(problem, dx0, z0, u_prev, shift)

    def _operating_point_model(self, x: np.ndarray) -> OperatingPointModel | None:
        """The operating-point model for this step, or None within the gate (module doc).

        Built at (x, u_prev) when none is in use or the command or the tracked
        quantities have moved by `operating_point_step` since it was built. If f_s
        cannot be linearised or its problem built there (a section at zero, a
        Riccati equation without a solution), the model in use is kept, or the
        reference's is used when there is none.
        """
        st = self.settings
        problem = self._require_problem()
        c_y = self._c_y
        if st.operating_point_gate <= 0.0 or float(
                np.max(np.abs(c_y @ (x - problem.lin.x_r)))) <= st.operating_point_gate:
            self.operating_point = None
            return None
        op = self.operating_point
        if op is not None and max(float(np.max(np.abs(self._u_prev - op.u_o))),
                                  float(np.max(np.abs(c_y @ (x - op.x_o))))
                                  ) <= st.operating_point_step:
            return op
        ref = problem.lin
        try:
            at = linearise(self.model, x, self._u_prev, st.dt_s)
            lin = LinearModel(x_r=ref.x_r, u_r=ref.u_r, a_c=at.a_c, b_c=at.b_c,
                              a_d=at.a_d, b_d=at.b_d, dt_s=ref.dt_s, f_r=ref.f_r)
            new_problem = build_problem(lin, st, self.rows, self.inputs, self.model.scaling)
            # the affine term of the linearisation at (x, u_prev) in deviation variables
            drift = zoh(at.a_c, at.f_r[:, None], st.dt_s)[1].ravel()
            d_o = ((np.eye(N_X) - at.a_d) @ (x - ref.x_r) - at.b_d @ (self._u_prev - ref.u_r)
                   + drift)
            shift = OffsetFreeEstimator(
                lin, c_y, st.offset_free_gain, st.offset_free_max_shift,
                st.offset_free_gate, self.inputs.u_min, self.inputs.u_max).target(d_o)
            op = OperatingPointModel(new_problem, FastSolver(new_problem), shift,
                                     x.copy(), self._u_prev.copy())
        except (ControllerError, np.linalg.LinAlgError, ValueError):
            return self.operating_point
        self.operating_point = op
        return op

    def solve(self, x: Any, path: SolverPath | str | None = None, z0: Any | None = None,
              u_prev: Any | None = None, shift: TargetShift | None = None) -> MPCSolution:
        """Solve the MPC problem at the absolute state x without advancing the controller.

        Defaults: the carried integral state and previous command, the configured
        path, no target shift (the plain problem). With a shift the solver sees
        x - x_r - dx_s and returns inputs du - du_s.
        """
        problem = self._require_problem()
        xv = check_vector("x", x, N_X)
        zv = self._z if z0 is None else check_vector("z0", z0, self.settings.n_z)
        up = self._u_prev if u_prev is None else np.clip(
            check_vector("u_prev", u_prev, N_U), self.inputs.u_min, self.inputs.u_max)
        chosen = self.settings.solver if path is None else SolverPath(path)
        dx0 = xv - problem.lin.x_r
        if shift is not None:
            dx0 = dx0 - shift.dx_s
        return self._paths[chosen](dx0, zv, up, shift)

    def step(self, x: Any, t: float) -> tuple[np.ndarray, ControllerStatus]:
        """One 10 ms control step: measured state in, valve sections out (Sec. 3.2)."""
        t0 = time.perf_counter()
        problem = self._require_problem()
        xv = check_vector("x", x, N_X)
        dx0 = xv - problem.lin.x_r
        op = self._operating_point_model(xv)
        if op is not None:
            shift: TargetShift | None = op.shift
            if self._estimator is not None:
                self._estimator.skip(xv)
        else:
            shift = None if self._estimator is None else self._estimator.update(xv)
        dx_q = dx0 if shift is None else dx0 - shift.dx_s  # what the QP regulates
        if op is None:
            sol = self._paths[self.settings.solver](dx_q, self._z, self._u_prev, shift)
        elif self.settings.solver == SolverPath.DAQP:
            sol = self._solve_fast(dx_q, self._z, self._u_prev, shift, op)
        else:
            sol = self._solve_reference(dx_q, self._z, self._u_prev, shift, op)
        if sol.success:
            u = problem.lin.u_r + sol.first_move
            if shift is not None:
                u = u + shift.du_s
            code = StatusCode.OK if sol.accurate else StatusCode.INACCURATE
        else:
            u = self._u_prev.copy()
            code = StatusCode.FAILED
        lo, hi = self.inputs.first_move_bounds(self._u_prev, self.settings.dt_s)
        u = np.clip(u, lo, hi)
        if op is None:  # far from the reference the integral state holds (module doc)
            self._z = self._z + self.settings.dt_s \
                * np.asarray(self.settings.k_i_diag_1_s) * (problem.c_z @ dx_q)
        if self._estimator is not None:
            self._estimator.record_command(u)
        self.last_target = shift
        self._u_prev = u.copy()
        self.last_solution = sol
        elapsed_ms = (time.perf_counter() - t0) * 1e3
        status = ControllerStatus(
            t_s=float(t), solve_time_ms=elapsed_ms, status=code,
            status_text=sol.status_text, cost=sol.cost if sol.success else float("nan"),
            max_violation=measured_violation(self.rows, self.inputs, xv, u),
            slack=sol.total_slack if sol.success else 0.0, iterations=sol.iterations,
            solver_path=sol.path if op is None else f"op+{sol.path}",
        )
        return u, status


def build_mpc(model: Any, settings: MPCSettings | None = None, limits: Any | None = None,
              x_r: Any | None = None, u_r: Any | None = None) -> MPCController:
    """An MPC controller on `model`; reset at (x_r, u_r) when both are given
    (default: the nominal equilibrium x = 1, u = 1)."""
    mpc = MPCController(model, settings, limits)
    mpc.reset(np.ones(N_X) if x_r is None else x_r, np.ones(N_U) if u_r is None else u_r)
    return mpc
