r"""The condensed QP solved first without its load-split variables and friction rows.

In the condensed QP ([`twip.mpc.condensed.CondensedQP`][twip.mpc.condensed.CondensedQP])
the load split $\xi_{k,2} = v_r - v_l$ of each step moves no coordinate the cost
weighs: its rows of H are zero but for the diagonal (its own weight), its entries of
g are zero, and it enters only the friction-cone rows (23b). Without those rows the
QP separates, and the load split's optimum is 0. So each tick first solves the
*reduced* QP — the torques (and the body's horizontal force when (22i–j) is dropped)
with the torque bounds and the motor-speed rows (23d), a third fewer variables and
two thirds fewer rows — and keeps its solution, with the load split 0, when it meets
every friction row exactly (no tolerance). It is then the full QP's solution too: it
minimizes a relaxation of it and is feasible for it, and the full QP has one
minimizer (H is positive definite). Otherwise, or whenever the reduction is not
exact at this tick (checked number by number: a coupled or bounded load split, an
equality, as when `MPCConfig.load_split` fixes it), the full QP is solved as before.

The reduced QP is solved as DAQP's dual active-set method starts: its unconstrained
minimizer (`unconstrained_optimum`, one Cholesky factorization, about (2/3)³ of the
full H's) is the solution when it meets every bound and row exactly; only when one
binds is DAQP called (on the reduced QP, then on the full one if a friction row
breaks). The solutions agree with DAQP's of the full QP to rounding (tests/
test_reduced.py: 1e-9). `solve_condensed_qp` is the compiled path (DAQP's C call,
[`twip.mpc.daqp_c`][twip.mpc.daqp_c]);
[`ReducedQP.solve_with`][twip.mpc.reduced.ReducedQP.solve_with] the same steps through
a Python solver object (the template path), on the same numbers.

The reduced QP's arrays are views into one float64 array ``data``:
``[H_r (n_r × n_r), g_r (n_r), C_r (rows × n_r), upper_r (n_r + rows),
lower_r (n_r + rows), x_r (n_r)]``; ``plan`` (int64) holds the sizes, DAQP's struct
addresses, the kept and dropped indices and DAQP's result struct (`PLAN_*`).
"""

from __future__ import annotations

import ctypes
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip._jit import jit
from twip.mpc.daqp_c import STRUCT_BYTES, DaqpCall, call_daqp, result_flags
from twip.solvers import BIG, DAQP_STATUS, QPResult

FloatArray = NDArray[np.float64]

#: Index of the load split v_r − v_l in each step's block of ξ.
LOAD_SPLIT_INDEX: int = 2
#: Words of ``plan``'s header: [n_r, kept rows, friction rows, result, problem and
#: settings addresses, offset of the result struct, enabled (0/1), free variables per
#: step n_f, friction rows per step].
PLAN_HEADER: int = 10
PLAN_KEPT, PLAN_ROWS, PLAN_FRICTION = 0, 1, 2
PLAN_STRUCTS, PLAN_RESULT, PLAN_ENABLED = 3, 6, 7
PLAN_FREE, PLAN_FRICTION_PER_STEP = 8, 9
#: Words of DAQP's result struct in ``plan``.
RESULT_WORDS: int = STRUCT_BYTES // 8


@jit
def reduced_views(data, plan):
    """The reduced QP's arrays in ``data``: (H_r, g_r, C_r, upper_r, lower_r, x_r, L_r).

    L_r (n_r × n_r) is the scratch of `unconstrained_optimum` (its Cholesky factor).
    """
    nr, rows = plan[PLAN_KEPT], plan[PLAN_ROWS]
    at = 0
    H = data[at : at + nr * nr].reshape((nr, nr))
    at += nr * nr
    g = data[at : at + nr]
    at += nr
    C = data[at : at + rows * nr].reshape((rows, nr))
    at += rows * nr
    upper = data[at : at + nr + rows]
    at += nr + rows
    lower = data[at : at + nr + rows]
    at += nr + rows
    x = data[at : at + nr]
    at += nr
    return H, g, C, upper, lower, x, data[at : at + nr * nr].reshape((nr, nr))


