"""The grip estimate (`twip.grip_estimate`), the plan's motor-speed limit, single support."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twip.exceptions import ParameterError
from twip.grip_estimate import GripEstimate
from twip.ground_aware import GroundAwareController, SlipDetector, normal_load
from twip.model import STATE_SIZE
from twip.mpc.config import MPCConfig
from twip.mpc.controller import DMDMPC
from twip.params import RobotParams
from twip.references import CommandReference
from twip.simulation import Observation

DT = 0.01
PARAMS = RobotParams()
CONE = PARAMS.friction_coefficient * 0.5 * normal_load(PARAMS, 0.0, 0.0, 0.0)


def _slide(estimate: GripEstimate, torques, slip, radius: float = PARAMS.wheel_radius) -> float:
    """Record ``torques`` (rows of commands) gripping, then flag the right wheel sliding."""
    for tau in torques:
        estimate.update(np.zeros(2, bool), np.zeros(2), CONE, radius, DT)
        estimate.command(np.asarray(tau, float))
    return estimate.update(np.array([True, False]), np.asarray(slip, float), CONE, radius, DT)


def test_a_slide_the_torque_drove_lowers_the_cone_to_its_force() -> None:
    estimate = GripEstimate(floor=0.1, restore=math.inf)
    R = PARAMS.wheel_radius
    # the wheel's torque is -tau on the body; slip < 0 (spinning backward) with tau > 0
    tau = 0.7 * CONE * R
    factor = _slide(estimate, [[0.2 * tau, 0.0], [tau, 0.0], [0.5 * tau, 0.0]], [-1.0, 0.0])
    assert factor == pytest.approx(0.7)  # the largest recent torque's share of the cone
    assert estimate.slides == 1
    # a later slide at a larger share does not raise it
    assert _slide(estimate, [[0.9 * CONE * R, 0.0]], [-1.0, 0.0]) == pytest.approx(0.7)
    assert estimate.slides == 1


def test_a_slide_against_the_torque_or_in_the_air_says_nothing() -> None:
    estimate = GripEstimate(floor=0.1, restore=math.inf)
    R = PARAMS.wheel_radius
    # the same torque, but the wheel slides the other way (the torque brakes the slide)
    assert _slide(estimate, [[0.5 * CONE * R, 0.0]], [+1.0, 0.0]) == 1.0
    assert estimate.slides == 0


def test_the_factor_is_floored_and_restored() -> None:
    estimate = GripEstimate(floor=0.6, restore=1.0)
    factor = _slide(estimate, [[0.1 * CONE * PARAMS.wheel_radius, 0.0]], [-1.0, 0.0])
    assert factor == pytest.approx(0.6)
    for _ in range(100):  # 1 s gripping: 1 - e^-1 of the way back
        factor = estimate.update(np.zeros(2, bool), np.zeros(2), CONE, PARAMS.wheel_radius, DT)
    assert factor == pytest.approx(1.0 - 0.4 * (1.0 - DT) ** 100, rel=1e-9)
    estimate.reset()
    assert estimate.factor == 1.0 and estimate.slides == 0


@pytest.mark.parametrize(("option", "value"), [("floor", 0.0), ("floor", 1.5), ("margin", 0.0),
                                               ("restore", 0.0), ("window", 0), ("window", True)])
def test_bad_settings_are_refused(option: str, value: float) -> None:
    with pytest.raises(ParameterError):
        GripEstimate(**{option: value})


class _Sensing:
    def __init__(self, radius: float) -> None:
        self.ground = SlipDetector(PARAMS)
        self.load = normal_load(PARAMS, 0.0, 0.0, 0.0)
        self.wheel_radius = radius


def test_the_cone_in_the_plan_takes_the_grip_estimates_factor() -> None:
    mpc = DMDMPC(PARAMS, MPCConfig(friction_load="measured"))
    sensing = _Sensing(PARAMS.wheel_radius)
    estimate = GripEstimate(floor=0.5, restore=math.inf)
    ctrl = GroundAwareController(mpc, sensing, PARAMS, cone_in_plan=True, grip_estimate=estimate)
    reference = CommandReference.for_robot(PARAMS)
    ctrl.reset()
    ctrl.control(Observation(time=0.0, state=np.zeros(STATE_SIZE)), reference)
    column = mpc.qp.G_friction[:, -1]
    np.testing.assert_allclose(column, PARAMS.friction_coefficient * 0.5 * sensing.load)
    estimate.factor = 0.5
    ctrl.control(Observation(time=DT, state=np.zeros(STATE_SIZE)), reference)
    np.testing.assert_allclose(column, 0.5 * PARAMS.friction_coefficient * 0.5 * sensing.load)
    ctrl.reset()
    assert estimate.factor == 1.0


def test_the_plans_motor_speed_limit_follows_the_radius_estimate() -> None:
    mpc = DMDMPC(PARAMS, MPCConfig(friction_load="measured"))
    sensing = _Sensing(1.2 * PARAMS.wheel_radius)
    ctrl = GroundAwareController(mpc, sensing, PARAMS, cone_in_plan=True, speed_in_plan=True)

    ctrl.control(Observation(time=0.0, state=np.zeros(STATE_SIZE)),
                 CommandReference.for_robot(PARAMS))
    limit = 1.2 * PARAMS.max_motor_speed
    assert mpc.qp.max_motor_speed == pytest.approx(limit)
    workspace = getattr(mpc, "_workspace", None)
    if workspace is not None:
        assert workspace.views["scalars"][2] == pytest.approx(limit)
    ctrl.reset()
    assert mpc.qp.max_motor_speed == pytest.approx(PARAMS.max_motor_speed)
    with pytest.raises(ParameterError, match="speed_in_plan"):
        GroundAwareController(DMDMPC(PARAMS, MPCConfig(motor_speed_limit=False)), sensing,
                              PARAMS, speed_in_plan=True)


@pytest.mark.parametrize(("mode", "expected"), [("mean", [4.0, 4.0]), ("grip", [10.0, 10.0]),
                                                ("transfer", [8.0, 0.0])])
def test_single_support_modes(mode: str, expected: list[float]) -> None:
    """One wheel (the left) off the ground: what each rule gives the two wheels."""
    sensing = _Sensing(PARAMS.wheel_radius)
    ctrl = GroundAwareController(_Fixed([10.0, -2.0]), sensing, PARAMS, traction=False,
                                 single_support=mode)
    sensing.ground.update(0.0, 0.0, np.array([0.0, 1.0]), DT)  # the left spins: off
    assert sensing.ground.single_support
    np.testing.assert_allclose(ctrl.control(Observation(time=0.0, state=np.zeros(STATE_SIZE)),
                                            None), expected)
    assert ctrl.yaw_held_ticks == 1
    with pytest.raises(ParameterError, match="single_support"):
        GroundAwareController(_Fixed([0.0, 0.0]), sensing, PARAMS, single_support="both")


class _Fixed:
    """A controller that always asks the same torques."""

    control_period = DT
    name = "fixed"

    def __init__(self, tau: list[float]) -> None:
        self.tau = np.asarray(tau, dtype=float)

    def reset(self) -> None:
        pass

    def control(self, observation: Observation, reference: object) -> np.ndarray:
        return self.tau.copy()


class _Asks(_Fixed):
    """Fixed torques, over a DMD-MPC in the chain (so that the cone can be found)."""

    def __init__(self, tau: list[float], controller: DMDMPC) -> None:
        super().__init__(tau)
        self.controller = controller


def test_the_grip_estimate_records_the_torque_sent_not_the_plans() -> None:
    """A single-support tick sends the mean of the asked torques: the estimate keeps that."""
    mpc = DMDMPC(PARAMS, MPCConfig(friction_load="measured"))
    sensing = _Sensing(PARAMS.wheel_radius)
    estimate = GripEstimate(floor=0.1, restore=math.inf)
    ctrl = GroundAwareController(_Asks([10.0, -2.0], mpc), sensing, PARAMS, traction=False,
                                 cone_in_plan=True, grip_estimate=estimate)
    sensing.ground.update(0.0, 0.0, np.array([0.0, 1.0]), DT)  # the left spins: off
    sent = ctrl.control(Observation(time=0.0, state=np.zeros(STATE_SIZE)), None)
    np.testing.assert_allclose(sent, [4.0, 4.0])
    np.testing.assert_allclose(estimate._torques[-1], sent)


@pytest.mark.parametrize(("options", "field"), [
    ({"grip_estimate": True}, "grip_estimate"),
    ({"grip_estimate": GripEstimate(), "cone_in_plan": False}, "grip_estimate"),
    ({"speed_factor": "0.9"}, "speed_factor"),
    ({"speed_factor": math.nan}, "speed_factor"),
    ({"speed_in_plan": "no"}, "speed_in_plan"),
])
def test_bad_ground_options_are_refused_by_name(options: dict, field: str) -> None:
    mpc = DMDMPC(PARAMS, MPCConfig(friction_load="measured"))
    settings = {"cone_in_plan": True, **options}
    with pytest.raises(ParameterError, match=field):
        GroundAwareController(mpc, _Sensing(PARAMS.wheel_radius), PARAMS, **settings)


def test_a_speed_factor_without_a_speed_limit_names_the_factor() -> None:
    with pytest.raises(ParameterError, match="speed_factor"):
        GroundAwareController(DMDMPC(PARAMS, MPCConfig(motor_speed_limit=False)),
                              _Sensing(PARAMS.wheel_radius), PARAMS, speed_factor=0.9)


@pytest.mark.parametrize("option", ["floor", "margin", "restore"])
def test_a_setting_that_is_not_a_number_is_refused(option: str) -> None:
    with pytest.raises(ParameterError, match="a number"):
        GripEstimate(**{option: "1"})


def test_a_slide_at_the_floor_already_is_not_counted() -> None:
    estimate = GripEstimate(floor=0.6, restore=math.inf)
    _slide(estimate, [[1.0, 0.0]], [-1.0, 0.0])  # a small force: down to the floor
    assert estimate.factor == 0.6 and estimate.slides == 1
    estimate.update(np.zeros(2, bool), np.zeros(2), CONE, PARAMS.wheel_radius, DT)
    _slide(estimate, [[1.0, 0.0]], [-1.0, 0.0])
    assert estimate.factor == 0.6 and estimate.slides == 1
