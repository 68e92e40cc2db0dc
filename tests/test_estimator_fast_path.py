"""The estimator's scalar fast path against its numpy implementation, bit for bit."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from twip.estimation import STUCK_COUNTS, SensorEstimator
from twip.sensors import SensorReadings, SensorSettings, point_acceleration

RECORDING = Path(__file__).resolve().parents[1] / "benchmarks" / "data" / (
    "closed_loop_torques_main.npz")


class NumpyEstimator(SensorEstimator):
    """The estimator with the numpy encoder bridge and plausibility check of 0.2.0."""

    def _bridge_encoders(self, r: SensorReadings, dt: float) -> SensorReadings:
        """The numpy implementation before the scalar one (verbatim)."""
        angle = np.array(r.encoder_angle, dtype=np.float64)
        if not (np.all(np.isfinite(r.gyro)) and math.isfinite(self.phi)):
            return r  # no yaw rate to bridge with: the plausibility check decides
        W, R = self.params.wheel_distance, self.wheel_radius
        dpsi = -float(r.gyro[0]) * math.sin(self.phi) + float(r.gyro[2]) * math.cos(self.phi)
        turn = W / R * dpsi * dt  # alpha_r - alpha_l gained over the tick
        finite = np.isfinite(angle)
        step = np.where(finite, angle - self._encoder_reading, np.nan)
        resolution = self.settings.encoder_resolution
        expected = np.empty(2)
        for j, sign in ((0, 1.0), (1, -1.0)):
            other = 1 - j
            good_other = finite[other] and not self.encoder_fault[other]
            expected[j] = (step[other] + sign * turn if good_other
                           else float(self.dalpha[j]) * dt)
        moved = finite & (np.abs(np.nan_to_num(step)) > 0.5 * resolution)
        self._unseen_motion = np.where(moved, 0.0, self._unseen_motion + np.abs(expected))
        stuck = finite & ~moved & (self._unseen_motion > STUCK_COUNTS * resolution)
        resumed = self.encoder_fault & moved
        self.alpha = np.where(resumed, angle, self.alpha)  # re-based on the moving reading
        fault = ~finite | stuck
        self.encoder_fault = fault
        self.encoder_fault_ticks += fault
        self._encoder_reading = np.where(finite, angle, self._encoder_reading)
        rate = np.asarray(r.encoder_rate, dtype=np.float64)
        if not np.any(fault) and np.all(np.isfinite(rate)):
            return r
        # a finite angle with a failed rate: the rate from the angle's step
        rate = np.where(np.isfinite(rate), rate, np.nan_to_num(step) / dt)
        angle = np.where(fault, self.alpha + expected, angle)
        rate = np.where(fault, expected / dt, rate)
        return dataclasses.replace(r, encoder_angle=angle, encoder_rate=rate)

    def _plausible(self, r: SensorReadings, dt: float) -> bool:
        """The numpy implementation before the scalar one (verbatim)."""
        s = self.settings
        values = (r.gyro, r.accel, r.encoder_angle, r.encoder_rate)
        if not all(np.all(np.isfinite(v)) for v in values):
            return False
        if np.any(np.abs(r.gyro) > s.gyro_range) or np.any(np.abs(r.accel) > s.accel_range):
            return False
        limit = 3.0 * self.params.max_motor_speed * dt + 2.0 * s.encoder_resolution
        return not np.any(np.abs(r.encoder_angle - self.alpha) > limit + np.abs(self.dalpha) * dt)


def _reference_point_acceleration(height, phi, dphi, ddphi, v, dv, dpsi, ddpsi):
    r = height * np.array([math.sin(phi), 0.0, math.cos(phi)])
    omega = np.array([0.0, dphi, dpsi])
    alpha = np.array([-dphi * dpsi, ddphi, ddpsi])
    return (np.array([dv, v * dpsi, 0.0]) + np.cross(alpha, r)
            + np.cross(omega, np.cross(omega, r)))


def test_point_acceleration_equals_the_cross_products():
    """The scalar point acceleration is numpy.cross's to the last bit, at seeded states."""
    rng = np.random.default_rng(7)
    for _ in range(2000):
        args = rng.normal(size=8) * rng.choice([1e-3, 1.0, 1e3], size=8)
        np.testing.assert_array_equal(point_acceleration(*args),
                                      _reference_point_acceleration(*args))


def _faulty(estimator, mode):
    """Right encoder stuck or NaN over 1.0-1.3 s; NaN gyro at 2.5 s; a wild angle at 3 s."""
    read = estimator.sensors.read
    frozen = {}

    def faulty(observation):
        r = read(observation)
        t = r.sample_time
        if 1.0 <= t < 1.3:
            if mode == "stuck":
                value = frozen.setdefault("angle", float(r.encoder_angle[0]))
                r.encoder_angle[0], r.encoder_rate[0] = value, 0.0
            else:
                r.encoder_angle[0] = r.encoder_rate[0] = math.nan
        if abs(t - 2.5) < 1e-9:
            r.gyro[1] = math.nan
        if abs(t - 3.0) < 1e-9:
            r.encoder_angle[1] += 50.0
        if abs(t - 3.5) < 1e-9:
            r.encoder_rate[1] = math.inf
        return r

    estimator.sensors.read = faulty


@pytest.mark.parametrize("method", ["complementary", "kalman"])
@pytest.mark.parametrize("mode", ["stuck", "dropped"])
def test_the_fast_estimator_equals_the_numpy_one(method, mode):
    """Through pushes, a stuck or dropped encoder, bad readings: the same estimates, bit for bit."""
    with np.load(RECORDING) as data:
        times, states = data["time"], data["states"]
    from twip.simulation import Observation

    estimators = [cls(SensorSettings(), method=method, estimate_wheel_radius=True)
                  for cls in (SensorEstimator, NumpyEstimator)]
    for estimator in estimators:
        _faulty(estimator, mode)
        estimator.reset(Observation(time=float(times[0]), state=states[0].copy()))
    for t, state in zip(times[1:], states[1:], strict=True):
        fast, slow = (e.measure(Observation(time=float(t), state=state.copy()))
                      for e in estimators)
        np.testing.assert_array_equal(fast.state, slow.state)
    fast, slow = estimators
    assert slow.rejected > 0 and np.any(slow.encoder_fault_ticks > 0)  # the faults were seen
    for name in ("rejected", "encoder_fault_ticks", "encoder_fault", "alpha", "dalpha",
                 "_unseen_motion", "_encoder_reading", "wheel_radius"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name), err_msg=name)
