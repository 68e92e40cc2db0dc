r"""Control that knows the ground: wheel slip and lift-off from the sensors, and what holds.

The paper's model rolls without slipping: the body's speed is read from the wheels,
$v = R(\dot\theta_r + \dot\theta_l)/2$, and every prediction error is a force on the
body. On a plant whose wheels can slide or leave the floor (MuJoCo, PyBullet, a real
robot), a hard push or brake makes a wheel spin against the ground; the encoders then
report a speed the body does not have, the disturbance observer takes the spin for a
push, the wheel-radius estimate takes it for a larger wheel, and a torque beyond what
the ground force can carry only spins the wheel further.

[`SlipDetector`][twip.ground_aware.SlipDetector] tells a gripping wheel from a sliding or
airborne one **from the sensors alone** (never the plant's contact or slip). It keeps
the axle's speed $\hat v$ from the accelerometer (its specific force in the heading
frame minus the IMU point's acceleration about the axle, integrated) and, with the
gyroscope's yaw rate, each wheel's contact-point speed
$\hat v_j = \hat v \pm \tfrac{W}{2}\dot\psi$ (right +, left −); $\hat v$ is pulled
towards the encoders with time constant τ by the gripping wheels only:

$$
\hat v \leftarrow \hat v + a\,\Delta t
    + \tfrac{\Delta t}{\tau}\,\overline{(R\dot\theta_j - \hat v_j)}_\text{gripping}.
$$

A wheel slides while $|R\dot\theta_j - \hat v_j|$ exceeds ``slip_speed``, and counts as
sliding for ``hold`` seconds after (the touch-down's transients pass); a slide of both
wheels longer than ``max_slide`` re-bases $\hat v$ on the encoders (a pitch error δ leaks
g·δ into the integral). The simulated IMU sees no vertical motion of the axle, so a wheel
off the ground is seen as one that slides (it spins freely under its motor), which is
what matters here.

[`GroundAwareEstimator`][twip.ground_aware.GroundAwareEstimator] is the sensors-plus-
estimator of [`twip.estimation`][twip.estimation] with the detector inside: while a wheel
slides, and ``radius_hold`` after, the wheel-radius estimate holds (``frozen``), put back
on the slide's first flagged tick to its value ``radius_rollback`` ticks before
([`RadiusRollback`][twip.ground_aware.RadiusRollback]: a push that lifts the wheels moves
it before the detector flags); it
estimates the normal load on both wheels from the IMU each tick
([`normal_load`][twip.ground_aware.normal_load]).

[`GroundAwareController`][twip.ground_aware.GroundAwareController] wraps the controller
chain: each wheel's ground force is limited to what its share of that load carries,
$|f_j| \le \mu_s \hat n_j$, by the friction cone (23b) of the MPC's plan on the measured
load (``cone_in_plan``: its condensed QP built with ``friction_load="measured"``, the
cone's bound set each tick), or its torque to $\mu_s \hat n_j R$ in the plan's torque
bounds (``grip_in_plan``) and on the command (``grip_limit``); while a wheel slides the
[`DisturbanceObserver`][twip.compensation.DisturbanceObserver] is put back to its estimate
of a few ticks before and held (``frozen``); while one wheel alone grips (it carries the
robot) the yaw loop holds: both wheels get the mean of the two torques.
"""

from __future__ import annotations

import math
import operator
from collections import deque
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip.actuator_health import find_torque_bounds, release_torque_bounds
from twip.compensation import DisturbanceObserver, LatencyCompensator
from twip.control import Controller, ControllerWrapper
from twip.estimation import SensorEstimator, WheelRadiusEstimator
from twip.exceptions import ParameterError
from twip.grip_estimate import GripEstimate
from twip.load_estimate import LoadEstimate, WheelLoadSplit, vertical_load
from twip.model import State
from twip.params import RobotParams
from twip.plan_limits import PlanSpeedLimit, PlanTorqueBounds, find_measured_cone, find_wrapped
from twip.references import ReferenceGenerator
from twip.sensors import (
    SensorReadings,
    SensorSettings,
    forward_specific_force,
    point_acceleration,
    wheel_rates,
    yaw_rate_from_gyro,
)
from twip.simulation import Observation

FloatArray = NDArray[np.float64]

_RATES = [State.DTHETA_R, State.DTHETA_L]


def axle_acceleration(accel: FloatArray, imu_height: float, phi: float, dphi: float,
                      ddphi: float, dpsi: float, ddpsi: float) -> float:
    """Return the axle midpoint's forward acceleration in [m/s²] from the accelerometer.

    Args:
        accel: Specific force (3,) in the body frame (forward, left, long axis) in [m/s²].
        imu_height: The IMU's distance above the axle along the body's long axis in [m].
        phi: Pitch in [rad].
        dphi: Pitch rate in [rad/s].
        ddphi: Pitch acceleration in [rad/s²].
        dpsi: Yaw rate in [rad/s].
        ddpsi: Yaw acceleration in [rad/s²].
    """
    forward = forward_specific_force(accel, phi)
    about_axle = point_acceleration(imu_height, phi, dphi, ddphi, 0.0, 0.0, dpsi, ddpsi)[0]
    return forward - float(about_axle)


