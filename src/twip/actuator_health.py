r"""Per-wheel actuator effectiveness: estimated from the sensors and compensated.

A motor that delivers only a fraction $e_j \in (0, 1]$ of its commanded torque
(a weak or overheated motor, a slipping gear, a low supply) is a fault the nominal loop
does not see: the DMD-MPC plans torques that never act.
[`ActuatorHealth`][twip.actuator_health.ActuatorHealth] estimates $e_r, e_l$ from the
prediction error of the controller's full model ([`twip.model`][twip.model], nominal
parameters), divides the planned torques by them (within ±τ_max) and tells an MPC the
torque each wheel can still deliver, $e_j\,\tau_{max}$.

**What the sensors tell.** With the applied torques $e_j \tau_j$ instead of the
commanded $\tau_j$, the residual generalized force $r = M(q)(\dot q - \hat{\dot q})/T$
on $q = [\phi, \theta_r, \theta_l]$ (the measured rates against the model's one-tick
prediction from the last measured state with the torques that acted) is
$B\,(\delta \circ \tau)$ plus whatever else the model lacks, with $\delta_j = e_j - 1$
and $B$ the motor map of [`twip.model`][twip.model]. A push, a slope or a mass error
act on the body through a force and a pitch couple, whose generalized forces have
equal wheel entries; the difference of the wheel rows (the yaw row of the equations,
times $2R/W$) sees none of them:

$$
y = r_{\theta_l} - r_{\theta_r} = \delta_r \tau_r - \delta_l \tau_l + w ,
$$

with $w$ what is left: a yaw disturbance (a push off the middle), wheel slip, noise.
A loss common to both wheels is, in the same residual, a horizontal force at the
contact line, which the disturbance observer
([`twip.compensation`][twip.compensation]) takes up; it is **not** estimated here.

**The estimate.** Only the difference $d = e_r - e_l$ is seen, so the model is that a
motor does not give more than it is told and that the stronger wheel is healthy:
$d < 0$ reads the right wheel at $1 + d$, $d > 0$ the left at $1 - d$, so that
$y = d\,\tau_r$ or $y = d\,\tau_l$. The per-tick residuals and torques are averaged
over a window (the MPC's step Δt: the velocity noise of the residual falls with the
window, while each tick's prediction stays short, the pitch being unstable), and each
window is one step of a scalar Kalman filter on d with the measurement noise σ_y,
whose variance relaxes toward the prior σ_0² with the time constant τ_e (a fault that
appears later is learnt; a robot standing still keeps what it learnt). No loss is read
beyond $1 - e_{min}$. A window is void when a wheel slips or leaves the ground (the
observation's ``slip`` and ``contact``) or a reading is not finite; one whose
innovation exceeds ``gate`` standard deviations is skipped.

**Scales.** σ_y, τ_e, the window and the slip threshold are derived from the robot
([`ActuatorHealth.for_robot`][twip.actuator_health.ActuatorHealth.for_robot]): σ_y is a
fraction of τ_max, τ_e a multiple of the disturbance observer's τ_d
([`twip.tuning`][twip.tuning]); a wheel is compensated only beyond a dead band (inside
it the torques and the MPC's limits are the nominal ones, bit for bit).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip.compensation import (
    DisturbanceObserver,
    LatencyCompensator,
    WheelRadiusCorrection,
    predict_state,
)
from twip.control import Controller, ControllerWrapper
from twip.exceptions import ParameterError
from twip.model import DQ_SLICE, State, TWIPModel
from twip.params import RobotParams
from twip.references import ReferenceGenerator
from twip.simulation import Observation
from twip.tuning import Tuning, default_tuning

FloatArray = NDArray[np.float64]

#: σ_y over τ_max: the yaw-row residual's noise the filter assumes.
RESIDUAL_SIGMA_RATIO: float = 0.15
#: τ_e over the disturbance observer's τ_d.
TIME_CONSTANT_RATIO: float = 4.0
#: Slip speed in [m/s] over √(g R) above which a tick is skipped.
SLIP_RATIO: float = 0.05


class ActuatorHealth(ControllerWrapper):
    r"""Estimate each wheel's actuator effectiveness and compensate it (module doc).

    Each tick: update the estimate from the last tick's prediction error, write the
    wheels' deliverable limits $e_j \tau_{max}$ into the wrapped MPC's torque bounds
    (the condensed DMD-MPC and the whole-body MPC; other controllers only get their
    torques divided), ask the wrapped controller for the torques $\tau^*$ that should
    act, and send $\tau_j = \mathrm{clip}(\tau^*_j / e_j, \pm\tau_{max})$. Wrap it
    around the disturbance observer (the observer then sees the torques that act).

    Args:
        controller: The wrapped controller.
        params: The controller's (nominal) parameters.
        time_constant: τ_e in [s], the time constant with which the covariance relaxes
            to the prior (how fast a new fault is learnt).
        residual_sigma: σ_y in [N·m], the standard deviation of the yaw-row residual
            $w$ averaged over a window.
        prior_sigma: σ_0, the prior standard deviation of d (no unit).
        min_effectiveness: $e_{min}$ in (0, 1): the lowest effectiveness read (and the
            largest factor 1/e_min a command is scaled by).
        dead_band: A wheel whose estimate is above 1 − dead_band is not compensated
            (its torque and limit are the nominal ones, exactly).
        gate: Innovations beyond this many standard deviations are skipped.
        max_slip: Slip speed in [m/s] of either wheel above which a window is void.
        delay: Known delay in [s] from a command to its effect on the measured state
            (the actuation delay plus the measurement latency), as for
            [`DisturbanceObserver`][twip.compensation.DisturbanceObserver].
        window: The averaging window in [s] (one filter step per window).
        compensate: Whether to compensate (False: only estimate).

    Attributes:
        effectiveness: The estimate $[e_r, e_l]$ (2,) in $[e_{min}, 1]$, one of them 1.
        applied_effectiveness: What the compensation uses: ``effectiveness`` with the
            dead band (1.0 exactly inside it).
        updates: Windows that updated the estimate; skipped: the ticks that voided a
            window and the windows the gate skipped.
    """

    def __init__(self, controller: Controller, params: RobotParams, *,
                 time_constant: float, residual_sigma: float, prior_sigma: float = 0.5,
                 min_effectiveness: float = 0.25, dead_band: float = 0.2,
                 gate: float = 4.0, max_slip: float = 0.05, delay: float = 0.0,
                 window: float = 0.1, compensate: bool = True) -> None:
        for name, value in (("time_constant", time_constant), ("window", window),
                            ("residual_sigma", residual_sigma), ("prior_sigma", prior_sigma),
                            ("gate", gate), ("max_slip", max_slip)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ParameterError(name, value, "a number > 0")
        if not (isinstance(min_effectiveness, (int, float)) and 0.0 < min_effectiveness < 1.0):
            raise ParameterError("min_effectiveness", min_effectiveness, "a number in (0, 1)")
        if not (isinstance(dead_band, (int, float)) and 0.0 <= dead_band < 1.0):
            raise ParameterError("dead_band", dead_band, "a number in [0, 1)")
        if not (isinstance(delay, (int, float)) and math.isfinite(delay) and delay >= 0.0):
            raise ParameterError("delay", delay, "a delay >= 0 s")
        super().__init__(controller)
        self.params = params
        self.model = TWIPModel(params)
        self.time_constant = float(time_constant)
        self.residual_sigma = float(residual_sigma)
        self.prior_sigma = float(prior_sigma)
        self.min_effectiveness = float(min_effectiveness)
        self.dead_band = float(dead_band)
        self.gate = float(gate)
        self.max_slip = float(max_slip)
        self.delay = float(delay)
        self.window = float(window)
        self.compensate = bool(compensate)
        self._bounds = find_torque_bounds(controller)
        self.reset()

    @classmethod
    def for_robot(cls, controller: Controller, params: RobotParams,
                  tuning: Tuning | None = None, **overrides: Any) -> ActuatorHealth:
        """Build it with the settings derived from the robot's scales (module doc).

        σ_y = [`RESIDUAL_SIGMA_RATIO`][twip.actuator_health.RESIDUAL_SIGMA_RATIO] · τ_max,
        τ_e = [`TIME_CONSTANT_RATIO`][twip.actuator_health.TIME_CONSTANT_RATIO] · τ_d (the
        disturbance observer's), the slip threshold
        [`SLIP_RATIO`][twip.actuator_health.SLIP_RATIO] · √(g R); the delay is the one a
        [`LatencyCompensator`][twip.compensation.LatencyCompensator] inside compensates.

        Args:
            controller: The wrapped controller.
            params: The controller's (nominal) parameters.
            tuning: The robot's tuning; None: [`default_tuning`][twip.tuning.default_tuning].
            **overrides: Keyword arguments of the class that replace the derived ones.
        """
        tuning = tuning if tuning is not None else default_tuning(params)
        settings: dict[str, Any] = {
            "time_constant": TIME_CONSTANT_RATIO * tuning.observer_time_constant,
            "residual_sigma": RESIDUAL_SIGMA_RATIO * params.max_torque,
            "max_slip": SLIP_RATIO * math.sqrt(params.gravity * params.wheel_radius),
            "delay": compensated_delay(controller),
            "window": tuning.sampling_period,
        }
        settings.update(overrides)
        return cls(controller, params, **settings)

    def reset(self) -> None:
        """Reset the wrapped controller and the estimate (both wheels healthy).

        Every writer's torque limits on the MPC's QP are released first (the chain's
        writers write their own again), so no old limit is inherited.
        """
        if self._bounds is not None:
            release_torque_bounds(self._bounds)
        super().reset()
        self._difference = 0.0  # d = e_r − e_l
        self._variance = self.prior_sigma**2
        self.effectiveness = np.ones(2)
        self.applied_effectiveness = np.ones(2)
        self.updates = 0
        self.skipped = 0
        self._last: tuple[float, FloatArray] | None = None  # the last tick's state
        # (time the command acts from [s], torque (2,) [N·m]) since the last tick
        self._commands: deque[tuple[float, FloatArray]] = deque()
        self._window = [0.0, 0.0, 0.0, 0.0]  # ∫y dt, ∫τ_r dt, ∫τ_l dt, ∫dt over the window
        self._write_limits()

    # --- the estimate -----------------------------------------------------------------
    def _acted(self, t0: float, t1: float) -> FloatArray:
        """The mean torques (2,) in [N·m] that acted over [t0, t1] (zero before the first)."""
        total = np.zeros(2)
        commands = list(self._commands)
        for i, (start, tau) in enumerate(commands):
            end = commands[i + 1][0] if i + 1 < len(commands) else math.inf
            overlap = min(end, t1) - max(start, t0)
            if overlap > 0.0:
                total += overlap * tau
        return total / (t1 - t0)

    def _residual(self, observation: Observation) -> tuple[float, FloatArray, float] | None:
        """Return the last tick's (y in [N·m], mean torques (2,) in [N·m], duration in [s]).

        The prediction starts from the last tick's state (one tick: its error stays
        small while the pitch, unstable, would run away over a longer prediction). None
        when there is no last tick or the prediction fails.
        """
        if self._last is None:
            return None
        t0, x0 = self._last
        t1 = observation.time
        if not t1 > t0:
            return None
        state = np.asarray(observation.state, dtype=np.float64)
        predicted = predict_state(self.model, x0, t0, t1, list(self._commands))
        if not np.all(np.isfinite(predicted)):
            return None
        residual = self.model.mass_matrix(float(state[State.PHI])) @ (
            state[DQ_SLICE] - predicted[DQ_SLICE]) / (t1 - t0)
        return float(residual[2] - residual[1]), self._acted(t0, t1), t1 - t0

    def _trusted(self, observation: Observation) -> bool:
        """Whether the observation is finite and both wheels roll (no slip, in contact)."""
        if not np.all(np.isfinite(np.asarray(observation.state, dtype=np.float64))):
            return False
        slip = np.asarray(observation.slip, dtype=np.float64)
        if slip.shape == (2,) and not np.all(np.abs(slip) <= self.max_slip):
            return False  # NaN slip (unknown) is not trusted either
        contact = np.asarray(observation.contact, dtype=np.float64)
        return not (contact.shape == (2,) and np.any(contact < 0.5))

    def _update(self, observation: Observation) -> None:
        """Add the last tick's residual to the window; a full window is one filter step."""
        if not self._trusted(observation):
            self.skipped += 1
            self._last = None  # the window is void; the next starts at a trusted tick
            self._window = [0.0, 0.0, 0.0, 0.0]
            return
        measured = self._residual(observation)
        if measured is not None:
            y, tau, dt = measured
            w = self._window
            w[0] += y * dt
            w[1] += float(tau[0]) * dt
            w[2] += float(tau[1]) * dt
            w[3] += dt
            if w[3] >= self.window - 1e-9:
                self._filter(w[0] / w[3], np.array((w[1], w[2])) / w[3], w[3])
                self._window = [0.0, 0.0, 0.0, 0.0]
        self._last = (observation.time, np.array(observation.state, dtype=np.float64))
        while len(self._commands) > 1 and self._commands[1][0] <= observation.time:
            self._commands.popleft()

    def _filter(self, y: float, tau: FloatArray, dt: float) -> None:
        """One Kalman step on d = e_r − e_l with ``y`` in [N·m] over ``dt`` in [s]."""
        # the variance relaxes to the prior with τ_e
        relax = math.exp(-dt / self.time_constant)
        P = relax * self._variance + (1.0 - relax) * self.prior_sigma**2
        d = self._difference
        # y = d τ_r when the right wheel is the weaker (d < 0), d τ_l when the left is
        h = float(tau[0] if d < 0.0 else tau[1] if d > 0.0 else 0.5 * (tau[0] + tau[1]))
        innovation = y - h * d
        S = h * h * P + self.residual_sigma**2
        self._variance = P
        if innovation * innovation > self.gate**2 * S:
            self.skipped += 1
            return
        gain = P * h / S
        self._difference = d + gain * innovation
        self._variance = P - gain * h * P
        self.updates += 1
        loss = min(abs(self._difference), 1.0 - self.min_effectiveness)
        self.effectiveness = (np.array((1.0 - loss, 1.0)) if self._difference < 0.0
                              else np.array((1.0, 1.0 - loss)))

    # --- the compensation -------------------------------------------------------------
    def _write_limits(self) -> None:
        """Tell the MPC e_j τ_max (healthy: no limit of this writer, the QP's own bounds)."""
        e = self.applied_effectiveness
        if self._bounds is None:
            return
        if e[0] == 1.0 and e[1] == 1.0:
            release_torque_bounds(self._bounds, "actuator_health")
        else:
            update_torque_bounds(self._bounds, e * self.params.max_torque)

    def control(self, observation: Observation, reference: ReferenceGenerator) -> FloatArray:
        """Update the estimate, tell the MPC the wheels' limits, scale the torques."""
        self._update(observation)
        if self.compensate:
            e = np.where(self.effectiveness > 1.0 - self.dead_band, 1.0, self.effectiveness)
            if not np.array_equal(e, self.applied_effectiveness):
                self.applied_effectiveness = e
                self._write_limits()
            elif self._bounds is not None and self._bounds.scale is not None:
                self._write_limits()  # ρ moves each tick: the limit in the QP's units too
        tau = np.asarray(self.controller.control(observation, reference), dtype=np.float64)
        e = self.applied_effectiveness
        if e[0] != 1.0 or e[1] != 1.0:
            limit = self.params.max_torque
            tau = np.clip(tau / e, -limit, limit)
        limit = self.params.max_torque
        self._commands.append((observation.time + self.delay, np.clip(tau, -limit, limit)))
        return tau


