"""The wheel-radius estimate put back on a slide's first flagged tick (``radius_rollback``)."""

from __future__ import annotations

import math

import pytest

from twip.estimation import WheelRadiusEstimator
from twip.exceptions import ParameterError
from twip.ground_aware import GroundAwareEstimator, RadiusRollback
from twip.sensors import SensorSettings

DT = 0.01


def _learn(est: WheelRadiusEstimator, back: RadiusRollback, ticks: int, gain: float) -> list[float]:
    """Feed ``ticks`` of a sine whose encoder speed is ``gain`` x the IMU's; ratios before each."""
    before = []
    for k in range(ticks):
        before.append(est.ratio)
        back.step(est, False, False)
        a = math.sin(0.2 * k)
        est.update(a, gain * DT * (1.0 - math.cos(0.2 * k)) / 0.2, DT)
    return before


def _spin(est: WheelRadiusEstimator, back: RadiusRollback, ticks: int) -> list[float]:
    """A push spinning the wheels, not yet flagged; the ratios before each tick."""
    before = []
    speed = 0.0
    for _ in range(ticks):
        before.append(est.ratio)
        back.step(est, False, False)
        speed += 3.0 * 20.0 * DT  # the IMU reads 20 m/s², the spinning wheels 3 x that
        est.update(20.0, speed, DT)
    return before


def test_the_estimate_goes_back_to_before_the_late_flagged_slide() -> None:
    est = WheelRadiusEstimator(0.1)
    back = RadiusRollback(5)
    _learn(est, back, 300, 1.25)  # encoders read 1.25 x: the wheel is 0.8 x
    learnt = est.ratio
    assert learnt < 0.9
    # a push spins the wheels for 5 ticks before the detector flags: the estimate runs off
    ratios = _spin(est, back, 5)
    assert abs(est.ratio - learnt) > 0.05
    back.step(est, False, True)  # the slide's first flagged tick
    assert est.ratio == ratios[0] == pytest.approx(learnt)
    assert back.rollbacks == 1
    # while the slide lasts, nothing is recorded nor put back again
    back.step(est, True, True)
    assert back.rollbacks == 1


def test_a_slide_flagged_again_soon_puts_back_the_same_estimate() -> None:
    est = WheelRadiusEstimator(0.1)
    back = RadiusRollback(3)
    _learn(est, back, 300, 1.25)
    learnt = est.ratio
    _spin(est, back, 3)  # the push moves the estimate for 3 ticks before the first flag
    assert abs(est.ratio - learnt) > 0.05
    back.step(est, False, True)  # flagged: put back
    assert est.ratio == pytest.approx(learnt)
    for _ in range(2):  # a bounce: one clean tick, then flagged again, twice
        back.step(est, True, False)
        back.step(est, False, True)
        assert est.ratio == pytest.approx(learnt)
    assert back.rollbacks == 3


def test_no_rollback_leaves_the_estimate_as_it_is() -> None:
    est = WheelRadiusEstimator(0.1)
    back = RadiusRollback(0)
    _learn(est, back, 100, 1.25)
    moved = est.ratio
    back.step(est, False, True)
    assert est.ratio == moved and back.rollbacks == 0


def test_bad_rollback_is_refused() -> None:
    with pytest.raises(ParameterError, match="radius_rollback"):
        GroundAwareEstimator(SensorSettings(), estimate_wheel_radius=True, radius_rollback=-1)
