"""The MuJoCo plant's rolling resistance and incline against the built-in plant, open loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twip import RobotParams, State, TWIPPlant, make_state

pytest.importorskip("twip.plants.mujoco", reason="needs MuJoCo: pip install 'twip-mpc[mujoco]'")

from twip.plants.mujoco import MujocoPlant

PARAMS = RobotParams()
SLOPE = math.radians(5.0)
HOLD = -PARAMS.wheel_radius * PARAMS.total_mass * PARAMS.gravity * math.sin(SLOPE) / 2.0


def trajectory(plant, state: np.ndarray, tau, steps: int = 60) -> np.ndarray:
    """Return the states of ``plant`` under constant torques at 100 Hz."""
    states = [plant.reset(state).state]
    for _ in range(steps):
        states.append(plant.step(tau, 0.01).state)
    return np.array(states)


@pytest.mark.parametrize(("incline", "state", "tau"), [
    (0.0, make_state(0.0135, dtheta=(10.0, 10.0)), (-0.996, -0.996)),  # 1 m/s, near steady
    (SLOPE, make_state(0.1105), (HOLD, HOLD)),  # held still on 5°
    (SLOPE, make_state(0.1, psi=0.4, dtheta=(6.0, 4.0)), (HOLD - 0.3, HOLD)),  # turning uphill
])
def test_mujoco_follows_the_builtin_plant_with_rolling_resistance_and_slope(incline, state, tau):
    """Same rolling resistance and slope: MuJoCo agrees with the built-in plant to 1e-4."""
    builtin = trajectory(TWIPPlant(PARAMS, incline=incline, rtol=1e-10, atol=1e-12), state, tau)
    mujoco = trajectory(MujocoPlant(PARAMS, incline=incline), state, tau)
    error = np.max(np.abs(mujoco - builtin), axis=0)
    assert error[State.PHI] < 1e-4
    assert max(error[State.X], error[State.Y]) < 1e-4
    assert max(error[State.DTHETA_R], error[State.DTHETA_L]) < 1e-2  # [rad/s]


def test_rolling_resistance_decelerates_mujoco_as_the_builtin_plant() -> None:
    """Without the couples the 1 m/s robot keeps going faster: the couples act in MuJoCo."""
    state, tau = make_state(0.0135, dtheta=(10.0, 10.0)), (-0.996, -0.996)
    free = PARAMS.replace(rolling_resistance_viscous=0.0, rolling_resistance_coefficient=0.0)
    with_rolling = trajectory(MujocoPlant(PARAMS), state, tau)
    without = trajectory(MujocoPlant(free), state, tau)
    assert without[-1, State.X] - with_rolling[-1, State.X] > 1e-3