def compensated_delay(controller: Controller) -> float:
    """The delay in [s] a latency compensator in ``controller``'s wrappers compensates, else 0."""
    inner: Any = controller
    while inner is not None:
        if isinstance(inner, LatencyCompensator):
            return float(inner.measurement_latency + inner.actuation_delay)
        if isinstance(inner, DisturbanceObserver):
            return float(inner.delay)
        inner = getattr(inner, "__dict__", {}).get("controller")
    return 0.0


class TorqueBounds:
    """The per-step torque bounds of an MPC's QP, written in place each tick.

    Several writers (this module's wrapper, [`twip.ground_aware`][twip.ground_aware]'s)
    may bound the same QP: each writes its own limits under its own name, and the
    bounds are the smallest of them, wheel by wheel
    ([`update_torque_bounds`][twip.actuator_health.update_torque_bounds]). A writer
    gives its limits in the units of the torques it sees (the plant's, when a
    [`WheelRadiusCorrection`][twip.compensation.WheelRadiusCorrection] lies between it
    and the MPC): they are kept in the QP's own units, divided by that correction's
    ratio ρ, so that the smallest compares like with like.

    Args:
        lower: The QP's lower-bound array (written in place).
        upper: The QP's upper-bound array.
        right: Indices of the right wheel's torque in every step; left: the left's.
        limits: The writers' limits ``[right, left]`` in [N·m] of the QP's units by
            writer, shared by every `TorqueBounds` of the same QP (None: a new, empty one).
        base: The QP's own bounds ``(lower, upper)`` at the torque entries ``right`` then
            ``left``, before any writer (None: the arrays' values now).
        scale: The radius correction between the writer and the QP, or None.
    """

    def __init__(self, lower: FloatArray, upper: FloatArray, right: NDArray[np.intp],
                 left: NDArray[np.intp], limits: dict[str, FloatArray] | None = None,
                 base: tuple[FloatArray, FloatArray] | None = None,
                 scale: WheelRadiusCorrection | None = None) -> None:
        self.lower, self.upper, self.right, self.left = lower, upper, right, left
        self.limits: dict[str, FloatArray] = {} if limits is None else limits
        index = np.concatenate([right, left])
        self.base = base if base is not None else (lower[index].copy(), upper[index].copy())
        self.scale = scale

    @property
    def ratio(self) -> float:
        """ρ of the correction between the writer and the QP (1 without one)."""
        rho = float(self.scale.ratio) if self.scale is not None else 1.0
        return rho if math.isfinite(rho) and rho > 0.0 else 1.0


