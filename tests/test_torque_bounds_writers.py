"""Torque-bound writers of one QP: released at a reset, compared in the QP's own units."""

from __future__ import annotations

import numpy as np
import pytest

from twip.actuator_health import (
    ActuatorHealth,
    find_torque_bounds,
    release_torque_bounds,
    update_torque_bounds,
)
from twip.compensation import WheelRadiusCorrection
from twip.ground_aware import GroundAwareController, SlipDetector
from twip.model import STATE_SIZE
from twip.mpc.config import MPCConfig
from twip.mpc.controller import DMDMPC
from twip.params import RobotParams
from twip.references import CommandReference
from twip.simulation import Observation

PARAMS = RobotParams()


class _Sensing:
    """A sensing stand-in: a detector, a load in [N] and a radius in [m]."""

    def __init__(self, load: float, sliding: bool = False) -> None:
        self.ground = SlipDetector(PARAMS)
        self.ground.sliding[:] = sliding
        self.ground.since_slide = 0.0 if sliding else np.inf
        self.load = load
        self.wheel_radius = PARAMS.wheel_radius


def _upper(ctrl: DMDMPC) -> np.ndarray:
    bounds = find_torque_bounds(ctrl)
    assert bounds is not None
    return np.array([bounds.upper[bounds.right], bounds.upper[bounds.left]])


def _tick(ctrl: GroundAwareController) -> None:
    ctrl.control(Observation(time=0.0, state=np.zeros(STATE_SIZE)),
                 CommandReference.for_robot(PARAMS))


def test_releasing_every_writer_gives_the_qps_own_bounds_back() -> None:
    ctrl = DMDMPC(PARAMS, MPCConfig())
    own = _upper(ctrl).copy()
    bounds = find_torque_bounds(ctrl)
    assert bounds is not None
    update_torque_bounds(bounds, np.array([5.0, 6.0]), writer="a")
    update_torque_bounds(bounds, np.array([7.0, 4.0]), writer="b")
    np.testing.assert_array_equal(_upper(ctrl)[:, 0], [5.0, 4.0])
    release_torque_bounds(bounds, "b")
    np.testing.assert_array_equal(_upper(ctrl)[:, 0], [5.0, 6.0])
    release_torque_bounds(bounds)
    np.testing.assert_array_equal(_upper(ctrl), own)
    np.testing.assert_array_equal(-bounds.lower[bounds.right], own[0])


def test_a_new_wrapper_over_a_reused_controller_inherits_no_limit() -> None:
    """A ground wrapper's grip limit does not outlive it: a new chain starts unbounded."""
    ctrl = DMDMPC(PARAMS, MPCConfig())
    own = _upper(ctrl).copy()
    light = 0.2 * PARAMS.max_torque / (PARAMS.friction_coefficient * PARAMS.wheel_radius)
    ground = GroundAwareController(ctrl, _Sensing(light), PARAMS, grip_limit=True,
                                   grip_in_plan=True)
    ground.reset()
    _tick(ground)
    assert np.all(_upper(ctrl) < own)  # the grip limit is on the QP
    health = ActuatorHealth.for_robot(ctrl, PARAMS)  # a new chain, no ground wrapper
    health.reset()
    np.testing.assert_array_equal(_upper(ctrl), own)
    # and the ground wrapper's own reset releases its limit as well
    _ = GroundAwareController(ctrl, _Sensing(light), PARAMS, grip_in_plan=True)
    update_torque_bounds(find_torque_bounds(ctrl), np.array([3.0, 3.0]), writer="ground_aware")
    _.reset()
    np.testing.assert_array_equal(_upper(ctrl), own)


