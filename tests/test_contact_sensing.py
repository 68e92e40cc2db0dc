"""Tests of ContactAwareSensing (twip.contact_sensing) and of push scaling on any robot."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from twip.contact_sensing import ContactAwareSensing, default_sensing
from twip.model import GroundForces, State
from twip.params import RobotParams
from twip.scenarios import get_scenario, push_scale, run_scenario, scale_push_forces
from twip.simulation import Observation

PARAMS = RobotParams()


def _observation(
    t: float,
    rates: tuple[float, float],
    angles: tuple[float, float],
    contact: tuple[float, float],
    dphi: float = 0.0,
) -> Observation:
    state = np.zeros(9)
    state[[State.THETA_R, State.THETA_L]] = angles
    state[[State.DTHETA_R, State.DTHETA_L]] = rates
    state[State.DPHI] = dphi
    return Observation(time=t, state=state, contact=np.array(contact, dtype=float))


def test_grounded_observations_pass_through_unchanged() -> None:
    """With both wheels down, the controller sees the true observation itself."""
    sensing = ContactAwareSensing(PARAMS)
    first = _observation(0.0, (1.0, 1.0), (0.0, 0.0), (1.0, 1.0))
    sensing.reset(first)
    second = _observation(0.01, (2.0, 1.5), (0.01, 0.01), (1.0, 1.0))
    assert sensing.measure(second) is second
    assert sensing.summary() == {"events": 0, "airborne_ticks": 0, "longest_airborne_s": 0.0}


def test_airborne_wheels_hold_the_grounded_speed_and_odometry_continues() -> None:
    """In the air the wheel rates are the last grounded ones, the angles their integral.

    On touch-down the angles continue from there (no jump from the free spin).
    """
    sensing = ContactAwareSensing(PARAMS)
    sensing.reset(_observation(0.0, (3.0, 3.0), (0.0, 0.0), (1.0, 1.0)))
    sensing.measure(_observation(0.01, (3.0, 3.0), (0.03, 0.03), (1.0, 1.0)))
    # lift-off: the wheels spin up to 40 rad/s in the air, the body pitches at 1 rad/s
    seen = sensing.measure(_observation(0.02, (40.0, 38.0), (0.4, 0.38), (0.0, 0.0), dphi=1.0))
    assert np.allclose(seen.state[[State.DTHETA_R, State.DTHETA_L]], 3.0)
    assert np.allclose(seen.state[[State.THETA_R, State.THETA_L]], 0.06)
    assert seen.state[State.DPHI] == 1.0  # the IMU's pitch rate is kept
    seen = sensing.measure(_observation(0.03, (50.0, 45.0), (0.85, 0.8), (1.0, 0.0)))
    assert np.allclose(seen.state[[State.THETA_R, State.THETA_L]], 0.09)
    # touch-down: the measured angle 1.2 jumped; the controller's continues from 0.12
    seen = sensing.measure(_observation(0.04, (2.0, 2.0), (1.2, 1.15), (1.0, 1.0)))
    assert np.allclose(seen.state[[State.THETA_R, State.THETA_L]], 0.12)
    assert np.allclose(seen.state[[State.DTHETA_R, State.DTHETA_L]], 2.0)
    seen = sensing.measure(_observation(0.05, (2.0, 2.0), (1.22, 1.17), (1.0, 1.0)))
    assert np.allclose(seen.state[[State.THETA_R, State.THETA_L]], 0.14)
    summary = sensing.summary()
    assert summary["events"] == 1 and summary["airborne_ticks"] == 2
    assert summary["longest_airborne_s"] == pytest.approx(0.01)


def test_unknown_contact_falls_back_on_the_normal_forces() -> None:
    """A NaN contact is judged from the normal forces (<= min_normal_force: airborne)."""
    sensing = ContactAwareSensing(PARAMS)
    ground = GroundForces(tangential=np.zeros(2), normal=np.array([0.0, 50.0]), lateral=0.0)
    observation = Observation(time=0.0, state=np.zeros(9), ground=ground)
    assert not sensing.grounded(observation)
    ground = GroundForces(tangential=np.zeros(2), normal=np.array([5.0, 50.0]), lateral=0.0)
    assert sensing.grounded(Observation(time=0.0, state=np.zeros(9), ground=ground))


def test_default_sensing_is_contact_aware_on_mujoco_only() -> None:
    """MuJoCo runs get ContactAwareSensing by default; the built-in plant none."""
    assert isinstance(default_sensing("mujoco", PARAMS), ContactAwareSensing)
    assert default_sensing("builtin", PARAMS) is None


def test_push_scale_is_the_weight_ratio() -> None:
    """Pushes scale by the weight ratio (1 for the paper's robot), offsets by the track."""
    assert push_scale(PARAMS) == 1.0
    small = PARAMS.replace(body_mass=4.0, wheel_mass=0.5, gravity=9.0)
    assert push_scale(small) == pytest.approx(5.0 * 9.0 / (20.0 * 9.81))
    pushes = get_scenario("station-keeping").build_pushes(PARAMS)
    scaled = scale_push_forces(pushes, 0.25, 0.5)
    for before, after in zip(pushes, scaled, strict=True):
        assert after.force[0] == 0.25 * before.force[0]
        assert after.point[1] == 0.5 * before.point[1] and after.point[2] == before.point[2]
    assert scale_push_forces(pushes, 1.0) == pushes


def test_scenario_scales_pushes_for_another_robot_and_can_switch_off() -> None:
    """run_scenario records the scale and applies it; scale_pushes=False keeps the forces."""
    small = PARAMS.replace(body_mass=4.0, wheel_mass=0.5)
    scenario = get_scenario("station-keeping").replace(robot=small.to_dict(), duration=2.1)
    run = run_scenario(scenario)
    assert run.push_scale == pytest.approx(5.0 / 20.0)
    assert abs(run.pushes[0].force[0]) == pytest.approx(0.25 * 120.0)
    kept = run_scenario(scenario.replace(scale_pushes=False))
    assert kept.push_scale == 1.0 and abs(kept.pushes[0].force[0]) == 120.0
    assert scenario.replace(scale_pushes=False).to_dict()["scale_pushes"] is False
    assert "scale_pushes" not in scenario.to_dict()


def test_a_replaced_state_keeps_every_other_field() -> None:
    """The measured observation differs from the true one in its state only, field by field."""
    import dataclasses

    from twip.contact_sensing import _with_state

    true = Observation(time=0.3, state=np.arange(9.0),
                       ground=GroundForces(tangential=np.ones(2), normal=np.full(2, 9.0),
                                           lateral=0.5),
                       slip=np.array([0.1, 0.2]), applied_torque=np.array([1.0, -1.0]),
                       contact=np.array([1.0, 0.0]), body_velocity=np.array([0.4, 0.1]))
    state = -np.arange(9.0)
    seen = _with_state(true, state)
    assert seen.state is state
    for field in dataclasses.fields(Observation):
        if field.name != "state":
            assert getattr(seen, field.name) is getattr(true, field.name), field.name


def _moving(t: float, rates: tuple[float, float], contact: tuple[float, float],
            body: tuple[float, float]) -> Observation:
    """An observation of a plant that reports the body's motion ``[v, ψ̇]``."""
    observation = _observation(t, rates, (0.0, 0.0), contact)
    return dataclasses.replace(observation, body_velocity=np.array(body, dtype=float))


def _seen_speed_and_yaw_rate(seen: Observation) -> tuple[float, float]:
    right, left = seen.state[State.DTHETA_R], seen.state[State.DTHETA_L]
    R, W = PARAMS.wheel_radius, PARAMS.wheel_distance
    return 0.5 * R * (right + left), R * (right - left) / W


def test_slipping_wheels_give_the_gyroscopes_yaw_rate_and_their_own_speed() -> None:
    """On the ground the yaw rate seen is the body's (the gyro's), the speed the wheels'.

    The slipping wheels' difference reads 4 rad/s; the body turns at -0.3 rad/s.
    """
    sensing = ContactAwareSensing(PARAMS)
    sensing.reset(_observation(0.0, (0.0, 0.0), (0.0, 0.0), (1.0, 1.0)))
    R, W = PARAMS.wheel_radius, PARAMS.wheel_distance
    spread = 4.0 * W / R  # the wheels' difference of a 4 rad/s yaw rate
    observation = _moving(0.01, (-10.0 + spread / 2, -10.0 - spread / 2), (1.0, 1.0),
                          (-0.9, -0.3))
    true_rates = observation.state[[State.DTHETA_R, State.DTHETA_L]].copy()
    seen = sensing.measure(observation)
    speed, yaw_rate = _seen_speed_and_yaw_rate(seen)
    assert speed == pytest.approx(-10.0 * R) and yaw_rate == pytest.approx(-0.3)
    assert np.array_equal(observation.state[[State.DTHETA_R, State.DTHETA_L]], true_rates)
    off = ContactAwareSensing(PARAMS, gyro_yaw_rate=False)
    off.reset(_observation(0.0, (0.0, 0.0), (0.0, 0.0), (1.0, 1.0)))
    assert off.measure(observation) is observation


def test_in_the_air_the_speed_is_the_bodys_and_the_odometry_integrates_it() -> None:
    """Airborne on a plant that reports the body's motion: its speed, not the held one.

    A contact that opens and closes within a tick leaves the floor braking the robot;
    the held speed (3 rad/s of wheel rate) would go stale while the body slows down.
    """
    R = PARAMS.wheel_radius
    sensing = ContactAwareSensing(PARAMS, airborne_speed="body")
    sensing.reset(_observation(0.0, (3.0, 3.0), (0.0, 0.0), (1.0, 1.0)))
    sensing.measure(_moving(0.01, (3.0, 3.0), (1.0, 1.0), (3.0 * R, 0.0)))
    seen = sensing.measure(_moving(0.02, (40.0, 20.0), (0.0, 1.0), (2.0 * R, 0.5)))
    speed, yaw_rate = _seen_speed_and_yaw_rate(seen)
    assert speed == pytest.approx(2.0 * R) and yaw_rate == pytest.approx(0.5)
    seen = sensing.measure(_moving(0.03, (45.0, 15.0), (0.0, 1.0), (-1.0 * R, 0.0)))
    assert _seen_speed_and_yaw_rate(seen)[0] == pytest.approx(-1.0 * R)
    # the wheel angles integrate the rates behind the view: 0.01 s of 2 and of -1 rad/s
    assert np.allclose(seen.state[[State.THETA_R, State.THETA_L]], 0.01 * (2.0 - 1.0))
    # a plant whose body speed is unknown (NaN) gets the held speed
    seen = sensing.measure(_moving(0.04, (45.0, 15.0), (0.0, 1.0), (np.nan, 0.0)))
    assert _seen_speed_and_yaw_rate(seen)[0] == pytest.approx(-1.0 * R)
    held = ContactAwareSensing(PARAMS)  # the default holds it
    held.reset(_observation(0.0, (3.0, 3.0), (0.0, 0.0), (1.0, 1.0)))
    held.measure(_moving(0.01, (3.0, 3.0), (1.0, 1.0), (3.0 * R, 0.0)))
    seen = held.measure(_moving(0.02, (40.0, 20.0), (0.0, 1.0), (2.0 * R, 0.5)))
    assert _seen_speed_and_yaw_rate(seen)[0] == pytest.approx(3.0 * R)


def test_an_unknown_airborne_speed_is_refused() -> None:
    """``airborne_speed`` is one of its named choices, and the error names them."""
    from twip.exceptions import ConfigError

    with pytest.raises(ConfigError, match=r"held, body.*'imu'"):
        ContactAwareSensing(PARAMS, airborne_speed="imu")
    for plant in ("builtin", "mujoco"):  # refused on every plant, used or not
        with pytest.raises(ConfigError, match=r"held, body.*'imu'"):
            default_sensing(plant, PARAMS, airborne_speed="imu")


def test_in_the_air_the_speed_is_held_and_the_yaw_rate_is_the_gyroscopes() -> None:
    """Airborne, held (the default): the last grounded speed, the gyro's live yaw rate."""
    sensing = ContactAwareSensing(PARAMS)
    sensing.reset(_observation(0.0, (3.0, 3.0), (0.0, 0.0), (1.0, 1.0)))
    sensing.measure(_moving(0.01, (3.0, 3.0), (1.0, 1.0), (0.3, 0.0)))
    seen = sensing.measure(_moving(0.02, (40.0, 20.0), (0.0, 1.0), (0.1, 0.5)))
    speed, yaw_rate = _seen_speed_and_yaw_rate(seen)
    assert speed == pytest.approx(3.0 * PARAMS.wheel_radius)
    assert yaw_rate == pytest.approx(0.5)
    seen = sensing.measure(_moving(0.03, (45.0, 15.0), (0.0, 1.0), (0.3, -0.2)))
    assert _seen_speed_and_yaw_rate(seen)[1] == pytest.approx(-0.2)
    assert sensing.summary()["airborne_ticks"] == 2
