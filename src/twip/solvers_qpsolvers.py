r"""Any QP solver qpsolvers knows, by name: ``solver = "qpsolvers:NAME"``.

[qpsolvers](https://qpsolvers.github.io/qpsolvers/) reaches 20+ QP solvers through one
``solve_problem`` call. This adapter solves the condensed QP of
[`twip.solvers`][twip.solvers]

$$
\min_x \tfrac12 x^\top H x + g^\top x \quad \text{s.t.} \quad
lb \le x \le ub, \; c_l \le C x \le c_u
$$

with any of them, in qpsolvers' form (min ½ xᵀPx + qᵀx s.t. Gx ≤ h, Ax = b,
lb ≤ x ≤ ub): the rows of C with c_l = c_u become equalities, the others one row of G
per finite side. It is the general path, for trying a solver; the hot loop's direct DAQP
path ([`DaqpSolver`][twip.solvers.DaqpSolver]) stays the fast one (each tick here builds
a ``qpsolvers.Problem``, and sparse solvers get their matrices converted).

Each solver runs with qpsolvers' defaults for it, so its accuracy is that solver's. On
the DMD-MPC's QPs (tests/test_solvers_qpsolvers.py), relative to the largest entry of
DAQP's solution: quadprog agrees to 1e-13, Clarabel, PIQP and HiGHS to 1e-7, SCS to
1e-4, OSQP (ADMM, no polishing) to 1e-2.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from twip.exceptions import ConfigError
from twip.solvers import BIG, QPResult, _require

FloatArray = NDArray[np.float64]

#: The prefix of a qpsolvers solver name: ``"qpsolvers:osqp"``.
QPSOLVERS_PREFIX: str = "qpsolvers:"


def _qpsolvers() -> Any:
    return _require("qpsolvers", "solvers")  # SolverError naming the extra if missing


def qpsolvers_names() -> tuple[str, ...]:
    """Return the solvers qpsolvers can run here (their packages installed), sorted.

    Raises:
        SolverError: If qpsolvers is not installed (the message names the extra).
    """
    return tuple(sorted(_qpsolvers().available_solvers))


def check_qpsolvers_name(name: str) -> str:
    """Return the qpsolvers solver of ``"qpsolvers:NAME"``, or raise ConfigError.

    Args:
        name: The full name, e.g. ``"qpsolvers:osqp"``.

    Raises:
        ConfigError: If NAME is empty or not a solver qpsolvers has here; the message
            lists the ones it has.
        SolverError: If qpsolvers is not installed.
    """
    inner = name[len(QPSOLVERS_PREFIX):] if name.startswith(QPSOLVERS_PREFIX) else name
    names = qpsolvers_names()
    if inner not in names:
        raise ConfigError(
            f"qpsolvers has no solver {inner!r} here; expected "
            f"qpsolvers:NAME with NAME one of {', '.join(names)} (the solvers whose package "
            "is installed; see qpsolvers' documentation for the others)"
        )
    return inner


def solver_formulation(name: str) -> str:
    """Return ``"condensed"``, the form every qpsolvers solver takes here, for a valid name.

    Raises:
        ConfigError: If NAME is not a solver qpsolvers has here.
        SolverError: If qpsolvers is not installed.
    """
    check_qpsolvers_name(name)
    return "condensed"


def build_solver(name: str, **settings: Any) -> QpsolversSolver:
    """Return a [`QpsolversSolver`][twip.solvers_qpsolvers.QpsolversSolver] for ``name``."""
    return QpsolversSolver(name, **settings)


class QpsolversSolver:
    """A dense solver (the condensed QP) that hands each QP to qpsolvers.

    Args:
        name: ``"qpsolvers:NAME"`` with NAME a solver of ``qpsolvers.available_solvers``.
        **options: Passed to ``qpsolvers.solve_problem`` (the solver's own settings).

    Raises:
        ConfigError: If NAME is not a solver qpsolvers has here.
        SolverError: If qpsolvers is not installed.
    """

    def __init__(self, name: str, **options: Any) -> None:
        self._qpsolvers = _qpsolvers()
        self.backend = check_qpsolvers_name(name)
        self.name = QPSOLVERS_PREFIX + self.backend
        self.options = options
        self._sparse = self.backend in self._qpsolvers.sparse_solvers \
            and self.backend not in self._qpsolvers.dense_solvers

    def solve(self, H: FloatArray, g: FloatArray, C: FloatArray, lower: FloatArray,
              upper: FloatArray) -> QPResult:
        """Solve the condensed QP, arguments as [`DenseSolver.solve`][twip.solvers.DenseSolver].

        A bound of magnitude 1e20 or more (``BIG``) counts as none, like inf.

        Returns:
            A [`QPResult`][twip.solvers.QPResult]; ``success`` is qpsolvers' ``found``.
        """
        problem = self._problem(H, g, C, lower, upper)
        try:
            solution = self._qpsolvers.solve_problem(problem, solver=self.backend,
                                                     **self.options)
        except Exception as exc:  # a solver's own error: a failed tick, not a crash
            return QPResult(x=np.full(len(g), np.nan), success=False,
                            status=f"{self.backend}: {exc}")
        x = solution.x
        if not solution.found or x is None or not np.all(np.isfinite(x)):
            return QPResult(x=np.full(len(g), np.nan), success=False,
                            status=f"{self.backend}: no solution found")
        return QPResult(x=np.asarray(x, dtype=np.float64), success=True, status="solved")

    def _problem(self, H: FloatArray, g: FloatArray, C: FloatArray, lower: FloatArray,
                 upper: FloatArray) -> Any:
        """Return the ``qpsolvers.Problem`` of the condensed QP."""
        n = len(g)
        lb = np.where(lower[:n] > -BIG, lower[:n], -np.inf)
        ub = np.where(upper[:n] < BIG, upper[:n], np.inf)
        c_lower, c_upper = lower[n:], upper[n:]
        equal = c_lower == c_upper
        high = ~equal & (c_upper < BIG)
        low = ~equal & (c_lower > -BIG)
        G = np.vstack([C[high], -C[low]])
        h = np.concatenate([c_upper[high], -c_lower[low]])
        A, b = C[equal], c_upper[equal]
        P: Any = H
        if self._sparse:  # hand sparse solvers CSC matrices (qpsolvers would warn)
            P, G, A = sp.csc_matrix(H), sp.csc_matrix(G), sp.csc_matrix(A)
        return self._qpsolvers.Problem(
            P, g, G if h.size else None, h if h.size else None,
            A if b.size else None, b if b.size else None,
            lb if np.any(np.isfinite(lb)) else None, ub if np.any(np.isfinite(ub)) else None,
        )