def find_torque_bounds(controller: Controller) -> TorqueBounds | None:
    """Return the torque bounds of the MPC inside ``controller``'s wrappers, or None.

    The condensed DMD-MPC ([`twip.mpc.condensed.CondensedQP`][twip.mpc.condensed.CondensedQP]:
    simple bounds first, τ_r, τ_l the first two of each step's free inputs) and the
    whole-body MPC (simple bounds on [τ_r, τ_l] per step) read their bound arrays at
    every solve; other controllers (the LQR, the sparse form) have none here. The first
    [`WheelRadiusCorrection`][twip.compensation.WheelRadiusCorrection] on the way in is
    the bounds' ``scale``.
    """
    from twip.controllers.wholebody_mpc import WholeBodyMPC
    from twip.mpc.condensed import CondensedQP

    inner: Any = controller
    scale: WheelRadiusCorrection | None = None
    while inner is not None:
        if scale is None and isinstance(inner, WheelRadiusCorrection):
            scale = inner
        qp = getattr(inner, "__dict__", {}).get("qp")
        if isinstance(qp, CondensedQP):
            steps = np.arange(qp.steps) * qp.free_count
            return _bounds_of(qp, qp.lower, qp.upper, steps, steps + 1, scale)
        if isinstance(inner, WholeBodyMPC):
            n = len(inner.g)
            return _bounds_of(inner, inner.lower, inner.upper, np.arange(0, n, 2),
                              np.arange(1, n, 2), scale)
        inner = getattr(inner, "__dict__", {}).get("controller")
    return None