def normal_load(params: RobotParams, phi: float, dphi: float, ddphi: float,
                vertical_force: float = 0.0) -> float:
    r"""Return the normal load on both wheels together in [N], + pushes up.

    The vertical momentum balance with the axle at the wheels' height (the simulated and
    the real IMU see no vertical motion of the axle): the body's CoM, L above the axle,
    accelerates vertically by $-L(\ddot\phi\sin\phi + \dot\phi^2\cos\phi)$, so

    $$ n_r + n_l = (m_b + 2m_w)\,g - m_b L(\ddot\phi\sin\phi + \dot\phi^2\cos\phi) - F_z, $$

    $F_z$ the vertical part of a push (up positive), which no inertial sensor sees when it
    does not move the robot: known to the caller or 0.

    Args:
        params: Robot parameters (masses, L, g).
        phi: Pitch in [rad].
        dphi: Pitch rate in [rad/s].
        ddphi: Pitch acceleration in [rad/s²].
        vertical_force: F_z in [N].
    """
    p = params
    return vertical_load(p.body_mass + 2.0 * p.wheel_mass, p.body_mass * p.axle_to_com,
                         p.gravity, phi, dphi, ddphi, vertical_force)


class SlipDetector:
    """Which wheels slide (or are off the ground), from the IMU against the encoders.

    Args:
        params: The controller's (nominal) robot parameters (track W).
        slip_speed: Contact-point speed in [m/s] of a wheel against the IMU's above which
            it slides.
        time_constant: τ in [s] of the IMU speed's pull towards the encoders while gripping.
        hold: Time in [s] a wheel still counts as sliding after it grips again.
        max_slide: Longest slide in [s]: when every wheel has slid this long the IMU's
            speed, integrated alone that long, has drifted (a pitch error of δ leaks
            g·δ into it), and is re-based on the encoders (the wheels grip again).

    Attributes:
        sliding: Per wheel ``[right, left]``: whether it slides now (held for ``hold``).
        slip: Per wheel, the encoder speed minus the IMU's in [m/s].
        speed: The IMU's speed of each wheel's contact point ``[right, left]`` in [m/s].
        axle_speed: The IMU's forward speed of the axle midpoint in [m/s].
        since_slide: Time in [s] since a wheel last slid (inf: never).
        events: Number of times a wheel started to slide.
        sliding_ticks: Ticks with at least one wheel sliding.
    """

    def __init__(self, params: RobotParams, *, slip_speed: float = 0.25,
                 time_constant: float = 0.3, hold: float = 0.1, max_slide: float = 0.4) -> None:
        for name, value in (("slip_speed", slip_speed), ("time_constant", time_constant),
                            ("max_slide", max_slide)):
            if not (math.isfinite(value) and value > 0.0):
                raise ParameterError(f"ground.{name}", value, "a number > 0")
        if not (math.isfinite(hold) and hold >= 0.0):
            raise ParameterError("ground.hold", hold, "a time >= 0 s")
        self.params = params
        self.slip_speed = float(slip_speed)
        self.time_constant = float(time_constant)
        self.hold = float(hold)
        self.max_slide = float(max_slide)
        self.reset()

    def reset(self, speed: FloatArray | None = None) -> None:
        """Start gripping, at contact-point speeds ``speed`` [right, left] in [m/s] (0)."""
        self.speed = np.zeros(2) if speed is None else np.asarray(speed, float).copy()
        self.axle_speed = float(np.mean(self.speed))
        self.slip = np.zeros(2)
        self.sliding = np.zeros(2, dtype=bool)
        self._release = np.zeros(2)  # time left until a wheel counts as gripping again
        self._all_sliding = 0.0  # how long every wheel has slid
        self.since_slide = math.inf
        self.events = 0
        self.sliding_ticks = 0

    @property
    def any_sliding(self) -> bool:
        """Whether a wheel slides (or is off the ground)."""
        return bool(np.any(self.sliding))

    @property
    def single_support(self) -> bool:
        """Whether exactly one wheel grips (that wheel carries the robot)."""
        return bool(self.sliding[0] != self.sliding[1])

    def update(self, acceleration: float, yaw_rate: float, encoder_speed: FloatArray,
               dt: float) -> FloatArray:
        """Take one tick; return `sliding`.

        Args:
            acceleration: The axle's forward acceleration from the IMU in [m/s²].
            yaw_rate: The yaw rate from the gyroscope in [rad/s].
            encoder_speed: Each wheel's contact-point speed from the encoders, R θ̇_j
                ``[right, left]``, in [m/s].
            dt: Time since the last update in [s].
        """
        encoder = np.asarray(encoder_speed, dtype=np.float64)
        if not (dt > 0.0 and math.isfinite(acceleration) and math.isfinite(yaw_rate)
                and np.all(np.isfinite(encoder))):
            return self.sliding
        self.axle_speed += dt * acceleration
        half = 0.5 * self.params.wheel_distance * yaw_rate
        self.speed = self.axle_speed + np.array([half, -half])
        self.slip = encoder - self.speed
        now = np.abs(self.slip) > self.slip_speed
        if np.any(now & ~self.sliding):
            self.events += 1
        self._release = np.where(now, self.hold, np.maximum(self._release - dt, 0.0))
        self.sliding = now | (self._release > 0.0)
        self.since_slide = 0.0 if np.any(self.sliding) else self.since_slide + dt
        self._all_sliding = self._all_sliding + dt if np.all(self.sliding) else 0.0
        if self._all_sliding > self.max_slide:  # drifted: re-based on the encoders
            self.axle_speed = float(np.mean(encoder - self.speed)) + self.axle_speed
            self.sliding[:] = False
            self._release[:] = 0.0
            self._all_sliding = 0.0
            self.slip = np.zeros(2)
            self.speed = self.axle_speed + np.array([half, -half])
            return self.sliding
        # gripping wheels pull the IMU's axle speed to the encoders' (a sliding wheel's
        # reading says nothing about the body's speed)
        grip = ~self.sliding
        if np.any(grip):
            gain = min(dt / self.time_constant, 1.0)
            self.axle_speed += gain * float(np.mean(self.slip[grip]))
        if np.any(self.sliding):
            self.sliding_ticks += 1
        return self.sliding


