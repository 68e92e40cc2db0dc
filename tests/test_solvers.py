"""Tests of twip.solvers: every QP solver on small QPs with closed-form solutions."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from twip.solvers import SOLVERS, QPResult, build_solver

DENSE_SOLVERS: tuple[str, ...] = tuple(n for n, (kind, _) in SOLVERS.items() if kind == "dense")
SPARSE_SOLVERS: tuple[str, ...] = tuple(n for n, (kind, _) in SOLVERS.items() if kind == "sparse")

#: Accuracy of the primal solution per solver, from its algorithm and default settings:
#: the active-set methods (DAQP, quadprog) solve the final KKT system exactly; the
#: interior-point ones (Clarabel, PIQP) stop at 1e-10-level gaps; OSQP is ADMM stopped
#: at 1e-7 residuals and then polished (the polished solution is an exact KKT solve
#: when polishing succeeds, which these well-conditioned problems allow).
TOLERANCE: dict[str, float] = {
    "daqp": 1e-10,
    "quadprog": 1e-12,
    "clarabel": 1e-8,
    "piqp": 1e-8,
    "osqp": 1e-6,
}

#: Target point of the projection problems min ‖x − a‖².
TARGET = np.array([2.0, -3.0, 0.5])
INF = np.inf


def projection_H_g(target: np.ndarray = TARGET) -> tuple[np.ndarray, np.ndarray]:
    """Return (H, g) of ½xᵀHx + gᵀx = ‖x − a‖² − ‖a‖²: H = 2I, g = −2a."""
    return 2.0 * np.eye(len(target)), -2.0 * target


def general_H_g() -> tuple[np.ndarray, np.ndarray]:
    """Return a positive-definite, non-diagonal (H, g) of size 3."""
    M = np.array([[2.0, 0.5, 0.0], [0.5, 3.0, -0.4], [0.0, -0.4, 1.5]])
    return M @ M.T, np.array([1.0, -2.0, 3.0])


def one_active_halfspace(H: np.ndarray, g: np.ndarray, c: np.ndarray, b: float) -> np.ndarray:
    r"""Return argmin ½xᵀHx + gᵀx s.t. cᵀx ≤ b when the constraint is active.

    .. math:: x^* = x_u - H^{-1}c\,\frac{c^\top x_u - b}{c^\top H^{-1} c},\quad x_u = -H^{-1}g.
    """
    x_u = -np.linalg.solve(H, g)
    assert c @ x_u > b, "the half-space must cut off the unconstrained minimum"
    Hc = np.linalg.solve(H, c)
    return x_u - Hc * (c @ x_u - b) / (c @ Hc)


def dense_solve(name: str, H, g, C=None, cl=None, cu=None, lb=None, ub=None) -> QPResult:
    """Solve lb ≤ x ≤ ub, cl ≤ Cx ≤ cu with the dense solver ``name``; missing bounds are inf."""
    n = len(g)
    C = np.zeros((0, n)) if C is None else np.atleast_2d(C)
    cl = np.full(len(C), -INF) if cl is None else np.asarray(cl, dtype=float)
    cu = np.full(len(C), INF) if cu is None else np.asarray(cu, dtype=float)
    lb = np.full(n, -INF) if lb is None else np.asarray(lb, dtype=float)
    ub = np.full(n, INF) if ub is None else np.asarray(ub, dtype=float)
    # the dense layout: simple bounds first, then the rows of C
    return build_solver(name).solve(H, g, C, np.concatenate([lb, cl]), np.concatenate([ub, cu]))


def assert_solved(result: QPResult, expected: np.ndarray, name: str) -> None:
    """Assert success and x = expected to the solver's tolerance."""
    assert result.success, result.status
    np.testing.assert_allclose(result.x, expected, rtol=0, atol=TOLERANCE[name])


# --- dense solvers ----------------------------------------------------------------------


@pytest.mark.parametrize("name", DENSE_SOLVERS)
def test_dense_unconstrained_minimum(name: str) -> None:
    """Without constraints the minimizer is −H⁻¹g."""
    H, g = general_H_g()
    assert_solved(dense_solve(name, H, g), -np.linalg.solve(H, g), name)


