r"""State estimation from the sensors of [`twip.sensors`][twip.sensors] only.

[`SensorEstimator`][twip.estimation.SensorEstimator] implements the closed loop's ``Sensing``
protocol: the true
observation goes into the sensor models ([`twip.sensors.SensorSuite`][twip.sensors.SensorSuite]),
and the
estimator sees nothing but their readings (gyroscope, accelerometer, encoder counts and
the torque command), and returns the controller's view as an
[`Observation`][twip.simulation.Observation].

- **Pitch and pitch rate** from the IMU, by one of [`ESTIMATORS`][twip.estimation.ESTIMATORS]:

  ``"complementary"``: the gyroscope integrated, pulled towards the accelerometer's
  pitch with time constant τ, and a gyroscope-bias estimate driven by the same error
  (a PI complementary filter, Mahony et al. 2008 reduced to one axis):

    $$
    \hat\phi \leftarrow \hat\phi + (\omega_y - \hat b)\Delta t
        + \tfrac{\Delta t}{\tau}(\phi_a - \hat\phi), \qquad
    \hat b \leftarrow \hat b - k_i \Delta t (\phi_a - \hat\phi);
    $$

  ``"kalman"``: a two-state Kalman filter on $[\phi, b]$ with the gyroscope as
  the input and the accelerometer's pitch as the measurement.

  The accelerometer's pitch is $\phi_a = \operatorname{atan2}(-f_1, f_3)$ after
  subtracting the estimated acceleration of the IMU point
  ([`twip.sensors.point_acceleration`][twip.sensors.point_acceleration] at the estimated state, its
  derivatives by
  backward differences: the filter low-passes them, so their noise does not matter);
  without it a 1 m/s² acceleration would read as a 0.1 rad lean. While the norm of the
  compensated specific force is away from g by Δ (a push, a hard brake) the correction
  is weighted down by $1/(1 + (\Delta/\text{gate})^2)$, and dropped beyond three
  gates (the gyroscope alone integrates).
- **Wheel angles and speeds** from the encoders: the angle relative to the body by a
  steady-state Kalman filter (constant velocity, white acceleration; an α-β filter),
  plus the estimated pitch: $\theta_j = \alpha_j + \hat\phi$.
- **Yaw** from the gyroscope's yaw rate $-\omega_1\sin\phi + \omega_3\cos\phi$
  integrated, pulled towards the odometry heading $\tfrac{R}{W}(\alpha_r -
  \alpha_l)$ with time constant τ_ψ (gyro at high, odometry at low frequency); x, y by
  dead reckoning. The pose at reset defines the odometry frame.

A reading that is not finite, beyond a sensor's full scale, or an encoder step faster
than three times the motor speed limit is *rejected*: the estimate is predicted over the
tick from the last rates (angles integrated, rates held) and `rejected` counts it.
The estimator never returns a non-finite value.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_discrete_are

from twip.exceptions import ParameterError
from twip.model import STATE_SIZE, State
from twip.params import RobotParams
from twip.sensors import (
    SensorReadings,
    SensorSettings,
    SensorSuite,
    forward_specific_force,
    point_acceleration,
    yaw_rate_from_gyro,
)
from twip.simulation import Observation

FloatArray = NDArray[np.float64]

#: Encoder counts of expected wheel motion without a change of the reading after which
#: the encoder counts as stuck (the bridge takes over; see `SensorEstimator`).
STUCK_COUNTS: float = 5.0
#: Averaging time of the accelerometer innovation that detects a gyroscope bias step
#: in [s] (see `SensorEstimator`'s ``bias_step_gate``).
BIAS_STEP_WINDOW: float = 0.5  # [s]
#: Estimators by name: ``"perfect"`` passes the true state (no sensors).
ESTIMATORS: tuple[str, ...] = ("perfect", "complementary", "kalman")


def encoder_filter_gains(period: float, acceleration_density: float,
                         resolution: float) -> tuple[float, float]:
    r"""Return the steady-state Kalman gains ``(k_angle, k_rate·Δt)`` of an encoder filter.

    Model: angle and rate with a white acceleration of density q in [rad/s²/√Hz]
    (process covariance $q^2[[\Delta t^3/3, \Delta t^2/2],[\Delta t^2/2, \Delta
    t]]$), measured angle with the quantization variance $\Delta^2/12$.

    Args:
        period: Filter step Δt in [s].
        acceleration_density: q in [rad/s²/√Hz].
        resolution: Encoder count Δ in [rad].
    """
    F = np.array([[1.0, period], [0.0, 1.0]])
    H = np.array([[1.0, 0.0]])
    Q = acceleration_density**2 * np.array([[period**3 / 3, period**2 / 2],
                                            [period**2 / 2, period]])
    R = np.array([[resolution**2 / 12.0]])
    P = solve_discrete_are(F.T, H.T, Q, R)
    K = P @ H.T / (H @ P @ H.T + R)
    return float(K[0, 0]), float(K[1, 0] * period)


class WheelRadiusEstimator:
    r"""Online estimate of the wheel radius: the IMU's forward acceleration against the encoders'.

    The axle's forward acceleration is measured twice: by the accelerometer, as
    $a_\text{imu}$ (its specific force rotated into the heading frame by the estimated
    pitch, minus the IMU point's acceleration about the axle), and by the encoders at the
    *nominal* radius, as $a_\text{enc} = \tfrac{d}{dt} R_0\bar{\dot\theta}$. They
    agree when $R = R_0$; otherwise $a_\text{imu} = \rho\, a_\text{enc}$ with the
    radius ratio $\rho = R/R_0$. Both go through the same band-pass
    $\mathrm{LP}_{\tau_f} - \mathrm{LP}_{\tau_s}$ (the differenced encoder speed's
    quantization noise out at high frequency, a slow pitch error's gravity leak at low),
    and $1/\rho$ is their least-squares ratio with the *accelerometer* as the regressor
    (its noise is small; the encoders' noise sits on the regressand, where it does not
    bias the ratio):

    $$
    \frac{1}{\hat\rho} = \frac{w_0 + \sum \lambda^{k} y_\text{imu} y_\text{enc}\,\Delta t}
                          {w_0 + \sum \lambda^{k} y_\text{imu}^2\,\Delta t},
    $$

    $w_0$ a prior that holds $\hat\rho = 1$ until the robot has accelerated,
    $\lambda$ a forgetting factor of time constant ``memory``. Only the pushes, the
    release and the braking excite it; a robot at rest keeps its last estimate. A wheel
    that slips or leaves the ground breaks the encoder's side: do not use it on a plant
    that slips often.

    Args:
        nominal_radius: R_0 in [m].
        fast: τ_f of the band-pass in [s].
        slow: τ_s of the band-pass in [s].
        memory: Forgetting time constant in [s] (inf: never forget).
        prior: w_0 in [m²/s³] (a band-passed acceleration of 1 m/s² for w_0 seconds).
        bounds: Range of ρ̂.

    Attributes:
        frozen: While True the estimate holds: `update` changes neither ρ̂ nor its
            filters, but still keeps each tick's speed and acceleration, so that the
            first update after it differences one tick only (set by a slip or lift-off
            detector: a slipping wheel's encoder speed is not the axle's).
    """

    def __init__(self, nominal_radius: float, *, fast: float = 0.05, slow: float = 1.0,
                 memory: float = 60.0, prior: float = 0.5,
                 bounds: tuple[float, float] = (0.5, 2.0)) -> None:
        for name, value in (("fast", fast), ("slow", slow), ("memory", memory),
                            ("prior", prior), ("nominal_radius", nominal_radius)):
            if not (value > 0.0):
                raise ParameterError(f"wheel_radius.{name}", value, "a number > 0")
        if not fast < slow:
            raise ParameterError("wheel_radius.fast", fast, f"a time constant < slow = {slow} s")
        if not 0.0 < bounds[0] <= 1.0 <= bounds[1]:
            raise ParameterError("wheel_radius.bounds", bounds, "(low <= 1 <= high), low > 0")
        self.nominal_radius = float(nominal_radius)
        self.fast, self.slow, self.memory, self.prior = fast, slow, memory, prior
        self.bounds = (float(bounds[0]), float(bounds[1]))
        #: While True, `update` records its inputs and keeps the estimate (a wheel slides).
        self.frozen = False
        self.reset()

    def reset(self) -> None:
        """Forget everything: ρ̂ = 1."""
        self.ratio = 1.0
        # the band-pass's low-passes: fast and slow, of the IMU's and the encoders' signal
        self._imu_fast = self._imu_slow = self._enc_fast = self._enc_slow = 0.0
        self._speed: float | None = None
        self._acceleration: float | None = None
        self._sxx = self._sxy = 0.0

    def snapshot(self) -> tuple[float, ...]:
        """The estimate as it stands: ρ̂, its band-pass's low-passes and its sums.

        Not the last speed and acceleration, which the next update differences; for
        [`restore`][twip.estimation.WheelRadiusEstimator.restore].
        """
        return (self.ratio, self._imu_fast, self._imu_slow, self._enc_fast, self._enc_slow,
                self._sxx, self._sxy)

    def restore(self, snapshot: tuple[float, ...]) -> None:
        """Put the estimate back to a `snapshot` of it."""
        (self.ratio, self._imu_fast, self._imu_slow, self._enc_fast, self._enc_slow,
         self._sxx, self._sxy) = snapshot

    @property
    def radius(self) -> float:
        """The estimated wheel radius ρ̂ R_0 in [m]."""
        return self.ratio * self.nominal_radius

    def update(self, acceleration: float, speed: float, dt: float) -> float:
        r"""Take one tick's measurements; return ρ̂.

        Args:
            acceleration: The axle's forward acceleration from the IMU in [m/s²], its
                mean over the last tick.
            speed: The axle's forward speed from the encoders at the nominal radius,
                $R_0(\dot\theta_r + \dot\theta_l)/2$, in [m/s], its mean over the
                last tick (encoder counts differenced).
            dt: Time since the last update in [s].
        """
        if not (dt > 0.0 and math.isfinite(acceleration) and math.isfinite(speed)):
            return self.ratio
        previous, self._speed = self._speed, speed
        earlier, self._acceleration = self._acceleration, acceleration
        if previous is None or earlier is None or self.frozen:
            return self.ratio
        encoder = (speed - previous) / dt
        # the speeds are means over their ticks, so their difference is centred a tick
        # before now; the accelerometer's mean over the last tick is centred half a tick
        # before now: its mean over the last two ticks lines up with the encoders'
        acceleration = 0.5 * (acceleration + earlier)
        gf, gs = min(dt / self.fast, 1.0), min(dt / self.slow, 1.0)
        self._imu_fast += gf * (acceleration - self._imu_fast)
        self._imu_slow += gs * (acceleration - self._imu_slow)
        self._enc_fast += gf * (encoder - self._enc_fast)
        self._enc_slow += gs * (encoder - self._enc_slow)
        y_imu = self._imu_fast - self._imu_slow
        y_enc = self._enc_fast - self._enc_slow
        keep = math.exp(-dt / self.memory)
        self._sxx = keep * self._sxx + y_imu * y_imu * dt
        self._sxy = keep * self._sxy + y_imu * y_enc * dt
        inverse = (self.prior + self._sxy) / (self.prior + self._sxx)
        low, high = self.bounds
        self.ratio = min(max(1.0 / inverse, low), high) if inverse > 0.0 else high
        return self.ratio


class SensorEstimator:
    """Sensors plus estimator: the ``Sensing`` of a robot without the true state.

    Args:
        settings: Sensor settings (noise, rates, encoder counts, latency, seed).
        plant_params: The plant's parameters (the sensors measure the real robot).
        model_params: The parameters the estimator assumes (nominal; wheel radius and
            distance for odometry, gravity, limits); ``plant_params`` if None.
        method: ``"complementary"`` or ``"kalman"`` (see
            [`ESTIMATORS`][twip.estimation.ESTIMATORS]).
        time_constant: τ of the complementary filter in [s].
        bias_gain: k_i of the complementary filter's bias estimate in [1/s²].
        accel_pitch_sigma: Standard deviation of the accelerometer pitch assumed by the
            Kalman filter in [rad] (its noise plus unmodelled accelerations).
        pitch_process_density: Process noise of the Kalman filter's pitch beyond the
            gyroscope's, in [rad/√s] (the gyro-integration model's error; with
            ``accel_pitch_sigma`` it sets the filter's time constant, about 0.5 s).
        yaw_time_constant: τ_ψ of the yaw filter in [s].
        encoder_acceleration_density: q of the encoder filters in [rad/s²/√Hz].
        initial_pitch: Pitch estimate at reset in [rad]; None: the accelerometer's.
        compensate_acceleration: Whether to subtract the estimated acceleration of the
            IMU point from the accelerometer before taking its pitch.
        accel_gate: Scale in [m/s²] of the accelerometer's de-weighting: its
            correction is weighted by 1/(1 + (Δ/gate)²), Δ the distance of the norm of
            its (compensated) specific force from g (the body's own acceleration), and
            dropped beyond 3 gates.
        estimate_wheel_radius: Whether to estimate the wheel radius online
            ([`WheelRadiusEstimator`][twip.estimation.WheelRadiusEstimator], exposed as
            [`wheel_radius`][twip.estimation.SensorEstimator.wheel_radius]) and use the
            estimate for the odometry and the IMU point's acceleration; else the
            nominal radius.
        bias_step_gate: Mean accelerometer innovation in [rad] beyond which the
            complementary filter runs fast to track a gyroscope bias step (see
            `_complementary_gains`; `bias_step` flags it); None (the default): off.
    """

    def __init__(
        self,
        settings: SensorSettings | None = None,
        plant_params: RobotParams | None = None,
        model_params: RobotParams | None = None,
        *,
        method: str = "complementary",
        time_constant: float = 1.0,
        bias_gain: float = 0.05,
        accel_pitch_sigma: float = 0.05,
        yaw_time_constant: float = 2.0,
        encoder_acceleration_density: float = 300.0,
        initial_pitch: float | None = None,
        compensate_acceleration: bool = True,
        accel_gate: float = 1.0,
        pitch_process_density: float = 0.01,
        estimate_wheel_radius: bool = False,
        bias_step_gate: float | None = None,
    ) -> None:
        if method not in ESTIMATORS[1:]:
            raise ParameterError("estimator", method, f"one of {', '.join(ESTIMATORS[1:])}")
        for name, value in (("time_constant", time_constant), ("bias_gain", bias_gain),
                            ("accel_pitch_sigma", accel_pitch_sigma),
                            ("yaw_time_constant", yaw_time_constant),
                            ("encoder_acceleration_density", encoder_acceleration_density)):
            if not (math.isfinite(value) and value > 0.0):
                raise ParameterError(f"estimator.{name}", value, "a number > 0")
        self.settings = settings if settings is not None else SensorSettings()
        self.plant_params = plant_params if plant_params is not None else RobotParams()
        self.params = model_params if model_params is not None else self.plant_params
        self.sensors = SensorSuite(self.settings, self.plant_params)
        self.method = method
        self.time_constant = time_constant
        self.bias_gain = bias_gain
        self.accel_pitch_sigma = accel_pitch_sigma
        self.yaw_time_constant = yaw_time_constant
        self.encoder_acceleration_density = encoder_acceleration_density
        self.initial_pitch = initial_pitch
        self.compensate_acceleration = compensate_acceleration
        self.accel_gate = float(accel_gate)
        self.pitch_process_density = float(pitch_process_density)
        if bias_step_gate is not None and not (math.isfinite(bias_step_gate)
                                               and bias_step_gate > 0.0):
            raise ParameterError("estimator.bias_step_gate", bias_step_gate,
                                 "None or an innovation in rad > 0")
        self.bias_step_gate = bias_step_gate
        self._accel_weight = 1.0
        self.radius_estimator = (WheelRadiusEstimator(self.params.wheel_radius)
                                 if estimate_wheel_radius else None)
        self._gains: dict[float, tuple[float, float]] = {}
        self.rejected = 0
        self.last_rejected = False
        self.estimate = np.zeros(STATE_SIZE)
        #: The pitch estimate φ in [rad] (+ forward) and its rate φ̇ in [rad/s]; 0 until
        #: the first reset, which sets them from the accelerometer.
        self.phi = self.dphi = 0.0
        self._ddphi = 0.0

    # --- Sensing protocol ----------------------------------------------------------------
    def reset(self, observation: Observation) -> None:
        """Start over at the plant's reset: sensors reset, estimate from the first readings."""
        self.sensors.reset(observation)
        readings = self.sensors.read(observation)
        self.rejected = 0
        self.last_rejected = False
        if self.radius_estimator is not None:
            self.radius_estimator.reset()
        pose = np.asarray(observation.state, dtype=np.float64)
        accel = readings.accel
        pitch = (math.atan2(-accel[0], accel[2]) if np.all(np.isfinite(accel)) else 0.0)
        if self.initial_pitch is not None:
            pitch = float(self.initial_pitch)
        self.phi, self.bias = pitch, 0.0
        self._innovation_mean, self.bias_step = 0.0, False
        bias_sigma = max(self.settings.gyro_initial_bias, 1e-3)
        self.P = np.diag([self.accel_pitch_sigma**2, bias_sigma**2])
        self.dphi = self._dphi_previous = 0.0
        angle = np.where(np.isfinite(readings.encoder_angle), readings.encoder_angle, 0.0)
        self.alpha = angle.copy()
        self.dalpha = np.zeros(2)
        self._encoder_reading = angle.copy()
        self._unseen_motion = np.zeros(2)
        self.encoder_fault = np.zeros(2, dtype=bool)
        self.encoder_fault_ticks = np.zeros(2, dtype=np.int64)
        self.psi = float(pose[State.PSI])
        self.rebase_yaw_odometry(angle)
        self.xy = np.array([pose[State.X], pose[State.Y]], dtype=np.float64)
        self._sample_time = readings.sample_time
        self._v = 0.0
        self._dpsi = 0.0
        self._dv = 0.0
        self._ddpsi = 0.0
        self._ddphi = 0.0
        self.estimate = self._state()

    def measure(self, observation: Observation) -> Observation:
        """Return the estimated observation at ``observation.time`` from the sensors."""
        readings = self.sensors.read(observation)
        dt = readings.sample_time - self._sample_time
        if dt > 0.0:
            readings = self._bridge_encoders(readings, dt)
            if self._plausible(readings, dt):
                self.last_rejected = False
                self._update(readings, dt)
            else:
                self.rejected += 1
                self.last_rejected = True
                self._predict(dt)
            self._sample_time = readings.sample_time
        self.estimate = self._state()
        return Observation(time=observation.time, state=self.estimate.copy(),
                           applied_torque=readings.applied_torque)

    @property
    def ddphi(self) -> float:
        """The pitch acceleration φ̈ in [rad/s²] (+ pitching forward).

        The estimated pitch rate's change over the last tick divided by its length (0
        before the second tick).
        """
        return self._ddphi

    @property
    def wheel_radius(self) -> float:
        """The wheel radius the odometry uses in [m]: the estimate, or the nominal one."""
        if self.radius_estimator is None:
            return self.params.wheel_radius
        return self.radius_estimator.radius

    # --- internals -----------------------------------------------------------------------
    def _complementary_gains(self, error: float, dt: float) -> tuple[float, float]:
        r"""Return the complementary filter's ``(τ, k_i)`` for this tick.

        With a ``bias_step_gate``, the accelerometer's weighted innovation is averaged
        over ``BIAS_STEP_WINDOW``; while its mean exceeds the gate (a gyroscope bias
        step makes it one-signed; noise and pushes average out) the filter runs fast:
        τ/4 and the critically damped $k_i = 1/(4(\tau/4)^2)$, until the mean is
        back under half the gate.
        """
        if self.bias_step_gate is None:
            return self.time_constant, self.bias_gain
        self._innovation_mean += min(dt / BIAS_STEP_WINDOW, 1.0) * (error
                                                                     - self._innovation_mean)
        level = abs(self._innovation_mean) / self.bias_step_gate
        self.bias_step = level > 1.0 or (self.bias_step and level > 0.5)
        if not self.bias_step:
            return self.time_constant, self.bias_gain
        fast = 0.25 * self.time_constant
        return fast, 1.0 / (4.0 * fast * fast)

    def _bridge_encoders(self, r: SensorReadings, dt: float) -> SensorReadings:
        r"""Detect a stuck or dropped encoder and replace its reading by the IMU's bridge.

        The gyroscope's yaw rate ties the wheels together, $\dot\alpha_r -
        \dot\alpha_l = \tfrac{W}{R}\dot\psi$, so each wheel's expected increment over
        the tick is the other wheel's plus or minus $\tfrac{W}{R}\dot\psi\Delta t$
        (the filter's own rate if the other wheel is faulty too). A wheel is faulty
        while its reading is not finite, or has not changed while its expected motion
        since the last change exceeds ``STUCK_COUNTS`` counts; its reading is then the
        filter's angle plus the expected increment. When a stuck reading moves again
        the filter's angle is re-based on it. `encoder_fault` flags the wheels
        ``[right, left]``; `encoder_fault_ticks` counts their faulty ticks.
        """
        gyro = _floats(r.gyro)
        if not (all(math.isfinite(g) for g in gyro) and math.isfinite(self.phi)):
            return r  # no yaw rate to bridge with: the plausibility check decides
        # per wheel in Python floats (the same operations as numpy's on the (2,) arrays,
        # a fraction of their cost)
        W, R = self.params.wheel_distance, self.wheel_radius
        dpsi = yaw_rate_from_gyro(gyro, self.phi)
        turn = W / R * dpsi * dt  # alpha_r - alpha_l gained over the tick
        angle = _floats(r.encoder_angle)
        reading, unseen = _floats(self._encoder_reading), _floats(self._unseen_motion)
        before = self.encoder_fault.tolist()
        finite = [math.isfinite(a) for a in angle]
        step = [a - b if ok else math.nan for a, b, ok in zip(angle, reading, finite, strict=True)]
        resolution = self.settings.encoder_resolution
        expected = [0.0, 0.0]
        for j, sign in ((0, 1.0), (1, -1.0)):
            other = 1 - j
            expected[j] = (step[other] + sign * turn if finite[other] and not before[other]
                           else float(self.dalpha[j]) * dt)
        moved = [ok and abs(d) > 0.5 * resolution for ok, d in zip(finite, step, strict=True)]
        unseen = [0.0 if m else u + abs(e) for m, u, e in zip(moved, unseen, expected,
                                                               strict=True)]
        self._unseen_motion = np.array(unseen)
        fault = [not ok or (not m and u > STUCK_COUNTS * resolution)
                 for ok, m, u in zip(finite, moved, unseen, strict=True)]
        if (before[0] and moved[0]) or (before[1] and moved[1]):  # re-based on the reading
            self.alpha = np.where(np.array(before) & np.array(moved), np.array(angle),
                                  self.alpha)
        self.encoder_fault = np.array(fault)
        self.encoder_fault_ticks += self.encoder_fault
        self._encoder_reading = np.array([a if ok else b for a, b, ok in zip(angle, reading,
                                                                             finite, strict=True)])
        rate = _floats(r.encoder_rate)
        if not (fault[0] or fault[1]) and math.isfinite(rate[0]) and math.isfinite(rate[1]):
            return r
        # a finite angle with a failed rate: the rate from the angle's step
        stepped = np.nan_to_num(np.array(step))
        faulty = self.encoder_fault
        bridged = np.array(expected)
        rates = np.where(np.isfinite(rate), rate, stepped / dt)
        angles = np.where(faulty, self.alpha + bridged, np.array(angle))
        rates = np.where(faulty, bridged / dt, rates)
        return dataclasses.replace(r, encoder_angle=angles, encoder_rate=rates)

    def _plausible(self, r: SensorReadings, dt: float) -> bool:
        s = self.settings
        gyro, accel = _floats(r.gyro), _floats(r.accel)
        angle, rate = _floats(r.encoder_angle), _floats(r.encoder_rate)
        if not all(math.isfinite(v) for v in (*gyro, *accel, *angle, *rate)):
            return False
        if any(abs(g) > s.gyro_range for g in gyro) or any(abs(a) > s.accel_range
                                                          for a in accel):
            return False
        limit = 3.0 * self.params.max_motor_speed * dt + 2.0 * s.encoder_resolution
        return not any(abs(a - b) > limit + abs(d) * dt for a, b, d in
                       zip(angle, _floats(self.alpha), _floats(self.dalpha), strict=True))

    def _predict(self, dt: float) -> None:
        self.phi += self.dphi * dt
        self.alpha = self.alpha + self.dalpha * dt
        self.psi += self._dpsi * dt
        self.xy = self.xy + self._v * dt * np.array([math.cos(self.psi), math.sin(self.psi)])

    def _gain(self, dt: float) -> tuple[float, float]:
        key = round(dt, 12)
        if key not in self._gains:
            self._gains[key] = encoder_filter_gains(dt, self.encoder_acceleration_density,
                                                    self.settings.encoder_resolution)
        return self._gains[key]

    def _accel_pitch(self, accel: FloatArray) -> float:
        f = accel
        if self.compensate_acceleration:
            a = point_acceleration(self.settings.imu_height, self.phi, self.dphi, self._ddphi,
                                   self._v, self._dv, self._dpsi, self._ddpsi)
            s, c = math.sin(self.phi), math.cos(self.phi)
            f = accel - np.array([c * a[0] - s * a[2], a[1], s * a[0] + c * a[2]])
        excess = (float(np.linalg.norm(f)) - self.params.gravity) / self.accel_gate
        # beyond three gates the body's acceleration swamps gravity: gyro only
        self._accel_weight = 1.0 / (1.0 + excess * excess) if abs(excess) < 3.0 else 0.0
        return math.atan2(-f[0], f[2])

    def _update(self, r: SensorReadings, dt: float) -> None:
        W = self.params.wheel_distance
        omega = float(r.gyro[1])
        phi_a = self._accel_pitch(r.accel)
        weight = self._accel_weight
        if self.method == "complementary":
            error = phi_a - self.phi
            tau, k_i = self._complementary_gains(weight * error, dt)
            self.phi += (omega - self.bias) * dt + weight * dt / tau * error
            self.bias -= weight * k_i * dt * error
        else:
            s = self.settings
            F = np.array([[1.0, -dt], [0.0, 1.0]])
            Q = np.diag([(s.gyro_sigma * dt) ** 2 + self.pitch_process_density**2 * dt,
                         max(s.gyro_bias_random_walk, 1e-6) ** 2 * dt])
            x = np.array([self.phi + (omega - self.bias) * dt, self.bias])
            P = F @ self.P @ F.T + Q
            innovation = phi_a - x[0]
            gain = (P[:, 0] / (P[0, 0] + self.accel_pitch_sigma**2 / weight) if weight > 0.0
                    else np.zeros(2))
            x = x + gain * innovation
            self.P = P - np.outer(gain, P[0, :])
            self.phi, self.bias = float(x[0]), float(x[1])
        dphi = omega - self.bias
        self._ddphi = (dphi - self.dphi) / dt
        self._dphi_previous, self.dphi = self.dphi, dphi
        # encoders: alpha-beta filter on the angle relative to the body
        k_angle, k_rate = self._gain(dt)
        predicted = self.alpha + self.dalpha * dt
        innovation = r.encoder_angle - predicted
        self.alpha = predicted + k_angle * innovation
        self.dalpha = self.dalpha + k_rate / dt * innovation
        if self.radius_estimator is not None:
            self._update_radius(r, dt)
        R = self.wheel_radius
        dtheta = self.dalpha + self.dphi
        v = 0.5 * R * float(dtheta[0] + dtheta[1])
        dpsi_odometry = R / W * float(self.dalpha[0] - self.dalpha[1])
        self._dv = (v - self._v) / dt
        self._ddpsi = (dpsi_odometry - self._dpsi) / dt
        self._v, self._dpsi = v, dpsi_odometry
        # yaw: gyro at high, odometry at low frequency
        psi_odometry = self._psi0 + R / W * (float(r.encoder_angle[0] - r.encoder_angle[1])
                                             - self._turn0)
        dpsi_gyro = yaw_rate_from_gyro(r.gyro, self.phi)
        self.psi += dpsi_gyro * dt + dt / self.yaw_time_constant * (psi_odometry - self.psi)
        self.xy = self.xy + v * dt * np.array([math.cos(self.psi), math.sin(self.psi)])

    def rebase_yaw_odometry(self, encoder_angle: FloatArray) -> None:
        """Take the yaw estimate as the odometry's reference from here on.

        The yaw estimate is pulled (time constant ``yaw_time_constant``) towards
        ψ₀ + R/W ((α_r − α_l) − turn₀), the wheel odometry's heading since its reference.
        This sets ψ₀ to the estimate now and turn₀ to the encoders' difference now, so a
        turn the encoders read before (a spinning wheel's, say) no longer pulls it.

        Args:
            encoder_angle: The encoders' angles ``[α_r, α_l]`` in [rad] (relative to the
                body), finite.
        """
        self._psi0 = self.psi
        self._turn0 = float(encoder_angle[0] - encoder_angle[1])

    def _update_radius(self, r: SensorReadings, dt: float) -> None:
        """Feed the wheel-radius estimate: the IMU's and the encoders' axle acceleration."""
        assert self.radius_estimator is not None
        phi = self.phi
        # the specific force in the heading frame, forward (inverse of specific_force)
        forward = forward_specific_force(r.accel, phi)
        # minus the IMU point's acceleration about the axle (v = 0, dv = 0 leave only it)
        about_axle = point_acceleration(self.settings.imu_height, phi, self.dphi, self._ddphi,
                                        0.0, 0.0, self._dpsi, self._ddpsi)[0]
        # the encoders' mean rate over the tick, plus the pitch rate at the tick's middle
        rate = (0.5 * float(r.encoder_rate[0] + r.encoder_rate[1])
                + 0.5 * (self.dphi + self._dphi_previous))
        self.radius_estimator.update(forward - float(about_axle),
                                     self.params.wheel_radius * rate, dt)

    def _state(self) -> FloatArray:
        state = np.zeros(STATE_SIZE)
        state[State.X], state[State.Y] = self.xy
        state[State.PSI] = self.psi
        state[State.PHI] = self.phi
        state[State.THETA_R], state[State.THETA_L] = self.alpha + self.phi
        state[State.DPHI] = self.dphi
        state[State.DTHETA_R], state[State.DTHETA_L] = self.dalpha + self.dphi
        if not np.all(np.isfinite(state)):  # never hand a non-finite state on
            state = np.where(np.isfinite(state), state, self.estimate)
        return state


def _floats(values: object) -> list[float]:
    """The entries of a reading (an array or a sequence) as Python floats."""
    if isinstance(values, np.ndarray):
        return values.astype(np.float64, copy=False).ravel().tolist()  # type: ignore[no-any-return]
    return [float(v) for v in values]  # type: ignore[attr-defined]


def build_sensing(settings: SensorSettings, plant_params: RobotParams,
                  model_params: RobotParams) -> SensorEstimator | None:
    """Return the ``Sensing`` that ``settings.estimator`` names (None for ``"perfect"``).

    Raises:
        ParameterError: If the estimator is unknown.
    """
    if settings.estimator == "perfect":
        return None
    if settings.estimator not in ESTIMATORS:
        raise ParameterError("sensing.estimator", settings.estimator,
                             f"one of {', '.join(ESTIMATORS)}")
    return SensorEstimator(settings, plant_params, model_params, method=settings.estimator,
                           estimate_wheel_radius=settings.estimate_wheel_radius)
