r"""One tick of any MPC here: validate, prepare and update, solve, accept or fall back.

[`MPCTemplate`][twip.mpc.template.MPCTemplate] holds the skeleton that the DMD-MPC
([`twip.mpc.DMDMPC`][twip.mpc.controller.DMDMPC]), the
whole-body MPC and the cvxpy MPC share; a formulation supplies only

- [`MPCTemplate.update`][twip.mpc.template.MPCTemplate.update]: prepare the tick from the
  measurement and update its QP
  in place; return the tick's data, or ``None`` when an input is not finite;
- [`MPCTemplate.solve`][twip.mpc.template.MPCTemplate.solve]: solve the QP of that tick;
- [`MPCTemplate.accept`][twip.mpc.template.MPCTemplate.accept]: turn a checked solution into the
  torques, the torque plan
  and the tick's record;
- [`MPCTemplate.failed_record`][twip.mpc.template.MPCTemplate.failed_record]: the record of a tick
  without a plan.

The template times the tick (*build*: from the call to the solver; *solve*: the solver
call), counts the ticks and the failures, and applies the fallback policy
([`twip.controllers.fallback`][twip.controllers.fallback]) whenever the tick gives no usable plan:
the solver
reports a failure, raises, or reports success with a solution that is not finite or
not of the QP's size, or the measurement is not finite. In strict mode those raise
instead ([`SolverError`][twip.exceptions.SolverError], or
[`ShapeError`][twip.exceptions.ShapeError] for a non-finite input). The returned torques are
always finite and within ±τ_max.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twip.control import StepInfo
from twip.controllers.fallback import FallbackPolicy, build_fallback
from twip.exceptions import ShapeError, SolverError, TwipError
from twip.references import ReferenceGenerator, check_body_reference
from twip.simulation import Observation
from twip.solvers import QPResult
from twip.validation import as_vector, as_yaw, check_control_inputs

FloatArray = NDArray[np.float64]

_clock = time.perf_counter
#: The float64 dtype, and the strides of C-contiguous float64 (3,) and (N, 8) arrays.
_FLOAT64 = np.dtype(np.float64)
_VECTOR_STRIDES: tuple[int] = (8,)
_REFERENCE_STRIDES: tuple[int, int] = (64, 8)


def solution_is_usable(x: Any, size: int) -> bool:
    """Return whether ``x`` is a finite float vector of length ``size``."""
    if not isinstance(x, np.ndarray) or x.shape != (size,) or x.dtype != np.float64:
        return False
    total = float(x.dot(x))  # NaN or inf anywhere (or an absurd 1e160) makes it non-finite
    return total - total == 0.0


class MPCTemplate:
    """The validate / time / update / solve / accept skeleton of one MPC tick.

    Subclasses set ``params``, ``config`` (with ``horizon``, ``sampling_period``,
    ``control_period``, ``strict``, ``fallback``, ``solver``), ``solution_size`` and
    ``_elapsed`` (the (N,) times (k − 1)Δt), call [`reset`][twip.mpc.template.MPCTemplate.reset] at
    the end of their
    ``__init__``, and implement [`update`][twip.mpc.template.MPCTemplate.update],
    [`solve`][twip.mpc.template.MPCTemplate.solve],
    [`accept`][twip.mpc.template.MPCTemplate.accept],
    [`failed_record`][twip.mpc.template.MPCTemplate.failed_record] and
    [`empty_record`][twip.mpc.template.MPCTemplate.empty_record].
    """

    #: Short name, e.g. ``"dmd-mpc"``.
    name: str = "mpc"
    #: What the failure messages call the QP.
    qp_name: str = "QP"
    #: The formulation in the messages (``"condensed"``, ``"sparse"``).
    formulation: str = "condensed"
    #: Length of the QP's solution vector.
    solution_size: int = 0
    #: Fallback policy (built by [`reset`][twip.mpc.template.MPCTemplate.reset]).
    fallback_policy: FallbackPolicy
    last: Any
    #: Set by the subclass: the robot parameters, its settings record (horizon,
    #: sampling_period, control_period, strict, fallback, solver) and the (N,) times
    #: (k − 1)Δt in [s].
    params: Any
    config: Any
    _elapsed: FloatArray

    # --- supplied by a formulation ---------------------------------------------------------
    def update(self, q: FloatArray, dq: FloatArray, x_ref: FloatArray, yaw: float | None
               ) -> Any:
        """Prepare the tick and update the QP in place; ``None`` if an input is not finite."""
        raise NotImplementedError

    def solve(self, tick: Any) -> QPResult:
        """Solve the QP of this tick."""
        raise NotImplementedError

    def accept(self, result: QPResult, tick: Any) -> tuple[FloatArray, FloatArray | None, Any]:
        """Return (torques (2,), torque plan (N−1, 2), record) of a usable solution.

        The plan may be None when ``record.inputs[:, 4:6]`` holds it (read only by a
        fallback policy that needs plans).
        """
        raise NotImplementedError

    def failed_record(self, result: QPResult, tick: Any) -> Any:
        """Return the record of a tick without a plan (``tick`` may be None)."""
        raise NotImplementedError

    def empty_record(self) -> Any:
        """Return the record before the first tick."""
        raise NotImplementedError

    # --- bookkeeping ---------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous plan, the last torques and the counters."""
        cfg = self.config
        self.last = self.empty_record()
        self.failure_count = 0
        self.step_count = 0
        self.fallback_policy = build_fallback(getattr(cfg, "fallback", "lqr"), self.params,
                                              cfg.sampling_period, cfg.control_period)
        self._applied = np.zeros(2)

    @property
    def info(self) -> StepInfo:
        """The last tick's report, in the controller-protocol form."""
        last = self.last
        info = object.__new__(StepInfo)  # read once a tick by the loop: without __init__
        info.__dict__ = {"status": last.status, "success": last.success,
                         "fallback": last.fallback, "build_time_us": last.build_time_us,
                         "solve_time_us": last.solve_time_us}
        return info

    @property
    def last_pitch_reference(self) -> float:
        """The pitch reference (19) at k = 1 of the last tick, in [rad]."""
        ref = self.last.pitch_reference
        return float(ref[0]) if len(ref) else math.nan

    # --- one tick ------------------------------------------------------------------------
    def check_inputs(self, q: ArrayLike, dq: ArrayLike, x_ref: ArrayLike, yaw: Any
                     ) -> tuple[FloatArray, FloatArray, FloatArray, float | None]:
        """Return the step's arguments as float arrays of the right shapes (not finiteness).

        Raises:
            ShapeError: On a wrong shape or a value that is not a number.
        """
        if not (isinstance(q, np.ndarray) and q.dtype == np.float64 and q.shape == (3,)):
            q = as_vector(q, 3, "q = [phi, theta_r, theta_l]", finite=False)
        if not (isinstance(dq, np.ndarray) and dq.dtype == np.float64 and dq.shape == (3,)):
            dq = as_vector(dq, 3, "dq = [dphi, dtheta_r, dtheta_l]", finite=False)
        horizon = self.config.horizon
        if not (isinstance(x_ref, np.ndarray) and x_ref.dtype == np.float64
                and x_ref.shape == (horizon, 8)):
            x_ref = np.asarray(check_body_reference_shape(x_ref, horizon))
        if type(yaw) is float or type(yaw) is np.float64:  # the common case, cheaply
            return q, dq, x_ref, float(yaw)
        return q, dq, x_ref, as_yaw(yaw)

    def check_compiled_inputs(self, q: ArrayLike, dq: ArrayLike, x_ref: ArrayLike, yaw: Any
                              ) -> tuple[FloatArray, FloatArray, FloatArray, float | None]:
        """As [`check_inputs`][twip.mpc.template.MPCTemplate.check_inputs], C-contiguous.

        A compiled tick's entry takes C-contiguous arrays only: a strided view is copied.
        The common case (contiguous float64 arrays of the right shapes, a float yaw) is
        recognized by a few identity and tuple comparisons.
        """
        if (type(q) is np.ndarray and type(dq) is np.ndarray and type(x_ref) is np.ndarray
                and q.dtype is _FLOAT64 and dq.dtype is _FLOAT64 and x_ref.dtype is _FLOAT64
                and q.shape == (3,) and dq.shape == (3,) and q.strides == _VECTOR_STRIDES
                and dq.strides == _VECTOR_STRIDES
                and x_ref.shape == (self.config.horizon, 8)
                and x_ref.strides == _REFERENCE_STRIDES
                and (type(yaw) is float or type(yaw) is np.float64)):
            return q, dq, x_ref, float(yaw)
        q, dq, x_ref, yaw = self.check_inputs(q, dq, x_ref, yaw)
        if not q.flags.c_contiguous:
            q = np.ascontiguousarray(q)
        if not dq.flags.c_contiguous:
            dq = np.ascontiguousarray(dq)
        if not x_ref.flags.c_contiguous:
            x_ref = np.ascontiguousarray(x_ref)
        return q, dq, x_ref, yaw

    def step(self, q: ArrayLike, dq: ArrayLike, x_ref: ArrayLike, yaw: float | None = None
             ) -> FloatArray:
        """Solve this tick's QP and return the torques ``[τ_r, τ_l]`` in [N·m] to apply now.

        Conventions (docs/conventions.md; a real robot's raw readings are converted by
        [`twip.adapter.RobotAdapter`][twip.adapter.RobotAdapter]):

        =====  =========================================  ======  ====================
        name   what it is                                 unit    sign / order
        =====  =========================================  ======  ====================
        φ      lean of the axle-to-CoM line from the      rad     + forward (the CoM
               vertical, NOT the body frame's pitch                ahead of the axle)
               (φ = φ_body + ``params.com_pitch_offset``)
        θ_j    absolute wheel angle from the vertical     rad     [right, left];
               (encoder angle + body pitch), not the               + rolls forward
               encoder angle
        φ̇, θ̇  their rates                                rad/s   as above
        ψ      heading of the axle                        rad     + counter-clockwise
                                                                  seen from above
        τ_j    motor torque on the BODY (the wheel        N·m     [right, left];
               receives −τ_j about the left-pointing              + pitches the body
               axle), not the joint torque                        forward
        =====  =========================================  ======  ====================

        Right is the wheel on the body's −y side (x forward, y left, z up). A driver
        that lists the left wheel first, or a wheel whose joint axis points right, needs
        the adapter's order and per-wheel axis sign.

        Args:
            q: ``[φ, θ_r, θ_l]`` in [rad].
            dq: Their rates in [rad/s].
            x_ref: Body reference (N, 8) ``[s_b, z_b, ψ, φ, ṡ_b, ż_b, ψ̇, φ̇]`` for
                k = 1..N (k = 1 is now); its φ column is replaced by (19) unless
                ``config.pitch_reference`` is off; its position column is used as given.
            yaw: Measured yaw ψ in [rad]; default R/W (θ_r − θ_l) (4a).

        Returns:
            Finite torques within ±τ_max: the plan's first ones, or the fallback's when
            the tick gives no usable plan (``last.fallback``).

        Raises:
            ShapeError: On wrong shapes; on NaN/inf inputs in strict mode.
            SolverError: In strict mode, when the QP fails.
        """
        start = _clock()
        q, dq, x_ref, yaw = self.check_inputs(q, dq, x_ref, yaw)
        try:
            tick = self.update(q, dq, x_ref, yaw)
        except TwipError as exc:  # e.g. kinematics that cannot be solved at an absurd pitch
            tick, failure = False, f"update failed: {exc}"
        else:
            failure = "" if tick is not None else "non-finite input"
        built = _clock()
        if tick is None or tick is False:
            if tick is None and self.config.strict:
                raise_non_finite(q, dq, x_ref, yaw)
            result = QPResult(np.zeros(0), False, failure)
        else:
            try:
                result = self.solve(tick)
            except Exception as exc:  # any solver crash is a failed QP
                result = QPResult(np.zeros(0), False,
                                  f"solver raised {type(exc).__name__}: {exc}")
            if result.success and not solution_is_usable(result.x, self.solution_size):
                result = QPResult(np.zeros(0), False, "solver reported success with a "
                                  "non-finite or malformed solution", result.iterations)
        solved = _clock()
        torque = None
        if result.success:
            torque, plan, record = self.accept(result, tick)
            if torque[0] - torque[0] == 0.0 and torque[1] - torque[1] == 0.0:
                policy = self.fallback_policy
                if policy.needs_plan:
                    policy.store(plan if plan is not None else record.inputs[:, 4:6])
                self.last = record
            else:
                torque = None
                result = QPResult(np.zeros(0), False, "non-finite torque from the plan",
                                  result.iterations)
        if torque is None:
            torque = self._fall_back(result, tick, q, dq, x_ref, yaw)
            record = self.last
        limit = self.params.max_torque
        torque = np.array((min(max(torque[0], -limit), limit),
                           min(max(torque[1], -limit), limit)))
        record.torque = torque
        record.build_time_us = (built - start) * 1e6
        record.solve_time_us = (solved - built) * 1e6
        self._applied = torque
        self.step_count += 1
        return torque.copy()

    def _fall_back(self, result: QPResult, tick: Any, q: FloatArray, dq: FloatArray,
                   x_ref: FloatArray, yaw: float | None) -> FloatArray:
        """Count the failure, raise in strict mode, else record it and return fallback torques."""
        self.failure_count += 1
        if self.config.strict:
            phi = float(q[0])
            raise SolverError(
                f"{self.qp_name} failed with status {result.status!r} at phi_c = {phi:.4f} rad "
                f"({self.config.solver}, {self.formulation})"
            )
        warnings.warn(f"{self.name}: QP failed ({result.status}); using the "
                      f"{self.fallback_policy.name} fallback torque", RuntimeWarning,
                      stacklevel=3)
        torque = np.asarray(self.fallback_policy.next_torque(q, dq, x_ref, yaw),
                            dtype=np.float64)
        if torque.shape != (2,) or not np.all(np.isfinite(torque)):
            torque = self._applied.copy()  # never a non-finite torque: hold the last one
        record = self.failed_record(result, tick if tick is not False else None)
        record.fallback = True
        self.last = record
        return torque

    def control(self, observation: Observation, reference: ReferenceGenerator) -> FloatArray:
        """Controller protocol: sample the reference over the horizon and `step`."""
        check_control_inputs(observation, reference)
        times = np.add(observation.time, self._elapsed, dtype=np.float64)
        x_ref = reference.body_reference(times, observation.state)
        return self.step(observation.q, observation.dq, x_ref, yaw=observation.psi)


def check_body_reference_shape(x_ref: ArrayLike, horizon: int) -> FloatArray:
    """Return ``x_ref`` as an (N, 8) float array (NaN allowed) or raise `ShapeError`."""
    try:
        array = np.asarray(x_ref, dtype=np.float64)
    except (TypeError, ValueError):
        raise ShapeError(f"body reference {x_ref!r} is not an array of numbers") from None
    if array.shape != (horizon, 8):
        check_body_reference(array, horizon)  # raises, naming the shapes
    return array


def raise_non_finite(q: FloatArray, dq: FloatArray, x_ref: FloatArray, yaw: float | None
                     ) -> None:
    """Raise `ShapeError` naming the first non-finite step argument."""
    for value, name in ((q, "q"), (dq, "dq"), (x_ref, "x_ref"), (yaw, "yaw")):
        if value is not None and not np.all(np.isfinite(value)):
            raise ShapeError(f"{name} holds NaN or inf: {value!r}; expected finite values "
                             "(in strict mode a non-finite input is an error, otherwise the "
                             "fallback torque is applied)")
    raise ShapeError("an input holds NaN or inf")