@jit
def fill_reduced(H, g, C, upper, lower, sense, data, plan):
    """Write the reduced QP from the full one; return whether the reduction is exact.

    Args:
        H: (n, n) the condensed Hessian.
        g: (n,) its linear term.
        C: (m, n) its rows, the friction rows first.
        upper: (n + m,) finite upper bounds (DAQP's), simple bounds first.
        lower: (n + m,) finite lower bounds.
        sense: (n + m,) DAQP's sense flags.
        data: The reduced arrays (module docstring), written.
        plan: The reduced QP's plan.
    """
    if plan[PLAN_ENABLED] == 0:
        return False
    n = H.shape[0]
    nr, rows, friction = plan[PLAN_KEPT], plan[PLAN_ROWS], plan[PLAN_FRICTION]
    keep = plan[PLAN_HEADER : PLAN_HEADER + nr]
    drop = plan[PLAN_HEADER + nr : PLAN_HEADER + n]
    for i in range(sense.shape[0]):
        if sense[i] != 0:  # an equality (e.g. a fixed load split)
            return False
    for d in drop:  # decoupled and free: its optimum without the friction rows is 0
        if not (H[d, d] > 0.0 and g[d] == 0.0 and upper[d] >= BIG and lower[d] <= -BIG):
            return False
        for j in range(n):
            if j != d and (H[d, j] != 0.0 or H[j, d] != 0.0):
                return False
        for r in range(friction, C.shape[0]):
            if C[r, d] != 0.0:
                return False
    Hr, gr, Cr, ur, lr, _, _ = reduced_views(data, plan)
    for a in range(nr):
        ka = keep[a]
        gr[a] = g[ka]
        ur[a] = upper[ka]
        lr[a] = lower[ka]
        for b in range(nr):
            Hr[a, b] = H[ka, keep[b]]
    for r in range(rows):
        for b in range(nr):
            Cr[r, b] = C[friction + r, keep[b]]
        ur[nr + r] = upper[n + friction + r]
        lr[nr + r] = lower[n + friction + r]
    return True


@jit
def expand_reduced(x_reduced, plan, x):
    """Write the full solution ``x`` (n,): the reduced one, the dropped entries 0."""
    nr = plan[PLAN_KEPT]
    x[:] = 0.0
    for a in range(nr):
        x[plan[PLAN_HEADER + a]] = x_reduced[a]
    return x