def _bounds_of(owner: Any, lower: FloatArray, upper: FloatArray, right: NDArray[np.intp],
               left: NDArray[np.intp], scale: WheelRadiusCorrection | None) -> TorqueBounds:
    """The bounds of the QP ``owner`` holds; the writers and its own bounds kept on it."""
    limits: dict[str, FloatArray] = owner.__dict__.setdefault("_torque_limits", {})
    index = np.concatenate([right, left])
    base = owner.__dict__.setdefault("_torque_base", (lower[index].copy(),
                                                      upper[index].copy()))
    return TorqueBounds(lower, upper, right, left, limits, base, scale)


def update_torque_bounds(bounds: TorqueBounds, limits: FloatArray,
                         writer: str = "actuator_health") -> None:
    """Set ``writer``'s torque limits ``[right, left]`` in [N·m]; write the QP's bounds.

    The limits are in the writer's units (the plant's, outside a radius correction) and
    kept in the QP's, divided by the bounds' `ratio` ρ. The bounds written are the
    smallest limits of all writers of the QP, wheel by wheel (each writer's last ones):
    a writer does not undo a tighter limit of another.
    """
    rho = bounds.ratio
    bounds.limits[writer] = np.array((float(limits[0]) / rho, float(limits[1]) / rho))
    _write(bounds)


