"""The reduced condensed QP (no load split, no friction rows) solved first: same solution."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from twip._jit import ENABLED
from twip.mpc import DMDMPC, MPCConfig
from twip.mpc.reduced import expand_reduced, fill_reduced, friction_rows_hold
from twip.params import RobotParams
from twip.references import command_reference_horizon
from twip.solvers import DaqpSolver

PARAMS = RobotParams()
pytestmark = pytest.mark.skipif(not ENABLED, reason="the reduction is taken with numba only")


def cases(seed: int, count: int, horizon: int = 6):
    """Seeded tilted, moving, turning states with moving references (some saturating)."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-4, 4), rng.uniform(-4, 4)])
        dq = np.array([rng.uniform(-2, 2), rng.uniform(-12, 12), rng.uniform(-12, 12)])
        x_ref = command_reference_horizon(rng.uniform(-1, 1), rng.uniform(-1, 1), horizon, 0.1,
                                          position=rng.uniform(-1, 1),
                                          com_height=PARAMS.axle_to_com)
        yield q, dq, x_ref, rng.uniform(-1, 1)


def full_solution(controller: DMDMPC) -> np.ndarray:
    """DAQP's solution of the controller's full condensed QP as it stands."""
    qp, v = controller.qp, controller._workspace.views
    result = DaqpSolver().solve_finite(qp.H, qp.g, qp.C, v["daqp_upper"], v["daqp_lower"],
                                       controller._sense)
    assert result.success
    return result.x


@pytest.mark.parametrize(("params", "changes", "horizon", "reducible"), [
    (PARAMS, {}, 6, True), (PARAMS, {}, 12, True),
    (PARAMS, {"couple_body_wheels": False}, 6, True),
    (PARAMS, {"friction_cone": False}, 6, True),
    # a slippery floor: the friction rows bind (the full QP is solved then)
    (RobotParams(friction_coefficient=0.02), {}, 6, False)])
def test_the_step_solves_the_full_qp(params, changes, horizon, reducible) -> None:
    """Each tick's solution is DAQP's of the full QP to 1e-9, reduced or not."""
    controller = DMDMPC(params, MPCConfig(horizon=horizon, **changes))
    reduced = controller._reduced
    used = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for q, dq, x_ref, yaw in cases(5, 40, horizon):
            controller.step(q, dq, x_ref, yaw)
            if not controller.last.success:
                continue
            inputs = controller.last.inputs  # ū + ξ Nᵀ of the step's solution ξ
            expected = full_solution(controller)
            qp, v = controller.qp, controller._workspace.views
            np.testing.assert_allclose(inputs, qp.inputs(expected), rtol=0.0, atol=1e-9)
            exact = fill_reduced(qp.H, qp.g, qp.C, v["daqp_upper"], v["daqp_lower"],
                                 controller._sense, reduced.data, reduced.plan)
            used += bool(exact and friction_rows_hold(qp.C, v["daqp_upper"], v["daqp_lower"],
                                                       expected, reduced.plan))
    if reducible:  # on a normal floor the reduced solution stands at some ticks
        assert used > 0


def test_the_slippery_floor_needs_the_full_qp_at_some_ticks() -> None:
    """With μ = 0.02 some ticks' reduced solutions break a friction row (the check bites)."""
    controller = DMDMPC(RobotParams(friction_coefficient=0.02), MPCConfig())
    reduced, broken = controller._reduced, 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for q, dq, x_ref, yaw in cases(5, 40):
            controller.step(q, dq, x_ref, yaw)
            qp, v = controller.qp, controller._workspace.views
            solver = DaqpSolver()
            if not fill_reduced(qp.H, qp.g, qp.C, v["daqp_upper"], v["daqp_lower"],
                                controller._sense, reduced.data, reduced.plan):
                continue
            result = solver.solve_finite(reduced.H, reduced.g, reduced.C, reduced.upper,
                                         reduced.lower, reduced.sense)
            x = expand_reduced(result.x, reduced.plan, np.empty(qp.size))
            broken += not friction_rows_hold(qp.C, v["daqp_upper"], v["daqp_lower"], x,
                                             reduced.plan)
    assert broken > 0


def test_a_fixed_load_split_is_not_reduced() -> None:
    """With the load split fixed (an equality), the reduction is refused: the full QP."""
    controller = DMDMPC(PARAMS, MPCConfig(load_split="centripetal"))
    q, dq, x_ref, yaw = next(cases(2, 1))
    controller.step(q, dq, x_ref, yaw)
    qp, v, reduced = controller.qp, controller._workspace.views, controller._reduced
    assert not fill_reduced(qp.H, qp.g, qp.C, v["daqp_upper"], v["daqp_lower"],
                            controller._sense, reduced.data, reduced.plan)


def test_a_coupled_load_split_is_not_reduced() -> None:
    """A load split that the cost couples to the torques (H off-diagonal) is not dropped."""
    controller = DMDMPC(PARAMS, MPCConfig())
    q, dq, x_ref, yaw = next(cases(2, 1))
    controller.step(q, dq, x_ref, yaw)
    qp, v, reduced = controller.qp, controller._workspace.views, controller._reduced
    args = (qp.g, qp.C, v["daqp_upper"], v["daqp_lower"], controller._sense, reduced.data,
            reduced.plan)
    assert fill_reduced(qp.H, *args)
    H = qp.H.copy()
    H[2, 0] = H[0, 2] = 1e-12
    assert not fill_reduced(H, *args)
    g = qp.g.copy()
    g[5] = 1e-12
    assert not fill_reduced(qp.H, g, *args[1:])
