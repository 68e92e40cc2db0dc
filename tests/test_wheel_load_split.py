"""Tests of `twip.load_estimate.WheelLoadSplit` and the cone's ``cone_split="lesser"``."""

from __future__ import annotations

import numpy as np
import pytest

from twip import RobotParams
from twip.exceptions import ParameterError
from twip.ground_aware import GroundAwareController, SlipDetector, normal_load
from twip.load_estimate import WheelLoadSplit
from twip.model import STATE_SIZE
from twip.mpc.config import MPCConfig
from twip.mpc.controller import DMDMPC
from twip.mpc.load_split import compute_load_split
from twip.references import CommandReference
from twip.simulation import Observation

PARAMS = RobotParams()
FRICTIONLESS = PARAMS.replace(motor_viscous_friction=0.0, rolling_resistance_viscous=0.0,
                              rolling_resistance_coefficient=0.0)


def test_a_steady_turn_matches_the_plans_centripetal_split() -> None:
    # upright, no pitch rate and no torque on a robot without friction: the turn is
    # steady (no yaw or pitch acceleration), so the roll balance is the steady turn's of
    # twip.mpc.load_split (written out by hand there); tilted, gravity accelerates the
    # pitch and the wheels, and the two differ
    split = WheelLoadSplit(FRICTIONLESS)
    for phi, speed, yaw_rate in ((0.0, 1.2, 1.5), (0.0, 0.8, -0.7), (0.0, -0.5, 0.9)):
        got = split.difference(phi, 0.0, speed, yaw_rate, np.zeros(2))
        want = compute_load_split(FRICTIONLESS, phi, speed, yaw_rate)
        assert got == pytest.approx(want, rel=1e-9, abs=1e-9)


def test_the_split_is_mirrored_by_the_turn_and_loads_the_outer_wheel() -> None:
    split = WheelLoadSplit(PARAMS)
    left = split.difference(0.05, 1.1, 0.6, 0.4, np.zeros(2))
    right = split.difference(0.05, 1.1, 0.6, -0.4, np.zeros(2))
    assert left > 0.0  # a left turn forward loads the right (outer) wheel
    assert right == pytest.approx(-left, rel=1e-9)
    assert split.difference(0.05, 1.1, 0.6, 0.0, np.zeros(2)) == pytest.approx(0.0, abs=1e-9)


def test_a_catch_pitching_while_it_turns_shifts_load_without_forward_speed() -> None:
    # the pitch rate times the yaw rate moves the body's CoM sideways (2 L cos(phi)
    # dphi dpsi) and turns its angular momentum: a load shift a steady turn has not
    split = WheelLoadSplit(PARAMS)
    shift = split.difference(0.0, 2.0, 0.0, 0.3, np.zeros(2))
    assert compute_load_split(PARAMS, 0.0, 0.0, 0.3) == 0.0
    assert shift > 5.0  # [N]: tens of newtons in a catch at 2 rad/s and a few tenths of rad/s


def test_the_split_from_the_imu_matches_pybullets_contact_forces() -> None:
    # an engine the project did not write: drive the robot into a turn while it
    # pitches, then compare the difference of its contact normal forces with the split
    # from what an IMU measures (pitch, pitch rate, axle speed, yaw rate)
    pytest.importorskip("pybullet")
    from twip.plants import build_plant

    plant = build_plant("pybullet", PARAMS)
    obs = plant.reset(np.zeros(STATE_SIZE))
    tau = np.array([-1.5, -0.5])
    for _ in range(40):
        obs = plant.step(tau, 0.01)
    assert obs.ground is not None and obs.body_velocity is not None
    measured = float(obs.ground.normal[0] - obs.ground.normal[1])
    assert abs(measured) > 10.0  # the run turns and pitches enough to tell
    speed, yaw_rate = obs.body_velocity
    model = WheelLoadSplit(PARAMS).difference(obs.phi, float(obs.dq[0]), float(speed),
                                              float(yaw_rate), tau)
    assert model == pytest.approx(measured, rel=0.01, abs=0.2)


class _Sensing:
    """A sensing that pitches forward while it turns left."""

    def __init__(self, params: RobotParams) -> None:
        self.ground = SlipDetector(params)
        self.ground.axle_speed = 0.6
        self.load = normal_load(params, 0.0, 0.0, 0.0)
        self.wheel_radius = params.wheel_radius
        self.phi, self.dphi, self.gyro_yaw_rate = 0.05, 1.1, 0.4


def test_the_lesser_split_gives_both_wheels_the_lesser_share() -> None:
    ctrl = DMDMPC(PARAMS, MPCConfig(friction_load="measured"))
    sensing = _Sensing(PARAMS)
    ground = GroundAwareController(ctrl, sensing, PARAMS, cone_in_plan=True,
                                   cone_split="lesser")
    ground.control(Observation(time=0.0, state=np.zeros(STATE_SIZE)),
                   CommandReference.for_robot(PARAMS))
    shift = abs(WheelLoadSplit(PARAMS).difference(0.05, 1.1, 0.6, 0.4, np.zeros(2)))
    mu = PARAMS.friction_coefficient
    np.testing.assert_allclose(ctrl.qp.G_friction[:, -1], mu * 0.5 * (sensing.load - shift))
    equal = GroundAwareController(DMDMPC(PARAMS, MPCConfig(friction_load="measured")),
                                  sensing, PARAMS, cone_in_plan=True)
    equal.control(Observation(time=0.0, state=np.zeros(STATE_SIZE)),
                  CommandReference.for_robot(PARAMS))
    np.testing.assert_allclose(equal._cone.G_friction[:, -1], mu * 0.5 * sensing.load)


def test_bad_splits_are_refused() -> None:
    ctrl = DMDMPC(PARAMS, MPCConfig(friction_load="measured"))
    sensing = _Sensing(PARAMS)
    with pytest.raises(ParameterError, match="cone_split"):
        GroundAwareController(ctrl, sensing, PARAMS, cone_in_plan=True, cone_split="per-wheel")
    with pytest.raises(ParameterError, match="cone_split"):  # nothing to split
        GroundAwareController(ctrl, sensing, PARAMS, cone_split="lesser")
    del sensing.gyro_yaw_rate
    with pytest.raises(ParameterError, match="gyro_yaw_rate"):
        GroundAwareController(ctrl, sensing, PARAMS, cone_in_plan=True, cone_split="lesser")