def release_torque_bounds(bounds: TorqueBounds, writer: str | None = None) -> None:
    """Drop ``writer``'s limits (None: every writer's); write the QP's bounds again.

    With no writer left the QP's own bounds are back. A wrapper's ``reset`` releases
    them all before its chain resets (each writer of the chain then writes its own
    again), so a new chain over a reused controller does not inherit an old limit.
    """
    if writer is None:
        bounds.limits.clear()
    else:
        bounds.limits.pop(writer, None)
    _write(bounds)


def _write(bounds: TorqueBounds) -> None:
    """Write the smallest writer's limits, wheel by wheel, or the QP's own bounds.

    A writer only tightens: its limit is never written beyond the QP's own bound (a limit
    divided by a radius ratio ρ < 1 can exceed ±τ_max).
    """
    if not bounds.limits:
        index = np.concatenate([bounds.right, bounds.left])
        bounds.lower[index], bounds.upper[index] = bounds.base
        return
    least = np.min(np.array(list(bounds.limits.values())), axis=0)
    base_lower, base_upper = bounds.base
    right = slice(0, len(bounds.right))
    left = slice(len(bounds.right), None)
    for index, limit, own in ((bounds.right, float(least[0]), right),
                              (bounds.left, float(least[1]), left)):
        bounds.lower[index] = np.maximum(-limit, base_lower[own])
        bounds.upper[index] = np.minimum(limit, base_upper[own])


__all__ = ["ActuatorHealth", "TorqueBounds", "compensated_delay", "find_torque_bounds",
           "release_torque_bounds", "update_torque_bounds"]
