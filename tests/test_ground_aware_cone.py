"""The friction cone on a measured load (``friction_load="measured"``) and shared torque bounds."""

from __future__ import annotations

import numpy as np
import pytest

from twip.actuator_health import find_torque_bounds, update_torque_bounds
from twip.decomposition import StackedInput
from twip.exceptions import ParameterError
from twip.ground_aware import GroundAwareController, SlipDetector, find_measured_cone, normal_load
from twip.mpc.config import MPCConfig
from twip.mpc.controller import DMDMPC
from twip.params import RobotParams
from twip.references import command_reference_horizon

PARAMS = RobotParams()
TILT = (np.array([0.3, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]))


def _mpc(**fields: object) -> DMDMPC:
    return DMDMPC(PARAMS, MPCConfig(**fields))


def _plan(ctrl: DMDMPC) -> tuple[np.ndarray, np.ndarray]:
    """Step the tilted robot from rest; return (torques (2,), stacked inputs (N−1, 10))."""
    ctrl.reset()
    rest = command_reference_horizon(0.0, 0.0, ctrl.config.horizon, 0.1,
                                     com_height=PARAMS.axle_to_com)
    tau = ctrl.step(*TILT, rest)
    return np.asarray(tau), np.asarray(ctrl.last.inputs)


def test_the_default_cone_is_the_plans_own() -> None:
    ctrl = _mpc()
    assert ctrl.qp.G_friction.shape == (4, 10) and not ctrl.qp.measured_load
    assert find_measured_cone(ctrl) is None
    with pytest.raises(ParameterError, match="friction_load"):
        ctrl.qp.set_cone_load(np.array([50.0, 50.0]))
    with pytest.raises(ParameterError, match="friction_load"):
        MPCConfig(friction_load="sensed")


def test_a_measured_load_bounds_each_wheels_ground_force() -> None:
    """|f_j| <= mu n_j at every step of the plan, for the load set; not for the plan's."""
    ctrl = _mpc(friction_load="measured")
    assert find_measured_cone(ctrl) is ctrl.qp
    mu = PARAMS.friction_coefficient
    _, free = _plan(_mpc(friction_cone=False))
    forces = free[:, [StackedInput.F_R, StackedInput.F_L]]
    small = 0.5 * float(np.max(np.abs(forces))) / mu  # half what the free plan asks
    ctrl.qp.set_cone_load(np.array([small, 2.0 * small]))
    _, inputs = _plan(ctrl)
    f = inputs[:, [StackedInput.F_R, StackedInput.F_L]]
    assert np.all(np.abs(f[:, 0]) <= mu * small + 1e-6)
    assert np.all(np.abs(f[:, 1]) <= 2.0 * mu * small + 1e-6)
    assert np.max(np.abs(f[:, 0])) == pytest.approx(mu * small, rel=1e-6)  # it binds
    # a load the plan never reaches: the plan of the QP without the cone
    ctrl.qp.set_cone_load(np.full(2, 1e6))
    tau, _ = _plan(ctrl)
    tau_free, _ = _plan(_mpc(friction_cone=False))
    np.testing.assert_allclose(tau, tau_free, atol=1e-9)
    # a wheel off the ground (a negative load) carries no ground force
    ctrl.qp.set_cone_load(np.array([-5.0, 1e6]))
    _, inputs = _plan(ctrl)
    assert np.max(np.abs(inputs[:, StackedInput.F_R])) <= 1e-6


def test_the_torque_carries_the_wheels_inertia_beyond_mu_n_r() -> None:
    """On a measured cone a wheel's torque is f R + I_w theta'': beyond mu n R when it spins up."""
    ctrl = _mpc(friction_load="measured")
    mu, R = PARAMS.friction_coefficient, PARAMS.wheel_radius
    _, free = _plan(_mpc(friction_cone=False))
    load = 0.5 * float(np.max(np.abs(free[:, StackedInput.F_R]))) / mu
    ctrl.qp.set_cone_load(np.full(2, load))
    tau, _ = _plan(ctrl)
    assert np.all(np.abs(tau) > mu * load * R)


class _Sensing:
    def __init__(self, params: RobotParams, load: float) -> None:
        self.ground = SlipDetector(params)
        self.load = load
        self.wheel_radius = params.wheel_radius


def test_the_ground_wrapper_sets_the_cone_each_tick() -> None:
    from twip.model import STATE_SIZE
    from twip.references import CommandReference
    from twip.simulation import Observation

    ctrl = _mpc(friction_load="measured")
    load = normal_load(PARAMS, 0.0, 0.0, 0.0)
    sensing = _Sensing(PARAMS, 0.5 * load)
    ground = GroundAwareController(ctrl, sensing, PARAMS, cone_in_plan=True, cone_margin=0.9)
    ground.control(Observation(time=0.0, state=np.zeros(STATE_SIZE)),
                   CommandReference.for_robot(PARAMS))
    mu = PARAMS.friction_coefficient
    np.testing.assert_allclose(ctrl.qp.G_friction[:, -1], mu * 0.9 * 0.25 * load)
    with pytest.raises(ParameterError, match="cone_in_plan"):
        GroundAwareController(_mpc(), sensing, PARAMS, cone_in_plan=True)
    with pytest.raises(ParameterError, match="cone_margin"):
        GroundAwareController(ctrl, sensing, PARAMS, cone_margin=0.0)


def test_two_writers_bound_the_qp_by_the_smaller_limit() -> None:
    """Actuator health and the ground's grip write into one QP: the smaller limit holds."""
    ctrl = _mpc()
    health, ground = find_torque_bounds(ctrl), find_torque_bounds(ctrl)
    assert health is not None and ground is not None
    update_torque_bounds(health, np.array([6.0, 12.0]))
    update_torque_bounds(ground, np.array([9.0, 9.0]), writer="ground_aware")
    np.testing.assert_array_equal(ground.upper[ground.right], 6.0)
    np.testing.assert_array_equal(ground.lower[ground.left], -9.0)
    update_torque_bounds(health, np.array([12.0, 12.0]))  # healthy again: the grip holds
    np.testing.assert_array_equal(health.upper[health.right], 9.0)
    update_torque_bounds(ground, np.array([12.0, 12.0]), writer="ground_aware")
    np.testing.assert_array_equal(health.upper[health.right], PARAMS.max_torque)