@pytest.mark.parametrize("name", DENSE_SOLVERS)
def test_dense_box_projection_is_clipping(name: str) -> None:
    """Projecting a onto the box [−1, 1]³ clips it: (1, −1, 0.5)."""
    H, g = projection_H_g()
    result = dense_solve(name, H, g, lb=-np.ones(3), ub=np.ones(3))
    assert_solved(result, np.clip(TARGET, -1.0, 1.0), name)


@pytest.mark.parametrize("name", DENSE_SOLVERS)
def test_dense_halfspace_projection(name: str) -> None:
    """Projecting a onto x₁ + x₂ + x₃ ≤ −1 moves it along the normal by (Σa + 1)/3."""
    H, g = projection_H_g()
    result = dense_solve(name, H, g, C=np.ones((1, 3)), cu=[-1.0])
    expected = TARGET - (TARGET.sum() + 1.0) / 3.0
    assert_solved(result, expected, name)
    assert result.x.sum() == pytest.approx(-1.0, abs=TOLERANCE[name])


@pytest.mark.parametrize("name", DENSE_SOLVERS)
def test_dense_lower_bounded_row_with_a_general_hessian(name: str) -> None:
    """A general H with one active lower-bounded row cl ≤ cᵀx matches the KKT closed form."""
    H, g = general_H_g()
    c = np.array([1.0, -2.0, 0.5])
    b = 4.0  # cᵀx >= 4, i.e. (−c)ᵀx <= −4
    expected = one_active_halfspace(H, g, -c, -b)
    # an inactive upper side and an inactive second row must not change the answer
    C = np.vstack([c, [0.0, 0.0, 1.0]])
    result = dense_solve(name, H, g, C=C, cl=[b, -100.0], cu=[INF, 100.0])
    assert_solved(result, expected, name)


@pytest.mark.parametrize("name", DENSE_SOLVERS)
def test_dense_memory_layout_does_not_matter(name: str) -> None:
    """Fortran-ordered and strided H and C give the same solution as C-ordered ones."""
    H, g = general_H_g()
    C = np.array([[1.0, -2.0, 0.5], [0.0, 0.0, 1.0]])
    cl, cu = [4.0, -100.0], [INF, 0.5]
    expected = dense_solve(name, H, g, C=C, cl=cl, cu=cu).x
    for H_layout, C_layout in ((np.asfortranarray(H), np.asfortranarray(C)),
                               (H, np.repeat(C, 2, axis=0)[::2])):
        result = dense_solve(name, H_layout, g, C=C_layout, cl=cl, cu=cu)
        assert_solved(result, expected, name)


@pytest.mark.parametrize("name", DENSE_SOLVERS)
def test_dense_equality_row(name: str) -> None:
    """A row with cl = cu is an equality: projecting a onto x₁ − x₂ = 1."""
    H, g = projection_H_g()
    c = np.array([1.0, -1.0, 0.0])
    # the projection onto cᵀx = 1 is a − c (cᵀa − 1)/‖c‖²
    expected = TARGET - c * (c @ TARGET - 1.0) / (c @ c)
    result = dense_solve(name, H, g, C=c[None, :], cl=[1.0], cu=[1.0])
    assert_solved(result, expected, name)


@pytest.mark.parametrize("name", DENSE_SOLVERS)
def test_dense_infeasible_is_a_result(name: str) -> None:
    """x₁ ≥ 1 and x₁ ≤ 0 together: success False, a status in words, NaN x, no exception."""
    H, g = projection_H_g()
    C = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    result = dense_solve(name, H, g, C=C, cl=[1.0, -INF], cu=[INF, 0.0])
    assert isinstance(result, QPResult)
    assert result.success is False
    assert isinstance(result.status, str) and result.status
    assert "solved" not in result.status
    assert result.x.shape == (3,) and np.all(np.isnan(result.x))


