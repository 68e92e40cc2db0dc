r"""The DMD-MPC as a user would write it first: QP (24) in cvxpy, rebuilt every tick.

Each tick prepares the frozen-pitch model and data exactly as
[`twip.mpc.DMDMPC`][twip.mpc.controller.DMDMPC]
does (this class inherits that part) and then builds a *new* cvxpy problem: new
variables, a new ``cp.Problem``, a fresh canonicalization and a cold solver, the cost
of a modelling layer with no parameters and no warm start. Two ways of writing it:

- ``model = "equations"`` (the default, what a user writes from the paper): a variable
  per subsystem and horizon (17), and a constraint per equation: the initial condition
  (20), the body and wheel dynamics (21) with the discrete matrices of (9), (16), the
  kinematics (22) in the configured form, the friction cone (23b) and the limits
  (23c–d); the cost (18) as sums of squares.
- ``model = "matrices"``: one variable and the matrices of
  [`twip.mpc.SparseQP`][twip.mpc.sparse.SparseQP],

    $$
    \min_z \tfrac12 z^\top P z + q^\top z \quad\text{s.t.}\quad
    A_{eq} z = b_{eq}, \;\; A_{up} z \le u_{up}, \;\; A_{lo} z \ge l_{lo},
    $$

  the same QP by construction, and about ten times cheaper to canonicalize.

Both give DMDMPC's torques (tested), so any difference is the solver's.

Timing ([`CvxpyStep`][twip.controllers.cvxpy_dmd.CvxpyStep]): *build* is the tick preparation, the
    problem construction
and cvxpy's compilation (``problem.compilation_time``, canonicalization to the
solver's form); *solve* is the time the solver reports
(``problem.solver_stats.solve_time``). The wall time of ``problem.solve()`` (the
compilation, the solver, the interface and the unpacking) is recorded as well.

cvxpy is an optional dependency: ``pip install "twip-mpc[cvxpy]"`` (or ``pip install cvxpy``).
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twip.exceptions import ConfigError, ParameterError, SolverError
from twip.mpc.config import MPCConfig
from twip.mpc.controller import DMDMPC, MPCStep
from twip.mpc.horizon import TickData
from twip.mpc.sparse import SparseQP
from twip.params import RobotParams
from twip.solvers import QPResult
from twip.tuning import mpc_defaults

FloatArray = NDArray[np.float64]

#: How the QP is written in cvxpy (see
#: [`CvxpyMPCConfig`][twip.controllers.cvxpy_dmd.CvxpyMPCConfig]).
CVXPY_MODELS: tuple[str, ...] = ("equations", "matrices")
#: The solvers cvxpy may dispatch the QP to: twip's sparse solver name -> cvxpy's name.
CVXPY_SOLVERS: dict[str, str] = {"clarabel": "CLARABEL", "osqp": "OSQP", "piqp": "PIQP"}


def _import_cvxpy() -> Any:
    try:
        return importlib.import_module("cvxpy")
    except ImportError as exc:
        raise SolverError(
            "controller 'dmd-mpc-cvxpy' needs cvxpy, which is not installed: "
            "pip install \"twip-mpc[cvxpy]\" (or pip install cvxpy)"
        ) from exc


@dataclass(frozen=True)
class CvxpyMPCConfig(MPCConfig):
    """Settings of `CvxpyDMDMPC`: those of `twip.mpc.MPCConfig` and a tolerance.

    Attributes:
        solver: The solver cvxpy dispatches the sparse QP to: ``"clarabel"`` (the
            default: an interior-point method, accurate without polishing),
            ``"osqp"`` (cvxpy's own default for QPs) or ``"piqp"``.
        tolerance: Tolerance handed to that solver: Clarabel's gap and feasibility
            tolerances, OSQP's and PIQP's absolute and relative ones (cvxpy has OSQP
            polish its solution). Tight by default so that the torques agree with
            DMDMPC's.
        model: ``"equations"`` (the default): the QP written as a user writes it from
            the paper, a cvxpy variable per subsystem and a constraint per equation
            (20)–(23); ``"matrices"``: one variable and the sparse form's matrices.
    """

    solver: str = "clarabel"
    tolerance: float = 1.0e-9
    model: str = "equations"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.solver not in CVXPY_SOLVERS:
            raise ParameterError("solver", self.solver,
                                 f"a solver cvxpy dispatches to: {', '.join(CVXPY_SOLVERS)}")
        if self.formulation not in (None, "sparse"):
            raise ParameterError("formulation", self.formulation,
                                 "'sparse' or unset: cvxpy is given the sparse form of (24)")
        if self.model not in CVXPY_MODELS:
            raise ParameterError("model", self.model, f"one of {', '.join(CVXPY_MODELS)}")
        value = self.tolerance
        if (isinstance(value, bool) or not isinstance(value, (int, float))
                or not math.isfinite(value) or value <= 0.0):
            raise ParameterError("tolerance", value, "a finite number > 0")
        object.__setattr__(self, "tolerance", float(value))

    def solver_options(self) -> dict[str, Any]:
        """Return the keyword arguments of ``problem.solve`` for `solver`."""
        tol = self.tolerance
        options: dict[str, Any] = {"solver": CVXPY_SOLVERS[self.solver]}
        if self.solver == "clarabel":
            options.update(tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol)
        elif self.solver == "osqp":
            options.update(eps_abs=tol, eps_rel=tol, max_iter=100000)  # cvxpy polishes
        else:
            options.update(eps_abs=tol, eps_rel=tol)
        return options


@dataclass
class CvxpyStep(MPCStep):
    """The record of the last tick of `CvxpyDMDMPC`: `MPCStep` and cvxpy's times.

    ``build_time_us`` is ``prepare_time_us + construction_time_us +
    compilation_time_us``; ``solve_time_us`` is ``solver_time_us``.

    Attributes:
        prepare_time_us: Tick preparation and the sparse QP's update in [µs].
        construction_time_us: New variable, expressions and ``cp.Problem`` in [µs].
        compilation_time_us: cvxpy's canonicalization (``problem.compilation_time``) in [µs].
        solve_call_time_us: Wall time of ``problem.solve()`` in [µs].
        solver_time_us: Time the solver reports (``solver_stats.solve_time``) in [µs];
            ``solve_call_time_us − compilation_time_us`` when it reports none.
    """

    prepare_time_us: float = 0.0
    construction_time_us: float = 0.0
    compilation_time_us: float = 0.0
    solve_call_time_us: float = 0.0
    solver_time_us: float = 0.0


class CvxpyDMDMPC(DMDMPC):
    """The DMD-MPC with QP (24) rebuilt in cvxpy every tick (name ``"dmd-mpc-cvxpy"``).

    Same ``step``/``control``/``info``/``last``/``reset`` interface, tick preparation,
    sparse QP and fallback policy as [`twip.mpc.DMDMPC`][twip.mpc.controller.DMDMPC]; only the solve
    differs.
    (The base class also sets up its own warm solver workspace, ``self.solver``, which
    this class does not use.)

    Args:
        params: Robot parameters.
        config: Settings; the DMD-MPC's defaults with cvxpy → Clarabel.

    Raises:
        SolverError: If cvxpy is not installed.
    """

    name = "dmd-mpc-cvxpy"

    def __init__(self, params: RobotParams | None = None,
                 config: CvxpyMPCConfig | None = None) -> None:
        self._cp = _import_cvxpy()
        # without a config: the robot's tuning (twip.tuning; the paper's on its robot)
        config = config if config is not None else CvxpyMPCConfig.from_dict(
            mpc_defaults(params if params is not None else RobotParams()))
        if not isinstance(config, CvxpyMPCConfig):
            raise ParameterError(
                "config", type(config).__name__,
                "a CvxpyMPCConfig (CvxpyMPCConfig.from_dict(mpc_config.to_dict()), with a "
                "solver cvxpy dispatches to)",
            )
        super().__init__(params, config)
        if not isinstance(self.qp, SparseQP):  # the base picks the form from the solver kind
            raise ConfigError(f"expected the sparse QP for solver {config.solver!r}, got "
                              f"{type(self.qp).__name__}")
        self.sparse: SparseQP = self.qp
        self.config: CvxpyMPCConfig = config
        self.solver_name = f"cvxpy-{config.solver}"
        self._options = config.solver_options()
        self.last = CvxpyStep()

    def build_problem(self) -> tuple[Any, Any]:
        """Return a new ``(problem, z)`` in cvxpy from the sparse QP's current matrices."""
        cp, qp = self._cp, self.sparse
        A, l, u = qp.A, qp.l, qp.u
        equality = qp.equality
        upper = ~equality & np.isfinite(u)
        lower = ~equality & np.isfinite(l)
        z = cp.Variable(qp.size)
        objective = 0.5 * cp.quad_form(z, cp.psd_wrap(qp.P)) + qp.q @ z
        constraints = [A[equality] @ z == u[equality]]
        if upper.any():
            constraints.append(A[upper] @ z <= u[upper])
        if lower.any():
            constraints.append(A[lower] @ z >= l[lower])
        return cp.Problem(cp.Minimize(objective), constraints), z

    def build_equations(self, tick: TickData) -> tuple[Any, Any]:
        """Return a new ``(problem, z)`` with QP (24) written equation by equation.

        ``z`` is an expression laid out like the sparse form's variables, so that the
        solution is read the same way.
        """
        cp, cfg, p = self._cp, self.config, self.params
        N, R, W = cfg.horizon, p.wheel_radius, p.wheel_distance
        A_b, B_b, G_b = self.model.body.discrete(tick.phi_c)  # (9)-(10) at φ_c
        wheel = self.model.wheel  # (16)
        x_b = cp.Variable((N, 8))  # (17)
        u_b = cp.Variable((N - 1, 6))
        x_r, x_l = cp.Variable((N, 6)), cp.Variable((N, 6))
        f, n = cp.Variable((N - 1, 2)), cp.Variable((N - 1, 2))
        measured = tick.state
        constraints = [x_b[0] == measured[:8], x_r[0] == measured[8:14],  # (20)
                       x_l[0] == measured[14:]]
        for k in range(N - 1):
            constraints.append(x_b[k + 1] == A_b @ x_b[k] + B_b @ u_b[k] + G_b)  # (21a)
            for j, x_j in ((0, x_r), (1, x_l)):  # u_j = [h_j, v_j, τ_j, f_j, n_j] (13)
                u_j = cp.hstack([u_b[k, j], u_b[k, 2 + j], u_b[k, 4 + j], f[k, j], n[k, j]])
                constraints.append(x_j[k + 1] == wheel.A_d @ x_j[k] + wheel.B_d @ u_j
                                   + wheel.G_d)  # (21b)
        a, b = tick.gain_z, tick.gain_s
        for k in range(1, N):  # (22), k = 2..N, in the configured form
            if cfg.kinematics_form == "velocity":
                constraints += [x_r[k, 4] == 0, x_l[k, 4] == 0,  # (22b)
                                x_r[k, 3] == R * x_r[k, 5], x_l[k, 3] == R * x_l[k, 5],  # (22d)
                                x_b[k, 6] == R / W * (x_r[k, 5] - x_l[k, 5]),  # (22f)
                                x_b[k, 5] == a * x_b[k, 7]]  # (22h)
                if cfg.couple_body_wheels:
                    constraints.append(x_b[k, 4] == R / 2 * (x_r[k, 5] + x_l[k, 5])
                                       + b * x_b[k, 7])  # (22j)
            else:
                yaw_offset = measured[2] - R / W * (measured[10] - measured[16])
                phi_c, L = tick.phi_c, p.axle_to_com
                constraints += [x_r[k, 1] == 0, x_l[k, 1] == 0,  # (22a)
                                x_r[k, 0] == R * x_r[k, 2], x_l[k, 0] == R * x_l[k, 2],  # (22c)
                                x_b[k, 2] == R / W * (x_r[k, 2] - x_l[k, 2]) + yaw_offset,
                                x_b[k, 1] == L * np.cos(phi_c) + a * (x_b[k, 3] - phi_c)]
                if cfg.couple_body_wheels:
                    constraints.append(x_b[k, 0] == R / 2 * (x_r[k, 2] + x_l[k, 2])
                                       + L * np.sin(phi_c) + b * (x_b[k, 3] - phi_c))  # (22i)
        if cfg.friction_cone:
            constraints.append(cp.abs(f) <= p.friction_coefficient * n)  # (23b)
        constraints += [u_b[:, 4:6] <= p.max_torque, u_b[:, 4:6] >= -p.max_torque]  # (23c)
        if cfg.motor_speed_limit:  # (23d), k = 2..N
            for x_j in (x_r, x_l):
                speed = x_j[1:, 5] - x_b[1:, 7]
                constraints += [speed <= p.max_motor_speed, speed >= -p.max_motor_speed]
        w = np.sqrt(np.asarray(cfg.state_weights))
        cost = cp.sum_squares(cp.multiply(x_b - tick.reference, w[None, :]))  # (18)
        cost += cfg.torque_weight * cp.sum_squares(u_b[:, 4:6])
        cost += cfg.load_split_weight * cp.sum_squares(u_b[:, 2] - u_b[:, 3])
        z = cp.hstack([cp.vec(cp.hstack([x_b, x_r, x_l]).T, order="F"),
                       cp.vec(cp.hstack([u_b, f, n]).T, order="F")])
        return cp.Problem(cp.Minimize(cost), constraints), z

    def update(self, q: FloatArray, dq: FloatArray, x_ref: FloatArray, yaw: float | None
               ) -> TickData | None:
        """Prepare the tick (and the sparse matrices for ``model = "matrices"``)."""
        tick = self._tick(q, dq, x_ref, yaw)
        if tick.phi_c != tick.phi_c:  # NaN or inf in the inputs
            return None
        if self.config.model == "matrices":
            self.sparse.update(tick)
        return tick

    def solve(self, tick: Any) -> QPResult:
        """Build a new cvxpy problem, solve it, and keep cvxpy's own times."""
        started = time.perf_counter()
        if self.config.model == "matrices":
            problem, z = self.build_problem()
        else:
            problem, z = self.build_equations(tick)
        constructed = time.perf_counter()
        self._times = {"construction": constructed - started, "compilation": 0.0,
                       "solve_call": 0.0, "solver": 0.0}
        try:
            problem.solve(**self._options)
            status = str(problem.status)
        except self._cp.error.SolverError as exc:
            status = f"solver error: {exc}"
        solved = time.perf_counter()
        success = status == self._cp.OPTIMAL and z.value is not None
        stats = problem.solver_stats
        iterations = getattr(stats, "num_iters", None) if stats is not None else None
        compilation = float(problem.compilation_time or 0.0)
        solve_call = solved - constructed
        reported = getattr(stats, "solve_time", None) if stats is not None else None
        solver_time = float(reported) if reported else max(solve_call - compilation, 0.0)
        self._times.update(compilation=compilation, solve_call=solve_call, solver=solver_time)
        return QPResult(
            x=np.asarray(z.value) if success else np.full(self.sparse.size, np.nan),
            success=success, status=status,
            iterations=int(iterations) if iterations is not None else -1,
        )

    def _with_times(self, record: MPCStep) -> CvxpyStep:
        return CvxpyStep(**{f.name: getattr(record, f.name) for f in dataclasses.fields(MPCStep)})

    def accept(self, result: QPResult, tick: Any
               ) -> tuple[FloatArray, FloatArray | None, CvxpyStep]:
        """As [`DMDMPC.accept`][twip.mpc.controller.DMDMPC.accept], with a `CvxpyStep` record."""
        torque, plan, record = super().accept(result, tick)
        return torque, plan, self._with_times(record)

    def failed_record(self, result: QPResult, tick: TickData | None) -> CvxpyStep:
        """As `DMDMPC.failed_record`, with a `CvxpyStep` record."""
        return self._with_times(super().failed_record(result, tick))

    def empty_record(self) -> CvxpyStep:
        """The record before the first tick."""
        return CvxpyStep()

    def step(self, q: ArrayLike, dq: ArrayLike, x_ref: ArrayLike, yaw: float | None = None
             ) -> FloatArray:
        """Build and solve QP (24) in cvxpy; return the torques ``[τ_r, τ_l]`` in [N·m].

        See [`twip.mpc.template.MPCTemplate.step`][twip.mpc.template.MPCTemplate.step]; the record
        splits cvxpy's times.
        """
        self._times = {"construction": 0.0, "compilation": 0.0, "solve_call": 0.0,
                       "solver": 0.0}
        torque = super().step(q, dq, x_ref, yaw)
        record, times = self.last, self._times
        record.prepare_time_us = record.build_time_us
        record.construction_time_us = times["construction"] * 1e6
        record.compilation_time_us = times["compilation"] * 1e6
        record.solve_call_time_us = times["solve_call"] * 1e6
        record.solver_time_us = times["solver"] * 1e6
        record.build_time_us = (record.prepare_time_us + record.construction_time_us
                                + record.compilation_time_us)
        record.solve_time_us = record.solver_time_us
        return torque


def build_cvxpy_dmd_mpc(params: RobotParams, settings: dict[str, Any]) -> CvxpyDMDMPC:
    """Controller-registry factory: a `CvxpyDMDMPC` from a settings dict.

    Raises:
        ConfigError: On an unknown key.
        ParameterError: On an invalid value.
        SolverError: If cvxpy is not installed.
    """
    return CvxpyDMDMPC(params, CvxpyMPCConfig.from_dict({**mpc_defaults(params), **settings}))