class GroundAwareEstimator(SensorEstimator):
    """The sensors and estimator of [`twip.estimation`][twip.estimation], aware of slip.

    Args:
        settings: Sensor settings, as
            [`SensorEstimator`][twip.estimation.SensorEstimator].
        plant_params: The plant's parameters (where the sensors sit).
        model_params: The parameters the estimator and the detector assume (nominal).
        method: The estimator (``"complementary"`` or ``"kalman"``).
        detector: The slip detector; None: a [`SlipDetector`][twip.ground_aware.SlipDetector]
            with its defaults on the model parameters.
        hold_speed: While a wheel slides, hand on the IMU's body speed (the detector's
            ``axle_speed``) and the gyroscope's yaw rate as the wheel rates, instead of
            the encoders'.
        radius_hold: Time in [s] after a slide during which the wheel-radius estimate
            still holds (its band-pass still carries the slide's transient).
        radius_rollback: On a slide's first flagged tick the wheel-radius estimate (its
            ratio, band-pass and sums) is put back to what it was this many ticks
            before (0: held as it is): the detector flags a tick or more late, and a
            push that lifts or spins the wheels has moved the estimate in those ticks
            already (on MuJoCo by up to 30 % in 0.1 s).
        gyro_heading: While a wheel slides, the heading comes from the gyroscope alone:
            the yaw angle's pull towards the wheel odometry (τ_ψ of the estimator) is
            re-based on the estimate on every sliding tick, so that a spinning wheel's
            encoder, which reads a turn the body does not make, does not drag the
            heading after the slide (the yaw loop would then steer the robot, at speed,
            towards a heading it never left).
        gyro_yaw: While a wheel slides, the wheel rates handed on keep the encoders' mean
            (the speed) but their difference is the gyroscope's yaw rate,
            θ̇_r − θ̇_l = W ψ̇_gyro / R̂ (measured, not adopted: docs/robustness.md).
        **options: Further [`SensorEstimator`][twip.estimation.SensorEstimator] options.

    Attributes:
        ground: The [`SlipDetector`][twip.ground_aware.SlipDetector].
        load: The normal load on both wheels in [N] (`normal_load`), last tick.
    """

    def __init__(self, settings: SensorSettings | None = None,
                 plant_params: RobotParams | None = None,
                 model_params: RobotParams | None = None, *, method: str = "complementary",
                 detector: SlipDetector | None = None, hold_speed: bool = False,
                 radius_hold: float = 1.0, radius_rollback: int = 0,
                 gyro_heading: bool = False, gyro_yaw: bool = False,
                 **options: Any) -> None:
        super().__init__(settings, plant_params, model_params, method=method, **options)
        self.ground = detector if detector is not None else SlipDetector(self.params)
        self.hold_speed = bool(hold_speed)
        for name, value in (("gyro_heading", gyro_heading), ("gyro_yaw", gyro_yaw)):
            if not isinstance(value, (bool, np.bool_)):
                raise ParameterError(f"ground.{name}", value, "True or False")
        self.gyro_heading = bool(gyro_heading)
        self.gyro_yaw = bool(gyro_yaw)
        #: The gyroscope's yaw rate in [rad/s] (+ counter-clockwise seen from above), last tick.
        self.gyro_yaw_rate = 0.0
        if not (math.isfinite(radius_hold) and radius_hold >= 0.0):
            raise ParameterError("ground.radius_hold", radius_hold, "a time >= 0 s")
        self.radius_hold = float(radius_hold)
        try:  # an integer of any kind (numpy's too), not a bool
            ticks = -1 if isinstance(radius_rollback, bool) else operator.index(radius_rollback)
        except TypeError:
            ticks = -1
        if ticks < 0:
            raise ParameterError("ground.radius_rollback", radius_rollback,
                                 "a number of ticks >= 0")
        self.radius_rollback = ticks
        self._radius_back = RadiusRollback(self.radius_rollback)
        self.load = normal_load(self.params, 0.0, 0.0, 0.0)
        #: The encoders' absolute wheel rates ``[θ̇_r, θ̇_l]`` in [rad/s], last tick.
        self.encoder_wheel_rates = np.zeros(2)

    def reset(self, observation: Observation) -> None:
        """Start over (the estimator's reset), all wheels gripping."""
        super().reset(observation)
        self._radius_back.clear()
        self.ground.reset(self.wheel_radius * self.estimate[_RATES])
        self.load = normal_load(self.params, self.phi, self.dphi, 0.0)

    def _update(self, r: SensorReadings, dt: float) -> None:
        """Detect slip on this tick's readings, hold the radius estimate, then update."""
        phi, dphi = self.phi, self.dphi
        dpsi_gyro = yaw_rate_from_gyro(r.gyro, phi)
        acceleration = axle_acceleration(r.accel, self.settings.imu_height, phi, dphi,
                                         self._ddphi, self._dpsi, self._ddpsi)
        rates = np.asarray(r.encoder_rate, dtype=np.float64) + dphi
        self.encoder_wheel_rates = rates
        was_sliding = self.ground.any_sliding
        sliding = self.ground.update(acceleration, dpsi_gyro, self.wheel_radius * rates, dt)
        radius = self.radius_estimator
        if radius is not None:
            self._radius_back.step(radius, was_sliding, self.ground.any_sliding)
            radius.frozen = self.ground.since_slide < self.radius_hold
        super()._update(r, dt)
        self.gyro_yaw_rate = dpsi_gyro
        if self.gyro_heading and self.ground.any_sliding:
            # the odometry's yaw re-based on the estimate: the pull ignores the slide's turn
            self.rebase_yaw_odometry(r.encoder_angle)
        self.load = normal_load(self.params, self.phi, self.dphi, self._ddphi)
        if self.hold_speed and np.any(sliding):
            # the body's speed from the IMU; the yaw rate from the gyroscope
            v = self.ground.axle_speed
            held = wheel_rates(v / self.wheel_radius, dpsi_gyro, self.wheel_radius,
                               self.params.wheel_distance)
            self.dalpha = np.array(held) - self.dphi
            self._v, self._dpsi = v, dpsi_gyro

    def _state(self) -> FloatArray:
        """The estimate; with ``gyro_yaw`` while sliding, the yaw rate from the gyroscope."""
        state = super()._state()
        if self.gyro_yaw and self.ground.any_sliding:
            mean = 0.5 * float(state[State.DTHETA_R] + state[State.DTHETA_L])
            state[State.DTHETA_R], state[State.DTHETA_L] = wheel_rates(
                mean, self.gyro_yaw_rate, self.wheel_radius, self.params.wheel_distance)
        return state

    def summary(self) -> dict[str, float | int]:
        """Return the slip counts (for ``summary.json``)."""
        return {"slip_events": int(self.ground.events),
                "sliding_ticks": int(self.ground.sliding_ticks)}


