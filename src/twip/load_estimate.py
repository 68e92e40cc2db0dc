r"""The robot's weight from its own motion: the friction cone's load without the nominal mass.

The friction cone (23b) bounds each wheel's ground force by $\mu_s n_j$, and the normal
load $n = n_r + n_l$ ([`normal_load`][twip.ground_aware.normal_load]) comes from the
masses the controller assumes. A robot lighter than its model (a ±20 % spread, a payload
taken off) then gets a cone wider than its floor carries: the plan's catch asks for more
ground force than there is, a wheel slides and the catch is lost.

[`LoadEstimate`][twip.load_estimate.LoadEstimate] measures the two numbers the load
needs, the mass $M = m_b + 2m_w$ and the body's moment $c = m_b L$, from the **horizontal
momentum balance** of the whole robot. With the axle's forward speed $v$ and the pitch
$\phi$, the horizontal momentum is $P = M v + c\,\dot\phi\cos\phi$; the only horizontal
forces on the robot are the ground forces $F_j$ on the wheels (and a push), and each
wheel's spin gives its ground force from its motor,
$I_w\ddot\theta_j = -\tau_j - b(\dot\theta_j - \dot\phi) - R(F_j + F^\text{rr}_j)$ (the
motor's torque $\tau_j$ acts on the body, the wheel takes $-\tau_j$; $F^\text{rr}_j$ the
model's rolling resistance, a couple $-R F^\text{rr}_j$ from the ground:
[`twip.model`][twip.model]). Over a window $[t_0, t_1]$ with no push,

$$
\underbrace{-\int_{t_0}^{t_1} \sum_j \Big(\frac{\tau_j + b(\dot\theta_j - \dot\phi)}{R}
 + F^\text{rr}_j\Big)\,dt
 - \frac{I_w}{R}\sum_j \Delta\dot\theta_j}_{Y}
 = M\,\Delta v + c\,\Delta(\dot\phi\cos\phi),
$$

linear in $(M, c)$, with no acceleration differentiated, and true whether the wheels grip,
slide or are in the air. $v$ is the IMU's axle speed (the
[`SlipDetector`][twip.ground_aware.SlipDetector]'s, which a sliding wheel does not
corrupt), $\dot\theta_j$ the encoders' wheel rates, $\tau_j$ the torque that acts over the
window (the command sent ``lag`` earlier: the sensors' latency plus the actuation delay).
$I_w$, $b$ and the rolling resistance are the model's; $R$ is the wheel radius the caller
estimates (the sensing's, which [`WheelRadiusCorrection`][twip.compensation.WheelRadiusCorrection]
also scales the torques by, so that the plan's ground force is the plant's), else the model's.

A recursive least-squares fit starts from the model's $(M, c)$ with a prior σ of
``prior`` of each, on windows of ``window`` seconds that do not overlap. A window enters
the fit when it excites it (the speed changed by at least ``min_speed_change``) and when
nothing pushed the robot in it. Two tests keep a push out:

- **the probe**: over every ``probe`` seconds inside the window, the ground's impulse must
  explain the momentum's change (from the estimate) but for ``push_share`` of the larger of
  the two, plus ``push_floor``. Model error leaves a share of the change unexplained (the
  mass's error, ±20 % of it); a push changes the momentum with no ground force behind it,
  at first all of it. A force held for seconds fails the probe too once the ground
  balances it, when it exceeds ``push_floor`` / (``probe`` · (1 − ``push_share``)): 20 N
  with the defaults.
- **the innovation gate**: the window's residual must lie within ``gate`` standard
  deviations of its prediction (the estimate's covariance and the impulse's noise,
  ``noise`` + ``relative_noise`` · |Y|).

The estimate stays within ``bounds`` of the model's. The load handed to the cone is then

$$ \hat n = \hat M g - \hat c\,(\ddot\phi\sin\phi + \dot\phi^2\cos\phi). $$
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numpy.typing import NDArray

from twip.exceptions import ParameterError
from twip.model import STATE_SIZE, State, TWIPModel, ground_reaction, rolling_forces
from twip.params import RobotParams

FloatArray = NDArray[np.float64]


def vertical_load(mass: float, moment: float, gravity: float, phi: float, dphi: float,
                  ddphi: float, vertical_force: float = 0.0) -> float:
    r"""Return the normal load on both wheels in [N] (+ pushes up).

    $n = M g - c\,(\ddot\phi\sin\phi + \dot\phi^2\cos\phi) - F_z$: the vertical
    momentum balance with the axle at the wheels' height
    ([`normal_load`][twip.ground_aware.normal_load] on a robot's parameters).

    Args:
        mass: M = m_b + 2 m_w in [kg].
        moment: c = m_b L in [kg·m].
        gravity: g in [m/s²].
        phi: Pitch in [rad].
        dphi: Pitch rate in [rad/s].
        ddphi: Pitch acceleration in [rad/s²].
        vertical_force: The vertical part F_z of a push in [N] (up positive).
    """
    lift = moment * (ddphi * math.sin(phi) + dphi * dphi * math.cos(phi))
    return mass * gravity - lift - vertical_force


class WheelLoadSplit:
    r"""How the normal load divides between the wheels: the rigid model's roll balance.

    A robot that turns while it pitches loads one wheel more than the other: the body's
    CoM accelerates sideways ($a_y = L\sin\phi\,\ddot\psi + 2L\cos\phi\,\dot\phi\dot\psi
    + v\dot\psi$), its angular momentum turns with the yaw, and the wheels' spin is
    gyroscopic; the moments about the forward axis through the axle midpoint give the
    difference $n_r - n_l$ ([`TWIPModel.ground_forces`][twip.model.TWIPModel.ground_forces]).
    In a push's catch the pitch rate is large, so a push off the body's centre line (a
    yaw rate of a few tenths of a rad/s) moves tens of newtons to one wheel; that wheel
    can push harder, and if the plan lets it, its extra force turns the robot further,
    which moves more load: the unloaded wheel slides and the robot yaws away on the
    other.

    The split is evaluated at the sensed state, the wheel rates built from the IMU's axle
    speed $v$ and the gyroscope's yaw rate $\dot\psi$ (which a sliding wheel does not
    corrupt, unlike the encoders): $\dot\theta_{r,l} = (v \pm \tfrac{W}{2}\dot\psi)/R$,
    with the torque last sent; a push is unknown to it, so the push's own moment is left
    out.

    Args:
        params: The controller's (nominal) robot parameters.
    """

    def __init__(self, params: RobotParams) -> None:
        self.params = params
        self._constants = TWIPModel(params).constants
        self._no_push = np.zeros((0, 6))
        # the full state the compiled roll balance reads, refilled each call (ψ, θ stay 0)
        self._state = np.zeros(STATE_SIZE)

    def difference(self, phi: float, dphi: float, speed: float, yaw_rate: float,
                   tau: FloatArray) -> float:
        """Return $n_r - n_l$ in [N] (+ the right wheel carries more).

        Args:
            phi: Pitch in [rad] (+ forward).
            dphi: Pitch rate in [rad/s].
            speed: The axle midpoint's forward speed v in [m/s].
            yaw_rate: The yaw rate ψ̇ in [rad/s] (+ counter-clockwise seen from above).
            tau: The torques ``[τ_r, τ_l]`` on the body in [N·m] last sent.
        """
        p = self.params
        half_turn = 0.5 * p.wheel_distance * yaw_rate
        state = self._state
        state[State.PHI] = phi
        state[State.DPHI] = dphi
        state[State.DTHETA_R] = (speed + half_turn) / p.wheel_radius
        state[State.DTHETA_L] = (speed - half_turn) / p.wheel_radius
        forces = ground_reaction(self._constants, state, np.asarray(tau, dtype=np.float64),
                                 self._no_push)
        return float(forces[2] - forces[3])  # [f_r, f_l, n_r, n_l, lateral]


class LoadEstimate:
    """The mass M = m_b + 2 m_w and the moment c = m_b L from the momentum balance.

    Args:
        params: The controller's (nominal) robot parameters: the prior, R, I_w, b, the
            rolling resistance, g, the torque limit.
        window: Length in [s] of a fit window (windows do not overlap).
        probe: Length in [s] of the push test's probes inside a window.
        push_share: Share of the momentum's change (or of the ground's impulse, the
            larger) that a probe may leave unexplained before its window counts as pushed.
        push_floor: The probe's allowance in [N·s] on top of that share (noise).
        min_speed_change: Least |Δv| in [m/s] over a window for it to enter the fit.
        gate: A window whose residual exceeds ``gate`` standard deviations of its
            prediction (the estimate's and the impulse's) is a push (or a fault) and
            is left out.
        noise: The impulse's noise floor in [N·s].
        relative_noise: The impulse's noise in proportion to it (model error: I_w, b,
            the rolling resistance, R).
        prior: σ of the prior of M and c, as a fraction of the model's.
        bounds: (low, high): the estimates stay within these fractions of the model's.

    Attributes:
        windows: Windows taken into the fit; rejected: windows left out as pushes.
    """

    def __init__(self, params: RobotParams, *, window: float = 0.2, probe: float = 0.03,
                 push_share: float = 0.5, push_floor: float = 0.3,
                 min_speed_change: float = 0.15, gate: float = 3.0, noise: float = 0.5,
                 relative_noise: float = 0.05, prior: float = 0.2,
                 bounds: tuple[float, float] = (0.6, 1.4)) -> None:
        for name, value in (("window", window), ("probe", probe), ("push_share", push_share),
                            ("push_floor", push_floor), ("min_speed_change", min_speed_change),
                            ("gate", gate), ("noise", noise), ("prior", prior)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ParameterError(f"load_estimate.{name}", value, "a number > 0")
        if not (math.isfinite(relative_noise) and relative_noise >= 0.0):
            raise ParameterError("load_estimate.relative_noise", relative_noise, "a number >= 0")
        low, high = bounds
        if not (0.0 < low <= 1.0 <= high and math.isfinite(high)):
            raise ParameterError("load_estimate.bounds", bounds,
                                 "(low, high) with 0 < low <= 1 <= high")
        self.params = params
        self.window = float(window)
        self.probe = float(probe)
        self.push_share = float(push_share)
        self.push_floor = float(push_floor)
        self.min_speed_change = float(min_speed_change)
        self.gate = float(gate)
        self.noise = float(noise)
        self.relative_noise = float(relative_noise)
        self.prior = float(prior)
        self.bounds = (float(low), float(high))
        p = params
        self._model = TWIPModel(params)
        self._nominal = np.array([p.body_mass + 2.0 * p.wheel_mass, p.body_mass * p.axle_to_com])
        self.reset()

    def reset(self) -> None:
        """Back to the model's mass and moment, no window taken."""
        self._theta = self._nominal.copy()
        self._cov = np.diag((self.prior * self._nominal) ** 2)
        self._start: tuple[float, float, float, float] | None = None  # t, v, φ̇cosφ, Σθ̇
        self._impulse = 0.0
        self._last_time: float | None = None
        self._pushed = False
        self._probe: tuple[tuple[float, float, float, float], float] | None = None
        self._torques: deque[tuple[float, FloatArray]] = deque()
        self.windows = self.rejected = 0

    @property
    def mass(self) -> float:
        """M̂ = m_b + 2 m_w in [kg]."""
        return float(self._theta[0])

    @property
    def moment(self) -> float:
        """ĉ = m_b L in [kg·m]."""
        return float(self._theta[1])

    def load(self, phi: float, dphi: float, ddphi: float) -> float:
        """Return the normal load n̂ on both wheels in [N] (+ pushes up).

        Args:
            phi: Pitch in [rad].
            dphi: Pitch rate in [rad/s].
            ddphi: Pitch acceleration in [rad/s²].
        """
        return vertical_load(self.mass, self.moment, self.params.gravity, phi, dphi, ddphi)

    def command(self, time: float, tau: FloatArray) -> None:
        """Record the torques ``[τ_r, τ_l]`` in [N·m] sent at ``time`` in [s]."""
        limit = self.params.max_torque
        self._torques.append((float(time), np.clip(np.asarray(tau, dtype=np.float64),
                                                   -limit, limit)))

    def update(self, time: float, lag: float, speed: float, phi: float, dphi: float,
               wheel_rates: FloatArray, radius: float | None = None) -> None:
        """Take this tick's estimate into the window; fit when a window closes.

        Args:
            time: The tick's time in [s].
            lag: Time in [s] from a command to the state the estimate describes (the
                sensors' latency plus the actuation delay): the torque acting now was
                sent ``lag`` ago.
            speed: The axle's forward speed in [m/s] (the IMU's).
            phi: Pitch in [rad].
            dphi: Pitch rate in [rad/s].
            wheel_rates: Absolute wheel rates ``[θ̇_r, θ̇_l]`` in [rad/s].
            radius: The wheel radius R in [m] that turns a wheel's torque into its ground
                force (an online estimate of the plant's); None: the model's.
        """
        p = self.params
        R = p.wheel_radius if radius is None else float(radius)
        rates = np.asarray(wheel_rates, dtype=np.float64)
        last = self._last_time
        self._last_time = time
        if last is not None and time > last:
            # the state moved from last - lag' to time - lag' under the command sent at
            # last - lag (zero-order hold; lag' the sensors' latency)
            tau = self._acting(last - lag)
            friction = p.motor_viscous_friction * (rates - dphi)
            rolling = rolling_forces(self._model.constants, float(rates[0]), float(rates[1]))
            self._impulse -= (float(np.sum(tau + friction)) / R
                              + float(np.sum(rolling))) * (time - last)
        spin = float(rates[0] + rates[1])
        here = (time, speed, dphi * math.cos(phi), spin)
        start = self._start
        if start is None:
            self._start, self._impulse, self._pushed = here, 0.0, False
            self._probe = (here, 0.0)
            return
        self._check_push(here, R)
        if time - start[0] < self.window - 1e-9:
            return
        y = self._impulse - p.wheel_inertia / R * (spin - start[3])
        h = np.array((speed - start[1], here[2] - start[2]))
        pushed = self._pushed
        self._start, self._impulse, self._pushed = here, 0.0, False
        self._probe = (here, 0.0)
        if abs(h[0]) < self.min_speed_change:
            return
        sigma2 = (self.noise + self.relative_noise * abs(y)) ** 2
        residual = y - float(h @ self._theta)
        if pushed or residual * residual > self.gate ** 2 * (float(h @ self._cov @ h) + sigma2):
            self.rejected += 1
            return
        self._fit(h, y, sigma2)

    def _check_push(self, here: tuple[float, float, float, float], R: float) -> None:
        """Flag the window when, over a probe, the ground's impulse misses the momentum's change.

        Model error leaves at most a fraction of the momentum's change unexplained; a push
        changes the momentum with no ground force behind it, at first all of it.
        """
        assert self._probe is not None  # set with the window's start
        (t0, v0, g0, spin0), impulse0 = self._probe
        if here[0] - t0 < self.probe - 1e-9:
            return
        p = self.params
        y = (self._impulse - impulse0) - p.wheel_inertia / R * (here[3] - spin0)
        change = float(self._theta @ (here[1] - v0, here[2] - g0))
        if abs(change - y) > self.push_share * max(abs(change), abs(y)) + self.push_floor:
            self._pushed = True
        self._probe = (here, self._impulse)

    def _fit(self, h: FloatArray, y: float, sigma2: float) -> None:
        """One recursive least-squares step on the window (h, y) of noise variance sigma2."""
        ph = self._cov @ h
        gain = ph / (float(h @ ph) + sigma2)
        self._theta = self._theta + gain * (y - float(h @ self._theta))
        self._cov = self._cov - np.outer(gain, ph)
        low, high = self.bounds
        self._theta = np.clip(self._theta, low * self._nominal, high * self._nominal)
        self.windows += 1

    def _acting(self, sent: float) -> FloatArray:
        """The torques in [N·m] sent last at or before ``sent`` in [s] (zero before any)."""
        queue = self._torques
        while len(queue) > 1 and queue[1][0] <= sent + 1e-9:
            queue.popleft()
        if queue and queue[0][0] <= sent + 1e-9:
            return queue[0][1]
        return np.zeros(2)


__all__ = ["LoadEstimate", "WheelLoadSplit", "vertical_load"]
