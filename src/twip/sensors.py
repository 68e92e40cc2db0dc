r"""Sensor models between the plant and the estimator: an IMU, wheel encoders, a latency.

The robot carries what a low-cost balancing robot carries:

- an **IMU** on the body, ``imu_height`` along the body's long axis above the axle
  midpoint, sampled at ``imu_rate``: a three-axis gyroscope (white noise of density
  $N_g$ and a bias doing a random walk of density $K_g$) and a three-axis
  accelerometer (white noise of density $N_a$) that measures the specific force
  $f = a_p - g$ of its point p, gravity included, in the body frame;
- two **wheel encoders** on the motor shafts, ``encoder_counts`` counts per wheel
  revolution, so each reads the wheel's angle *relative to the body*
  $\alpha_j = \theta_j - \phi$ quantized to $2\pi/\text{CPR}$, and the rate
  is the finite difference of two readings;
- a **measurement latency** d: the readings delivered at t are those of the true state
  at the last control tick at or before t − d (a buffer of true observations).

A white noise of density N sampled at f_s has the per-sample standard deviation
$\sigma = N\sqrt{f_s/2}$ (the noise in the band up to Nyquist); the bias moves by
$K_g\sqrt{\Delta t}$ per sample. Frames (see [`twip.model`][twip.model]): the body frame
has axes forward, left and along the long axis; the body's angular velocity in it is

$$
\omega_b = [-\dot\psi\sin\phi,\ \dot\phi,\ \dot\psi\cos\phi],
$$

and the IMU point $p = o + h\,e_3$ (o the axle midpoint, $e_3$ the long
axis) accelerates, in the heading frame (forward, left, up; ω = φ̇ e_y + ψ̇ e_z),

$$
a_p = (\dot v,\ v\dot\psi,\ 0) + \alpha\times r + \omega\times(\omega\times r),
\quad r = h(\sin\phi, 0, \cos\phi),\quad \alpha = (-\dot\phi\dot\psi,\ \ddot\phi,
\ \ddot\psi).
$$

The sensors only see what a real one would; the true accelerations come from finite
differences of the true velocities between two control ticks (the mean over the tick).
The IMU measures the body: v and ψ̇ are the plant's
[`body_velocity`][twip.simulation.Observation] where it reports one (a plant whose
wheels slip or lift), else the wheels' rolling kinematics.

Defaults (datasheet figures): gyroscope rate-noise spectral density 0.005 °/s/√Hz and
accelerometer noise density 400 µg/√Hz, both from the InvenSense MPU-6050 product
specification (PS-MPU-6000A-00 rev. 3.4, tables 6.1 and 6.2), with its ±2000 °/s and
±16 g full-scale ranges; the gyroscope bias random walk is not in that datasheet: 0.0005
°/s/√s is a typical Allan-variance figure of MEMS gyroscopes of that class. The encoder
is a 512-line quadrature encoder (CUI AMT102-V set to 512 PPR, 2048 counts per
revolution in ×4 decoding) on the wheel axle.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from twip.config_io import ConfigRecord
from twip.exceptions import ParameterError, ShapeError
from twip.model import State
from twip.params import RobotParams
from twip.simulation import Observation

FloatArray = NDArray[np.float64]

#: Standard gravity, the unit "g" of accelerometer datasheets, in [m/s²].
STANDARD_GRAVITY: float = 9.80665
#: TOML table of the sensor settings (under ``[scenario.sensing]``).
SENSING_TABLE: str = "sensing"

#: Upper bounds of the sensor settings, each far beyond any sensor it models and below
#: where the model stops meaning anything (a run then "falls" for no physical reason).
#: A sample rate above 1 MHz is beyond any IMU (MEMS gyroscopes sample at up to 32 kHz),
#: in [Hz].
MAX_IMU_RATE: float = 1.0e6
#: A latency or actuation delay above 1 s is more than four time constants √(L/g) of the
#: paper's pendulum (0.23 s): no feedback balances on a state that old, in [s].
MAX_DELAY: float = 1.0
#: Gyroscope white-noise density, in [rad/s/√Hz]: 0.1 is over 1000 times the MPU-6050's
#: (8.7e-5) and beyond the noisiest MEMS gyroscopes sold.
MAX_GYRO_NOISE_DENSITY: float = 0.1
#: Gyroscope bias random walk, in [rad/s/√s]: 0.1 is 10⁴ times the default's.
MAX_GYRO_BIAS_RANDOM_WALK: float = 0.1
#: Accelerometer white-noise density, in [m/s²/√Hz]: 1 is about 250 times the MPU-6050's
#: (3.9e-3, 400 µg/√Hz).
MAX_ACCEL_NOISE_DENSITY: float = 1.0
#: The upper bound of each bounded setting, with its unit.
SENSING_BOUNDS: dict[str, tuple[float, str]] = {
    "imu_rate": (MAX_IMU_RATE, "Hz"),
    "latency": (MAX_DELAY, "s"),
    "actuation_delay": (MAX_DELAY, "s"),
    "gyro_noise_density": (MAX_GYRO_NOISE_DENSITY, "rad/s/√Hz"),
    "gyro_bias_random_walk": (MAX_GYRO_BIAS_RANDOM_WALK, "rad/s/√s"),
    "accel_noise_density": (MAX_ACCEL_NOISE_DENSITY, "m/s²/√Hz"),
}


@dataclass(frozen=True)
class SensorSettings(ConfigRecord):
    """Settings of the IMU, the encoders and the latency (defaults: MPU-6050, AMT102-V).

    Attributes:
        imu_rate: IMU sample rate in [Hz], in (0, 1 MHz] (`MAX_IMU_RATE`);
            between samples the last sample is held (a rate below the control rate
            is allowed: the controller then sees repeated samples).
        imu_height: Distance of the IMU from the axle along the body's long axis in [m].
        gyro_noise_density: Gyroscope white-noise density in [rad/s/√Hz], in [0, 0.1]
            (`MAX_GYRO_NOISE_DENSITY`; MPU-6050: 0.005 °/s/√Hz = 8.7e-5).
        gyro_bias_random_walk: Density of the gyroscope bias random walk in [rad/s/√s],
            in [0, 0.1] (`MAX_GYRO_BIAS_RANDOM_WALK`).
        gyro_initial_bias: Standard deviation of each gyroscope axis' bias at start in
            [rad/s] (what is left after the calibration at rest; 0 = calibrated), at
            most ``gyro_range``.
        gyro_range: Gyroscope full scale in [rad/s] (readings are clipped to ±this;
            MPU-6050: 2000 °/s).
        accel_noise_density: Accelerometer white-noise density in [m/s²/√Hz], in [0, 1]
            (`MAX_ACCEL_NOISE_DENSITY`; MPU-6050: 400 µg/√Hz = 3.9e-3).
        accel_range: Accelerometer full scale in [m/s²] (MPU-6050: 16 g).
        encoder_counts: Encoder counts per wheel revolution (AMT102-V at 512 PPR, ×4).
        latency: Measurement latency in [s], in [0, 1] (`MAX_DELAY`), realized on
            the control-tick grid.
        seed: Seed of the sensor noise.
        estimator: Name of the state estimator fed by these sensors (see
            [`twip.estimation.ESTIMATORS`][twip.estimation.ESTIMATORS]); ``"perfect"`` turns the
            sensors off
            (the controller sees the true state).
        compensate_latency: Whether the controller predicts the measured state forward
            over the measurement latency and the actuation delay (see
            [`twip.compensation`][twip.compensation]).
        estimate_wheel_radius: Whether the estimator also estimates the wheel radius
            online from the accelerometer and the encoders
            ([`twip.estimation.WheelRadiusEstimator`][twip.estimation.WheelRadiusEstimator]) and the
            controller's wheel
            angles, rates and torques are rescaled by the estimate
            ([`twip.compensation.WheelRadiusCorrection`][twip.compensation.WheelRadiusCorrection]).
        actuation_delay: Delay between the controller's output and the motor torque in
            [s], in [0, 1] (`MAX_DELAY`; a scenario's ``[scenario.sensing]`` table
            sets the loop's delay).
    """

    imu_rate: float = 1000.0
    imu_height: float = 0.1
    gyro_noise_density: float = math.radians(0.005)
    gyro_bias_random_walk: float = math.radians(0.0005)
    gyro_initial_bias: float = 0.0
    gyro_range: float = math.radians(2000.0)
    accel_noise_density: float = 400e-6 * STANDARD_GRAVITY
    accel_range: float = 16.0 * STANDARD_GRAVITY
    encoder_counts: int = 2048
    latency: float = 0.0
    seed: int = 0
    estimator: str = "perfect"
    compensate_latency: bool = False
    estimate_wheel_radius: bool = False
    actuation_delay: float = 0.0

    TABLE = SENSING_TABLE

    def __post_init__(self) -> None:
        positive = ("imu_rate", "gyro_range", "accel_range")
        nonnegative = ("gyro_noise_density", "gyro_bias_random_walk", "gyro_initial_bias",
                       "accel_noise_density", "latency", "actuation_delay")
        for name in (*positive, *nonnegative, "imu_height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise ParameterError(f"sensing.{name}", value, "a finite number")
            object.__setattr__(self, name, float(value))
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ParameterError(f"sensing.{name}", getattr(self, name), "a number > 0")
        for name in nonnegative:
            if getattr(self, name) < 0.0:
                raise ParameterError(f"sensing.{name}", getattr(self, name), "a number >= 0")
        for name, (bound, unit) in SENSING_BOUNDS.items():
            if getattr(self, name) > bound:
                raise ParameterError(f"sensing.{name}", getattr(self, name),
                                     f"at most {bound:g} {unit} (see twip.sensors.SENSING_BOUNDS)")
        if self.gyro_initial_bias > self.gyro_range:
            raise ParameterError("sensing.gyro_initial_bias", self.gyro_initial_bias,
                                 f"at most gyro_range = {self.gyro_range:g} rad/s")
        for name in ("encoder_counts", "seed"):
            value = getattr(self, name)
            smallest = 0 if name == "seed" else 1
            if isinstance(value, bool) or not isinstance(value, int) or value < smallest:
                raise ParameterError(f"sensing.{name}", value,
                                     "an integer >= 1" if name != "seed" else "an integer >= 0")
        if not isinstance(self.estimator, str):
            raise ParameterError("sensing.estimator", self.estimator, "an estimator name")
        for name in ("compensate_latency", "estimate_wheel_radius"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterError(f"sensing.{name}", getattr(self, name), "true or false")

    @property
    def gyro_sigma(self) -> float:
        """Per-sample standard deviation of the gyroscope white noise in [rad/s]."""
        return self.gyro_noise_density * math.sqrt(0.5 * self.imu_rate)

    @property
    def accel_sigma(self) -> float:
        """Per-sample standard deviation of the accelerometer white noise in [m/s²]."""
        return self.accel_noise_density * math.sqrt(0.5 * self.imu_rate)

    @property
    def encoder_resolution(self) -> float:
        """Angle of one encoder count in [rad]."""
        return 2.0 * math.pi / self.encoder_counts


@dataclass(frozen=True)
class SensorReadings:
    """What the sensors deliver at one control tick.

    Attributes:
        time: Time the readings are delivered at in [s].
        sample_time: Time of the true state they were taken from in [s]
            (``time`` − latency, on the tick grid).
        gyro: Angular velocity (3,) in the body frame (forward, left, long axis) in [rad/s].
        accel: Specific force (3,) in the body frame in [m/s²] (+g on the long axis at rest).
        encoder_angle: Wheel angles relative to the body ``[right, left]`` in [rad],
            quantized.
        encoder_rate: Finite-difference rates of the encoder angles in [rad/s].
        applied_torque: The motor torques of the last step in [N·m] (the command the
            motor driver knows).
    """

    time: float
    sample_time: float
    gyro: FloatArray
    accel: FloatArray
    encoder_angle: FloatArray
    encoder_rate: FloatArray
    applied_torque: FloatArray


def body_rates(phi: float, dphi: float, dpsi: float) -> FloatArray:
    """Return the body's angular velocity (3,) in the body frame in [rad/s].

    Args:
        phi: Pitch in [rad].
        dphi: Pitch rate in [rad/s].
        dpsi: Yaw rate in [rad/s].
    """
    return np.array([-dpsi * math.sin(phi), dphi, dpsi * math.cos(phi)])


def yaw_rate_from_gyro(gyro: Sequence[float] | FloatArray, phi: float) -> float:
    """Return the yaw rate in [rad/s] that a gyroscope reading implies at pitch ``phi``.

    The inverse of [`body_rates`][twip.sensors.body_rates]' yaw part:
    ψ̇ = −ω_x sin φ + ω_z cos φ.

    Args:
        gyro: The body-frame angular velocity ``[ω_x, ω_y, ω_z]`` in [rad/s].
        phi: Pitch in [rad].
    """
    return -float(gyro[0]) * math.sin(phi) + float(gyro[2]) * math.cos(phi)


def forward_specific_force(accel: Sequence[float] | FloatArray, phi: float) -> float:
    """Return an accelerometer's specific force along the heading's forward axis in [m/s²].

    The first row of the inverse of [`specific_force`][twip.sensors.specific_force]'s
    rotation: f_forward = a_x cos φ + a_z sin φ.

    Args:
        accel: The body-frame reading ``[a_x, a_y, a_z]`` in [m/s²].
        phi: Pitch in [rad].
    """
    return math.cos(phi) * float(accel[0]) + math.sin(phi) * float(accel[2])


def wheel_rates(mean_rate: float, yaw_rate: float, wheel_radius: float,
                wheel_distance: float) -> tuple[float, float]:
    """Return the absolute wheel rates ``(θ̇_r, θ̇_l)`` in [rad/s] of a rolling motion.

    mean ± (W / 2R) ψ̇: the rates whose mean is ``mean_rate`` and whose difference
    R (θ̇_r − θ̇_l) / W is ``yaw_rate``.

    Args:
        mean_rate: The wheels' mean rate in [rad/s] (the axle's speed over R).
        yaw_rate: The yaw rate ψ̇ in [rad/s] (positive turning left).
        wheel_radius: R in [m].
        wheel_distance: The track W in [m].
    """
    half = 0.5 * wheel_distance / wheel_radius * yaw_rate
    return mean_rate + half, mean_rate - half


def point_acceleration(height: float, phi: float, dphi: float, ddphi: float, v: float,
                       dv: float, dpsi: float, ddpsi: float) -> FloatArray:
    """Return the acceleration (3,) of the body point ``height`` above the axle, heading frame.

    Args:
        height: Distance along the body's long axis in [m].
        phi: Pitch in [rad].
        dphi: Pitch rate in [rad/s].
        ddphi: Pitch acceleration in [rad/s²].
        v: Forward speed of the axle midpoint in [m/s].
        dv: Its derivative in [m/s²].
        dpsi: Yaw rate in [rad/s].
        ddpsi: Yaw acceleration in [rad/s²].

    Returns:
        ``[forward, left, up]`` in [m/s²].
    """
    # a + α × r + ω × (ω × r) with r = h [sin φ, 0, cos φ], ω = [0, φ̇, ψ̇],
    # α = [−φ̇ ψ̇, φ̈, ψ̈], in scalars (the same operations as numpy.cross, in order; a
    # tenth of its cost, which was most of a sensed tick's)
    r0, r1, r2 = height * math.sin(phi), height * 0.0, height * math.cos(phi)
    o0, o1, o2 = 0.0, dphi, dpsi
    a0, a1, a2 = -dphi * dpsi, ddphi, ddpsi
    w0, w1, w2 = o1 * r2 - o2 * r1, o2 * r0 - o0 * r2, o0 * r1 - o1 * r0  # ω × r
    return np.array([
        (dv + (a1 * r2 - a2 * r1)) + (o1 * w2 - o2 * w1),
        (v * dpsi + (a2 * r0 - a0 * r2)) + (o2 * w0 - o0 * w2),
        (0.0 + (a0 * r1 - a1 * r0)) + (o0 * w1 - o1 * w0),
    ])


def specific_force(acceleration: FloatArray, phi: float, gravity: float) -> FloatArray:
    """Return what an accelerometer reads (3,) in the body frame in [m/s²].

    Args:
        acceleration: Acceleration of its point (3,) in the heading frame in [m/s²].
        phi: Pitch in [rad].
        gravity: Gravitational acceleration in [m/s²].
    """
    f = acceleration + np.array([0.0, 0.0, gravity])
    s, c = math.sin(phi), math.cos(phi)
    return np.array([c * f[0] - s * f[2], f[1], s * f[0] + c * f[2]])


def _speeds(observation: Observation, params: RobotParams) -> tuple[float, float]:
    """The body's forward speed in [m/s] and yaw rate in [rad/s]: the plant's, or rolling."""
    body = observation.body_velocity
    if body is not None:
        if np.shape(body) != (2,):
            raise ShapeError(f"Observation.body_velocity of shape {np.shape(body)} is not "
                             "[v in m/s, yaw rate in rad/s] (shape (2,))")
        return float(body[0]), float(body[1])
    state = observation.state
    R, W = params.wheel_radius, params.wheel_distance
    v = 0.5 * R * (state[State.DTHETA_R] + state[State.DTHETA_L])
    dpsi = R / W * (state[State.DTHETA_R] - state[State.DTHETA_L])
    return v, dpsi


class SensorSuite:
    """The IMU, the encoders and the latency buffer of one robot.

    Args:
        settings: Sensor settings.
        params: The *plant's* robot parameters (wheel radius and distance, gravity: the
            sensors measure the real robot).
    """

    def __init__(self, settings: SensorSettings | None = None,
                 params: RobotParams | None = None) -> None:
        self.settings = settings if settings is not None else SensorSettings()
        self.params = params if params is not None else RobotParams()
        self._buffer: deque[Observation] = deque()
        self.reset_rng()

    def reset_rng(self) -> None:
        """Restart the noise from the settings' seed."""
        self._rng = np.random.default_rng(self.settings.seed)

    def reset(self, observation: Observation) -> None:
        """Start over at the plant's reset ``observation``: empty buffer, new bias."""
        s = self.settings
        self.reset_rng()
        self._buffer.clear()
        self._buffer.append(observation)
        self.bias = s.gyro_initial_bias * self._rng.standard_normal(3)
        self._previous: Observation | None = None
        self._next_sample = -math.inf
        self._last_sample = observation.time
        self._held: tuple[FloatArray, FloatArray] | None = None
        self._last_encoder: tuple[float, FloatArray] | None = None

    def _delayed(self, observation: Observation) -> Observation:
        latency = self.settings.latency
        self._buffer.append(observation)
        due = observation.time - latency + 1e-9
        # keep the newest observation at or before the due time, and all after it
        while len(self._buffer) > 1 and self._buffer[1].time <= due:
            self._buffer.popleft()
        return self._buffer[0]

    def _imu(self, true: Observation) -> tuple[FloatArray, FloatArray]:
        s, p = self.settings, self.params
        state = true.state
        phi, dphi = float(state[State.PHI]), float(state[State.DPHI])
        v, dpsi = _speeds(true, p)
        previous = self._previous
        if previous is not None and true.time > previous.time:
            dt = true.time - previous.time
            v0, dpsi0 = _speeds(previous, p)
            dv, ddpsi = (v - v0) / dt, (dpsi - dpsi0) / dt
            ddphi = (dphi - float(previous.state[State.DPHI])) / dt
        else:
            dv = ddpsi = ddphi = 0.0
        accel = specific_force(
            point_acceleration(s.imu_height, phi, dphi, ddphi, v, dv, dpsi, ddpsi), phi,
            p.gravity)
        gyro = body_rates(phi, dphi, dpsi)
        if self._held is None or true.time >= self._next_sample - 1e-9:
            period = 1.0 / s.imu_rate
            if self._held is not None:
                elapsed = max(true.time - self._last_sample, 0.0)
                self.bias = self.bias + s.gyro_bias_random_walk * math.sqrt(elapsed) \
                    * self._rng.standard_normal(3)
            self._last_sample = true.time
            gyro = gyro + self.bias + s.gyro_sigma * self._rng.standard_normal(3)
            accel = accel + s.accel_sigma * self._rng.standard_normal(3)
            self._held = (np.clip(gyro, -s.gyro_range, s.gyro_range),
                          np.clip(accel, -s.accel_range, s.accel_range))
            self._next_sample = true.time + period
        return self._held[0].copy(), self._held[1].copy()

    def _encoders(self, true: Observation) -> tuple[FloatArray, FloatArray]:
        resolution = self.settings.encoder_resolution
        state = true.state
        relative = np.array([state[State.THETA_R], state[State.THETA_L]]) - state[State.PHI]
        angle = np.floor(relative / resolution + 0.5) * resolution
        rate = np.zeros(2)
        if self._last_encoder is not None and true.time > self._last_encoder[0]:
            rate = (angle - self._last_encoder[1]) / (true.time - self._last_encoder[0])
        self._last_encoder = (true.time, angle)
        return angle, rate

    def read(self, observation: Observation) -> SensorReadings:
        """Return the readings delivered at ``observation.time`` (the true observation).

        A true state holding NaN or inf (a plant whose measurement failed) reads NaN on
        every channel; the estimator rejects and bridges it.
        """
        true = self._delayed(observation)
        if np.all(np.isfinite(true.state)):
            gyro, accel = self._imu(true)
            angle, rate = self._encoders(true)
            self._previous = true
        else:  # a failed measurement of the plant (a dropout): every channel reads NaN,
            # and the next good sample differences against the last good one
            gyro, accel = np.full(3, np.nan), np.full(3, np.nan)
            angle, rate = np.full(2, np.nan), np.full(2, np.nan)
        return SensorReadings(
            time=observation.time, sample_time=true.time, gyro=gyro, accel=accel,
            encoder_angle=angle, encoder_rate=rate,
            applied_torque=np.asarray(observation.applied_torque, dtype=np.float64).copy(),
        )