class RadiusRollback:
    """Put a wheel-radius estimate back to its value a few ticks before a slide was flagged.

    Args:
        ticks: How many ticks back (0: never).
    """

    def __init__(self, ticks: int) -> None:
        self.ticks = int(ticks)
        #: The estimator's snapshots (`WheelRadiusEstimator.snapshot`), oldest first.
        self._history: deque[tuple[float, ...]] = deque(maxlen=max(self.ticks, 1))
        #: Times the estimate was put back.
        self.rollbacks = 0

    def clear(self) -> None:
        """Forget the history."""
        self._history.clear()

    def step(self, estimator: WheelRadiusEstimator, was_sliding: bool, sliding: bool) -> None:
        """Before this tick's update: on a slide's first tick put back, else record.

        Args:
            estimator: The radius estimator (updated after this call, on this tick).
            was_sliding: Whether a wheel slid on the tick before.
            sliding: Whether a wheel slides now.
        """
        if self.ticks <= 0:
            return
        if sliding and not was_sliding and self._history:
            restored = self._history[0]
            estimator.restore(restored)
            # the other snapshots were taken while the push moved the estimate: a slide
            # flagged again within ``ticks`` must put back this one, not them
            self._history.clear()
            self._history.append(restored)
            self.rollbacks += 1
        elif not sliding:
            self._history.append(estimator.snapshot())


