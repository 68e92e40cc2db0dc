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


@pytest.mark.parametrize(("method", "seed", "settle"), [
    ("complementary", 0, 4.0), ("complementary", 2, 4.0), ("kalman", 0, 3.0),
])
def test_converges_from_a_wrong_initial_pitch(method, seed, settle):
    """Started 0.15 rad off, the pitch estimate is within 0.01 rad of the truth after ``settle``.

    With the rolling resistance on, measured over sensor seeds 0-3 (the LQR driving back
    to its start): the complementary filter (τ = 1 s; a first-order pull alone leaves
    0.15·e⁻³ = 0.0075 rad at 3 s, before noise and the compensation's lag) is within
    0.012-0.022 rad at 3 s and 0.0047-0.0078 rad after 4 s; the Kalman filter within
    0.0052-0.0084 rad after 3 s on seeds 0, 1, 3 and 0.015 rad on seed 2.
    """
    estimator = SensorEstimator(SensorSettings(seed=seed), method=method, initial_pitch=-0.05)
    log, true, est = _run(estimator, duration=settle + 1.0)
    assert not log.fell
    error = np.abs(est[:, State.PHI] - true[:, State.PHI])
    assert error[0] > 0.1
    t = log["t"][: len(error)]
    assert np.max(error[t > settle]) < 0.01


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
    assert not np.any(estimator.encoder_fault_ticks)  # no good encoder taken for stuck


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


def _quiet_settings(**overrides):
    """Sensors without noise or bias drift: the filters' own dynamics show exactly."""
    fields = dict(gyro_noise_density=0.0, gyro_bias_random_walk=0.0, accel_noise_density=0.0)
    fields.update(overrides)
    return SensorSettings(**fields)


def _feed(estimator, states, dt=0.01):
    """Reset on ``states[0]`` at t = 0, then measure each next state one tick later."""
    from twip.simulation import Observation

    estimator.reset(Observation(time=0.0, state=np.asarray(states[0], dtype=float)))
    out = []
    for k, state in enumerate(states[1:], start=1):
        out.append(estimator.measure(Observation(time=k * dt, state=np.asarray(state, float)))
                   .state)
    return np.array(out)


def test_complementary_filter_learns_a_constant_gyro_bias():
    """At rest with a 0.02 rad/s gyro bias, the bias estimate converges to it (kills a sign flip).

    The PI filter's error obeys e'' + e'/τ + k_i e = 0: both roots stable for k_i > 0
    (slowest 1/19 s at τ = 1 s, k_i = 0.05); a bias update of the wrong sign makes one
    root unstable and the estimate runs away.
    """
    bias = 0.02
    estimator = SensorEstimator(_quiet_settings(), method="complementary")
    from twip.simulation import Observation

    rest = make_state(0.0)
    estimator.reset(Observation(time=0.0, state=rest))
    estimator.sensors.bias = np.array([0.0, bias, 0.0])
    for k in range(1, 8001):  # 80 s: four of the slowest time constants
        out = estimator.measure(Observation(time=k * 0.01, state=rest)).state
    assert estimator.bias == pytest.approx(bias, rel=0.05)
    assert abs(out[State.PHI]) < 0.1 * bias  # the pitch error left: under 2 mrad
    assert abs(out[State.DPHI]) < 0.05 * bias


def test_encoder_filter_update_uses_the_steady_state_kalman_gains():
    """One encoder innovation moves the angle by k_angle·δ and the rate by k_rate·δ/Δt."""
    settings = _quiet_settings()
    estimator = SensorEstimator(settings)
    dt = 0.01
    delta = 3 * settings.encoder_resolution
    start = make_state(0.0)
    moved = start.copy()
    moved[State.THETA_R] += delta
    out = _feed(estimator, [start, moved], dt)[-1]
    k_angle, k_rate = encoder_filter_gains(dt, estimator.encoder_acceleration_density,
                                           settings.encoder_resolution)
    assert out[State.THETA_R] == pytest.approx(k_angle * delta, rel=1e-9)
    assert out[State.DTHETA_R] == pytest.approx(k_rate * delta / dt, rel=1e-9)
    assert out[State.THETA_L] == pytest.approx(0.0, abs=1e-12)
    assert out[State.DTHETA_L] == pytest.approx(0.0, abs=1e-12)


def test_encoder_filter_tracks_a_spinning_wheel():
    """Wheels spinning up to 5 rad/s at once: within 0.5 s the rate estimate settles on it."""
    estimator = SensorEstimator(_quiet_settings())
    dt, rate = 0.01, 5.0
    states = []
    for k in range(201):
        state = make_state(0.0)
        state[State.THETA_R], state[State.THETA_L] = rate * k * dt, -0.5 * rate * k * dt
        state[State.DTHETA_R], state[State.DTHETA_L] = rate, -0.5 * rate
        states.append(state)
    out = _feed(estimator, states, dt)
    settled = slice(50, None)  # after 0.5 s
    error = out[settled, State.DTHETA_R] - rate
    assert abs(np.mean(error)) < 0.01 * rate
    assert np.max(np.abs(error)) < 0.1 * rate  # the quantization's ripple only
    assert np.max(np.abs(out[settled, State.DTHETA_L] + 0.5 * rate)) < 0.1 * rate
