"""The offset-free tick in one compiled call, and the estimators' ``frozen`` switch."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest

from twip._jit import ENABLED
from twip.bench_tick import recording_from_arrays
from twip.compensation import PREDICTION_FIRST_STEP, DisturbanceObserver
from twip.control import ControllerWrapper
from twip.estimation import WheelRadiusEstimator
from twip.model import State
from twip.mpc import DMDMPC
from twip.mpc.fused_observer import OBSERVER_OFFSETS, observer_update
from twip.params import RobotParams

RECORDING = Path(__file__).resolve().parents[1] / "benchmarks" / "data" / (
    "closed_loop_torques_main.npz")

compiled = pytest.mark.skipif(not ENABLED, reason="the fused tick needs numba")


class Passthrough(ControllerWrapper):
    """A wrapper that hides the DMD-MPC's type: the observer then runs its own update."""

    def control(self, observation, reference):
        """The wrapped controller's torques."""
        return self.controller.control(observation, reference)


@pytest.fixture(scope="module")
def recording():
    with np.load(RECORDING) as data:
        return recording_from_arrays(data["time"], data["states"], data["x_ref"])


def _replay(observer, recording, ticks, frozen=()):
    torques, estimates = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for i in range(ticks):
            observer.frozen = i in frozen
            torques.append(observer.control(recording.observation(i), recording.reference))
            estimates.append((observer.force, observer.torque))
    return np.array(torques), np.array(estimates)


@compiled
def test_the_fused_tick_equals_the_separate_calls(recording):
    """Observer update, wrench and tick in one call give bit-identical torques and estimates."""
    p = RobotParams()
    fused = DisturbanceObserver(DMDMPC(p), p)
    separate = DisturbanceObserver(Passthrough(DMDMPC(p)), p)
    assert fused._fused and not separate._fused
    ticks = min(len(recording), 400)
    torques, estimates = _replay(fused, recording, ticks)
    expected_torques, expected_estimates = _replay(separate, recording, ticks)
    assert np.abs(expected_estimates).max() > 1.0  # the pushes moved the estimate
    np.testing.assert_array_equal(torques, expected_torques)
    np.testing.assert_array_equal(estimates, expected_estimates)
    assert fused.controller.disturbance == tuple(estimates[-1])


@compiled
def test_the_fused_tick_leaves_a_controller_ticking_alone_plain(recording):
    """The DMD-MPC an observer fused into, stepped on its own, gives the plain torques."""
    p = RobotParams()
    controller, plain = DMDMPC(p), DMDMPC(p)
    DisturbanceObserver(controller, p)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for i in range(50):
            observation = recording.observation(i)
            np.testing.assert_array_equal(controller.control(observation, recording.reference),
                                          plain.control(observation, recording.reference))
    assert controller.disturbance == (0.0, 0.0)


@compiled
def test_an_observer_another_took_the_controller_from_still_estimates(recording):
    """A second observer fused into the same DMD-MPC: the first takes the separate path."""
    p = RobotParams()
    first = DisturbanceObserver(DMDMPC(p), p)
    DisturbanceObserver(first.controller, p)
    alone = DisturbanceObserver(Passthrough(DMDMPC(p)), p)
    ticks = min(len(recording), 300)
    torques, estimates = _replay(first, recording, ticks)
    expected_torques, expected_estimates = _replay(alone, recording, ticks)
    assert np.abs(expected_estimates).max() > 1.0
    np.testing.assert_array_equal(estimates, expected_estimates)
    np.testing.assert_array_equal(torques, expected_torques)


@compiled
def test_a_controller_whose_control_is_overridden_is_not_fused():
    class Shifted(DMDMPC):
        def control(self, observation, reference):
            return super().control(observation, reference) + 0.5

    p = RobotParams()
    assert not DisturbanceObserver(Shifted(p), p)._fused
    assert DisturbanceObserver(DMDMPC(p), p)._fused