def test_both_writers_in_one_chain_bound_by_the_smaller_after_a_reset() -> None:
    """Ground outside actuator health: after the chain's reset and a tick, the min holds."""
    ctrl = DMDMPC(PARAMS, MPCConfig())
    health = ActuatorHealth.for_robot(ctrl, PARAMS)
    health.applied_effectiveness = np.array([0.5, 1.0])
    load = 2.0 * 0.8 * PARAMS.max_torque / (PARAMS.friction_coefficient * PARAMS.wheel_radius)
    ground = GroundAwareController(health, _Sensing(load), PARAMS, grip_in_plan=True)
    ground.reset()  # the chain's reset: health healthy again, no limit of either
    np.testing.assert_array_equal(_upper(ctrl)[:, 0], [PARAMS.max_torque] * 2)
    health.compensate = False  # the weak right wheel stays as set (no estimate)
    health.applied_effectiveness = np.array([0.5, 1.0])
    health._write_limits()
    _tick(ground)
    grip = 0.8 * PARAMS.max_torque
    np.testing.assert_allclose(_upper(ctrl)[:, 0], [0.5 * PARAMS.max_torque, grip])


def test_writers_through_a_radius_correction_compare_like_with_like() -> None:
    """Limits in the plant's units, outside a correction of ratio rho: kept over rho."""
    mpc = DMDMPC(PARAMS, MPCConfig())
    rho = 0.9
    chain = WheelRadiusCorrection(mpc, PARAMS.wheel_radius, rho * PARAMS.wheel_radius)
    chain.ratio = rho
    bounds = find_torque_bounds(chain)
    assert bounds is not None and bounds.scale is chain and bounds.ratio == rho
    # health: 6.5 N·m on the right in the plant's units, the ground's grip 6.3 N·m:
    # the grip is the smaller, in either units (6.3/0.9 = 7.0 < 6.5/0.9 = 7.22)
    update_torque_bounds(bounds, np.array([6.5, PARAMS.max_torque]))
    update_torque_bounds(bounds, np.array([6.3, 6.3]), writer="ground_aware")
    np.testing.assert_allclose(bounds.upper[bounds.right], 6.3 / rho)
    np.testing.assert_allclose(bounds.upper[bounds.left], 6.3 / rho)
    health = ActuatorHealth.for_robot(chain, PARAMS)
    assert health._bounds is not None and health._bounds.scale is chain


def test_grip_on_slide_bounds_only_while_a_wheel_slides() -> None:
    ctrl = DMDMPC(PARAMS, MPCConfig())
    own = _upper(ctrl).copy()
    light = 0.2 * PARAMS.max_torque / (PARAMS.friction_coefficient * PARAMS.wheel_radius)
    sensing = _Sensing(light)
    ground = GroundAwareController(ctrl, sensing, PARAMS, grip_limit=True, grip_in_plan=True,
                                   grip_on_slide=True, grip_hold=0.5)
    ground.reset()
    _tick(ground)
    np.testing.assert_array_equal(_upper(ctrl), own)  # gripping: no grip limit
    sensing.ground.sliding[:] = True
    sensing.ground.since_slide = 0.0
    _tick(ground)
    grip = 0.1 * PARAMS.max_torque
    np.testing.assert_allclose(_upper(ctrl), grip)
    sensing.ground.sliding[:] = False
    sensing.ground.since_slide = 0.3  # within the hold: still bounded
    _tick(ground)
    np.testing.assert_allclose(_upper(ctrl), grip)
    sensing.ground.since_slide = 0.6
    _tick(ground)
    np.testing.assert_array_equal(_upper(ctrl), own)
    with pytest.raises(Exception, match="grip_hold"):
        GroundAwareController(ctrl, sensing, PARAMS, grip_hold=-1.0)


def test_a_writer_never_loosens_the_qps_own_bound() -> None:
    ctrl = DMDMPC(PARAMS, MPCConfig())
    own = _upper(ctrl).copy()
    bounds = find_torque_bounds(ctrl)
    assert bounds is not None
    update_torque_bounds(bounds, np.array([2.0 * PARAMS.max_torque, 5.0]), writer="a")
    np.testing.assert_array_equal(_upper(ctrl)[0], own[0])
    np.testing.assert_array_equal(_upper(ctrl)[1], 5.0)
    np.testing.assert_array_equal(-bounds.lower[bounds.right], own[0])
