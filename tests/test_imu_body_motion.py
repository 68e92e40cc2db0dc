"""Tests of the IMU on a plant whose wheels slip: it measures the body, not the wheels.

A plant whose wheels can slip or leave the floor reports the body's own motion
(:attr:`twip.simulation.Observation.body_velocity`); the simulated IMU measures that
motion, and falls back to the wheels' rolling kinematics where the plant reports none.
"""

import numpy as np
import pytest

from twip.exceptions import ShapeError
from twip.params import RobotParams
from twip.sensors import SensorSettings, SensorSuite
from twip.simulation import Observation, make_state

DT = 0.01


def test_imu_measures_the_body_velocity_the_plant_reports():
    """Wheels at 10 rad/s but the body still (spinning in place): the IMU sees no motion."""
    params = RobotParams()
    settings = SensorSettings(gyro_noise_density=0.0, gyro_bias_random_walk=0.0,
                              accel_noise_density=0.0, imu_height=0.0)
    suite = SensorSuite(settings, params)
    spinning = [make_state(dtheta=(10.0 + 5.0 * k, 10.0 + 5.0 * k)) for k in range(5)]
    still = np.zeros(2)
    suite.reset(Observation(0.0, spinning[0], body_velocity=still))
    read = [suite.read(Observation(k * DT, s, body_velocity=still)) for k, s in enumerate(spinning)]
    assert np.allclose(read[-1].accel, [0.0, 0.0, params.gravity])
    # the same states without the plant's body velocity: rolling, 5 rad/s per tick → 50 m/s²·R
    suite.reset(Observation(0.0, spinning[0]))
    rolling = [suite.read(Observation(k * DT, s)) for k, s in enumerate(spinning)]
    assert rolling[-1].accel[0] == pytest.approx(5.0 / DT * params.wheel_radius)
    # a body turning at 0.7 rad/s with the wheels not differential: the gyro sees the body
    turning = np.array([0.0, 0.7])
    suite.reset(Observation(0.0, spinning[0], body_velocity=turning))
    gyro = suite.read(Observation(DT, spinning[1], body_velocity=turning)).gyro
    assert gyro[2] == pytest.approx(0.7)


def test_mujoco_plant_reports_the_body_velocity():
    """Rolling: the body's speed is the wheels'; on ice the wheels spin, the body does not."""
    mujoco_plant = pytest.importorskip("twip.plants.mujoco")
    params = RobotParams()
    plant = mujoco_plant.MujocoPlant(params)
    plant.reset(make_state(0.0, dtheta=(5.0, 3.0)))
    obs = plant.step(np.zeros(2), 0.1)
    R, W = params.wheel_radius, params.wheel_distance
    rolling = 0.5 * R * (obs.state[7] + obs.state[8]), R / W * (obs.state[7] - obs.state[8])
    assert obs.body_velocity is not None
    assert obs.body_velocity == pytest.approx(rolling, abs=2e-3)
    ice = mujoco_plant.MujocoPlant(params.replace(friction_coefficient=0.02))
    ice.reset(make_state(0.0))
    for _ in range(20):
        obs = ice.step(np.array([-3.0, -3.0]), 0.01)
    wheels = 0.5 * R * (obs.state[7] + obs.state[8])
    assert abs(wheels) > 1.0
    assert abs(obs.body_velocity[0]) < 0.2 * abs(wheels)


def test_a_body_velocity_of_the_wrong_shape_is_refused():
    """A plant that reports [vx, vy, vz] instead of [v, ψ̇] gets a clear error."""
    suite = SensorSuite(SensorSettings(), RobotParams())
    state = make_state(0.0)
    with pytest.raises(ShapeError, match="body_velocity"):
        suite.reset(Observation(0.0, state, body_velocity=np.zeros(3)))
        suite.read(Observation(DT, state, body_velocity=np.zeros(3)))