@jit
def friction_rows_hold(C, upper, lower, x, plan):
    """Whether ``x`` meets every friction row of the full QP (exactly, no tolerance).

    The friction rows are block-diagonal, as `twip.mpc.condensed.condense` writes them:
    step k's rows touch only step k's n_f variables (the other entries stay zero).
    """
    n = x.shape[0]
    nf, per_step = plan[PLAN_FREE], plan[PLAN_FRICTION_PER_STEP]
    for r in range(plan[PLAN_FRICTION]):
        first = (r // per_step) * nf
        total = 0.0
        for j in range(first, first + nf):
            total += C[r, j] * x[j]
        if total > upper[n + r] or total < lower[n + r]:
            return False
    return True


@jit
def unconstrained_optimum(H, g, C, upper, lower, L, x):
    """Write x = −H⁻¹g (Cholesky, H's lower triangle); return whether it is feasible.

    Feasible: every simple bound and row met exactly (no tolerance). It is then the
    QP's solution — the point DAQP's dual active-set method returns after its first
    iteration (empty working set) — found without DAQP's setup (its inverse factor and
    the transformed rows). False also when H is not numerically positive definite.

    Args:
        H: (n, n) Hessian.
        g: (n,) linear term.
        C: (m, n) rows.
        upper: (n + m,) upper bounds, simple bounds first.
        lower: (n + m,) lower bounds.
        L: (n, n) scratch: the Cholesky factor (lower triangle written).
        x: (n,) written.
    """
    n = H.shape[0]
    for j in range(n):
        pivot = H[j, j]
        for k in range(j):
            pivot -= L[j, k] * L[j, k]
        if not pivot > 0.0:
            return False
        pivot = np.sqrt(pivot)
        L[j, j] = pivot
        for i in range(j + 1, n):
            total = H[i, j]
            for k in range(j):
                total -= L[i, k] * L[j, k]
            L[i, j] = total / pivot
    for i in range(n):  # L y = −g
        total = -g[i]
        for k in range(i):
            total -= L[i, k] * x[k]
        x[i] = total / L[i, i]
    for i in range(n - 1, -1, -1):  # Lᵀ x = y
        total = x[i]
        for k in range(i + 1, n):
            total -= L[k, i] * x[k]
        x[i] = total / L[i, i]
    for i in range(n):
        if not (lower[i] <= x[i] <= upper[i]):  # NaN fails too
            return False
    for r in range(C.shape[0]):
        total = 0.0
        for j in range(n):
            total += C[r, j] * x[j]
        if not (lower[n + r] <= total <= upper[n + r]):
            return False
    return True


@jit
def solve_condensed_qp(H, g, C, upper, lower, sense, function, structs, result, x, data,
                       plan):
    """Solve the condensed QP by DAQP's C call, the reduced QP first; solution in ``x``.

    Args:
        H: (n, n) the condensed Hessian.
        g: (n,) its linear term.
        C: (m, n) its rows, the friction rows first.
        upper: (n + m,) finite upper bounds (DAQP's), simple bounds first.
        lower: (n + m,) finite lower bounds.
        sense: (n + m,) DAQP's sense flags.
        function: Address of ``daqp_quadprog``.
        structs: (3,) addresses of the full QP's DAQP structs (`DaqpCall.structs`).
        result: The int64 view of the full QP's result struct.
        x: (n,) the full QP's solution buffer (the full `DaqpCall.x`), written.
        data: The reduced arrays (`ReducedQP.data`).
        plan: The reduced QP's plan (`ReducedQP.plan`).

    Returns:
        (DAQP exit flag, iterations) of the solve whose solution ``x`` holds.
    """
    if fill_reduced(H, g, C, upper, lower, sense, data, plan):
        Hr, gr, Cr, ur, lr, xr, Lr = reduced_views(data, plan)
        if unconstrained_optimum(Hr, gr, Cr, ur, lr, Lr, xr):
            exitflag, iterations = 1, 1  # as DAQP reports an unconstrained optimum
        else:
            call_daqp(function, plan[PLAN_STRUCTS], plan[PLAN_STRUCTS + 1],
                      plan[PLAN_STRUCTS + 2])
            at = plan[PLAN_RESULT]
            exitflag, iterations = result_flags(plan[at : at + RESULT_WORDS])
        if exitflag == 1 or exitflag == 2:  # 1 optimal, 2 soft-optimal
            expand_reduced(xr, plan, x)
            if friction_rows_hold(C, upper, lower, x, plan):
                return exitflag, iterations
    call_daqp(function, structs[0], structs[1], structs[2])
    return result_flags(result)


def _python(kernel: Any) -> Any:
    """The plain-Python function of a kernel (to take numpy views in Python)."""
    return getattr(kernel, "py_func", kernel)


class ReducedQP:
    """The reduced QP's arrays and plan for a condensed QP, and DAQP's call over them.

    Args:
        size: n, the condensed QP's variables (N − 1 steps × ``free_count``).
        free_count: Free variables per step (3, or 4 without (22i–j)).
        rows: m, the condensed QP's rows (friction rows first, then motor-speed rows).
        friction_rows: How many of them are friction rows (0 when (23b) is off).
        primal_tol: DAQP's primal feasibility tolerance.
        library: The daqp wheel's library (`twip.mpc.daqp_c.daqp_library`), or None:
            no compiled call (`call` None), only `solve_with`.
    """

    def __init__(self, size: int, free_count: int, rows: int, friction_rows: int,
                 primal_tol: float, library: ctypes.CDLL | None) -> None:
        keep = [i for i in range(size) if i % free_count != LOAD_SPLIT_INDEX]
        drop = [i for i in range(size) if i % free_count == LOAD_SPLIT_INDEX]
        nr, kept_rows = len(keep), rows - friction_rows
        self.size = size
        self.friction_rows = friction_rows
        # H_r, g_r, C_r, upper_r, lower_r, x_r, L_r (reduced_views)
        self.data = np.zeros(2 * nr * nr + nr + kept_rows * nr + 2 * (nr + kept_rows) + nr)
        self.plan = np.zeros(PLAN_HEADER + size + RESULT_WORDS, dtype=np.int64)
        plan = self.plan
        plan[PLAN_KEPT], plan[PLAN_ROWS], plan[PLAN_FRICTION] = nr, kept_rows, friction_rows
        plan[PLAN_HEADER : PLAN_HEADER + size] = keep + drop
        plan[PLAN_RESULT] = PLAN_HEADER + size
        plan[PLAN_ENABLED] = int(bool(drop))
        plan[PLAN_FREE] = free_count
        plan[PLAN_FRICTION_PER_STEP] = friction_rows // max(size // free_count, 1)
        (self.H, self.g, self.C, self.upper, self.lower, self.x,
         self._factor) = _python(reduced_views)(self.data, plan)
        self.sense = np.zeros(nr + kept_rows, dtype=np.int32)
        self.call: DaqpCall | None = None
        if library is not None:
            at = PLAN_HEADER + size
            self.call = DaqpCall(self.H, self.g, self.C, self.upper, self.lower, self.sense,
                                 primal_tol, library, solution=self.x,
                                 result=plan[at : at + RESULT_WORDS])
            plan[PLAN_STRUCTS : PLAN_STRUCTS + 3] = self.call.structs

    def solve_with(self, solver: Any, H: FloatArray, g: FloatArray, C: FloatArray,
                   upper: FloatArray, lower: FloatArray, sense: NDArray[np.int32]) -> QPResult:
        """`solve_condensed_qp`'s steps with ``solver.solve_finite`` (`twip.solvers.DaqpSolver`).

        The same numbers as the compiled call, hence the same solution, exit status and
        iterations.
        """
        if fill_reduced(H, g, C, upper, lower, sense, self.data, self.plan):
            if unconstrained_optimum(self.H, self.g, self.C, self.upper, self.lower,
                                     self._factor, self.x):
                result = QPResult(x=self.x.copy(), success=True, status=DAQP_STATUS[1],
                                  iterations=1)
            else:
                result = solver.solve_finite(self.H, self.g, self.C, self.upper, self.lower,
                                             self.sense)
            if result.success:
                x = expand_reduced(result.x, self.plan, np.empty(self.size))
                if friction_rows_hold(C, upper, lower, x, self.plan):
                    return QPResult(x=x, success=True, status=result.status,
                                    iterations=result.iterations)
        return solver.solve_finite(H, g, C, upper, lower, sense)