@pytest.mark.parametrize("wrap", [False, True], ids=["fused", "separate"])
def test_a_frozen_observer_holds_and_then_spans_one_tick(recording, wrap):
    """While frozen the estimate holds; the update after it starts from the last frozen tick."""
    p = RobotParams()
    controller = DMDMPC(p)
    observer = DisturbanceObserver(Passthrough(controller) if wrap else controller, p)
    frozen = range(200, 230)  # across the push at 2 s
    _, estimates = _replay(observer, recording, 230, frozen=frozen)
    assert np.all(estimates[200:] == estimates[199])
    before = observer.force, observer.torque
    tau = observer._tau.copy()  # the torques applied since the last frozen tick
    observer.frozen = False
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        observer.control(recording.observation(230), recording.reference)
    estimate = np.array(before)
    settings = np.array([p.axle_to_com, observer.time_constant, observer.max_force,
                         observer.max_torque, PREDICTION_FIRST_STEP])
    units = np.ascontiguousarray(np.vstack([observer._unit_force, *observer._unit_couple]))
    observer_update(observer.model.constants, recording.states[229].copy(),
                    float(recording.time[229]), float(recording.time[230]), tau,
                    recording.states[230].copy(), np.ascontiguousarray(observer.model.speed_map),
                    units, estimate, settings)
    assert (observer.force, observer.torque) != before
    np.testing.assert_allclose((observer.force, observer.torque), estimate, rtol=1e-12,
                               atol=1e-12)


def _excite(estimator, speeds, accelerations, dt):
    ratios = []
    for v, a in zip(speeds, accelerations, strict=True):
        ratios.append(estimator.update(a, v, dt))
    return np.array(ratios)


def test_a_frozen_wheel_radius_estimate_holds_and_then_spans_one_tick():
    """Frozen: ρ̂ and its filters hold; the next update differences the last frozen tick."""
    dt, ratio = 0.01, 1.25
    t = np.arange(0.0, 6.0, dt)
    speed = 0.4 * np.sin(2.0 * t)
    acceleration = ratio * np.gradient(speed, dt)  # the IMU sees ρ times the encoders'
    estimator = WheelRadiusEstimator(0.1)
    _excite(estimator, speed[:300], acceleration[:300], dt)
    held = dict(vars(estimator))
    estimator.frozen = True
    ratios = _excite(estimator, 3.0 * speed[300:400], acceleration[300:400], dt)
    assert np.all(ratios == held["ratio"])
    for name in ("_imu_fast", "_imu_slow", "_enc_fast", "_enc_slow", "_sxx", "_sxy"):
        assert getattr(estimator, name) == held[name], name
    estimator.frozen = False
    reference = WheelRadiusEstimator(0.1)
    vars(reference).update(held)
    reference._speed, reference._acceleration = 3.0 * speed[399], acceleration[399]
    assert estimator.update(acceleration[400], speed[400], dt) == reference.update(
        acceleration[400], speed[400], dt)
    assert estimator._sxy == reference._sxy


@compiled
@pytest.mark.parametrize("feedforward", [False, True], ids=["plain", "friction-feedforward"])
def test_the_fused_tick_keeps_the_torques_it_returns(recording, feedforward):
    """The torques the next update assumes are the ones returned (feedforward included)."""
    p = RobotParams()
    config = dataclasses.replace(DMDMPC(p).config, friction_feedforward=feedforward)
    observer = DisturbanceObserver(DMDMPC(p, config), p)
    assert observer._fused
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for i in range(210):
            tau = observer.control(recording.observation(i), recording.reference)
            np.testing.assert_array_equal(observer._tau, np.clip(tau, -p.max_torque,
                                                                 p.max_torque))
            assert observer._data[OBSERVER_OFFSETS["pending"]] == 0.0


@compiled
def test_the_fused_tick_keeps_a_fallback_torque(recording):
    """A tick without a plan (a NaN in the state): the fallback's torques are the ones kept."""
    p = RobotParams()
    observer = DisturbanceObserver(DMDMPC(p), p)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for i in range(20):
            observer.control(recording.observation(i), recording.reference)
        observer._tau[:] = np.nan  # anything but the fallback's torques
        observation = recording.observation(20)
        observation.state[State.DPHI] = np.nan
        tau = observer.control(observation, recording.reference)
    assert observer.controller.last.fallback
    np.testing.assert_array_equal(observer._tau, tau)