class GroundAwareController(ControllerWrapper):
    r"""Traction control, and hold what a slide corrupts.

    The outermost wrapper of a controller chain. Each tick it reads the estimator's
    [`SlipDetector`][twip.ground_aware.SlipDetector] (the sensing of the loop, updated on
    this tick's readings before the controller is called):

    - **traction**: a sliding wheel j whose torque feeds its slide (the wheel's torque
      $-\tau_j$ along the slip, $\tau_j s_j < 0$; ``tau`` is the torque on the body)
      gets at most the torque its ground force can carry, $\mu_s \hat n_j R$, with
      $\hat n_j$ half the estimated normal load
      ([`GroundAwareEstimator.load`][twip.ground_aware.GroundAwareEstimator]) and R the
      wheel radius the estimator uses;
    - with ``hold_observer``, the chain's
      [`DisturbanceObserver`][twip.compensation.DisturbanceObserver], if any, is
      ``frozen`` while a wheel slides;
    - with ``hold_yaw``, while one wheel alone grips (it carries the robot) both wheels
      get the mean of the two torques (a torque difference would only spin the free
      wheel).

    Args:
        controller: The controller chain.
        sensing: The loop's sensing, a
            [`GroundAwareEstimator`][twip.ground_aware.GroundAwareEstimator].
        params: The controller's (nominal) parameters (μ_s).
        traction: Whether to limit a sliding wheel's torque.
        hold_observer: Whether to hold the observer while a wheel slides.
        hold_yaw: Whether to hold the yaw loop in single support.
        grip_limit: Whether to limit every wheel's torque to μ_s n̂_j R on every tick,
            sliding or not (the slide is prevented, not answered).
        grip_in_plan: Whether the MPC's plan knows that limit: the torque bounds of its
            condensed QP are set to it each tick (through the bounds the QP reads at
            every solve, as its fixed load split is).
        rollback: With ``hold_observer``: on a slide's first tick the observer's estimate
            is put back to what it was this many ticks before (before the update of the
            tick ``rollback`` ticks earlier; 0: held as it is) (the detector flags a
            slide a tick or two after it starts; the estimate has taken those ticks'
            residual in already), then held.
        grip_margin: Factor on the grip limit μ_s n̂/2 R (1: the limit itself).
        cone_in_plan: Whether the friction cone (23b) of the MPC's QP bounds each
            wheel's ground force by μ_s n̂_j, the measured load's share (its condensed QP
            built with ``friction_load="measured"``; set each tick), so that the plan's
            torque may carry the wheel's own inertia on top.
        cone_margin: Factor on the cone's load n̂_j (1: the load itself).
        grip_on_slide: Whether the grip limit (``grip_limit``, ``grip_in_plan``) holds
            only while a wheel slides and ``grip_hold`` after (the cone in the plan, if
            any, bounds the gripping ticks); False: on every tick.
        grip_hold: Time in [s] after a slide during which ``grip_on_slide``'s limit
            still holds.
        grip_estimate: A [`GripEstimate`][twip.grip_estimate.GripEstimate] whose factor
            multiplies the cone's load (``cone_in_plan``), lowered by the slides the
            torque drove; None: the cone's load as measured.
        speed_in_plan: Whether the plan's motor-speed limit (23d) is the motor's own,
            ω_max, in the plant's wheel rates: the radius correction's ρ̂ = R̂/R₀ scales
            the rates the plan sees, so its limit on ρ̂θ̇ is set to ρ̂ ω_max each tick
            (False: ω_max on ρ̂θ̇, the motor's limit divided by ρ̂). Exact at φ̇ = 0:
            (23d) bounds the motor's rate θ̇ − φ̇, which the plan sees as ρ̂θ̇ − φ̇, off
            by (ρ̂ − 1) φ̇ (about 1 % of ω_max at ρ̂ = 1.2 and φ̇ = 2 rad/s).
        speed_factor: Factor on the plan's motor-speed limit (1: the limit itself; < 1
            keeps the plan below the motor's limit).
        single_support: With ``hold_yaw``, the torques while one wheel alone grips:
            ``"mean"`` (both wheels the mean of the two), ``"grip"`` (both the
            gripping wheel's own torque) or ``"transfer"`` (the
            gripping wheel the sum of the two, up to ±τ_max, the free wheel what is
            left: the ground force the plan asked of both wheels, and the same torque
            on the body).
        load_estimate: A [`LoadEstimate`][twip.load_estimate.LoadEstimate] whose load
            (the robot's mass learnt from its motion) the cone takes; None: the sensing's.
        cone_split: How the cone's load divides between the wheels: ``"equal"`` (half
            each) or ``"lesser"`` (both wheels the lesser wheel's share,
            $(\hat n - |n_r - n_l|)/2$, the difference from the rigid model's roll balance
            at the sensed state, [`WheelLoadSplit`][twip.load_estimate.WheelLoadSplit]:
            equal ground forces add no yaw moment, so a turn that loads one wheel cannot
            feed itself).

    Raises:
        ParameterError: If ``sensing`` has no ``ground`` detector, or, with a
            ``load_estimate``, lacks the pitch, its rate and acceleration
            (``phi``, ``dphi``, ``ddphi``) or ``encoder_wheel_rates``.
    """

    def __init__(self, controller: Controller, sensing: Any, params: RobotParams, *,
                 traction: bool = True, hold_observer: bool = True,
                 hold_yaw: bool = True, grip_limit: bool = False,
                 grip_in_plan: bool = False, rollback: int = 0,
                 grip_margin: float = 1.0, cone_in_plan: bool = False,
                 cone_margin: float = 1.0, grip_on_slide: bool = False,
                 grip_hold: float = 0.0, grip_estimate: GripEstimate | None = None,
                 speed_in_plan: bool = False, speed_factor: float = 1.0,
                 single_support: str = "mean", load_estimate: LoadEstimate | None = None,
                 cone_split: str = "equal") -> None:
        if not isinstance(getattr(sensing, "ground", None), SlipDetector):
            raise ParameterError("sensing", type(sensing).__name__,
                                 "a sensing with a SlipDetector as its ground attribute")
        super().__init__(controller)
        self.sensing = sensing
        self.params = params
        #: The load in [N] at rest, where the sensing gives no estimate (``load``).
        self._static_load = float(normal_load(params, 0.0, 0.0, 0.0))
        self.traction = bool(traction)
        self.hold_observer = bool(hold_observer)
        self.hold_yaw = bool(hold_yaw)
        self.grip_limit = bool(grip_limit)
        self.observer = find_wrapped(controller, DisturbanceObserver)
        self.grip_in_plan = bool(grip_in_plan)
        self._plan = PlanTorqueBounds.find(controller) if grip_in_plan else None
        if not (math.isfinite(grip_margin) and grip_margin > 0.0):
            raise ParameterError("grip_margin", grip_margin, "a factor > 0")
        self.grip_margin = float(grip_margin)
        if not (math.isfinite(cone_margin) and cone_margin > 0.0):
            raise ParameterError("cone_margin", cone_margin, "a factor > 0")
        self.cone_margin = float(cone_margin)
        if not (math.isfinite(grip_hold) and grip_hold >= 0.0):
            raise ParameterError("grip_hold", grip_hold, "a time >= 0 s")
        self.grip_on_slide = bool(grip_on_slide)
        self.grip_hold = float(grip_hold)
        self._all_bounds = find_torque_bounds(controller)
        self._cone = find_measured_cone(controller) if cone_in_plan else None
        if cone_in_plan and self._cone is None:
            raise ParameterError("cone_in_plan", True, "a DMD-MPC whose condensed QP has "
                                 "friction_load='measured' in the chain")
        if grip_estimate is not None and not isinstance(grip_estimate, GripEstimate):
            raise ParameterError("grip_estimate", type(grip_estimate).__name__,
                                 "a GripEstimate or None")
        if grip_estimate is not None and self._cone is None:
            raise ParameterError("grip_estimate", type(grip_estimate).__name__,
                                 "None without cone_in_plan (its factor scales the cone's load)")
        self.grip_estimate = grip_estimate
        if single_support not in ("mean", "grip", "transfer"):
            raise ParameterError("single_support", single_support,
                                 "'mean', 'grip' or 'transfer'")
        self.single_support = single_support
        if (isinstance(speed_factor, bool) or not isinstance(speed_factor, (int, float, np.number))
                or not (math.isfinite(speed_factor) and speed_factor > 0.0)):
            raise ParameterError("speed_factor", speed_factor, "a factor > 0")
        if not isinstance(speed_in_plan, (bool, np.bool_)):
            raise ParameterError("speed_in_plan", speed_in_plan, "True or False")
        self.speed_in_plan = bool(speed_in_plan)
        self.speed_factor = float(speed_factor)
        wants_speed = self.speed_in_plan or self.speed_factor != 1.0
        self._speed = PlanSpeedLimit.find(controller) if wants_speed else None
        if wants_speed and self._speed is None:
            name, value = (("speed_in_plan", True) if self.speed_in_plan
                           else ("speed_factor", self.speed_factor))
            raise ParameterError(name, value, "a DMD-MPC with a condensed QP and the "
                                 "motor-speed limit in the chain")
        if load_estimate is not None and not isinstance(load_estimate, LoadEstimate):
            raise ParameterError("load_estimate", type(load_estimate).__name__,
                                 "a LoadEstimate or None")
        if load_estimate is not None:
            missing = [name for name in _LOAD_ESTIMATE_READS if not _provides(sensing, name)]
            if missing:
                raise ParameterError("sensing", type(sensing).__name__,
                                     "a sensing that provides " + ", ".join(_LOAD_ESTIMATE_READS)
                                     + " for the load estimate (a GroundAwareEstimator); "
                                     "missing: " + ", ".join(missing))
        self.load_estimate = load_estimate
        if cone_split not in ("equal", "lesser"):
            raise ParameterError("cone_split", cone_split, "'equal' or 'lesser'")
        if cone_split == "lesser":
            missing = [name for name in _SPLIT_READS if not _provides(sensing, name)]
            if self._cone is None or missing:
                raise ParameterError("cone_split", cone_split, "'equal', or cone_in_plan with "
                                     "a sensing that provides " + ", ".join(_SPLIT_READS))
        self.cone_split = cone_split
        self._split = WheelLoadSplit(params) if cone_split == "lesser" else None
        self._sent = np.zeros(2)
        compensator = find_wrapped(controller, LatencyCompensator)
        #: Time in [s] from a command to the state the sensing describes (the load
        #: estimate's lag): the compensator's latency plus its actuation delay, else 0.
        self.command_lag = (0.0 if compensator is None else
                            compensator.measurement_latency + compensator.actuation_delay)
        self.rollback = int(rollback)
        if self.rollback < 0:
            raise ParameterError("rollback", rollback, "a number of ticks >= 0")
        self._history: deque[dict[str, Any]] = deque(maxlen=max(self.rollback, 1))
        self._was_sliding = False
        self._last_time: float | None = None
        #: Ticks with the observer held, with the yaw loop held, with a sliding wheel's
        #: torque limited (traction), with a command over the grip limit.
        self.held_ticks = self.yaw_held_ticks = self.traction_ticks = self.grip_ticks = 0

    def reset(self) -> None:
        """Reset the chain and the counts.

        Every writer's torque limits on the MPC's QP are released first (the chain's
        writers write their own again), so no old limit is inherited.
        """
        if self._all_bounds is not None:
            release_torque_bounds(self._all_bounds)
        super().reset()
        self.held_ticks = self.yaw_held_ticks = self.traction_ticks = self.grip_ticks = 0
        self._history.clear()
        self._was_sliding = False
        self._sent = np.zeros(2)
        self._last_time = None
        if self.observer is not None:
            self.observer.frozen = False
        if self.grip_estimate is not None:
            self.grip_estimate.reset()
        if self._speed is not None:
            self._speed.set(1.0)
        if self.load_estimate is not None:
            self.load_estimate.reset()

    def control(self, observation: Observation, reference: ReferenceGenerator) -> FloatArray:
        """Hold what slip corrupts, control, then limit the torques of sliding wheels."""
        ground: SlipDetector = self.sensing.ground
        sliding = ground.any_sliding
        if self.observer is not None and self.hold_observer:
            self._hold(sliding)
        estimate = self.load_estimate
        if estimate is not None:
            s = self.sensing
            estimate.update(observation.time, self.command_lag, ground.axle_speed, s.phi,
                            s.dphi, s.encoder_wheel_rates, self._radius())
        load = self._load()
        grip = self._grip(load)  # the sensing's estimate is this tick's throughout
        gripping = self.grip_on_slide and not (sliding or ground.since_slide < self.grip_hold)
        if self._plan is not None:
            if gripping:
                self._plan.release()
            else:
                self._plan.set(min(grip, self.params.max_torque))
        if self._cone is not None:
            share = self.cone_margin * 0.5 * max(load - self._load_difference(), 0.0)
            if self.grip_estimate is not None:
                share *= self._estimate_grip(ground, share, observation.time)
            self._cone.set_cone_load(np.array((share, share)))
        if self._speed is not None:
            rho = self._radius() / self.params.wheel_radius if self.speed_in_plan else 1.0
            self._speed.set(self.speed_factor * rho)
        tau = self._limit(np.asarray(self.controller.control(observation, reference),
                                     dtype=np.float64), ground, sliding, grip, gripping)
        self._sent = tau
        if self.grip_estimate is not None:
            self.grip_estimate.command(tau)  # the torque sent, after `_limit`
        if estimate is not None:
            estimate.command(observation.time, tau)
        return tau

    def _limit(self, tau: FloatArray, ground: SlipDetector, sliding: bool, grip: float,
               gripping: bool) -> FloatArray:
        """The grip limit, the single-support rule and traction on the MPC's torques.

        Args:
            tau: The MPC's torques ``[τ_r, τ_l]`` in [N·m].
            ground: The sensing's slip detector (this tick's flags).
            sliding: Whether any wheel slides.
            grip: The torque in [N·m] a wheel's ground force carries (`_grip`).
            gripping: Whether ``grip_on_slide`` lets the grip limit off this tick.

        Returns:
            The torques to send in [N·m].
        """
        if self.grip_limit and not gripping and tau.shape == (2,):
            if np.any(np.abs(tau) > grip):
                self.grip_ticks += 1
                tau = np.clip(tau, -grip, grip)
        if not (sliding and tau.shape == (2,)):
            return tau
        if self.hold_yaw and ground.single_support:
            self.yaw_held_ticks += 1
            tau = self._single_support(tau, ground.sliding)
        if self.traction:
            feeds = ground.sliding & (tau * ground.slip < 0.0) & (np.abs(tau) > grip)
            if np.any(feeds):
                self.traction_ticks += 1
                tau = np.where(feeds, np.sign(tau) * grip, tau)
        return tau

    def _single_support(self, tau: FloatArray, sliding: FloatArray) -> FloatArray:
        """The torques in [N·m] while one wheel alone grips (``single_support`` decides how).

        Args:
            tau: The torques ``[τ_r, τ_l]`` in [N·m].
            sliding: The detector's flags ``[right, left]`` (one True).
        """
        total = float(tau[0] + tau[1])
        if self.single_support == "mean":
            return np.full(2, 0.5 * total)
        if self.single_support == "grip":  # the gripping wheel's own torque, on both
            return np.full(2, float(tau[0] if not sliding[0] else tau[1]))
        # "transfer": the gripping wheel takes the plan's whole torque (the ground force
        # the plan asked of both, and the same reaction on the body), up to the motor's
        # limit; the free wheel the rest
        grip = 0 if not sliding[0] else 1
        limit = self.params.max_torque
        out = np.empty(2)
        out[grip] = min(max(total, -limit), limit)
        out[1 - grip] = total - out[grip]
        return out

    def _hold(self, sliding: bool) -> None:
        """Hold the observer while sliding; on the slide's first tick, roll it back."""
        observer = self.observer
        assert observer is not None
        if sliding and not self._was_sliding and self.rollback > 0 and self._history:
            _restore(observer, self._history[0])
        if not sliding:
            self._history.append(_snapshot(observer))
        observer.frozen = sliding
        self.held_ticks += sliding
        self._was_sliding = sliding

    def _load(self) -> float:
        """The normal load n̂ in [N] on both wheels.

        The load estimate's, where there is one; else the sensing's estimate; else at rest.
        """
        if self.load_estimate is not None:
            s = self.sensing
            return self.load_estimate.load(s.phi, s.dphi, s.ddphi)
        return float(getattr(self.sensing, "load", self._static_load))

    def _load_difference(self) -> float:
        """|n_r − n_l| in [N] from the rigid model at the sensed state (0 with ``"equal"``)."""
        if self._split is None:
            return 0.0
        s = self.sensing
        return abs(self._split.difference(s.phi, s.dphi, s.ground.axle_speed,
                                          s.gyro_yaw_rate, self._sent))

    def _radius(self) -> float:
        """The wheel radius R̂ in [m] the sensing estimates (the nominal one without)."""
        return float(getattr(self.sensing, "wheel_radius", self.params.wheel_radius))

    def _grip(self, load: float) -> float:
        """The torque in [N·m] a wheel's ground force carries: μ_s n̂/2 R."""
        return (self.grip_margin * self.params.friction_coefficient * max(0.5 * load, 0.0)
                * self._radius())

    def _estimate_grip(self, ground: SlipDetector, share: float, time: float) -> float:
        """Update the grip estimate on this tick's slide flags; return its factor."""
        estimate = self.grip_estimate
        assert estimate is not None
        last = self._last_time
        dt = time - last if last is not None and time > last else 0.0
        self._last_time = time
        return estimate.update(ground.sliding, ground.slip,
                               self.params.friction_coefficient * share, self._radius(), dt)


