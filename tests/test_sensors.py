"""Tests of the sensor models: their statistics match their settings."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from twip.exceptions import ParameterError
from twip.model import State
from twip.params import RobotParams
from twip.sensors import (
    SensorSettings,
    SensorSuite,
    body_rates,
    forward_specific_force,
    point_acceleration,
    specific_force,
    wheel_rates,
    yaw_rate_from_gyro,
)
from twip.simulation import Observation, make_state

PERIOD = 0.01


def _readings(suite, states, period=PERIOD):
    suite.reset(Observation(time=0.0, state=states[0]))
    return [suite.read(Observation(time=k * period, state=s)) for k, s in enumerate(states)]


def test_gyro_and_accel_noise_match_settings_at_rest():
    """At rest and tilted, gyro and accel means are the true values and their σ the settings'."""
    settings = SensorSettings(gyro_bias_random_walk=0.0, imu_rate=100.0, seed=3)
    phi = 0.2
    n = 4000
    readings = _readings(SensorSuite(settings), [make_state(phi)] * n)[1:]
    gyro = np.array([r.gyro for r in readings])
    accel = np.array([r.accel for r in readings])
    g = RobotParams().gravity
    expected = np.array([-g * math.sin(phi), 0.0, g * math.cos(phi)])
    for values, mean, sigma in ((gyro, np.zeros(3), settings.gyro_sigma),
                                (accel, expected, settings.accel_sigma)):
        assert np.all(np.abs(values.mean(axis=0) - mean) < 5 * sigma / math.sqrt(n - 1))
        assert np.allclose(values.std(axis=0, ddof=1), sigma, rtol=5 * math.sqrt(2 / n))
    assert settings.gyro_sigma == pytest.approx(settings.gyro_noise_density * math.sqrt(50.0))


def test_gyro_bias_random_walk_variance_grows_linearly():
    """The bias after time t has variance K² t over independent seeds."""
    density = 0.01
    settings = SensorSettings(gyro_noise_density=0.0, gyro_bias_random_walk=density,
                              imu_rate=100.0)
    ticks, seeds = 100, 300
    final = []
    for seed in range(seeds):
        readings = _readings(SensorSuite(settings.replace(seed=seed)), [make_state()] * ticks)
        final.append(readings[-1].gyro)
    final = np.array(final)
    elapsed = (ticks - 1) * PERIOD
    assert np.allclose(final.var(axis=0, ddof=1), density**2 * elapsed,
                       rtol=5 * math.sqrt(2 / seeds))


def test_encoder_angles_quantized_and_rates_are_finite_differences():
    """Encoder angles are whole counts within half a count of θ − φ; rates are their differences."""
    settings = SensorSettings(encoder_counts=512)
    rng = np.random.default_rng(0)
    states = [make_state(0.05 * math.sin(k / 7), theta=(0.013 * k + rng.normal(0, 1e-3), -0.02 * k))
              for k in range(200)]
    readings = _readings(SensorSuite(settings), states)
    step = 2 * math.pi / 512
    angles = np.array([r.encoder_angle for r in readings])
    true = np.array([[s[State.THETA_R] - s[State.PHI], s[State.THETA_L] - s[State.PHI]]
                     for s in states])
    counts = angles / step
    assert np.allclose(counts, np.round(counts), atol=1e-9)
    assert np.all(np.abs(angles - true) <= step / 2 + 1e-12)
    rates = np.array([r.encoder_rate for r in readings])
    assert np.allclose(rates[1:], np.diff(angles, axis=0) / PERIOD)


def test_latency_delivers_the_state_of_its_age():
    """With latency 3 ticks, the noise-free gyro reads the pitch rate of three ticks before."""
    settings = SensorSettings(gyro_noise_density=0.0, gyro_bias_random_walk=0.0,
                              accel_noise_density=0.0, latency=0.03)
    states = [make_state(dphi=0.1 * k) for k in range(20)]
    readings = _readings(SensorSuite(settings), states)
    for k in range(3, 20):
        assert readings[k].gyro[1] == pytest.approx(0.1 * (k - 3))
        assert readings[k].sample_time == pytest.approx((k - 3) * PERIOD)