@pytest.mark.parametrize("name", DENSE_SOLVERS)
def test_dense_infeasible_bounds_are_a_result(name: str) -> None:
    """Contradictory simple bounds with a row give success False, not an exception."""
    H, g = projection_H_g()
    C = np.array([[1.0, 1.0, 1.0]])
    result = dense_solve(name, H, g, C=C, cl=[10.0], cu=[INF], lb=-np.ones(3), ub=np.ones(3))
    assert result.success is False
    assert np.all(np.isnan(result.x))


# --- sparse solvers -----------------------------------------------------------------------


def sparse_problem() -> dict:
    """Return a sparse QP with an equality, a two-sided row, one-sided rows and inf bounds.

    min ½xᵀHx + gᵀx over x ∈ R³ (H, g of :func:`general_H_g`) subject to
    x₁ − x₂ = 1 (equality), −5 ≤ x₃ ≤ 5 (inactive), x₁ + x₂ + x₃ ≤ b (active).
    """
    H, g = general_H_g()
    A = sp.csc_matrix(np.array([[1.0, -1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 1.0]]))
    return dict(P=sp.csc_matrix(H), q=g, A=A, l=np.array([1.0, -5.0, -INF]),
                u=np.array([1.0, 5.0, -2.0]), equality=np.array([True, False, False]))


def equality_and_halfspace(H, g, e, e_value, c, b) -> np.ndarray:
    """Return argmin ½xᵀHx + gᵀx s.t. eᵀx = e_value and cᵀx = b (both active), by KKT."""
    return kkt_solve(H, g, np.vstack([e, c]), np.array([e_value, b]))[0]


def kkt_solve(H, g, E, e) -> tuple[np.ndarray, np.ndarray]:
    """Return (x, λ) of min ½xᵀHx + gᵀx s.t. Ex = e: Hx + g + Eᵀλ = 0."""
    n, m = len(g), len(e)
    kkt = np.zeros((n + m, n + m))
    kkt[:n, :n] = H
    kkt[:n, n:] = E.T
    kkt[n:, :n] = E
    solution = np.linalg.solve(kkt, np.concatenate([-g, e]))
    return solution[:n], solution[n:]


def test_sparse_problem_closed_form_is_optimal() -> None:
    """The closed form of the sparse test problem is feasible with a multiplier >= 0 on its row."""
    problem = sparse_problem()
    H, g = general_H_g()
    E = np.array([[1.0, -1.0, 0.0], [1.0, 1.0, 1.0]])
    x, multipliers = kkt_solve(H, g, E, np.array([1.0, -2.0]))
    Ax = problem["A"] @ x
    assert np.all(Ax >= problem["l"] - 1e-12) and np.all(Ax <= problem["u"] + 1e-12)
    assert multipliers[1] > 0.1  # the inequality x₁ + x₂ + x₃ <= −2 is strongly active


@pytest.mark.parametrize("name", SPARSE_SOLVERS)
def test_sparse_solver_on_a_known_qp(name: str) -> None:
    """Each sparse solver finds the KKT closed form with an equality and an active row."""
    problem = sparse_problem()
    H, g = general_H_g()
    expected = equality_and_halfspace(H, g, np.array([1.0, -1.0, 0.0]), 1.0, np.ones(3), -2.0)
    solver = build_solver(name)
    solver.setup(**problem)
    assert_solved(solver.solve(), expected, name)


@pytest.mark.parametrize("name", SPARSE_SOLVERS)
def test_sparse_update_changes_q_values_of_A_and_bounds(name: str) -> None:
    """After update(q, A.data, l, u) the solver solves the new problem, same sparsity pattern."""
    problem = sparse_problem()
    solver = build_solver(name)
    solver.setup(**problem)
    assert solver.solve().success
    # new problem: x₁ − 2x₂ = 0.5, x₁ + x₂ + 3x₃ <= −1, new g
    A = problem["A"].copy()
    A_new = sp.csc_matrix(np.array([[1.0, -2.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 3.0]]))
    assert np.array_equal(A.indices, A_new.indices) and np.array_equal(A.indptr, A_new.indptr)
    g_new = np.array([1.0, -0.5, -4.0])
    l_new = np.array([0.5, -5.0, -INF])
    u_new = np.array([0.5, 5.0, -1.0])
    solver.update(g_new, A_new.data, l_new, u_new)
    H, _ = general_H_g()
    expected = equality_and_halfspace(H, g_new, np.array([1.0, -2.0, 0.0]), 0.5,
                                      np.array([1.0, 1.0, 3.0]), -1.0)
    x_u = -np.linalg.solve(H, g_new)
    assert x_u @ [1.0, 1.0, 3.0] > -1.0  # the row is active in the new problem too
    assert_solved(solver.solve(), expected, name)