#: What [`GroundAwareController`][twip.ground_aware.GroundAwareController] reads of its
#: sensing each tick when it has a load estimate: the pitch in [rad], its rate in [rad/s]
#: and acceleration in [rad/s²], the encoders' absolute wheel rates in [rad/s].
_LOAD_ESTIMATE_READS: tuple[str, ...] = ("phi", "dphi", "ddphi", "encoder_wheel_rates")
#: What it reads with ``cone_split="lesser"``: the pitch and its rate, the gyroscope's
#: yaw rate in [rad/s] (the detector's axle speed is checked with the detector).
_SPLIT_READS: tuple[str, ...] = ("phi", "dphi", "gyro_yaw_rate")


def _provides(sensing: Any, name: str) -> bool:
    """Whether ``sensing`` has ``name``: an attribute of its own or of its class.

    Not ``hasattr``, which would evaluate a property before the sensing's first reset.
    """
    return name in getattr(sensing, "__dict__", {}) or hasattr(type(sensing), name)


#: The observer's attributes that make up its estimate (for the roll-back).
_OBSERVER_STATE: tuple[str, ...] = ("force", "torque", "correction", "_estimate", "_covariance",
                                    "_fit")


def _snapshot(observer: Any) -> dict[str, Any]:
    """Copy the observer's estimate (the attributes of `_OBSERVER_STATE` it has)."""
    values = {name: getattr(observer, name, None) for name in _OBSERVER_STATE}
    return {name: np.copy(value) if isinstance(value, np.ndarray) else value
            for name, value in values.items() if value is not None}


