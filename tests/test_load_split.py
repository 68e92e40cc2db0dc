"""Tests of the per-wheel friction option :mod:`twip.mpc.load_split`."""

from __future__ import annotations

import numpy as np
import pytest

from twip import RobotParams, TWIPModel
from twip.exceptions import ParameterError
from twip.mpc import DMDMPC, MPCConfig
from twip.mpc.load_split import compute_load_split
from twip.references import command_reference_horizon

PARAMS = RobotParams()
FRICTIONLESS = PARAMS.replace(
    motor_viscous_friction=0.0, rolling_resistance_viscous=0.0, rolling_resistance_coefficient=0.0
)
#: Turning left at speed: v = 1.2 m/s, ω = 1.5 rad/s, wheel rates (v ± ωW/2)/R.
SPEED, YAW_RATE = 1.2, 1.5
TURNING_DQ = np.array([0.0, (SPEED + YAW_RATE * 0.25) / 0.1, (SPEED - YAW_RATE * 0.25) / 0.1])


@pytest.mark.parametrize(("speed", "yaw_rate"), [(1.2, 1.5), (-0.5, 2.0), (0.8, -1.0)])
def test_load_split_is_the_full_models_in_steady_turning(speed: float, yaw_rate: float) -> None:
    """Upright, turning at constant speed (zero accelerations): n_r − n_l of the full model."""
    p = FRICTIONLESS
    half = yaw_rate * p.wheel_distance / 2.0
    dq = np.array([0.0, (speed + half) / p.wheel_radius, (speed - half) / p.wheel_radius])
    model = TWIPModel(p)
    np.testing.assert_allclose(model.accelerations(np.zeros(3), dq, np.zeros(2)), 0.0, atol=1e-12)
    normal = model.ground_forces(np.zeros(3), dq, np.zeros(2)).normal
    assert compute_load_split(p, 0.0, speed, yaw_rate) == pytest.approx(
        normal[0] - normal[1], rel=1e-12)
    assert np.sign(normal[0] - normal[1]) == np.sign(speed * yaw_rate)  # the outer wheel


@pytest.mark.parametrize("solver", ["daqp", "clarabel"])
def test_plan_uses_the_fixed_split_and_each_wheels_own_cone(solver: str) -> None:
    """With load_split="centripetal" every step's v_r − v_l is the split; |f_j| ≤ μ n_j."""
    config = MPCConfig(solver=solver, load_split="centripetal")
    controller = DMDMPC(PARAMS, config)
    x_ref = command_reference_horizon(SPEED, YAW_RATE, config.horizon, config.sampling_period,
                                      com_height=PARAMS.axle_to_com)
    controller.step([0.02, 0.0, 0.0], TURNING_DQ, x_ref)
    assert controller.last.success, controller.last.status
    inputs = controller.last.inputs
    split = compute_load_split(PARAMS, 0.02, SPEED, YAW_RATE)
    assert split > 20.0  # a sizeable transfer to the outer (right) wheel
    np.testing.assert_allclose(inputs[:, 2] - inputs[:, 3], split, rtol=1e-6, atol=1e-5)
    mu = PARAMS.friction_coefficient
    for f, n in ((6, 8), (7, 9)):
        assert np.all(np.abs(inputs[:, f]) <= mu * inputs[:, n] + 1e-6)


def test_condensed_and_sparse_agree_with_the_fixed_split() -> None:
    """Condensed (DAQP) and sparse (Clarabel) give the same torques with the option on."""
    torques = []
    for solver in ("daqp", "clarabel"):
        config = MPCConfig(solver=solver, load_split="centripetal")
        x_ref = command_reference_horizon(SPEED, YAW_RATE, config.horizon,
                                          config.sampling_period, com_height=PARAMS.axle_to_com)
        torques.append(DMDMPC(PARAMS, config).step([0.02, 0.0, 0.0], TURNING_DQ, x_ref))
    np.testing.assert_allclose(torques[0], torques[1], atol=1e-5)


def test_free_split_differs_and_bad_choice_raises() -> None:
    """The paper's free split plans another split; an unknown choice raises ParameterError."""
    config = MPCConfig()
    x_ref = command_reference_horizon(SPEED, YAW_RATE, config.horizon, config.sampling_period,
                                      com_height=PARAMS.axle_to_com)
    free = DMDMPC(PARAMS, config)
    free.step([0.02, 0.0, 0.0], TURNING_DQ, x_ref)
    split = compute_load_split(PARAMS, 0.02, SPEED, YAW_RATE)
    assert np.max(np.abs(free.last.inputs[:, 2] - free.last.inputs[:, 3] - split)) > 1.0
    with pytest.raises(ParameterError, match="load_split"):
        MPCConfig(load_split="roll")


def test_dropping_the_coupling_kinematics_warns_loudly() -> None:
    """couple_body_wheels=False warns UncoupledKinematicsWarning naming (22i-j) and the fall."""
    from twip.mpc.config import UncoupledKinematicsWarning

    with pytest.warns(UncoupledKinematicsWarning, match=r"\(22i-j\).*falls"):
        MPCConfig(couple_body_wheels=False)
