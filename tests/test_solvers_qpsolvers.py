"""The qpsolvers backend: any solver qpsolvers has, by "qpsolvers:NAME", agrees with DAQP."""

from __future__ import annotations

import re

import numpy as np
import pytest

from twip.exceptions import ConfigError
from twip.mpc import DMDMPC, MPCConfig
from twip.params import RobotParams
from twip.references import CommandReference
from twip.simulation import TWIPPlant, make_state
from twip.solvers import DaqpSolver, build_solver, solver_formulation

qpsolvers = pytest.importorskip("qpsolvers")

from twip.solvers_qpsolvers import QpsolversSolver, qpsolvers_names  # noqa: E402

PARAMS = RobotParams()
#: Tolerance on the solution, relative to its largest entry, per solver: the active-set
#: solvers are exact to round-off, the interior-point ones to their default tolerances,
#: OSQP's ADMM (qpsolvers' defaults, no polishing) to about 1 %.
TOLERANCES: dict[str, float] = {"quadprog": 1e-10, "clarabel": 1e-6, "piqp": 1e-6,
                                "osqp": 3e-2}


def condensed_qps() -> list[tuple[np.ndarray, ...]]:
    """Return the condensed QPs of three DMD-MPC ticks (at rest, pushed, leaning, rolling)."""
    controller = DMDMPC(PARAMS, MPCConfig(solver="daqp"))
    reference = CommandReference.for_robot(PARAMS)
    plant = TWIPPlant(PARAMS)
    out = []
    for pitch, pitch_rate in ((0.0, 0.0), (0.1, 0.5), (0.25, -2.0)):
        state = make_state(pitch)
        state[6], state[7], state[8] = pitch_rate, 8.0, 8.0
        controller.control(plant.reset(state), reference)
        qp = controller.qp
        out.append(tuple(np.array(a, copy=True) for a in (qp.H, qp.g, qp.C, qp.lower, qp.upper)))
    return out


@pytest.mark.parametrize("name", sorted(TOLERANCES))
def test_qpsolvers_solution_matches_the_direct_daqp_path(name: str) -> None:
    """qpsolvers:NAME solves each tick's QP to DAQP's solution within NAME's tolerance."""
    if name not in qpsolvers_names():
        pytest.skip(f"qpsolvers has no {name} here")
    solver = build_solver(f"qpsolvers:{name}")
    assert isinstance(solver, QpsolversSolver) and solver.name == f"qpsolvers:{name}"
    for H, g, C, lower, upper in condensed_qps():
        direct = DaqpSolver().solve(H, g, C, lower, upper)
        result = solver.solve(H, g, C, lower, upper)
        assert direct.success and result.success, result.status
        scale = max(1.0, float(np.abs(direct.x).max()))
        assert np.abs(result.x - direct.x).max() <= TOLERANCES[name] * scale


def test_mpc_with_a_qpsolvers_backend_applies_the_daqp_torques() -> None:
    """DMDMPC(solver="qpsolvers:quadprog") applies DAQP's torques (condensed form) to 1e-8."""
    if "quadprog" not in qpsolvers_names():
        pytest.skip("qpsolvers has no quadprog here")
    reference = CommandReference.for_robot(PARAMS)
    plant = TWIPPlant(PARAMS)
    direct = DMDMPC(PARAMS, MPCConfig(solver="daqp"))
    backend = DMDMPC(PARAMS, MPCConfig(solver="qpsolvers:quadprog"))
    assert solver_formulation("qpsolvers:quadprog") == "condensed"
    for pitch in (0.0, 0.05, 0.2):
        observation = plant.reset(make_state(pitch))
        np.testing.assert_allclose(backend.control(observation, reference),
                                   direct.control(observation, reference), rtol=0, atol=1e-8)
        assert backend.info.success


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_failed_qpsolvers_solve_is_a_result_not_an_exception() -> None:
    """An infeasible QP (x >= 1 and x <= 0) comes back as success=False with NaNs."""
    solver = QpsolversSolver(f"qpsolvers:{qpsolvers_names()[0]}")
    H, g, C = np.eye(1), np.zeros(1), np.ones((1, 1))
    result = solver.solve(H, g, C, np.array([1.0, -np.inf]), np.array([np.inf, 0.0]))
    assert not result.success and np.isnan(result.x).all()


@pytest.mark.parametrize("name", ["qpsolvers:nope", "qpsolvers:", "qpsolvers:DAQP"])
def test_unknown_qpsolvers_name_is_refused_listing_what_qpsolvers_has(name: str) -> None:
    """An unknown qpsolvers name is a ConfigError listing qpsolvers' installed solvers."""
    listed = ", ".join(sorted(qpsolvers.available_solvers))
    for build in (lambda: build_solver(name), lambda: MPCConfig(solver=name)):
        with pytest.raises(ConfigError, match=re.escape(f"NAME one of {listed}")):
            build()