def _restore(observer: Any, snapshot: dict[str, Any]) -> None:
    """Put a `_snapshot` back, arrays in place (the observer's may be views of its data)."""
    for name, value in snapshot.items():
        current = getattr(observer, name, None)
        if isinstance(current, np.ndarray) and isinstance(value, np.ndarray) and (
                current.shape == value.shape):
            current[...] = value
        else:
            setattr(observer, name, np.copy(value) if isinstance(value, np.ndarray) else value)


def build_ground_sensing(settings: SensorSettings, plant_params: RobotParams,
                         model_params: RobotParams, **options: Any) -> GroundAwareEstimator:
    """Return the slip-aware estimator of ``settings`` (``settings.estimator`` its method).

    Raises:
        ParameterError: If ``settings.estimator`` is ``"perfect"`` (no sensors to read).
    """
    if settings.estimator == "perfect":
        raise ParameterError("sensing.estimator", settings.estimator,
                             "an estimator that reads the sensors (complementary, kalman)")
    return GroundAwareEstimator(settings, plant_params, model_params, method=settings.estimator,
                                estimate_wheel_radius=settings.estimate_wheel_radius, **options)


__all__ = ["GroundAwareController", "GroundAwareEstimator", "RadiusRollback", "SlipDetector",
           "axle_acceleration", "build_ground_sensing", "find_measured_cone", "find_wrapped",
           "normal_load"]
