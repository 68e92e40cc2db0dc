"""Tests of the MPC step's rule (twip.tuning.sampling_period): T/T_p, finer on slow motors."""

from __future__ import annotations

import dataclasses
import math

import pytest

from twip.exceptions import ParameterError
from twip.params import RobotParams
from twip.robot_import import suggested_sampling_period
from twip.tuning import STEP_MOTOR_SPEED, default_tuning, sampling_period
from twip.zoo import generate_family

PAPER = RobotParams()
#: A short robot on big wheels (zoo-10's body and wheels), its motors' speed to be set.
SHORT = RobotParams(body_mass=2.6, wheel_mass=0.224, axle_to_com=0.18147,
                    wheel_radius=0.27745, wheel_distance=0.3, max_torque=4.07,
                    max_motor_speed=7.57)


def _time(params: RobotParams) -> float:
    return math.sqrt(params.axle_to_com / params.gravity)


def _pendulum_rule(params: RobotParams) -> float:
    """The step before the motors' factor: 0.1 s x T/T_p, rounded, within [0.01, 0.1] s."""
    return min(0.1, max(0.01, round(0.1 * _time(params) / _time(PAPER), 2)))


def test_the_papers_robot_and_fast_motors_keep_the_pendulums_step() -> None:
    """Exactly 0.1 s on the paper's robot; T/T_p wherever ω_max T >= 1.5."""
    assert sampling_period(PAPER) == 0.1 == default_tuning(PAPER).sampling_period
    assert PAPER.max_motor_speed * _time(PAPER) > 5 * STEP_MOTOR_SPEED  # 7.9
    for robot in generate_family():
        params = robot.params
        if params.max_motor_speed * _time(params) >= STEP_MOTOR_SPEED:
            assert sampling_period(params) == _pendulum_rule(params), robot.name


def test_slow_motors_shorten_the_step_in_proportion() -> None:
    """Below ω_max T = 1.5 the step is the pendulum's times ω_max T / 1.5 (rounded, >= 0.01 s)."""
    T = _time(SHORT)
    pendulum = 0.1 * T / _time(PAPER)
    steps = []
    for speed in (0.1, 0.5, 0.8, 1.2, 1.49, 1.5, 6.0):  # ω_max T
        params = dataclasses.replace(SHORT, max_motor_speed=speed / T)
        want = min(0.1, max(0.01, round(pendulum * min(1.0, speed / STEP_MOTOR_SPEED), 2)))
        assert sampling_period(params) == want, speed
        steps.append(sampling_period(params))
    assert steps == sorted(steps)  # slower motors, never a longer step
    assert steps[0] == 0.01 < steps[-1] == _pendulum_rule(SHORT) == 0.06
    # the pitch rate gravity adds over a step stays at most 0.3 ω_max per rad of lean
    # (Δt <= 0.3 ω_max T²) wherever the rule is not at its 0.01 s floor, up to the
    # rounding to 0.01 s; the paper's robot is far inside it (0.056 ω_max)
    for speed in (0.5, 0.8, 1.2):
        params = dataclasses.replace(SHORT, max_motor_speed=speed / T)
        assert sampling_period(params) <= 0.3 * params.max_motor_speed * T**2 + 0.005
    assert 0.1 * (PAPER.gravity / PAPER.axle_to_com) < 0.06 * PAPER.max_motor_speed


def test_the_import_suggests_the_tunings_step_and_the_horizon_keeps_its_look_ahead() -> None:
    """suggested_sampling_period is the rule; N Δt stays 0.5 s x T/T_p on a shortened step."""
    for speed in (0.65, 1.0, 2.5, 8.0):
        params = dataclasses.replace(SHORT, max_motor_speed=speed / _time(SHORT))
        tuning = default_tuning(params)
        assert suggested_sampling_period(params) == sampling_period(params)
        assert tuning.sampling_period == sampling_period(params)
        look_ahead = 0.5 * _time(params) / _time(PAPER)
        assert abs((tuning.horizon - 1) * tuning.sampling_period - look_ahead) <= (
            tuning.sampling_period / 2)


@pytest.mark.parametrize("speed", [-1.0, 0.0])
def test_a_robot_without_motor_speed_is_refused_before_the_rule(speed: float) -> None:
    """RobotParams refuses a motor speed limit <= 0, so the rule never sees one."""
    with pytest.raises(ParameterError, match="max_motor_speed"):
        dataclasses.replace(SHORT, max_motor_speed=speed)
