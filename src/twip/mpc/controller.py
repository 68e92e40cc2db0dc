r"""The paper's controller: Dynamic Model Decomposition MPC, one QP (24) per tick.

Each tick: the pitch φ_c is measured and frozen over the horizon; the body model (8)
is discretized exactly at φ_c (only the acceleration rows of $B_b$ change); the
OLQP gains a*, b* of (22g–j) are computed at φ_c; the body reference's pitch column
is replaced by (19); the QP (condensed or sparse, built once) is updated in place
and solved; the first planned torques $\tau^*[1]$ are applied.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twip._jit import ENABLED, announce_compilation
from twip.decomposition import (
    COORDINATE_COUNT,
    STACKED_INPUT_SIZE,
    STACKED_STATE_SIZE,
    VELOCITY_INDEX,
    StackedModel,
)
from twip.exceptions import ConfigError, ParameterError
from twip.friction_compensation import FrictionFeedforward
from twip.linearization import PitchLinearization
from twip.model import DQ_SLICE, Q_SLICE, State
from twip.mpc.condensed import CondensedQP
from twip.mpc.config import MPCConfig
from twip.mpc.daqp_c import DaqpCall, daqp_library
from twip.mpc.fused import (
    build_workspace,
    entry_point,
    snapshot_size,
    tick_condensed,
    tick_solve_condensed,
)
from twip.mpc.fused_observer import WRENCH_OFFSETS, balancing_lean, build_wrench
from twip.mpc.horizon import (
    BODY_LEAN,
    FEEDBACK_SLOW,
    LEAN_HANDED,
    TickData,
    feedback_lean_bound,
    fill_tick,
    pitch_settings,
)
from twip.mpc.load_split import compute_load_split, fix_condensed_load_split
from twip.mpc.reduced import ReducedQP
from twip.mpc.sparse import SparseQP
from twip.mpc.template import (
    _FLOAT64,
    _REFERENCE_STRIDES,
    _VECTOR_STRIDES,
    MPCTemplate,
    _clock,
)
from twip.params import RobotParams
from twip.references import Body, ReferenceGenerator
from twip.simulation import Observation
from twip.solvers import DAQP_STATUS, DaqpSolver, QPResult, build_solver, solver_formulation
from twip.tuning import mpc_defaults

FloatArray = NDArray[np.float64]
#: The shape of a full state (`twip.model.State`).
_STATE_SHAPE: tuple[int] = (9,)
#: A fused kernel's measured state on a tick without one (`DMDMPC.step`); never written.
_NO_STATE: FloatArray = np.full(9, np.nan)


@dataclass
class MPCStep:
    """The record of the last tick of [`DMDMPC`][twip.mpc.controller.DMDMPC].

    Attributes:
        torque: Applied torques ``[τ_r, τ_l]`` in [N·m].
        status: Solver status in words.
        success: Whether the QP was solved.
        fallback: Whether the torque came from the fallback policy.
        build_time_us: Time to update the QP in [µs] (tick data, matrices, vectors). On
            the compiled tick (the condensed form with DAQP, `DMDMPC.step`): the
            Python checks before the one compiled call.
        solve_time_us: Time in the solver in [µs]. On the compiled tick: the one compiled
            call (tick preparation, QP update, DAQP's solve and the clip).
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
    rollout: tuple[StackedModel, float, FloatArray, tuple[float, float]] | None = field(
        default_factory=lambda: None, repr=False)

    def __getattr__(self, name: str) -> object:
        # the condensed fast paths leave ``inputs`` to be computed when first read, from
        # the solution ξ and that tick's (N, ū): ū + ξ Nᵀ; the compiled tick leaves its
        # numbers in one snapshot array (tick_solve_condensed) and these fields to be read
        # from it when first read
        values = self.__dict__
        if "_snapshot" in values and name in ("inputs", "pitch_reference", "rollout"):
            self._unpack_snapshot(name)
            return values[name]
        if name == "inputs" and "_source" in values:
            x, N, u_bar = values["_source"]
            inputs = u_bar + x.reshape(len(u_bar), N.shape[1]) @ N.T
            values["inputs"] = inputs
            return inputs
        raise AttributeError(name)

    def _unpack_snapshot(self, name: str) -> None:
        values = self.__dict__
        snapshot, shapes, model, phi_c, disturbance = values["_snapshot"]
        n, (rows, free), (steps, inputs), states, horizon = shapes
        if name == "pitch_reference":  # the last block, read every tick by a logging loop
            values[name] = snapshot[len(snapshot) - horizon :]
            return
        del values["_snapshot"]
        at = 0
        x = snapshot[at : at + n]
        at += n
        N = snapshot[at : at + rows * free].reshape(rows, free)
        at += rows * free
        u_bar = snapshot[at : at + steps * inputs].reshape(steps, inputs)
        at += steps * inputs
        state = snapshot[at : at + states]
        at += states
        values["pitch_reference"] = snapshot[at : at + horizon]
        values["rollout"] = (model, phi_c, state, disturbance)
        values["inputs"] = u_bar + x.reshape(steps, free) @ N.T

    @classmethod
    def compiled(cls, exitflag: int, iterations: int, snapshot: tuple[Any, ...],
                 torque: FloatArray, build_time_us: float, solve_time_us: float) -> MPCStep:
        """A compiled tick's record; its plan and references read from the snapshot later.

        Args:
            exitflag: DAQP's exit flag (1 or 2).
            iterations: DAQP's iterations.
            snapshot: (array, shapes, model, φ_c, disturbance): the array that
                `twip.mpc.fused.tick_solve_condensed` wrote, the shapes of its blocks
                ``(n, (10, n_f), (N−1, 10), 20, N)``, and the rollout's model, φ_c in
                [rad] and assumed disturbance (s̈_b, φ̈) (`constant_term`).
            torque: The applied torques (2,) in [N·m] (the record keeps this array).
            build_time_us: The tick's build time in [µs].
            solve_time_us: The compiled call's time in [µs].
        """
        record = object.__new__(cls)
        record.__dict__ = {
            "torque": torque, "status": DAQP_STATUS[exitflag], "success": True,
            "fallback": False, "build_time_us": build_time_us, "solve_time_us": solve_time_us,
            "iterations": iterations, "predicted": None, "_snapshot": snapshot}
        return record

    @classmethod
    def solved(cls, status: str, iterations: int, pitch_reference: FloatArray,
               source: tuple[FloatArray, FloatArray, FloatArray],
               rollout: tuple[StackedModel, float, FloatArray, tuple[float, float]]
               ) -> MPCStep:
        """A successful condensed tick's record, its inputs computed when first read."""
        record = object.__new__(cls)
        record.__dict__.update(
            torque=None, status=status, success=True, fallback=False, build_time_us=0.0,
            solve_time_us=0.0, iterations=iterations, pitch_reference=pitch_reference,
            predicted=None, rollout=rollout, _source=source)
        return record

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


class DMDMPC(MPCTemplate):
    """Model predictive control by Dynamic Model Decomposition (Shen & Hong, Sec. III).

    The tick's skeleton (validation, timing, fallback) is
    [`twip.mpc.template.MPCTemplate`][twip.mpc.template.MPCTemplate];
    this class supplies the tick preparation and QP update
    ([`update`][twip.mpc.controller.DMDMPC.update]) and the solve.

    Args:
        params: Robot parameters (the controller's model; limits and μ_s).
        config: MPC settings; defaults are the paper's Section IV.

    Examples:
        >>> ctrl = DMDMPC()
        >>> x_ref = command_reference_horizon(0.0, 0.0, ctrl.config.horizon, 0.1)
        >>> tau = ctrl.step([0.05, 0.0, 0.0], [0.0, 0.0, 0.0], x_ref)
    """

    name = "dmd-mpc"

    def __init__(self, params: RobotParams | None = None, config: MPCConfig | None = None) -> None:
        self.params = params if params is not None else RobotParams()
        # without a config: the robot's tuning (twip.tuning; the paper's values on the
        # paper's robot, bit for bit)
        self.config = config if config is not None else MPCConfig.from_dict(
            mpc_defaults(self.params))
        cfg = self.config
        # before anything compiles: the tick (the fallback announces its own kernel)
        announce_compilation(tick_condensed if solver_formulation(cfg.solver) == "condensed"
                             else fill_tick)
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
        # CondensedQP or SparseQP, by self._condensed (Any: the two have different members)
        self.qp: Any
        if formulation == "condensed":
            self.qp = CondensedQP(self.model, self.params, cfg)
        else:
            self.qp = SparseQP(self.model, self.params, cfg)
            self.qp.update(self._tick(np.zeros(3), np.zeros(3), self._rest_reference(), None))
            qp = self.qp
            self.solver.setup(qp.P, qp.q, qp.A, qp.l, qp.u, qp.equality)
        self._condensed = isinstance(self.qp, CondensedQP)
        self.solution_size = self.qp.size
        self._sense = np.zeros(len(self.qp.lower) if self._condensed else 0, dtype=np.int32)
        p = self.params
        # the assumed wrench, as twip.mpc.fused_observer.WRENCH_BLOCKS (set_disturbance); a
        # block of the condensed form's workspace (build_workspace)
        self._wrench = build_wrench(p.body_mass, p.body_inertia_yy, p.gravity, p.wheel_radius,
                                    p.axle_to_com, cfg.disturbance_lean, self.model.gravity)
        self._workspace: Any = build_workspace(self) if self._condensed else None
        #: The assumed wrench's accelerations (s̈_b [m/s²], φ̈ [rad/s²]) for the rollout.
        self._disturbance_acc = (0.0, 0.0)
        self._fused_tick: Any = None
        self._reduced = self._build_reduced()
        self._daqp_call = self._build_daqp_call()
        #: The solver the compiled call was built over: a solver put in its place later
        #: (a wrapper, another solver) ticks through the template instead.
        self._compiled_solver = self.solver
        #: Whether `control` may call the compiled tick directly (not when a subclass
        #: overrides `step`).
        self._compiled_control = self._daqp_call is not None and type(self).step is DMDMPC.step
        self._reference_shape = (cfg.horizon, 8)
        self.reset()

    def _build_reduced(self) -> ReducedQP | None:
        """The reduced QP (`twip.mpc.reduced`) of the condensed form solved by DAQP, else None.

        None also with numba off (plain numpy, e.g. a first run on a cold cache): there
        the reduction's loops cost more than they save, and the full QP goes to DAQP.
        """
        if not (ENABLED and self._condensed and type(self.solver) is DaqpSolver):
            return None
        qp = self.qp
        friction_rows = 4 * qp.steps if self.config.friction_cone else 0
        return ReducedQP(qp.size, qp.free_count, qp.C.shape[0], friction_rows,
                         self.solver.primal_tol, daqp_library())

    def _build_daqp_call(self) -> DaqpCall | None:
        """DAQP's C call over the workspace, when the compiled tick applies (else None).

        It applies to the condensed form solved by DAQP whose wheel exports its C API,
        with numba on; every other configuration ticks through
        `MPCTemplate.step`.
        """
        solver = self.solver
        if not (self._condensed and type(solver) is DaqpSolver and ENABLED):
            return None
        library = daqp_library()
        if library is None or self._reduced is None or self._reduced.call is None:
            return None
        qp, v = self.qp, self._workspace.views
        call = DaqpCall(qp.H, qp.g, qp.C, v["daqp_upper"], v["daqp_lower"], self._sense,
                        solver.primal_tol, library)
        layout = self._workspace.layout
        self._snapshot_size = snapshot_size(layout)
        self._snapshot_shapes = (qp.size, qp.N.shape, qp.u_bar.shape, STACKED_STATE_SIZE,
                                 self.config.horizon)
        announce_compilation(tick_solve_condensed)
        self._reduced_data, self._reduced_plan = self._reduced.data, self._reduced.plan
        rest = np.zeros(3)
        self._tick_example = (
            rest, rest, 0.0, True, self._rest_reference(), self._workspace.data, layout,
            VELOCITY_INDEX, self._sense, call.function, call.structs, call.result, call.x,
            np.empty(self._snapshot_size), self.params.max_torque, self._reduced.data,
            self._reduced.plan)
        self._tick_solve = entry_point(tick_solve_condensed, *self._tick_example)
        # the arguments of every tick between x_ref and the snapshot, and after it
        self._tick_arguments = (self._tick_example[5:13], self._tick_example[14:])
        return call

    @property
    def compiled_tick(self) -> bool:
        """Whether `step` runs the tick in one compiled call (else through the template)."""
        return self._daqp_call is not None and self.solver is self._compiled_solver

    def fuse_tick(self, kernel: Any, data: Any) -> bool:
        """Run ``kernel`` in place of the tick's compiled call, with arguments of its own.

        ``kernel(data, state, <the arguments of tick_solve_condensed>)`` must return what
        `twip.mpc.fused.tick_solve_condensed` returns, after that tick's work, then the
        assumed wrench's accelerations (s̈_b [m/s²], φ̈ [rad/s²]); it may set the wrench
        (the workspace's ``wrench`` block, `twip.mpc.fused_observer.WRENCH_BLOCKS`) as
        `set_disturbance` does (`twip.mpc.fused_observer.write_wrench`). The
        offset-free design fuses its observer so
        (`twip.mpc.fused_observer.tick_solve_offset_free`). ``state`` is the tick's
        measured full state (9,) from `compiled_control`, NaN when the tick came through
        `step`, which has none.

        Returns:
            Whether the kernel is in place: False (and nothing changed) when this
            controller has no compiled tick.
        """
        if self._daqp_call is None:
            return False
        announce_compilation(kernel)
        self._tick_solve = entry_point(kernel, data, _NO_STATE, *self._tick_example)
        self._fused_tick = data
        return True

    @property
    def last_pitch_reference(self) -> float:
        """The pitch reference (19) at k = 1 of the last tick, in [rad].

        A compiled tick's record still holds its snapshot: the number is read from there
        (the first entry of its last block) without unpacking the record.
        """
        packed = self.last.__dict__.get("_snapshot")
        if packed is None:
            return super().last_pitch_reference
        snapshot = packed[0]
        return float(snapshot[len(snapshot) - self.config.horizon])

    @property
    def disturbance(self) -> tuple[float, float]:
        """The assumed constant external wrench (force [N], torque [N·m]) on the body."""
        w, at = self._wrench, WRENCH_OFFSETS["force"]
        return float(w[at]), float(w[at + 1])

    def step(self, q: ArrayLike, dq: ArrayLike, x_ref: ArrayLike, yaw: float | None = None
             ) -> FloatArray:
        """Solve this tick's QP and return the torques ``[τ_r, τ_l]`` in [N·m] to apply now.

        As `MPCTemplate.step` (the conventions, arguments and errors are there). The
        condensed form with DAQP runs the tick in one compiled call
        (`twip.mpc.fused.tick_solve_condensed`: preparation, QP update, DAQP's C
        solve and the clip) and builds its record only when read; a tick that gives no
        usable plan (a non-finite input, a failed solve) is run again through
        `MPCTemplate.step`, whose fallback and strict-mode rules then apply.
        """
        if self._daqp_call is None or self.solver is not self._compiled_solver:
            return super().step(q, dq, x_ref, yaw)
        start = _clock()
        q, dq, x_ref, yaw = self.check_compiled_inputs(q, dq, x_ref, yaw)
        return self._compiled_step(q, dq, x_ref, yaw, start)

    def _compiled_step(self, q: FloatArray, dq: FloatArray, x_ref: FloatArray,
                       yaw: float | None, start: float, state: FloatArray | None = None
                       ) -> FloatArray:
        """The compiled tick of `step` on checked, C-contiguous arguments.

        ``start`` is the tick's start on the template's clock in [s] (its build time
        runs from there to the compiled call); ``state`` the measured full state (9,)
        when known (`compiled_control`), which a fused kernel is handed.
        """
        if self.config.load_split != "free":  # beyond the paper: twip.mpc.load_split
            self._fix_load_split(q, dq)
        snapshot = np.empty(self._snapshot_size)
        middle, last = self._tick_arguments
        yaw_value, use_yaw = (0.0, False) if yaw is None else (yaw, True)
        fused = self._fused_tick
        pitch = self._pitch_settings  # (19)'s slow parts advance once a tick (a re-run below
        slow = (pitch[FEEDBACK_SLOW], pitch[LEAN_HANDED], pitch[BODY_LEAN])  # from these)
        built = _clock()
        if fused is None:
            status, phi_c, exitflag, iterations, tau_r, tau_l = self._tick_solve(
                q, dq, yaw_value, use_yaw, x_ref, *middle, snapshot, *last)
        else:  # a kernel fused in (fuse_tick): its data first; it may set the wrench
            status, phi_c, exitflag, iterations, tau_r, tau_l, acc_s, acc_phi = (
                self._tick_solve(fused, _NO_STATE if state is None else state, q, dq,
                                 yaw_value, use_yaw, x_ref, *middle, snapshot, *last))
            self._disturbance_acc = (acc_s, acc_phi)
        solved = _clock()
        if status != 0:  # the template's rules for a tick without a plan
            pitch[FEEDBACK_SLOW], pitch[LEAN_HANDED], pitch[BODY_LEAN] = slow
            return super().step(q, dq, x_ref, yaw)
        torque = np.array((tau_r, tau_l))
        record = MPCStep.compiled(exitflag, iterations, (
            snapshot, self._snapshot_shapes, self.model, phi_c, self._disturbance_acc),
            torque, (built - start) * 1e6, (solved - built) * 1e6)
        policy = self.fallback_policy
        if policy.needs_plan:
            policy.store(record.inputs[:, 4:6])
        self.last = record
        self._applied = torque
        self.step_count += 1
        return torque.copy()

    def set_disturbance(self, force: float, torque: float) -> None:
        r"""Assume a constant external wrench on the body over the whole horizon.

        It enters the body's constant acceleration term, in the condensed and the sparse
        form alike, from the next tick on (and stays until set again):

        $$
        \ddot s_b \mathrel{+}= F / m_b, \qquad \ddot\phi \mathrel{+}= T / I_{yy}.
        $$

        With ``config.disturbance_lean`` (the default) the pitch reference (19) also gains
        the lean that balances this wrench at rest
        ([`equilibrium_lean`][twip.mpc.controller.equilibrium_lean]), so that the
        robot leans against a known push where it stands, and from then on the feedback
        part of (19) is bounded around that lean by ``config.feedback_lean_limit``
        ([`fill_body_reference`][twip.mpc.horizon.fill_body_reference]); a controller
        never given a wrench keeps (19) unbounded, as printed.

        Args:
            force: Horizontal force F on the body along the heading in [N], forward +.
            torque: Pitch torque T on the body about the axle in [N·m], + leans forward
                (it enters (6d), the body's rotation, as T / I_yy; a force acting at
                height h above the axle also gives a torque F (h − L) cos φ about the CoM).

        Raises:
            ParameterError: If a value is not a finite number.
        """
        values = []
        for name, value in (("force", force), ("torque", torque)):
            if type(value) is not float and (  # a float needs only the finiteness check
                    isinstance(value, bool) or not isinstance(value, (int, float, np.floating))):
                raise ParameterError(name, value, "a finite number")
            if not math.isfinite(value):
                raise ParameterError(name, value, "a finite number")
            values.append(float(value))
        p = self.params
        self._pitch_settings[5] = (equilibrium_lean(p, values[0], values[1])
                                   if self.config.disturbance_lean else 0.0)
        if self.config.disturbance_lean:  # the feedback of (19) is bounded around that lean
            self._pitch_settings[6] = feedback_lean_bound(self.config)
        acc_s, acc_phi = values[0] / p.body_mass, values[1] / p.body_inertia_yy
        self.qp.set_disturbance(acc_s, acc_phi)
        # the rollout's constant term follows from these when a record's states are read
        w = self._wrench
        w[WRENCH_OFFSETS["force"]], w[WRENCH_OFFSETS["torque"]] = values
        at = WRENCH_OFFSETS["acceleration"]
        w[at], w[at + 1] = acc_s, acc_phi
        self._disturbance_acc = (acc_s, acc_phi)

    # --- bookkeeping ----------------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous plan, the counters, (19)'s slow parts and the body lean φ̄."""
        super().reset()
        pitch = self._pitch_settings
        pitch[FEEDBACK_SLOW] = pitch[LEAN_HANDED] = pitch[BODY_LEAN] = 0.0

    def empty_record(self) -> MPCStep:
        """The record before the first tick."""
        return MPCStep()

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

    def update(self, q: FloatArray, dq: FloatArray, x_ref: FloatArray, yaw: float | None
               ) -> TickData | float | None:
        """Prepare the tick (4), (12), (19), (22) and update the QP in place.

        The condensed form does it in one compiled call
        ([`twip.mpc.fused.tick_condensed`][twip.mpc.fused.tick_condensed])
        and returns φ_c; the sparse form returns the [`TickData`][twip.mpc.horizon.TickData]. None
        when an input
        is not finite (the compiled preparation checks).

        Raises:
            ParameterError: If the kinematics cannot be solved at this φ_c.
        """
        if self.config.load_split != "free":  # beyond the paper: twip.mpc.load_split
            self._fix_load_split(q, dq)
        if self._condensed:
            W = self._workspace
            status, phi_c = tick_condensed(q, dq, 0.0 if yaw is None else yaw, yaw is not None,
                                           x_ref, W.data, W.layout, VELOCITY_INDEX,
                                           self._sense)
            if status == 0:
                return phi_c
            if status == 1:
                return None
            raise ParameterError("phi_c", phi_c, "a pitch where the kinematics can be solved")
        tick = self._tick(q, dq, x_ref, yaw)
        if tick.phi_c != tick.phi_c:  # NaN: fill_tick found a NaN or inf in the inputs
            return None
        qp = self.qp
        qp.update(tick)
        if self.config.load_split != "free":
            qp.fix_load_split(self._load_split)
        self.solver.update(qp.q, qp.A.data, qp.l, qp.u)
        return tick

    def solve(self, tick: TickData | float) -> QPResult:
        """Solve the updated QP (24)."""
        qp = self.qp
        if self._condensed:
            solver = self.solver
            if type(solver) is DaqpSolver:
                v = self._workspace.views
                if self._reduced is not None:  # the reduced QP first (twip.mpc.reduced)
                    return self._reduced.solve_with(solver, qp.H, qp.g, qp.C, v["daqp_upper"],
                                                    v["daqp_lower"], self._sense)
                return solver.solve_finite(qp.H, qp.g, qp.C, v["daqp_upper"], v["daqp_lower"],
                                           self._sense)
            return solver.solve(qp.H, qp.g, qp.C, qp.lower, qp.upper)
        return self.solver.solve()

    def accept(self, result: QPResult, tick: TickData | float
               ) -> tuple[FloatArray, FloatArray | None, MPCStep]:
        """Return the first planned torques, the torque plan and the tick's record.

        The condensed form's plan is None (the record computes it when read): its first
        torques are ξ's first two entries.
        """
        qp = self.qp
        x = result.x
        if not isinstance(tick, TickData):  # the condensed form: the tick is φ_c
            b = self._buffers
            record = MPCStep.solved(
                result.status, result.iterations, b["reference"][:, Body.PHI].copy(),
                (x, qp.N.copy(), qp.u_bar.copy()),
                (self.model, float(tick), b["state"].copy(), self._disturbance_acc))
            return x[:2].copy(), None, record
        record = MPCStep(status=result.status, success=True, iterations=result.iterations,
                         pitch_reference=tick.reference[:, Body.PHI].copy())
        inputs = qp.inputs(x)
        record.inputs = inputs
        record.predicted = qp.states(x)
        plan = inputs[:, 4:6]
        return plan[0].copy(), plan, record

    def failed_record(self, result: QPResult, tick: TickData | None) -> MPCStep:
        """The record of a tick without a plan: NaN inputs and states."""
        steps = self.config.horizon - 1
        if tick is None:
            pitch_reference = np.full(steps + 1, np.nan)
        elif isinstance(tick, TickData):
            pitch_reference = tick.reference[:, Body.PHI].copy()
        else:
            pitch_reference = self._buffers["reference"][:, Body.PHI].copy()
        return MPCStep(
            status=result.status, success=False, iterations=result.iterations,
            pitch_reference=pitch_reference,
            inputs=np.full((steps, 10), np.nan), predicted=np.full((steps + 1, 20), np.nan),
        )


    def _fix_load_split(self, q: FloatArray, dq: FloatArray) -> None:
        """Fix v_r − v_l over the horizon from the roll-moment balance (twip.mpc.load_split).

        The condensed form fixes it through the split variable's simple bounds (lb = ub,
        before the compiled tick, which passes equal bounds to DAQP as an equality); the
        sparse form through its split rows, after its update.
        """
        p = self.params
        speed = 0.5 * p.wheel_radius * float(dq[1] + dq[2])
        yaw_rate = p.wheel_radius / p.wheel_distance * float(dq[1] - dq[2])
        self._load_split = compute_load_split(p, float(q[0]), speed, yaw_rate)
        qp = self.qp
        if isinstance(qp, CondensedQP):
            fix_condensed_load_split(qp.lower, qp.upper, qp.free_count, qp.steps,
                                     self._load_split)

    def compiled_control(self, observation: Observation, reference: ReferenceGenerator
                         ) -> FloatArray | None:
        """`control`'s compiled tick on a plant's own observation; None for anything else.

        A plant's own observation: its state a C-contiguous float64 (9,) array, its time
        a finite float; with a reference that has a ``body_reference`` method and this
        controller's compiled tick in place, the checks of the template's ``control`` and
        ``step`` hold by these types (``q`` and ``dq`` are views of the state). The body
        reference is ``body_reference(times, state)`` at the horizon's times; one of
        another layout than the C-contiguous (N, 8) float64 array gets the template's
        full checks. A fused kernel (`fuse_tick`) is handed the state as the tick's
        measured full state. Returns the torques (with the friction feedforward), or
        None (nothing done) where the observation or reference is not of that kind.
        """
        if type(observation) is not Observation:
            return None
        state, time = observation.state, observation.time
        if not (type(state) is np.ndarray and type(time) is float and time - time == 0.0
                and state.dtype is _FLOAT64 and state.shape == _STATE_SHAPE
                and state.strides == _VECTOR_STRIDES and self._compiled_control
                and self.solver is self._compiled_solver
                and callable(body_reference := getattr(reference, "body_reference", None))):
            return None
        start = _clock()
        x_ref = body_reference(self._elapsed + time, state)
        q, dq = state[Q_SLICE], state[DQ_SLICE]
        yaw: float | None = float(state[State.PSI])
        if not (type(x_ref) is np.ndarray and x_ref.dtype is _FLOAT64
                and x_ref.shape == self._reference_shape and x_ref.strides == _REFERENCE_STRIDES):
            q, dq, x_ref, yaw = self.check_compiled_inputs(q, dq, x_ref, yaw)
        torque = self._compiled_step(q, dq, x_ref, yaw, start, state)
        if self.config.friction_feedforward:
            torque = self._feedforward.apply(torque, state[DQ_SLICE])
        return torque

    def control(self, observation: Observation, reference: ReferenceGenerator) -> FloatArray:
        """Controller protocol: `MPCTemplate.control`, then the friction feedforward.

        With ``config.friction_feedforward`` the torques gain the feedforward that cancels
        the known motor friction and rolling resistance (beyond the paper;
        [`twip.friction_compensation`][twip.friction_compensation]), clipped to ±τ_max again.
        A plant's own observation runs the compiled tick directly (`compiled_control`).
        """
        torque = self.compiled_control(observation, reference)
        if torque is not None:
            return torque
        torque = super().control(observation, reference)
        if self.config.friction_feedforward:
            torque = self._feedforward.apply(torque, observation.dq)
        return torque


def equilibrium_lean(params: RobotParams, force: float, torque: float) -> float:
    r"""Return the pitch at which the robot stands still under a constant wrench, in [rad].

    The force F acts at the body CoM along the heading (forward +, in [N]) and the
    torque T on the body about the axle (+ leans forward, in [N·m]), as in
    [`DMDMPC.set_disturbance`][twip.mpc.controller.DMDMPC.set_disturbance]. At rest the moments
    about the wheels' contact line
    balance (the wheels' weight and the ground force act on that line, the motor
    torques are internal):

    $$
    m_b g L \sin\phi + F (R + L\cos\phi) + T = 0 ,
    $$

    solved as $r \sin(\phi + \alpha) = -(F R + T)$ with
    $r = L\sqrt{(m_b g)^2 + F^2}$, $\alpha = \operatorname{atan2}(F, m_b g)$.
    Where no lean balances the wrench (|F R + T| > r) the lean of largest balancing
    moment is returned (±π/2 − α).
    """
    p = params  # the formula is twip.mpc.fused_observer.balancing_lean's, compiled
    return float(balancing_lean(p.body_mass * p.gravity, p.axle_to_com, p.wheel_radius,
                                float(force), float(torque)))


def constant_term(model: StackedModel, acc_s: float, acc_phi: float) -> FloatArray:
    """The discrete constant term G_d (20,) of gravity and an assumed disturbance.

    Args:
        model: The stacked model.
        acc_s: The disturbance's s̈_b in [m/s²] (`DMDMPC.set_disturbance`).
        acc_phi: Its φ̈ in [rad/s²].
    """
    if acc_s == 0.0 and acc_phi == 0.0:
        return model.G_d
    body = model.body
    G = body.G.copy()
    G[Body.DS] += acc_s
    G[Body.DPHI] += acc_phi
    G_d = model.G_d.copy()
    G_d[: len(G)] = body.gamma @ G
    return G_d


def _roll_out(model: StackedModel, phi_c: float, initial: FloatArray,
              disturbance: tuple[float, float], inputs: FloatArray) -> FloatArray:
    """Predicted stacked states (N, 20) from the measurement under ``inputs`` (9), (16).

    ``disturbance`` is the assumed disturbance's (s̈_b, φ̈) of `constant_term`.
    """
    G_d = constant_term(model, *disturbance)
    B = model.input_matrix(phi_c)
    states = np.empty((len(inputs) + 1, len(initial)))
    states[0] = initial
    for k, u in enumerate(inputs):
        states[k + 1] = model.A_d @ states[k] + B @ u + G_d
    return states
