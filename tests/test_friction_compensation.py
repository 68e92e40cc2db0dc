"""Tests of the friction feedforward :mod:`twip.friction_compensation`."""

from __future__ import annotations

import numpy as np
import pytest

from twip import RobotParams, ShapeError, TWIPModel
from twip.friction_compensation import FrictionFeedforward

PARAMS = RobotParams()
FRICTIONLESS = PARAMS.replace(
    motor_viscous_friction=0.0, rolling_resistance_viscous=0.0, rolling_resistance_coefficient=0.0
)


def random_states(seed: int, count: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Return seeded random (q, dq, τ)."""
    rng = np.random.default_rng(seed)
    return [(np.array([rng.uniform(-0.5, 0.5), 0.0, 0.0]),
             np.array([rng.uniform(-2, 2), *rng.uniform(-15, 15, 2)]),
             rng.uniform(-5, 5, 2)) for _ in range(count)]


@pytest.mark.parametrize(("q", "dq", "tau"), random_states(0, 5))
def test_motor_feedforward_cancels_the_motor_friction_exactly(q, dq, tau) -> None:
    """With the motor term, the robot with motor friction moves as the one without."""
    no_rolling = PARAMS.replace(rolling_resistance_viscous=0.0, rolling_resistance_coefficient=0.0)
    feedforward = FrictionFeedforward(no_rolling, rolling=False)
    got = TWIPModel(no_rolling).accelerations(q, dq, tau + feedforward.torque(dq))
    expected = TWIPModel(FRICTIONLESS).accelerations(q, dq, tau)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize(("q", "dq", "tau"), random_states(1, 5))
def test_full_feedforward_leaves_only_a_pitch_torque_on_the_body(q, dq, tau) -> None:
    """With both terms only −R ΣF_j on the pitch remains: the ground reacts the couple."""
    model = TWIPModel(PARAMS)
    got = model.accelerations(q, dq, tau + FrictionFeedforward(PARAMS).torque(dq))
    frictionless = TWIPModel(FRICTIONLESS)
    rolling = model.rolling_resistance(dq)
    lhs = frictionless.mass_matrix(q[0]) @ got + frictionless.coriolis(q, dq) + (
        frictionless.gravity(q))
    rhs = np.array([[1.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]) @ tau - np.array(
        [PARAMS.wheel_radius * rolling.sum(), 0.0, 0.0])
    np.testing.assert_allclose(lhs, rhs, rtol=1e-12, atol=1e-9)
    assert np.max(np.abs(rolling)) > 1.0  # the test is not trivial


def test_feedforward_is_clipped_and_validates() -> None:
    """apply() clips to ±max_torque; a bad dq raises ShapeError."""
    feedforward = FrictionFeedforward(PARAMS)
    fast = np.array([0.0, 300.0, -300.0])
    tau = feedforward.apply([11.9, -11.9], fast)
    assert np.all(np.abs(tau) <= PARAMS.max_torque)
    with pytest.raises(ShapeError, match="dq"):
        feedforward.torque([0.0, 1.0])
