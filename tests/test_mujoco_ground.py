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


@pytest.mark.parametrize("push", [False, True])
def test_tilted_floor_and_tilted_gravity_agree(push: bool) -> None:
    """The slope as a tilted floor geom and as tilted gravity: the same states and forces.

    Two implementations of one physics (the world rotated by the slope): the floor's
    frame conversions of the tilted floor (state, ground forces, pushes) are checked
    against the flat floor under tilted gravity, turning, braking and pushed.
    """
    from twip.disturbances import Push

    top = (0.0, 0.02, 2 * PARAMS.axle_to_com)
    pushes = [Push((30.0, 10.0, 0.0), top, 0.1, 0.2)] if push else []
    state = make_state(0.1, psi=0.4, dtheta=(6.0, 4.0))
    runs = []
    for slope in ("floor", "gravity"):
        plant = MujocoPlant(PARAMS, incline=SLOPE, slope=slope)
        obs = plant.reset(state)
        states, forces = [obs.state], [np.r_[obs.ground.tangential, obs.ground.normal]]
        for _ in range(40):
            obs = plant.step((HOLD - 0.3, HOLD), 0.01, pushes)
            states.append(obs.state)
            forces.append(np.r_[obs.ground.tangential, obs.ground.normal])
        runs.append((np.array(states), np.array(forces), plant))
    (floor, floor_forces, tilted), (gravity, gravity_forces, _) = runs
    np.testing.assert_allclose(floor, gravity, rtol=0, atol=1e-6)
    np.testing.assert_allclose(floor_forces, gravity_forces, rtol=0, atol=1e-4)
    # and the tilted floor is tilted: its normal leans back, and the axle moved along it
    normal = tilted.data.geom_xmat[tilted._floor].reshape(3, 3)[:, 2]
    np.testing.assert_allclose(normal, [-math.sin(SLOPE), 0.0, math.cos(SLOPE)], atol=1e-12)
    x, y = floor[-1, State.X], floor[-1, State.Y]
    assert abs(x - floor[0, State.X]) > 0.05
    height = PARAMS.wheel_radius - tilted.static_sink
    expected = [x * math.cos(SLOPE) - height * math.sin(SLOPE), y,
                x * math.sin(SLOPE) + height * math.cos(SLOPE)]
    np.testing.assert_allclose(tilted.data.qpos[0:3], expected, rtol=0, atol=1e-4)


def test_a_bad_slope_mode_is_refused() -> None:
    """A slope mode other than "floor" or "gravity" raises ParameterError."""
    from twip.exceptions import ParameterError

    with pytest.raises(ParameterError, match="slope"):
        MujocoPlant(PARAMS, incline=SLOPE, slope="tilted")
