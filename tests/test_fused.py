"""The one compiled call per tick and the live simple bounds of the condensed QP."""

from __future__ import annotations

import numpy as np
import pytest

from twip.decomposition import StackedInput
from twip.mpc import DMDMPC, MPCConfig
from twip.mpc.condensed import CondensedQP
from twip.mpc.fused import BLOCKS, TickWorkspace
from twip.params import RobotParams
from twip.references import command_reference_horizon

PARAMS = RobotParams()
L = PARAMS.axle_to_com


def cases(seed: int, count: int):
    """Seeded tilted, moving, turning states with moving references."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-4, 4), rng.uniform(-4, 4)])
        dq = np.array([rng.uniform(-1, 1), rng.uniform(-6, 6), rng.uniform(-6, 6)])
        x_ref = command_reference_horizon(rng.uniform(-1, 1), rng.uniform(-1, 1), 6, 0.1,
                                          position=rng.uniform(-1, 1), com_height=L)
        yield q, dq, x_ref, rng.uniform(-1, 1)


@pytest.mark.parametrize("changes", [{}, {"friction_cone": False}, {"motor_speed_limit": False},
                                     {"couple_body_wheels": False}, {"linearization": "jacobian"}])
def test_one_compiled_call_equals_the_separate_kernels(changes) -> None:
    """The fused tick writes the H, g, C and bounds that fill_tick + plain-numpy condense give."""
    ctrl = DMDMPC(PARAMS, MPCConfig(**changes))
    reference = DMDMPC(PARAMS, MPCConfig(**changes))
    plain = CondensedQP(reference.model, PARAMS, reference.config, compiled=False)
    for q, dq, x_ref, yaw in cases(3, 6):
        ctrl.step(q, dq, x_ref, yaw)
        plain.update(reference._tick(q, dq, x_ref, yaw))
        for name in ("H", "g", "C", "lower", "upper", "N", "u_bar"):
            np.testing.assert_allclose(getattr(ctrl.qp, name), getattr(plain, name),
                                       rtol=1e-12, atol=1e-9, err_msg=name)
        views = ctrl._workspace.views
        np.testing.assert_array_equal(views["daqp_upper"], np.minimum(plain.upper, 1e20))
        np.testing.assert_array_equal(views["daqp_lower"], np.maximum(plain.lower, -1e20))


def test_workspace_views_share_one_array() -> None:
    """Every block is a view into the one data array, in BLOCKS order, without overlap."""
    arrays = {name: np.full((2, 3) if i % 2 else (4,), float(i)) for i, name in enumerate(BLOCKS)}
    workspace = TickWorkspace(arrays)
    for name in BLOCKS:
        view = workspace.views[name]
        assert np.shares_memory(view, workspace.data)
        np.testing.assert_array_equal(view, arrays[name])
    assert workspace.data.size == sum(a.size for a in arrays.values())
    with pytest.raises(KeyError, match="missing"):
        TickWorkspace({})


def test_load_split_fixed_through_the_live_bounds() -> None:
    """Equal bounds on index 2 of each step's block fix v_r − v_l in the plan; undo restores."""
    ctrl = DMDMPC(PARAMS)
    qp = ctrl.qp
    nf = qp.free_count
    q, dq, x_ref, yaw = next(cases(4, 1))
    ctrl.step(q, dq, x_ref, yaw)
    free_plan = ctrl.last.inputs.copy()
    split = np.array([12.0, -5.0, 3.0, 0.0, 7.5])
    qp.lower[2 : qp.size : nf] = split
    qp.upper[2 : qp.size : nf] = split
    ctrl.step(q, dq, x_ref, yaw)
    assert ctrl.last.success
    inputs = ctrl.last.inputs
    np.testing.assert_allclose(inputs[:, StackedInput.V_R] - inputs[:, StackedInput.V_L], split,
                               rtol=0, atol=1e-9)
    qp.lower[2 : qp.size : nf] = -np.inf
    qp.upper[2 : qp.size : nf] = np.inf
    ctrl.step(q, dq, x_ref, yaw)
    np.testing.assert_allclose(ctrl.last.inputs, free_plan, rtol=0, atol=1e-9)
