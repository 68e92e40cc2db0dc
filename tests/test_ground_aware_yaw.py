"""The heading and yaw rate from the gyroscope while a wheel slides (gyro_heading, gyro_yaw)."""

from __future__ import annotations

import numpy as np
import pytest

from twip.exceptions import ParameterError
from twip.ground_aware import GroundAwareEstimator
from twip.model import STATE_SIZE, State
from twip.params import RobotParams
from twip.sensors import SensorSettings
from twip.simulation import Observation

DT = 0.01


def _estimator(gyro_yaw: bool, seed: int = 3) -> GroundAwareEstimator:
    """An estimator after 0.3 s of the robot rolling forward at 1 m/s and turning at 0.5 rad/s."""
    p = RobotParams()
    est = GroundAwareEstimator(SensorSettings(estimator="complementary", seed=seed), p, p,
                               gyro_yaw=gyro_yaw)
    state = np.zeros(STATE_SIZE)
    est.reset(Observation(time=0.0, state=state.copy()))
    half = 0.5 * p.wheel_distance * 0.5
    rates = np.array([(1.0 + half) / p.wheel_radius, (1.0 - half) / p.wheel_radius])
    for k in range(1, 31):
        state[State.DTHETA_R], state[State.DTHETA_L] = rates
        state[State.THETA_R] += rates[0] * DT
        state[State.THETA_L] += rates[1] * DT
        est.measure(Observation(time=k * DT, state=state.copy()))
    assert not est.ground.any_sliding
    return est


def test_a_sliding_wheel_hands_on_the_gyroscope_turn() -> None:
    """While a wheel slides, the rates' difference is W ψ̇_gyro / R̂, their mean the encoders'."""
    p = RobotParams()
    est = _estimator(True)
    rolling = est._state()
    est.ground.sliding[:] = (True, False)  # the detector flags the right wheel
    est.gyro_yaw_rate = -2.0  # the body turns the other way round from the encoders
    sliding = est._state()
    diff = sliding[State.DTHETA_R] - sliding[State.DTHETA_L]
    assert diff == pytest.approx(p.wheel_distance / est.wheel_radius * -2.0)
    assert (sliding[State.DTHETA_R] + sliding[State.DTHETA_L]) == pytest.approx(
        rolling[State.DTHETA_R] + rolling[State.DTHETA_L], abs=1e-12)
    # the encoders' own difference was the rolling turn (+0.5 rad/s), not the gyroscope's
    assert rolling[State.DTHETA_R] - rolling[State.DTHETA_L] > 0.0
    # without gyro_yaw the slide changes nothing in what is handed on
    plain = _estimator(False)
    before = plain._state()
    plain.ground.sliding[:] = (True, False)
    plain.gyro_yaw_rate = -2.0
    assert np.array_equal(plain._state(), before)


def _after_a_spin(gyro_heading: bool) -> float:
    """The yaw error in [rad] 0.8 s after the right wheel spun 10 rad/s fast for 0.2 s.

    The robot rolls forward at 1 m/s, turning at 0.5 rad/s, throughout (the plant reports
    that body velocity, which the gyroscope reads); the detector is made to flag the
    spin's ticks, and the wheels roll on unflagged after.
    """
    p = RobotParams()
    est = GroundAwareEstimator(SensorSettings(estimator="complementary", seed=3), p, p,
                               gyro_heading=gyro_heading)
    state = np.zeros(STATE_SIZE)
    est.reset(Observation(time=0.0, state=state.copy()))
    half = 0.5 * p.wheel_distance * 0.5
    rates = np.array([(1.0 + half) / p.wheel_radius, (1.0 - half) / p.wheel_radius])
    update = est.ground.update
    for k in range(1, 131):
        state[State.DTHETA_R], state[State.DTHETA_L] = rates
        spinning = 30 <= k < 50
        extra = 10.0 if spinning else 0.0  # the right wheel spins 10 rad/s faster
        state[State.DTHETA_R] += extra
        state[State.THETA_R] += (rates[0] + extra) * DT
        state[State.THETA_L] += rates[1] * DT
        state[State.PSI] = 0.5 * k * DT
        if spinning:
            est.ground.update = lambda *args: np.ones(2, dtype=bool)  # type: ignore[method-assign]
            est.ground.sliding = np.ones(2, dtype=bool)
        est.measure(Observation(time=k * DT, state=state.copy(),
                                body_velocity=np.array([1.0, 0.5])))
        if spinning:
            est.ground.update = update  # type: ignore[method-assign]
            est.ground.sliding = np.zeros(2, dtype=bool)
    return est.psi - 0.5 * 130 * DT


def test_the_yaw_angle_is_not_pulled_to_a_spin_turn() -> None:
    """With ``gyro_heading`` the odometry is re-based while sliding: no pull to its turn."""
    # the spin is an odometry turn of R/W * 10 rad/s * 0.2 s = 0.4 rad; pulled with
    # tau_psi = 2 s, the estimate without the re-basing follows it by a good part of that
    assert _after_a_spin(False) > 0.1
    assert abs(_after_a_spin(True)) < 0.03


def test_without_a_slide_nothing_changes() -> None:
    """On rolling wheels the estimate with both options is the one without, to the bit."""
    p = RobotParams()
    runs = []
    for on in (True, False):
        est = GroundAwareEstimator(SensorSettings(estimator="complementary", seed=5), p, p,
                                   gyro_heading=on, gyro_yaw=on)
        state = np.zeros(STATE_SIZE)
        est.reset(Observation(time=0.0, state=state.copy()))
        seen = []
        for k in range(1, 80):  # rolling forward and turning slowly, no slip
            state[State.DTHETA_R], state[State.DTHETA_L] = 2.0, 1.5
            state[State.THETA_R] += 2.0 * DT
            state[State.THETA_L] += 1.5 * DT
            seen.append(np.asarray(est.measure(Observation(time=k * DT, state=state.copy())).state))
        assert not est.ground.any_sliding and est.ground.sliding_ticks == 0
        runs.append(np.array(seen))
    assert np.array_equal(runs[0], runs[1])


@pytest.mark.parametrize("name", ["gyro_heading", "gyro_yaw"])
@pytest.mark.parametrize("value", [1, "yes", None])
def test_the_options_must_be_booleans(name: str, value: object) -> None:
    with pytest.raises(ParameterError, match=name):
        GroundAwareEstimator(SensorSettings(estimator="complementary"), RobotParams(),
                             RobotParams(), **{name: value})  # type: ignore[arg-type]


def test_the_study_builds_the_heading_option() -> None:
    """``GROUND_SETTINGS`` reach the sensed row's estimator; without sensors nothing changes."""
    from twip import robustness

    setup = robustness.build_trial("dmd-mpc-ground", "sensed-combined", 0, "builtin")
    assert isinstance(setup.sensing, GroundAwareEstimator)
    assert setup.sensing.gyro_heading is True  # the adopted design (docs/robustness.md)
    assert setup.sensing.gyro_yaw is bool(robustness.GROUND_SETTINGS["gyro_yaw"])
    assert robustness.build_trial("dmd-mpc-ground", "nominal", 0, "builtin").sensing is None