@pytest.mark.parametrize("name", SPARSE_SOLVERS)
def test_sparse_projection_onto_a_box_with_one_sided_rows(name: str) -> None:
    """Projecting a onto {x ≥ −1 (rows with inf upper), x ≤ 1 (rows with inf lower)} clips a."""
    H, g = projection_H_g()
    eye = np.eye(3)
    A = sp.csc_matrix(np.vstack([eye, eye]))
    solver = build_solver(name)
    solver.setup(sp.csc_matrix(H), g, A, np.r_[-np.ones(3), np.full(3, -INF)],
                 np.r_[np.full(3, INF), np.ones(3)], np.zeros(6, bool))
    assert_solved(solver.solve(), np.clip(TARGET, -1.0, 1.0), name)


@pytest.mark.parametrize("name", SPARSE_SOLVERS)
def test_sparse_infeasible_is_a_result(name: str) -> None:
    """x₁ ≥ 1 and x₁ ≤ 0 together: success False, a status in words, NaN x, no exception."""
    H, g = projection_H_g()
    A = sp.csc_matrix(np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    solver = build_solver(name)
    solver.setup(sp.csc_matrix(H), g, A, np.array([1.0, -INF]), np.array([INF, 0.0]),
                 np.zeros(2, bool))
    result = solver.solve()
    assert isinstance(result, QPResult)
    assert result.success is False
    assert isinstance(result.status, str) and "infeasible" in result.status
    assert result.x.shape == (3,) and np.all(np.isnan(result.x))


@pytest.mark.parametrize("name", SPARSE_SOLVERS)
def test_sparse_solver_recovers_after_an_infeasible_problem(name: str) -> None:
    """An infeasible update followed by the feasible data again solves the feasible problem."""
    problem = sparse_problem()
    good = {key: problem[key].copy() for key in ("q", "l", "u")}
    good_A = problem["A"].data.copy()
    H, g = general_H_g()
    expected = equality_and_halfspace(H, g, np.array([1.0, -1.0, 0.0]), 1.0, np.ones(3), -2.0)
    solver = build_solver(name)
    solver.setup(**problem)
    # the third row becomes x₁ − x₂ + 0·x₃ <= −2 against x₁ − x₂ = 1: infeasible (the explicit
    # zero keeps the sparsity pattern, as the MPC's φ_c-dependent entries do at φ_c = 0)
    bad_A = sp.csc_matrix(np.array([[1.0, -1.0, 0.0], [0.0, 0.0, 1.0], [1.0, -1.0, 1.0]])).data
    bad_A[-1] = 0.0  # the x₃ entry of the last row (CSC: last column, last row)
    solver.update(good["q"], bad_A, good["l"], good["u"])
    assert solver.solve().success is False
    solver.update(good["q"], good_A, good["l"], good["u"])
    assert_solved(solver.solve(), expected, name)


@pytest.mark.parametrize("name", SPARSE_SOLVERS)
def test_sparse_solver_leaves_the_callers_arrays_alone(name: str) -> None:
    """setup, update and solve do not modify the caller's P, q, A, l, u."""
    problem = sparse_problem()
    snapshot = {key: (value.copy() if not sp.issparse(value) else value.toarray())
                for key, value in problem.items()}
    A_before = problem["A"].data
    solver = build_solver(name)
    solver.setup(**problem)
    solver.solve()
    new_A = problem["A"].data * 2.0
    solver.update(problem["q"] + 1.0, new_A, problem["l"] - 1.0, problem["u"] + 1.0)
    solver.solve()
    assert problem["A"].data is A_before
    for key, value in problem.items():
        current = value.toarray() if sp.issparse(value) else value
        np.testing.assert_array_equal(current, snapshot[key])
