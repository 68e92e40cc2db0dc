r"""The paper's controller: Dynamic Model Decomposition MPC, one QP (24) per tick.

Each tick: the pitch φ_c is measured and frozen over the horizon; the body model (8)
is discretized exactly at φ_c (only the acceleration rows of :math:`B_b` change); the
OLQP gains a*, b* of (22g–j) are computed at φ_c; the body reference's pitch column
is replaced by (19); the QP (condensed or sparse, built once) is updated in place
and solved; the first planned torques :math:`\tau^*[1]` are applied.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twip.control import ShiftedPlan, StepInfo
from twip.decomposition import (
    COORDINATE_COUNT,
    STACKED_INPUT_SIZE,
    STACKED_STATE_SIZE,
    StackedModel,
)
from twip.exceptions import ConfigError, ShapeError, SolverError
from twip.friction_compensation import FrictionFeedforward
from twip.linearization import PitchLinearization
from twip.mpc.condensed import CondensedQP
from twip.mpc.config import MPCConfig
from twip.mpc.horizon import TickData, fill_tick, pitch_settings
from twip.mpc.load_split import compute_load_split, fix_condensed_load_split
from twip.mpc.sparse import SparseQP
from twip.params import RobotParams
from twip.references import Body, ReferenceGenerator, check_body_reference
from twip.simulation import Observation
from twip.solvers import QPResult, build_solver, solver_formulation
from twip.validation import as_vector, as_yaw, check_control_inputs

FloatArray = NDArray[np.float64]


@dataclass
class MPCStep:
    """The record of the last tick of :class:`DMDMPC`.

    Attributes:
        torque: Applied torques ``[τ_r, τ_l]`` in [N·m].
        status: Solver status in words.
        success: Whether the QP was solved.
        fallback: Whether the torque came from the fallback policy.
        build_time_us: Time to update the QP in [µs] (tick data, matrices, vectors).
        solve_time_us: Time in the solver in [µs].
        iterations: Solver iterations (-1 if unknown).
        pitch_reference: The pitch reference (19) for k = 1..N in [rad].
        inputs: Planned stacked inputs (N−1, 10) ``[h_r, h_l, v_r, v_l, τ_r, τ_l, f_r,
            f_l, n_r, n_l]`` in [N] and [N·m] (NaN after a failure).
        states: Predicted stacked states (N, 20) ``[x_b, x_r, x_l]`` (NaN after a
            failure). For the condensed form they are rolled out by (9), (16) when
            first read, not in the control loop.
    """

    torque: FloatArray = field(default_factory=lambda: np.zeros(2))
    status: str = "not run"
    success: bool = False
    fallback: bool = False
    build_time_us: float = 0.0
    solve_time_us: float = 0.0
    iterations: int = -1
    pitch_reference: FloatArray = field(default_factory=lambda: np.zeros(0))
    inputs: FloatArray = field(default_factory=lambda: np.zeros((0, 10)))
    predicted: FloatArray | None = None
    rollout: tuple[StackedModel, float, FloatArray] | None = field(default=None, repr=False)

    @property
    def states(self) -> FloatArray:
        """Predicted stacked states (N, 20) ``[x_b, x_r, x_l]``."""
        if self.predicted is None:
            if self.rollout is None:
                return np.zeros((0, 20))
            self.predicted = _roll_out(*self.rollout, self.inputs)
        return self.predicted

    @property
    def body_states(self) -> FloatArray:
        """Predicted body trajectory (N, 8) ``[s_b, z_b, ψ, φ, ṡ_b, ż_b, ψ̇, φ̇]``."""
        return self.states[:, :8]

    @property
    def ground_forces(self) -> FloatArray:
        """Planned ground forces (N−1, 4) ``[f_r, f_l, n_r, n_l]`` in [N]."""
        return self.inputs[:, 6:10]


class DMDMPC:
    """Model predictive control by Dynamic Model Decomposition (Shen & Hong, Sec. III).

    Args:
        params: Robot parameters (the controller's model; limits and μ_s).
        config: MPC settings; defaults are the paper's Section IV.

    Example:
        >>> ctrl = DMDMPC()
        >>> x_ref = command_reference_horizon(0.0, 0.0, ctrl.config.horizon, 0.1)
        >>> tau = ctrl.step([0.05, 0.0, 0.0], [0.0, 0.0, 0.0], x_ref)
    """

    name = "dmd-mpc"

    def __init__(self, params: RobotParams | None = None, config: MPCConfig | None = None) -> None:
        self.params = params if params is not None else RobotParams()
        self.config = config if config is not None else MPCConfig()
        cfg = self.config
        solver_kind = solver_formulation(cfg.solver)
        formulation = cfg.formulation or solver_kind
        if formulation != solver_kind:
            raise ConfigError(
                f"solver {cfg.solver!r} solves the {solver_kind} formulation, but formulation "
                f"= {formulation!r}; choose a {formulation} solver or unset formulation"
            )
        self.formulation = formulation
        self.control_period = cfg.control_period
        self.model = StackedModel(self.params, cfg.sampling_period, cfg.couple_body_wheels)
        self.linearization = PitchLinearization(
            self.params.axle_to_com, cfg.linearization, cfg.linearization_radius,
            cfg.linearization_samples,
        )
        self.solver = build_solver(cfg.solver)
        self._elapsed = cfg.sampling_period * np.arange(cfg.horizon)
        p = self.params
        self._geometry = np.array([p.wheel_radius, p.wheel_distance, p.axle_to_com,
                                   p.body_inertia_yy, p.body_inertia_xx, p.body_inertia_zz,
                                   self.linearization.kappa])
        self._pitch_settings = pitch_settings(cfg, p)
        self._feedforward = FrictionFeedforward(p)
        self._buffers = {
            "state": np.zeros(STACKED_STATE_SIZE),
            "reference": np.zeros((cfg.horizon, 8)),
            "acceleration": np.zeros((COORDINATE_COUNT, STACKED_INPUT_SIZE)),
            "kinematics": np.zeros((self.model.relation_count, COORDINATE_COUNT)),
        }
        self.qp: CondensedQP | SparseQP
        if formulation == "condensed":
            self.qp = CondensedQP(self.model, self.params, cfg)
        else:
            self.qp = SparseQP(self.model, self.params, cfg)
            self.qp.update(self._tick(np.zeros(3), np.zeros(3), self._rest_reference(), None))
            qp = self.qp
            self.solver.setup(qp.P, qp.q, qp.A, qp.l, qp.u, qp.equality)
        self.reset()

    # --- bookkeeping ----------------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous plan and the counters."""
        self.last = MPCStep()
        self.failure_count = 0
        self.step_count = 0
        self._fallback = ShiftedPlan(self.config.sampling_period, self.config.control_period)

    @property
    def info(self) -> StepInfo:
        """The last tick's report, in the controller-protocol form."""
        last = self.last
        return StepInfo(status=last.status, success=last.success, fallback=last.fallback,
                        build_time_us=last.build_time_us, solve_time_us=last.solve_time_us)

    @property
    def last_pitch_reference(self) -> float:
        """The pitch reference (19) at k = 1 of the last tick, in [rad]."""
        ref = self.last.pitch_reference
        return float(ref[0]) if len(ref) else math.nan

    def _rest_reference(self) -> FloatArray:
        ref = np.zeros((self.config.horizon, 8))
        ref[:, Body.Z] = self.params.axle_to_com
        return ref

    # --- one tick ------------------------------------------------------------------------
    def _tick(self, q: FloatArray, dq: FloatArray, x_ref: FloatArray, yaw: float | None
              ) -> TickData:
        b = self._buffers
        phi_c, gain_z, gain_s = fill_tick(
            q, dq, 0.0 if yaw is None else yaw, yaw is not None, x_ref, self._geometry,
            self._pitch_settings, self._elapsed, self.model.acceleration_template,
            self.model.kinematics_template, b["state"], b["reference"], b["acceleration"],
            b["kinematics"],
        )
        return TickData(phi_c=phi_c, gain_z=gain_z, gain_s=gain_s, state=b["state"],
                        reference=b["reference"], acceleration=b["acceleration"],
                        kinematics=b["kinematics"])

    def step(self, q: ArrayLike, dq: ArrayLike, x_ref: ArrayLike, yaw: float | None = None
             ) -> FloatArray:
        """Solve one QP (24) and return the torques ``[τ_r, τ_l]`` in [N·m] to apply now.

        Conventions (docs/conventions.md; a real robot's raw readings are converted by
        :class:`twip.adapter.RobotAdapter`):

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
                ``config.pitch_reference`` is off.
            yaw: Measured yaw ψ in [rad]; default R/W (θ_r − θ_l) (4a).

        Raises:
            ShapeError: On wrong shapes or NaN/inf inputs.
            SolverError: In strict mode, when the QP fails.
        """
        start = time.perf_counter()
        # shapes here; NaN and inf are caught by the compiled tick preparation
        q = as_vector(q, 3, "q = [phi, theta_r, theta_l]", finite=False)
        dq = as_vector(dq, 3, "dq = [dphi, dtheta_r, dtheta_l]", finite=False)
        if not (isinstance(x_ref, np.ndarray) and x_ref.dtype == np.float64
                and x_ref.shape == (self.config.horizon, 8)):
            x_ref = check_body_reference(x_ref, self.config.horizon)
        yaw = as_yaw(yaw)
        tick = self._tick(q, dq, x_ref, yaw)
        if tick.phi_c != tick.phi_c:  # NaN: fill_tick found a NaN or inf in the inputs
            for value, name in ((q, "q"), (dq, "dq"), (x_ref, "x_ref"), (yaw, "yaw")):
                if value is not None and not np.all(np.isfinite(value)):
                    raise ShapeError(f"{name} holds NaN or inf: {value!r}")
        qp = self.qp
        qp.update(tick)
        if self.config.load_split != "free":  # beyond the paper: twip.mpc.load_split
            self._fix_load_split(q, dq)
        if isinstance(qp, SparseQP):
            self.solver.update(qp.q, qp.A.data, qp.l, qp.u)
        built = time.perf_counter()
        if isinstance(qp, CondensedQP):
            result = self.solver.solve(qp.H, qp.g, qp.C, qp.lower, qp.upper)
        else:
            result = self.solver.solve()
        solved = time.perf_counter()
        torque = self._accept(result, tick)
        self.last.build_time_us = (built - start) * 1e6
        self.last.solve_time_us = (solved - built) * 1e6
        self.step_count += 1
        return torque

    def _fix_load_split(self, q: FloatArray, dq: FloatArray) -> None:
        """Fix v_r − v_l over the horizon from the roll-moment balance (twip.mpc.load_split)."""
        p = self.params
        speed = 0.5 * p.wheel_radius * float(dq[1] + dq[2])
        yaw_rate = p.wheel_radius / p.wheel_distance * float(dq[1] - dq[2])
        split = compute_load_split(p, float(q[0]), speed, yaw_rate)
        qp = self.qp
        if isinstance(qp, CondensedQP):
            fix_condensed_load_split(qp.lower, qp.upper, qp.free_count, qp.steps, split)
        else:
            qp.fix_load_split(split)

    def _accept(self, result: QPResult, tick: TickData) -> FloatArray:
        qp = self.qp
        steps = self.config.horizon - 1
        record = MPCStep(status=result.status, success=result.success,
                         iterations=result.iterations,
                         pitch_reference=tick.reference[:, Body.PHI].copy())
        if result.success:
            inputs = qp.inputs(result.x)
            record.inputs = inputs
            if isinstance(qp, CondensedQP):
                record.rollout = (self.model, tick.phi_c, tick.state.copy())
            else:
                record.predicted = qp.states(result.x)
            plan = inputs[:, 4:6]
            self._fallback.store(plan)
            torque = plan[0].copy()
        else:
            self.failure_count += 1
            if self.config.strict:
                raise SolverError(
                    f"QP failed with status {result.status!r} at phi_c = {tick.phi_c:.4f} rad "
                    f"({self.config.solver}, {self.formulation})"
                )
            warnings.warn(f"DMD-MPC: QP failed ({result.status}); using the fallback torque",
                          RuntimeWarning, stacklevel=3)
            torque = self._fallback.next_torque()
            record.fallback = True
            record.inputs = np.full((steps, 10), np.nan)
            record.predicted = np.full((steps + 1, 20), np.nan)
        limit = self.params.max_torque
        np.clip(torque, -limit, limit, out=torque)
        record.torque = torque
        self.last = record
        return torque.copy()

    def control(self, observation: Observation, reference: ReferenceGenerator) -> FloatArray:
        """Controller protocol: sample the reference over the horizon and :meth:`step`."""
        check_control_inputs(observation, reference)
        times = np.asarray(observation.time + self._elapsed, dtype=np.float64)
        x_ref = reference.body_reference(times, observation.state)
        torque = self.step(observation.q, observation.dq, x_ref, yaw=observation.psi)
        if self.config.friction_feedforward:  # beyond the paper: twip.friction_compensation
            torque = self._feedforward.apply(torque, observation.dq)
        return torque


def _roll_out(model: StackedModel, phi_c: float, initial: FloatArray, inputs: FloatArray
              ) -> FloatArray:
    """Predicted stacked states (N, 20) from the measurement under ``inputs`` (9), (16)."""
    B = model.input_matrix(phi_c)
    states = np.empty((len(inputs) + 1, len(initial)))
    states[0] = initial
    for k, u in enumerate(inputs):
        states[k + 1] = model.A_d @ states[k] + B @ u + model.G_d
    return states
