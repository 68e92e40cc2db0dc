r"""The DMD-MPC as a user would write it first: QP (24) in cvxpy, rebuilt every tick.

Each tick prepares the frozen-pitch model and data exactly as :class:`twip.mpc.DMDMPC`
does (this class inherits that part), writes them into the sparse form
:class:`twip.mpc.SparseQP` (every variable of (17); its rows are the initial
condition (20), the dynamics (21), the kinematics (22), the friction cone (23b) and
the limits (23c–d)), and then builds a *new* cvxpy problem from that tick's matrices

.. math::
    \min_z \tfrac12 z^\top P z + q^\top z \quad\text{s.t.}\quad
    A_{eq} z = b_{eq}, \;\; A_{up} z \le u_{up}, \;\; A_{lo} z \ge l_{lo},

the rows of :math:`l \le Az \le u` split into equalities (:math:`l = u`) and the finite
sides of the inequalities (cvxpy should not be handed infinite bounds). New
``cp.Variable``, ``cp.Problem`` and a fresh canonicalization every tick, and a cold
solver: the cost of a modelling layer with no parameters and no warm start. Writing
the matrices rather than the equations one horizon step at a time makes the QP the
same as DMDMPC's by construction, so any difference in the torques is the solver's;
the equation-by-equation model costs more to canonicalize, so the build time here is
a lower bound on that baseline.

Timing (:class:`CvxpyStep`): *build* is the tick preparation, the problem construction
and cvxpy's compilation (``problem.compilation_time``, canonicalization to the
solver's form); *solve* is the time the solver reports
(``problem.solver_stats.solve_time``). The wall time of ``problem.solve()`` (the
compilation, the solver, the interface and the unpacking) is recorded as well.

cvxpy is an optional dependency: ``pip install "twip[bench]"`` (or ``pip install cvxpy``).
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

from twip.config_io import record_from_dict
from twip.exceptions import ConfigError, ParameterError, SolverError
from twip.mpc.config import CONTROLLER_TABLE, MPCConfig
from twip.mpc.controller import DMDMPC, MPCStep
from twip.mpc.sparse import SparseQP
from twip.params import RobotParams
from twip.solvers import QPResult
from twip.validation import controller_inputs

FloatArray = NDArray[np.float64]

#: The solvers cvxpy may dispatch the QP to: twip's sparse solver name -> cvxpy's name.
CVXPY_SOLVERS: dict[str, str] = {"clarabel": "CLARABEL", "osqp": "OSQP", "piqp": "PIQP"}


def _import_cvxpy() -> Any:
    try:
        return importlib.import_module("cvxpy")
    except ImportError as exc:
        raise SolverError(
            "controller 'dmd-mpc-cvxpy' needs cvxpy, which is not installed: "
            "pip install \"twip[bench]\" (or pip install cvxpy)"
        ) from exc


@dataclass(frozen=True)
class CvxpyMPCConfig(MPCConfig):
    """Settings of :class:`CvxpyDMDMPC`: those of :class:`twip.mpc.MPCConfig` and a tolerance.

    Attributes:
        solver: The solver cvxpy dispatches the sparse QP to: ``"clarabel"`` (the
            default: an interior-point method, accurate without polishing),
            ``"osqp"`` (cvxpy's own default for QPs) or ``"piqp"``.
        tolerance: Tolerance handed to that solver: Clarabel's gap and feasibility
            tolerances, OSQP's and PIQP's absolute and relative ones (cvxpy has OSQP
            polish its solution). Tight by default so that the torques agree with
            DMDMPC's.
    """

    solver: str = "clarabel"
    tolerance: float = 1.0e-9

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.solver not in CVXPY_SOLVERS:
            raise ParameterError("solver", self.solver,
                                 f"a solver cvxpy dispatches to: {', '.join(CVXPY_SOLVERS)}")
        if self.formulation not in (None, "sparse"):
            raise ParameterError("formulation", self.formulation,
                                 "'sparse' or unset: cvxpy is given the sparse form of (24)")
        value = self.tolerance
        if (isinstance(value, bool) or not isinstance(value, (int, float))
                or not math.isfinite(value) or value <= 0.0):
            raise ParameterError("tolerance", value, "a finite number > 0")
        object.__setattr__(self, "tolerance", float(value))

    def replace(self, **changes: Any) -> CvxpyMPCConfig:
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, mapping: dict[str, Any]) -> CvxpyMPCConfig:
        """Build settings from a dict; missing keys take the defaults."""
        return record_from_dict(cls, mapping, where=f"[{CONTROLLER_TABLE}]")

    def solver_options(self) -> dict[str, Any]:
        """Return the keyword arguments of ``problem.solve`` for :attr:`solver`."""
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
    """The record of the last tick of :class:`CvxpyDMDMPC`: :class:`MPCStep` and cvxpy's times.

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
    sparse QP and fallback policy as :class:`twip.mpc.DMDMPC`; only the solve differs.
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
        config = config if config is not None else CvxpyMPCConfig()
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

    def reset(self) -> None:
        """Forget the previous plan and the counters."""
        super().reset()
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

    def step(self, q: ArrayLike, dq: ArrayLike, x_ref: ArrayLike, yaw: float | None = None
             ) -> FloatArray:
        """Build and solve QP (24) in cvxpy; return the torques ``[τ_r, τ_l]`` in [N·m].

        Args:
            q: ``[φ, θ_r, θ_l]`` in [rad].
            dq: Their rates in [rad/s].
            x_ref: Body reference (N, 8) ``[s_b, z_b, ψ, φ, ṡ_b, ż_b, ψ̇, φ̇]`` for
                k = 1..N; its φ column is replaced by (19) unless
                ``config.pitch_reference`` is off.
            yaw: Measured yaw ψ in [rad]; default R/W (θ_r − θ_l) (4a).

        Raises:
            ShapeError: On wrong shapes or NaN/inf inputs.
            SolverError: In strict mode, when the QP fails.
        """
        start = time.perf_counter()
        q, dq, x_ref, yaw = controller_inputs(q, dq, x_ref, yaw, self.config.horizon)
        tick = self._tick(q, dq, x_ref, yaw)
        self.sparse.update(tick)
        prepared = time.perf_counter()
        problem, z = self.build_problem()
        constructed = time.perf_counter()
        try:
            problem.solve(**self._options)
            status = str(problem.status)
        except self._cp.error.SolverError as exc:
            status = f"solver error: {exc}"
        solved = time.perf_counter()
        success = status == self._cp.OPTIMAL and z.value is not None
        stats = problem.solver_stats
        iterations = getattr(stats, "num_iters", None) if stats is not None else None
        result = QPResult(
            x=np.asarray(z.value) if success else np.full(self.sparse.size, np.nan),
            success=success, status=status,
            iterations=int(iterations) if iterations is not None else -1,
        )
        compilation = float(problem.compilation_time or 0.0)
        solve_call = solved - constructed
        reported = getattr(stats, "solve_time", None) if stats is not None else None
        solver_time = float(reported) if reported else max(solve_call - compilation, 0.0)
        torque = self._accept(result, tick)
        record = CvxpyStep(
            **{f.name: getattr(self.last, f.name) for f in dataclasses.fields(MPCStep)},
            prepare_time_us=(prepared - start) * 1e6,
            construction_time_us=(constructed - prepared) * 1e6,
            compilation_time_us=compilation * 1e6,
            solve_call_time_us=solve_call * 1e6,
            solver_time_us=solver_time * 1e6,
        )
        record.build_time_us = (constructed - start + compilation) * 1e6
        record.solve_time_us = record.solver_time_us
        self.last = record
        self.step_count += 1
        return torque


def build_cvxpy_dmd_mpc(params: RobotParams, settings: dict[str, Any]) -> CvxpyDMDMPC:
    """Controller-registry factory: a :class:`CvxpyDMDMPC` from a settings dict.

    Raises:
        ConfigError: On an unknown key.
        ParameterError: On an invalid value.
        SolverError: If cvxpy is not installed.
    """
    return CvxpyDMDMPC(params, CvxpyMPCConfig.from_dict(settings))


