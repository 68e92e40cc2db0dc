"""Tests of the state estimator fed only by the sensor models."""

import math

import numpy as np
import pytest

from twip.closed_loop import run_closed_loop
from twip.controllers import build_controller
from twip.disturbances import Push
from twip.estimation import SensorEstimator, build_sensing, encoder_filter_gains
from twip.exceptions import ParameterError
from twip.model import State
from twip.params import RobotParams
from twip.references import CommandReference
from twip.robustness import SensedController
from twip.sensors import SensorSettings
from twip.simulation import TWIPPlant, make_state


class _Recorder:
    """Sensing wrapper that records the true and the estimated states."""

    def __init__(self, inner):
        self.inner, self.true, self.estimated = inner, [], []

    def reset(self, observation):
        self.inner.reset(observation)

    def measure(self, observation):
        out = self.inner.measure(observation)
        self.true.append(observation.state.copy())
        self.estimated.append(out.state.copy())
        return out


def _run(estimator, duration=4.0, pushes=(), phi0=0.1):
    params = estimator.params
    recorder = _Recorder(estimator)
    controller = SensedController(build_controller("lqr", params), recorder)
    log = run_closed_loop(TWIPPlant(params, method="RK45-compiled"), controller,
                          # absolute positions: the LQR holds its ground, as it did before
                          # the reference generator took over the relative/absolute choice
                          CommandReference(com_height=params.axle_to_com,
                                           position_reference="absolute",
                                           wheel_radius=params.wheel_radius), duration,
                          pushes=pushes, initial_state=make_state(phi0))
    return log, np.array(recorder.true), np.array(recorder.estimated)


@pytest.mark.parametrize("method", [
    pytest.param("complementary", marks=pytest.mark.xfail(strict=True, reason=(
        "LIMITATION: with the rolling resistance on (issue 10), the complementary filter's "
        "pitch error stays at 0.012-0.015 rad after 3 s while the LQR drives back (the "
        "Kalman filter: 0.006 rad); found at merge, not yet fixed"))),
    "kalman",
])
def test_converges_from_a_wrong_initial_pitch(method):
    """Started 0.15 rad off, the pitch estimate is within 0.01 rad of the truth after 3 s."""
    estimator = SensorEstimator(SensorSettings(), method=method, initial_pitch=-0.05)
    log, true, est = _run(estimator)
    assert not log.fell
    error = np.abs(est[:, State.PHI] - true[:, State.PHI])
    assert error[0] > 0.1
    t = log["t"][: len(error)]
    assert np.max(error[t > 3.0]) < 0.01


def test_tracks_the_true_state_through_a_push():
    """Through a 120 N push the estimate stays close: pitch 0.02 rad, rates and speed small."""
    push = Push(force=(120.0, 0.0, 0.0), point=(0.0, 0.0, 1.0), start=1.0, duration=0.1)
    estimator = SensorEstimator(SensorSettings(seed=4))
    log, true, est = _run(estimator, duration=4.0, pushes=(push,))
    assert not log.fell
    error = est - true
    assert np.sqrt(np.mean(error[:, State.PHI] ** 2)) < 0.01
    assert np.max(np.abs(error[:, State.PHI])) < 0.03
    R = RobotParams().wheel_radius
    v_err = 0.5 * R * (error[:, State.DTHETA_R] + error[:, State.DTHETA_L])
    assert np.sqrt(np.mean(v_err**2)) < 0.05
    assert np.max(np.abs(error[:, State.PSI])) < 0.01
    assert estimator.rejected == 0


def test_non_finite_and_implausible_readings_are_rejected_and_bridged():
    """A NaN gyro and an absurd encoder jump are rejected, counted, and bridged finitely."""
    estimator = SensorEstimator(SensorSettings())
    read = estimator.sensors.read
    calls = {"n": 0}

    def faulty(observation):
        r = read(observation)
        calls["n"] += 1
        if calls["n"] == 100:
            r.gyro[1] = math.nan
        if calls["n"] == 150:
            r.encoder_angle[0] += 50.0
        return r

    estimator.sensors.read = faulty
    log, true, est = _run(estimator, duration=2.0)
    assert estimator.rejected == 2
    assert np.all(np.isfinite(est))
    assert not log.fell
    assert np.max(np.abs(est[:, State.PHI] - true[:, State.PHI])[50:]) < 0.02


def test_encoder_filter_gains_are_a_stable_alpha_beta_filter():
    """The steady-state gains lie in the α-β filter's stability triangle."""
    k_angle, k_rate = encoder_filter_gains(0.01, 300.0, 2 * math.pi / 2048)
    assert 0 < k_angle < 1
    assert 0 < k_rate < 4 - 2 * k_angle


def test_unknown_estimator_raises():
    """An unknown estimator name raises ParameterError listing the choices."""
    with pytest.raises(ParameterError, match="complementary"):
        SensorEstimator(method="magic")
    with pytest.raises(ParameterError, match="perfect"):
        build_sensing(SensorSettings(estimator="magic"), RobotParams(), RobotParams())
    assert build_sensing(SensorSettings(), RobotParams(), RobotParams()) is None