def test_accelerometer_sees_the_body_acceleration():
    """Upright, a constant forward acceleration a reads (a, 0, g) at the axle."""
    params = RobotParams()
    settings = SensorSettings(gyro_noise_density=0.0, gyro_bias_random_walk=0.0,
                              accel_noise_density=0.0, imu_height=0.0)
    a = 1.5
    R = params.wheel_radius
    states = [make_state(dtheta=(a * k * PERIOD / R,) * 2) for k in range(5)]
    readings = _readings(SensorSuite(settings, params), states)
    assert np.allclose(readings[-1].accel, [a, 0.0, params.gravity])


def test_point_acceleration_matches_finite_differences():
    """The IMU point's acceleration equals the second difference of its position."""
    h = 0.3

    def position(t):  # heading frame fixed at t = 0; motion planar with yaw
        phi, psi = 0.2 * math.sin(2 * t), 0.5 * t**2
        x = 0.3 * t**2  # axle path along the initial heading, for a simple check
        return np.array([x + h * math.sin(phi) * math.cos(psi), h * math.sin(phi) * math.sin(psi),
                         h * math.cos(phi)]), phi, psi

    t, e = 0.0, 1e-4
    p = [position(t + k * e)[0] for k in (-1, 0, 1)]
    numeric = (p[2] - 2 * p[1] + p[0]) / e**2
    analytic = point_acceleration(h, 0.0, 0.4, 0.0, 0.0, 0.6, 0.0, 1.0)
    assert np.allclose(numeric, analytic, atol=1e-5)
    assert np.allclose(body_rates(0.0, 0.4, 0.0), [0.0, 0.4, 0.0])
    assert np.allclose(specific_force(np.zeros(3), 0.0, 9.81), [0.0, 0.0, 9.81])


@pytest.mark.parametrize(("field", "value"), [("imu_rate", 0.0), ("encoder_counts", 0),
                                              ("latency", -0.01), ("gyro_noise_density", "x")])
def test_invalid_settings_raise(field, value):
    """Out-of-range or non-numeric settings raise ParameterError naming the field."""
    with pytest.raises(ParameterError, match=f"sensing.{field}"):
        SensorSettings(**{field: value})


@given(phi=st.floats(-1.4, 1.4), dphi=st.floats(-5.0, 5.0), dpsi=st.floats(-5.0, 5.0))
def test_the_yaw_rate_from_the_gyro_inverts_the_body_rates(phi: float, dphi: float,
                                                           dpsi: float) -> None:
    """ψ̇ read back from ω_b = body_rates(φ, φ̇, ψ̇) is ψ̇, whatever the pitch rate."""
    assert yaw_rate_from_gyro(body_rates(phi, dphi, dpsi), phi) == pytest.approx(dpsi, abs=1e-12)


@given(phi=st.floats(-1.4, 1.4), forward=st.floats(-30.0, 30.0), up=st.floats(-30.0, 30.0))
def test_the_forward_specific_force_inverts_the_accelerometers_rotation(
        phi: float, forward: float, up: float) -> None:
    """The heading frame's forward specific force, read back from the body-frame reading."""
    reading = specific_force(np.array([forward, 0.3, up]), phi, 9.81)
    assert forward_specific_force(reading, phi) == pytest.approx(forward, abs=1e-9)


def test_wheel_rates_have_the_mean_and_the_yaw_rate_asked_for() -> None:
    """Mean ± W ψ̇ / (2R): their mean is the mean, R (θ̇_r − θ̇_l) / W the yaw rate."""
    R, W = 0.08, 0.42
    right, left = wheel_rates(12.5, -0.7, R, W)
    assert 0.5 * (right + left) == pytest.approx(12.5)
    assert R * (right - left) / W == pytest.approx(-0.7)
    assert right < left  # turning right (ψ̇ < 0): the left wheel runs faster
