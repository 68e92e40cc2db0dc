r"""QP solvers behind two small interfaces, chosen by name.

A *dense* solver takes the condensed QP

$$
\min_x \tfrac12 x^\top H x + g^\top x \quad \text{s.t.} \quad
lb \le x \le ub, \; c_l \le C x \le c_u,
$$

a *sparse* solver the paper's form with every variable of (17), in the OSQP layout

$$
\min_z \tfrac12 z^\top P z + q^\top z \quad \text{s.t.} \quad l \le A z \le u
$$

(rows with ``l == u`` are equalities), set up once and then updated in place each tick.
Every solver is an optional import: asking for a missing one raises
[`SolverError`][twip.exceptions.SolverError] naming the extra to install.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from twip.exceptions import ConfigError, SolverError

FloatArray = NDArray[np.float64]
#: Stand-in for an infinite bound, for solvers that do not take inf.
BIG: float = 1.0e20


@dataclass
class QPResult:
    """Outcome of one QP solve.

    Attributes:
        x: Primal solution (NaN-filled when the solver found none).
        success: Whether an optimal solution was found.
        status: The solver's status in words.
        iterations: Iterations the solver took (-1 if unknown).
    """

    x: FloatArray
    success: bool
    status: str
    iterations: int = -1


class DenseSolver(Protocol):
    """A solver of the condensed QP."""

    name: str

    def solve(self, H: FloatArray, g: FloatArray, C: FloatArray, lower: FloatArray,
              upper: FloatArray) -> QPResult:
        """Solve the condensed QP (see module docstring).

        Args:
            H: (n, n) positive-definite Hessian.
            g: (n,) linear term.
            C: (m, n) constraint matrix.
            lower: (n + m,) lower bounds: first on x, then on C x (-inf for none).
            upper: (n + m,) upper bounds, same layout (inf for none).
        """
        ...


class SparseSolver(Protocol):
    """A solver of the sparse QP, set up once and updated each tick."""

    name: str

    def setup(self, P: sp.csc_matrix, q: FloatArray, A: sp.csc_matrix, l: FloatArray,
              u: FloatArray, equality: NDArray[np.bool_]) -> None:
        """Build the workspace; P is the full symmetric cost matrix."""
        ...

    def update(self, q: FloatArray, A_data: FloatArray, l: FloatArray, u: FloatArray) -> None:
        """Replace q, the values of A (same sparsity), l and u."""
        ...

    def solve(self) -> QPResult:
        """Solve the current problem (warm-started where the solver can)."""
        ...


def _require(module: str, extra: str) -> Any:
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise SolverError(
            f"the QP solver {module!r} is not installed: pip install \"twip-mpc[{extra}]\""
            f" (or pip install {module})"
        ) from exc


# --- dense solvers ---------------------------------------------------------------------


class DaqpSolver:
    """DAQP, a dual active-set solver for small dense QPs.

    Each tick is solved cold: the setup, which factorizes H, is part of the solve time,
    and the iterations are few.
    """

    name = "daqp"

    def __init__(self, primal_tol: float = 1e-9) -> None:
        self._daqp = _require("daqp", "solvers")
        self.primal_tol = primal_tol
        self._upper = self._lower = np.zeros(0)
        self._sense = np.zeros(0, dtype=np.int32)

    def solve(self, H: FloatArray, g: FloatArray, C: FloatArray, lower: FloatArray,
              upper: FloatArray) -> QPResult:
        """Solve; DAQP takes the simple bounds as its leading bound rows, as laid out."""
        if self._upper.shape != upper.shape:
            self._upper = np.empty_like(upper)
            self._lower = np.empty_like(lower)
            self._sense = np.zeros(len(upper), dtype=np.int32)
        np.minimum(upper, BIG, out=self._upper)  # DAQP takes no inf
        np.maximum(lower, -BIG, out=self._lower)
        return self.solve_finite(H, g, C, self._upper, self._lower, self._sense)

    def solve_finite(self, H: FloatArray, g: FloatArray, C: FloatArray, upper: FloatArray,
                     lower: FloatArray, sense: NDArray[np.int32]) -> QPResult:
        """Solve with bounds already finite (±`BIG` for none) and DAQP's sense flags.

        The lowest-overhead way into DAQP from Python: ``daqp.solve`` on preallocated,
        contiguous arrays. (``daqp.Model`` keeps a workspace, but its ``update`` with a
        new H refactorizes and rebuilds the dual problem anyway; measured here it is
        slower than ``daqp.solve`` when every number of H changes each tick.)

        Args:
            H: (n, n) Hessian.
            g: (n,) linear term.
            C: (m, n) constraint matrix.
            upper: (n + m,) finite upper bounds, simple bounds first.
            lower: (n + m,) finite lower bounds.
            sense: (n + m,) int32 DAQP sense flags (0 inequality, 5 equality).
        """
        x, _, exitflag, info = self._daqp.solve(H, g, C, upper, lower, sense,
                                                primal_tol=self.primal_tol)
        if exitflag == 1 or exitflag == 2:  # 1 optimal, 2 soft-optimal
            return QPResult(x=x, success=True, status=DAQP_STATUS[exitflag],
                            iterations=info["iterations"])
        return QPResult(
            x=np.full(len(g), np.nan), success=False,
            status=DAQP_STATUS.get(exitflag, f"exitflag {exitflag}"),
            iterations=int(info.get("iterations", -1)),
        )


#: DAQP's exit flags in words.
DAQP_STATUS: dict[int, str] = {
    1: "solved", 2: "solved (soft)", -1: "infeasible", -2: "cycling", -3: "unbounded",
    -4: "iteration limit", -5: "non-convex", -6: "initial working set overdetermined",
}


class QuadprogSolver:
    """quadprog, Goldfarb–Idnani dual method (needs a positive-definite H)."""

    name = "quadprog"

    def __init__(self) -> None:
        self._quadprog = _require("quadprog", "solvers")

    def solve(self, H: FloatArray, g: FloatArray, C: FloatArray, lower: FloatArray,
              upper: FloatArray) -> QPResult:
        """Solve by rewriting every finite bound as a row of ``G x >= b``."""
        n = len(g)
        rows = np.vstack([np.eye(n), C])
        low = np.isfinite(lower) & (lower > -BIG)
        high = np.isfinite(upper) & (upper < BIG)
        blocks = [rows[low], -rows[high]]
        rhs = [lower[low], -upper[high]]
        G = np.vstack(blocks)
        b = np.concatenate(rhs)
        try:
            if len(b):
                x, *_ = self._quadprog.solve_qp(H, -g, G.T.copy(), b, 0)
            else:
                x, *_ = self._quadprog.solve_qp(H, -g)
        except ValueError as exc:
            return QPResult(x=np.full(n, np.nan), success=False, status=str(exc))
        return QPResult(x=x, success=True, status="solved")


# --- sparse solvers --------------------------------------------------------------------


class OsqpSolver:
    """OSQP, ADMM with a cached factorization; updated in place and warm-started."""

    name = "osqp"

    def __init__(self, eps_abs: float = 1e-7, eps_rel: float = 1e-7, max_iter: int = 20000,
                 polish: bool = True) -> None:
        self._osqp = _require("osqp", "solvers")
        self.settings = dict(eps_abs=eps_abs, eps_rel=eps_rel, max_iter=max_iter,
                             polishing=polish, verbose=False, warm_starting=True)
        self._problem: Any = None
        self._n = 0

    def setup(self, P: sp.csc_matrix, q: FloatArray, A: sp.csc_matrix, l: FloatArray,
              u: FloatArray, equality: NDArray[np.bool_]) -> None:
        """Build the OSQP workspace (P's upper triangle)."""
        self._problem = self._osqp.OSQP()
        # OSQP keeps (and later rebinds) the matrices it is given: hand it copies
        self._problem.setup(sp.triu(P, format="csc"), q.copy(), A.copy(), l.copy(), u.copy(),
                            **self.settings)
        self._n = P.shape[0]

    def update(self, q: FloatArray, A_data: FloatArray, l: FloatArray, u: FloatArray) -> None:
        """Update vectors and matrix values in place."""
        self._problem.update(q=q, l=l, u=u, Ax=A_data)

    def solve(self) -> QPResult:
        """Solve, warm-started from the previous solution."""
        result = self._problem.solve(raise_error=False)
        status = str(result.info.status)
        success = status in ("solved",)
        x = np.asarray(result.x) if success else np.full(self._n, np.nan)
        return QPResult(x=x, success=success, status=status, iterations=int(result.info.iter))


class PiqpSolver:
    """PIQP, a proximal interior-point method (sparse)."""

    name = "piqp"

    def __init__(self, eps_abs: float = 1e-12, eps_rel: float = 1e-12,
                 eps_duality_gap: float = 1e-12) -> None:
        self._piqp = _require("piqp", "solvers")
        self.eps_abs, self.eps_rel = eps_abs, eps_rel
        self.eps_duality_gap = eps_duality_gap
        self._solver: Any = None

    def setup(self, P: sp.csc_matrix, q: FloatArray, A: sp.csc_matrix, l: FloatArray,
              u: FloatArray, equality: NDArray[np.bool_]) -> None:
        """Split rows into equalities and two-sided inequalities and set up PIQP."""
        self._eq = np.flatnonzero(equality)
        self._ineq = np.flatnonzero(~equality)
        self._A = A.copy()
        self._solver = self._piqp.SparseSolver()
        self._solver.settings.eps_abs = self.eps_abs
        self._solver.settings.eps_rel = self.eps_rel
        # the cost is ~1e4: the default duality-gap tolerances stop too early
        self._solver.settings.eps_duality_gap_abs = self.eps_duality_gap
        self._solver.settings.eps_duality_gap_rel = self.eps_duality_gap
        self._solver.settings.verbose = False
        self._P = sp.triu(P, format="csc")
        self._solver.setup(self._P, q, *self._split(l, u))

    def _split(self, l: FloatArray, u: FloatArray) -> tuple[Any, ...]:
        A_eq = self._A[self._eq].tocsc()
        G = self._A[self._ineq].tocsc()
        return (A_eq, u[self._eq], G, np.maximum(l[self._ineq], -np.inf),
                np.minimum(u[self._ineq], np.inf))

    def update(self, q: FloatArray, A_data: FloatArray, l: FloatArray, u: FloatArray) -> None:
        """Update the problem (PIQP re-slices A into its equality and inequality parts)."""
        self._A.data[:] = A_data
        A_eq, b, G, h_l, h_u = self._split(l, u)
        self._solver.update(c=q, A=A_eq, b=b, G=G, h_l=h_l, h_u=h_u)

    def solve(self) -> QPResult:
        """Solve."""
        status = self._solver.solve()
        success = status == self._piqp.PIQP_SOLVED
        x = np.array(self._solver.result.x)  # a copy: PIQP reuses its buffer
        return QPResult(x=x if success else np.full(len(x), np.nan), success=success,
                        status=str(status).split(".")[-1].lower(),
                        iterations=int(self._solver.result.info.iter))


class ClarabelSolver:
    """Clarabel, an interior-point conic solver; data updated in place."""

    name = "clarabel"

    def __init__(self, tol: float = 1e-10) -> None:
        self._clarabel = _require("clarabel", "solvers")
        self.tol = tol
        self._solver: Any = None

    def setup(self, P: sp.csc_matrix, q: FloatArray, A: sp.csc_matrix, l: FloatArray,
              u: FloatArray, equality: NDArray[np.bool_]) -> None:
        """Rewrite ``l <= Az <= u`` as a zero cone and a nonnegative cone."""
        cl = self._clarabel
        eq = np.flatnonzero(equality)
        ineq = np.flatnonzero(~equality)
        upper = ineq[np.isfinite(u[ineq]) & (u[ineq] < BIG)]
        lower = ineq[np.isfinite(l[ineq]) & (l[ineq] > -BIG)]
        self._rows = (eq, upper, lower)
        stacked = sp.vstack([A[eq], A[upper], -A[lower]], format="csc")
        # map from A.data to the stacked matrix's data (same order as a stacked index)
        marker = A.copy()
        marker.data = np.arange(1, A.nnz + 1, dtype=np.float64)
        stacked_marker = sp.vstack([marker[eq], marker[upper], -marker[lower]], format="csc")
        self._source = np.abs(stacked_marker.data).astype(np.intp) - 1
        self._sign = np.sign(stacked_marker.data)
        settings = cl.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False
        settings.input_sparse_dropzeros = False
        settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = self.tol
        cones = [cl.ZeroConeT(len(eq)), cl.NonnegativeConeT(len(upper) + len(lower))]
        self._stacked = stacked
        self._solver = cl.DefaultSolver(sp.triu(P, format="csc"), q, stacked,
                                        self._rhs(l, u), cones, settings)
        self._n = P.shape[0]

    def _rhs(self, l: FloatArray, u: FloatArray) -> FloatArray:
        eq, upper, lower = self._rows
        return np.concatenate([u[eq], u[upper], -l[lower]])

    def update(self, q: FloatArray, A_data: FloatArray, l: FloatArray, u: FloatArray) -> None:
        """Update q, b and the values of A."""
        data = self._sign * A_data[self._source]
        self._solver.update(q=q, A=data, b=self._rhs(l, u))

    def solve(self) -> QPResult:
        """Solve."""
        solution = self._solver.solve()
        status = str(solution.status)
        success = status == "Solved"
        x = np.asarray(solution.x)
        return QPResult(x=x if success else np.full(self._n, np.nan), success=success,
                        status=status.lower(), iterations=int(solution.iterations))


#: Solvers by name: (kind, factory). Kind ``"dense"`` solves the condensed form,
#: ``"sparse"`` the paper's sparse form.
SOLVERS: dict[str, tuple[str, Callable[..., Any]]] = {
    "daqp": ("dense", DaqpSolver),
    "quadprog": ("dense", QuadprogSolver),
    "osqp": ("sparse", OsqpSolver),
    "piqp": ("sparse", PiqpSolver),
    "clarabel": ("sparse", ClarabelSolver),
}
#: Which formulation each kind of solver takes.
FORMULATION_OF_KIND: dict[str, str] = {"dense": "condensed", "sparse": "sparse"}


#: Solver families by prefix: ``"PREFIX:NAME"`` is solver NAME of a family, resolved by
#: the module registered here, imported on first use, which provides
#: ``solver_formulation(name)`` and ``build_solver(name, **settings)``.
#: ``"qpsolvers:NAME"`` is any solver qpsolvers has (`twip.solvers_qpsolvers`).
SOLVER_FAMILIES: dict[str, str] = {"qpsolvers": "twip.solvers_qpsolvers"}


def _family(name: object) -> Any:
    """Return the module of the family ``name`` belongs to, or None."""
    if not isinstance(name, str) or ":" not in name:
        return None
    module = SOLVER_FAMILIES.get(name.partition(":")[0])
    return None if module is None else importlib.import_module(module)


def solver_formulation(name: str) -> str:
    """Return the formulation (``"condensed"`` or ``"sparse"``) a solver takes.

    Raises:
        ConfigError: If the name is unknown.
        SolverError: For a family's name (``"qpsolvers:NAME"``) if its package is missing.
    """
    family = _family(name)
    if family is not None:
        return str(family.solver_formulation(name))
    if name not in SOLVERS:
        raise ConfigError(f"unknown QP solver {name!r}; valid choices: {', '.join(SOLVERS)}, "
                          f"or {' or '.join(f'{prefix}:NAME' for prefix in SOLVER_FAMILIES)}")
    return FORMULATION_OF_KIND[SOLVERS[name][0]]


def build_solver(name: str, **settings: Any) -> Any:
    """Return a new solver instance by name.

    Raises:
        ConfigError: If the name is unknown.
        SolverError: If the solver's package is not installed.
    """
    family = _family(name)
    if family is not None:
        return family.build_solver(name, **settings)
    solver_formulation(name)
    return SOLVERS[name][1](**settings)


def available_solvers() -> list[str]:
    """Return the names of the registered solvers whose package is installed."""
    out = []
    for name in SOLVERS:
        try:
            build_solver(name)
        except SolverError:
            continue
        out.append(name)
    return out
