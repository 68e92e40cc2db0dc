r"""Controller wrappers against what the nominal loop does not see: latency and model error.

[`LatencyCompensator`][twip.compensation.LatencyCompensator] predicts the measured state forward to
the time the new
torque will act, with the controller's full-order model ([`twip.model`][twip.model], the
nominal parameters) and the torques it sent itself, then asks the wrapped controller.
With a measurement latency $d_m$ (the measured state is that of $t-d_m$)
and an actuation delay $d_a$ (a command sent at $t_j$ acts on
$[t_j + d_a, t_{j+1} + d_a)$), the prediction integrates the model from
$t - d_m$ to $t + d_a$, piecewise with the command that acts at each
instant.

[`DisturbanceObserver`][twip.compensation.DisturbanceObserver] (offset-free MPC) estimates a
constant horizontal force
$F$ at the body's CoM and a pitch torque $M$ on the body from the one-tick
prediction error of the same model: with the measured generalized velocities
$\dot q_k$ and the model's prediction $\hat{\dot q}_k$ from
$x_{k-1}$, the applied torque and the current estimate, the residual generalized
force is $M(q)(\dot q_k - \hat{\dot q}_k)/T$; its least-squares fit by the two
disturbance directions is low-passed (time constant τ_d) into the estimate, which is
handed to the controller by ``set_disturbance(force, torque)`` when it has one (the
DMD-MPC then assumes it over its horizon).

With ``inertia_correction`` the observer is a Kalman filter instead, on the wrench and
three corrections of the mass matrix in the pitch/forward plane: a plant whose inertia
differs from the model's (a higher CoM, a lighter body, a smaller wheel) leaves a residual
$(M - M_p)\ddot q$ that follows the robot's own acceleration; read as a force, it
moves the lean target of (19) the way the robot is already accelerating, and the loop
through the estimate oscillates or runs away. The corrections take up that part.

[`WheelRadiusCorrection`][twip.compensation.WheelRadiusCorrection] lets a controller with the
nominal wheel radius drive a
robot whose radius differs (known, or estimated online by
[`twip.estimation.WheelRadiusEstimator`][twip.estimation.WheelRadiusEstimator]): it rescales the
wheel angles, the rates
and the torques at the controller's boundary.
"""

from __future__ import annotations

import math
from collections import deque
from itertools import pairwise
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip.control import Controller, ControllerWrapper
from twip.exceptions import ParameterError
from twip.model import (
    DQ_SLICE,
    Q_SLICE,
    State,
    TWIPModel,
    integrate_dopri,
    push_array,
)
from twip.mpc.fused import entry_point
from twip.mpc.fused_observer import (
    OBSERVER_BLOCKS,
    OBSERVER_OFFSETS,
    OBSERVER_SIZE,
    TAU_WRITTEN,
    observer_update,
    tick_solve_offset_free,
)
from twip.params import RobotParams
from twip.references import ReferenceGenerator
from twip.simulation import Observation, wheel_contact
from twip.tuning import OBSERVER_LIFT_OFF_TICKS, Tuning, default_tuning

FloatArray = NDArray[np.float64]

_NO_PUSH: FloatArray = np.empty((0, 6))
#: State entries [`WheelRadiusCorrection`][twip.compensation.WheelRadiusCorrection] rescales: the
#: wheel angles and rates.
_WHEEL_ENTRIES = [State.THETA_R, State.THETA_L, State.DTHETA_R, State.DTHETA_L]


def predict_state(model: TWIPModel, state: FloatArray, t0: float, t1: float,
                  commands: list[tuple[float, FloatArray]], pushes: FloatArray = _NO_PUSH,
                  rtol: float = 1e-6, atol: float = 1e-8) -> FloatArray:
    """Integrate the full model from ``t0`` to ``t1`` in [s] under a command schedule.

    Args:
        model: The model (its parameters are the controller's).
        state: Full state (9,) at ``t0``.
        t0: Start time in [s].
        t1: End time in [s].
        commands: ``(activation time [s], torques (2,) [N·m])`` sorted by time; the
            torque acting at s is the last one activated at or before s (zero before the
            first).
        pushes: Push rows (k, 6) ``[force, point]`` acting throughout.
        rtol: Relative tolerance of the integrator.
        atol: Absolute tolerance of the integrator.
    """
    if t1 <= t0:
        return np.array(state, dtype=np.float64)
    edges = [t0, *(t for t, _ in commands if t0 < t < t1), t1]
    x = np.array(state, dtype=np.float64)
    limit = model.params.max_torque
    for a, b in pairwise(edges):
        tau = np.zeros(2)
        for t, u in commands:
            if t <= a + 1e-12:
                tau = u
        tau = np.clip(tau, -limit, limit)
        if b - a <= 1e-12:
            continue
        x, _, ok = integrate_dopri(model.constants, x, a, b, tau, pushes, rtol, atol,
                                   min(1e-3, b - a))
        if not ok:
            break
    return x


class LatencyCompensator(ControllerWrapper):
    """Wrap a controller so that it acts on the state predicted to when its torque acts.

    Args:
        controller: The wrapped controller.
        params: The controller's (nominal) parameters of the prediction model.
        measurement_latency: Age of the measured state d_m in [s].
        actuation_delay: Delay d_a between a command and its torque in [s].
    """

    def __init__(self, controller: Controller, params: RobotParams, *,
                 measurement_latency: float = 0.0, actuation_delay: float = 0.0) -> None:
        for name, value in (("measurement_latency", measurement_latency),
                            ("actuation_delay", actuation_delay)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ParameterError(name, value, "a delay >= 0 s")
        super().__init__(controller)
        self.model = TWIPModel(params)
        self.measurement_latency = float(measurement_latency)
        self.actuation_delay = float(actuation_delay)
        self.reset()

    def reset(self) -> None:
        """Reset the wrapped controller and forget the sent commands."""
        super().reset()
        self._commands: deque[tuple[float, FloatArray]] = deque()
        self.predicted: FloatArray | None = None

    def control(self, observation: Observation, reference: ReferenceGenerator) -> FloatArray:
        """Predict the measured state to ``t + d_a`` and return the wrapped controller's torques."""
        t = observation.time
        start, end = t - self.measurement_latency, t + self.actuation_delay
        horizon = self.measurement_latency + self.actuation_delay + 2.0 * self.control_period
        while len(self._commands) > 1 and self._commands[1][0] <= start - horizon:
            self._commands.popleft()
        predicted = predict_state(self.model, observation.state, start, end, list(self._commands))
        if not np.all(np.isfinite(predicted)):
            predicted = np.array(observation.state, dtype=np.float64)
        self.predicted = predicted
        ahead = Observation(time=end, state=predicted, ground=observation.ground,
                            slip=observation.slip, applied_torque=observation.applied_torque)
        tau = np.asarray(self.controller.control(ahead, reference), dtype=np.float64)
        self._commands.append((end, tau.copy()))
        return tau


_OBSERVER_BLOCKS = OBSERVER_BLOCKS
_T0, _T1, _PENDING, _FROZEN, _HAS_LAST, _ESTIMATE = (
    OBSERVER_OFFSETS[name] for name in ("t0", "t1", "pending", "frozen", "has_last", "estimate"))
#: First step in [s] of the default observer's prediction over a tick (adaptive
#: Dormand–Prince, rtol 1e-6, atol 1e-8; min(this, the tick)). The tick itself (inf)
#: would save one step (7 evaluations of 13) and about 1 µs of a 35 µs tick, but moves
#: the recorded offset-free torques by up to 3.5e-6 N·m: a speed change may not move
#: them (docs/performance.md, "The prediction's first step").
PREDICTION_FIRST_STEP: float = 1e-3


#: The default ``lift_off_ticks`` of
#: [`DisturbanceObserver`][twip.compensation.DisturbanceObserver] (2: see
#: [`OBSERVER_LIFT_OFF_TICKS`][twip.tuning.OBSERVER_LIFT_OFF_TICKS]).
LIFT_OFF_TICKS: int = OBSERVER_LIFT_OFF_TICKS


class DisturbanceObserver(ControllerWrapper):
    r"""Offset-free wrapper: estimate a constant force and pitch torque, tell the controller.

    With ``inertia_correction``, the estimate is
    $p = [F, M, \Delta_{\phi\phi}, \Delta_{\phi\theta}, \Delta_{\theta\theta}]$, the
    residual against the model *without* disturbance is measured as
    $r = D(\phi)[F, M]^T + A(\ddot q)\,\Delta + w$, with
    $A$ the regressors of a symmetric error of the mass matrix
    ($\Delta_{\phi\phi}$ on $\ddot\phi$ in the pitch row,
    $\Delta_{\phi\theta}$ coupling $\ddot\phi$ and $\ddot\theta_r +
    \ddot\theta_l$, $\Delta_{\theta\theta}$ on $\ddot\theta_r + \ddot\theta_l$
    in the wheel rows) at the model's own acceleration over the tick, and w white with the
    standard deviations ``residual_sigma``. F and M are random walks sized so that the
    filter's time constant on them is ``time_constant``; the Δ start at 0 with standard
    deviation ``correction_sigma`` [kg·m²] and walk with time constant
    ``correction_time_constant``. The Δ are a regularized nuisance, not an identification
    of the plant's inertia: they stay within a few ``correction_sigma`` of zero.

    Args:
        controller: The wrapped controller; its ``set_disturbance(force, torque)`` is
            called each tick when it has one (else the estimate is only recorded).
        params: The controller's (nominal) parameters.
        time_constant: τ_d of the estimate's low-pass in [s].
        max_force: Bound on |F| in [N]; max_torque: bound on |M| in [N·m].
        inertia_correction: Whether to estimate the mass-matrix corrections (a Kalman
            filter, above) or not (the low-passed least-squares fit).
        residual_sigma: Standard deviations of the residual's noise on the pitch row and
            the two wheel rows in [N·m] (inertia_correction only).
        correction_sigma: Prior standard deviation of each Δ in [kg·m²].
        correction_time_constant: Time constant of the Δ random walk in [s].
        lift_off_ticks: While a wheel's contact flag is off (the observation's
            ``contact``, 0 airborne: the plant's, which `ContactAwareSensing` passes on;
            the noise stage `twip.robustness.GaussianNoise` and the estimators of
            `twip.estimation` report none, so with them the rule does nothing) the
            estimate is held,
            and once the flag has been off at this many consecutive control ticks it is
            set to zero: the residual of a model whose wheels roll is no disturbance in
            the air, and what a hop has put into the estimate leans the robot the wrong
            way when it lands. One flagged tick alone (a contact that chatters while it
            carries the load) only holds it. 0: no lift-off rule (the estimate updates
            through a hop, as before). Observations without finite flags: no effect.
        delay: Known delay in [s] between a command and its effect on the measured
            state, the actuation delay plus the measurement latency: the prediction then
            integrates with the torques that acted over the tick, not the last one sent
            (as [`LatencyCompensator`][twip.compensation.LatencyCompensator] does).

    Attributes:
        frozen: While True the estimate holds: no update, but each tick's state and
            time are still kept (set by a slip or lift-off detector).
        force: The estimated force F in [N] (forward +, at the body's CoM).
        torque: The estimated pitch torque M in [N·m] (+ leans forward).
        lifted_ticks: Consecutive control ticks so far with a wheel's flag off.
        lift_off_resets: How often the lift-off rule has set the estimate to zero.

    The default observer (no ``delay``, no ``inertia_correction``) around a condensed
    [`DMDMPC`][twip.mpc.DMDMPC] with a compiled tick runs its update inside that tick's
    compiled call ([`twip.mpc.fused_observer`][twip.mpc.fused_observer]); around any other
    controller the same compiled update runs before the controller's ``control``.
    """

    def __init__(self, controller: Controller, params: RobotParams, *,
                 time_constant: float = 0.5, max_force: float = 60.0,
                 max_torque: float = 20.0, inertia_correction: bool = False,
                 residual_sigma: tuple[float, float, float] = (15.0, 3.0, 3.0),
                 correction_sigma: float = 0.1,
                 correction_time_constant: float = 1000.0,
                 lift_off_ticks: int = LIFT_OFF_TICKS, delay: float = 0.0) -> None:
        if not (math.isfinite(delay) and delay >= 0.0):
            raise ParameterError("delay", delay, "a delay >= 0 s")
        for name, value in (("time_constant", time_constant),
                            ("correction_sigma", correction_sigma),
                            ("correction_time_constant", correction_time_constant),
                            *((f"residual_sigma[{i}]", v) for i, v in enumerate(residual_sigma))):
            if not (math.isfinite(value) and value > 0.0):
                raise ParameterError(name, value, "a number > 0")
        if isinstance(lift_off_ticks, bool) or not isinstance(lift_off_ticks, int) or (
                lift_off_ticks < 0):
            raise ParameterError("lift_off_ticks", lift_off_ticks,
                                 "a whole number of control ticks >= 0 (0: no lift-off rule)")
        if len(residual_sigma) != 3:
            raise ParameterError("residual_sigma", residual_sigma,
                                 "three standard deviations (pitch, right, left rows) in N·m")
        super().__init__(controller)
        self.delay = float(delay)
        self.lift_off_ticks = int(lift_off_ticks)
        self.inertia_correction = bool(inertia_correction)
        self.residual_sigma = tuple(float(v) for v in residual_sigma)
        self.correction_sigma = float(correction_sigma)
        self.correction_time_constant = float(correction_time_constant)
        self.params = params
        self.model = TWIPModel(params)
        self.time_constant = float(time_constant)
        self.max_force = float(max_force)
        self.max_torque = float(max_torque)
        self.supported = callable(getattr(controller, "set_disturbance", None))
        # the unit pushes of the two directions, validated once: a force of 1 N at the
        # CoM; a couple of ±1/L N at the top (2L) and the axle... as `_rows` applies
        L = params.axle_to_com
        self._unit_force = push_array([1.0, 0.0, 0.0], [0.0, 0.0, L], L)
        self._unit_couple = (push_array([1.0 / L, 0.0, 0.0], [0.0, 0.0, 2 * L], L),
                             push_array([1.0 / L, 0.0, 0.0], [0.0, 0.0, L], L))
        # the compiled update's numbers, in one array (twip.mpc.fused_observer.OBSERVER_BLOCKS)
        self._data = data = np.zeros(OBSERVER_SIZE)
        self._held_in_air = False  # whether the lift-off rule holds the estimate
        self.frozen = False
        views = {name: data[at : at + size] for (name, size), at in
                 zip(_OBSERVER_BLOCKS, OBSERVER_OFFSETS.values(), strict=True)}
        self._x0, self._tau = views["x0"], views["tau"]
        self._fit = views["estimate"]
        self._speed_map = views["speed_map"].reshape(3, 3)
        self._speed_map[...] = self.model.speed_map
        self._units = views["units"].reshape(3, 6)
        self._units[...] = np.vstack([self._unit_force, *self._unit_couple])
        self._settings = views["settings"]
        self._settings[...] = (L, self.time_constant, self.max_force, self.max_torque,
                               PREDICTION_FIRST_STEP)
        views["model"][...] = self.model.constants
        self._kernel: Any = None
        self._limit = float(params.max_torque)
        self._default = not (self.delay > 0.0 or self.inertia_correction)
        # the update inside the controller's compiled tick (twip.mpc.DMDMPC.fuse_tick), when
        # it is the controller itself (a wrapper in between would forward the call)
        # fused only where the compiled path is the controller's own `control` (a
        # subclass that overrides `control` would be bypassed by it)
        kind = type(controller)
        owner = next((c for c in kind.__mro__ if "fuse_tick" in c.__dict__), None)
        own_control = owner is not None and getattr(kind, "control", None) is owner.__dict__.get(
            "control")
        self._fused = bool(self._default and own_control
                           and controller.fuse_tick(  # type: ignore[attr-defined]
                               tick_solve_offset_free, data))
        # with the friction feedforward the torques returned are not the compiled tick's
        config = getattr(controller, "config", None)
        self._tau_from_tick = not getattr(config, "friction_feedforward", True)
        self.reset()

    @property
    def frozen(self) -> bool:
        """While True the estimate holds.

        No update, but each tick's state and time are still kept, so that the first
        update after it spans one tick only (set by a slip or lift-off detector: the
        model's prediction does not hold then). Kept in the compiled update's data. The
        lift-off rule's hold (``lift_off_ticks``) is kept apart: the estimate holds while
        either is set, and setting this property does not undo the rule's hold (nor the
        rule's release this one).
        """
        return bool(self._data[_FROZEN] > 0.5)

    @frozen.setter
    def frozen(self, value: bool) -> None:
        self._frozen_by_caller = bool(value)
        self._data[_FROZEN] = 1.0 if (value or self._held_in_air) else 0.0

    @property
    def force(self) -> float:
        """The estimated force F in [N], forward +, at the body's CoM."""
        return float(self._data[_ESTIMATE])

    @force.setter
    def force(self, value: float) -> None:
        self._data[_ESTIMATE] = value

    @property
    def torque(self) -> float:
        """The estimated pitch torque M in [N·m], + leans forward."""
        return float(self._data[_ESTIMATE + 1])

    @torque.setter
    def torque(self, value: float) -> None:
        self._data[_ESTIMATE + 1] = value

    def reset(self) -> None:
        """Reset the wrapped controller and the estimate."""
        super().reset()
        self.force = 0.0
        self.torque = 0.0
        #: Mass-matrix corrections [Δφφ, Δφθ, Δθθ] in [kg·m²] (inertia_correction).
        self.correction = np.zeros(3)
        self._estimate = np.zeros(5)  # [F, M, Δ] of the Kalman filter, unclipped
        self._covariance = np.diag([1e2, 1e2, *[self.correction_sigma**2] * 3])
        self._data[_HAS_LAST] = self._data[_PENDING] = 0.0  # no tick recorded yet
        self._commands: deque[tuple[float, FloatArray]] = deque()
        self._held_in_air = False
        self.frozen = self._frozen_by_caller
        self.lifted_ticks = 0
        self.lift_off_resets = 0
        self._apply()

    def _rows(self, phi: float) -> FloatArray:
        # the force at the CoM (heading frame, forward); the torque as a couple of
        # forces ±M/(2L) at the top and the axle (a pure pitch torque on the body)
        L = self.params.axle_to_com
        rows = [[self.force, 0.0, 0.0, 0.0, 0.0, L]]
        if self.torque:
            f = self.torque / L
            rows += [[f, 0.0, 0.0, 0.0, 0.0, 2.0 * L], [-f, 0.0, 0.0, 0.0, 0.0, L]]
        del phi
        return np.array(rows)

    def _apply(self) -> None:
        if self.supported:
            self.controller.set_disturbance(self.force, self.torque)  # type: ignore[attr-defined]

    def _directions(self, phi: float) -> FloatArray:
        """The generalized forces (3, 2) on q of a unit force at the CoM and a unit couple."""
        model = self.model
        T = model.speed_map.T
        force = T @ model._push_u(phi, self._unit_force)
        top, axle = self._unit_couple
        torque = T @ (model._push_u(phi, top) - model._push_u(phi, axle))
        return np.column_stack([force, torque])

    def _lift_off(self, observation: Observation) -> None:
        """Hold the estimate while a wheel's flag is off; zero it after ``lift_off_ticks``."""
        touching = wheel_contact(observation)
        if touching is None:
            return
        lifted = not (touching[0] and touching[1])
        self.lifted_ticks = self.lifted_ticks + 1 if lifted else 0
        if self.lifted_ticks == self.lift_off_ticks:
            self.force = self.torque = 0.0
            self._estimate[:2] = 0.0  # the Kalman filter's (inertia_correction) too
            self.lift_off_resets += 1
        self._held_in_air = lifted
        self._data[_FROZEN] = 1.0 if (lifted or self._frozen_by_caller) else 0.0

    def _update(self, observation: Observation) -> None:
        """Update the estimate from the last tick (not the fused path's; nor while frozen)."""
        if self._data[_HAS_LAST] < 0.5 or self.frozen:
            return
        t0, x0, tau = float(self._data[_T0]), self._x0, self._tau
        dt = observation.time - t0
        if not dt > 0.0:
            return
        if self._default:  # one compiled call
            state = observation.state
            if not (isinstance(state, np.ndarray) and state.dtype == np.float64
                    and state.flags.c_contiguous):
                state = np.ascontiguousarray(state, dtype=np.float64)
            arguments = (self.model.constants, x0, t0, float(observation.time), tau,
                         state, self._speed_map, self._units, self._fit, self._settings)
            if self._kernel is None:  # its compiled entry, for these argument types
                self._kernel = entry_point(observer_update, *arguments)
            self._kernel(*arguments)
            return
        rows = self._rows(float(x0[State.PHI]))
        if self.delay > 0.0:  # the torques that acted over the tick
            while len(self._commands) > 1 and self._commands[1][0] <= t0:
                self._commands.popleft()
            predicted = predict_state(self.model, x0, t0, observation.time,
                                      list(self._commands), rows)
            ok = True
        else:
            predicted, _, ok = integrate_dopri(self.model.constants, x0, t0, observation.time,
                                               tau, rows, 1e-6, 1e-8, min(1e-3, dt))
        state = np.asarray(observation.state, dtype=np.float64)
        if not ok or not np.all(np.isfinite(predicted)) or not np.all(np.isfinite(state)):
            return
        q = state[Q_SLICE]
        residual = self.model.mass_matrix(float(q[0])) @ (state[DQ_SLICE] - predicted[DQ_SLICE])
        residual /= dt
        D = self._directions(float(q[0]))
        if self.inertia_correction:
            acceleration = (predicted[DQ_SLICE] - x0[DQ_SLICE]) / dt
            # the residual against the model without the assumed wrench
            self._kalman_update(residual + D @ np.array([self.force, self.torque]), D,
                                acceleration, dt)
            return
        # least squares of the two directions on the 3 residuals (normal equations, 2 x 2)
        a = float(D[:, 0] @ D[:, 0])
        b = float(D[:, 0] @ D[:, 1])
        c = float(D[:, 1] @ D[:, 1])
        r0, r1 = float(D[:, 0] @ residual), float(D[:, 1] @ residual)
        det = a * c - b * b
        if not det > 1e-12 * max(a * c, 1e-300):
            return
        delta = ((c * r0 - b * r1) / det, (a * r1 - b * r0) / det)
        gain = min(dt / self.time_constant, 1.0)
        force = float(self.force + gain * delta[0])
        torque = float(self.torque + gain * delta[1])
        self.force = min(max(force, -self.max_force), self.max_force)
        self.torque = min(max(torque, -self.max_torque), self.max_torque)

    def _kalman_update(self, residual: FloatArray, D: FloatArray, acceleration: FloatArray,
                       dt: float) -> None:
        """One step of the Kalman filter on [F, M, Δ] (``inertia_correction``)."""
        ddphi, ddr, ddl = (float(a) for a in acceleration)
        wheels = ddr + ddl
        H = np.empty((3, 5))
        H[:, :2] = D
        H[:, 2] = (ddphi, 0.0, 0.0)
        H[:, 3] = (wheels, ddphi, ddphi)
        H[:, 4] = (0.0, wheels, wheels)
        noise = np.square(self.residual_sigma)
        # the wrench's random walk: per-tick gain dt/τ_d on its one-tick information
        info = (D * D / noise[:, None]).sum(axis=0)
        walk = (dt / self.time_constant) ** 2 / info
        Q = np.diag([*walk, *[self.correction_sigma**2 * dt
                              / self.correction_time_constant] * 3])
        P = self._covariance + Q
        p = self._estimate
        S = H @ P @ H.T + np.diag(noise)
        K = np.linalg.solve(S, H @ P).T
        p = p + K @ (residual - H @ p)
        self._covariance = P - K @ H @ P
        if not np.all(np.isfinite(p)):
            return
        self._estimate = p
        self.correction = p[2:].copy()
        self.force = min(max(float(p[0]), -self.max_force), self.max_force)
        self.torque = min(max(float(p[1]), -self.max_torque), self.max_torque)

    def control(self, observation: Observation, reference: ReferenceGenerator) -> FloatArray:
        """Update the estimate from the last tick's prediction error, then control.

        The torques returned are the wrapped controller's; clipped to ±τ_max they are
        the ones the next update assumes acted over the tick.
        """
        data, state, time = self._data, observation.state, observation.time
        if self.lift_off_ticks:
            self._lift_off(observation)
        if (self._fused and type(time) is float
                and self.controller._fused_tick is data):  # type: ignore[attr-defined]
            # (a second observer fused into the same controller since takes the slow path)
            # the update (on the measured state the controller hands its kernel), the
            # wrench and the tick in the controller's one compiled call, which also keeps
            # the tick's torques when it gives them (TAU_WRITTEN); None: not a plant's
            # own observation, nothing done
            data[_T1] = time
            data[_PENDING] = 1.0
            try:
                tau = self.controller.compiled_control(  # type: ignore[attr-defined]
                    observation, reference)
            except BaseException:
                data[_PENDING] = 0.0
                raise
            if tau is not None:
                if data[_PENDING] != TAU_WRITTEN or not self._tau_from_tick:
                    self._tau[:] = tau  # the DMD-MPC's torques are within ±τ_max already
                data[_PENDING] = 0.0
                return tau  # type: ignore[no-any-return]
            data[_PENDING] = 0.0
        self._update(observation)
        self._apply()
        tau = self.controller.control(observation, reference)
        self._x0[:] = state
        data[_T0] = time
        data[_HAS_LAST] = 1.0
        if type(tau) is not np.ndarray or tau.dtype != np.float64:
            tau = np.asarray(tau, dtype=np.float64)
        limit = self._limit
        if tau.shape == (2,):
            self._tau[0] = min(max(tau[0], -limit), limit)
            self._tau[1] = min(max(tau[1], -limit), limit)
        else:
            self._tau[:] = np.minimum(np.maximum(tau, -limit), limit)
        if self.delay > 0.0:
            self._commands.append((time + self.delay, self._tau.copy()))
        return tau


class WheelRadiusCorrection(ControllerWrapper):
    r"""Let a controller built for the nominal wheel radius drive a robot of another radius.

    With the radius ratio $\rho = R/R_0$ (the plant's radius over the controller's),
    the wrapped controller sees the wheel angles and rates scaled by ρ, so that its
    $R_0\theta$ is the distance the plant really rolled and $R_0\dot\theta$ its
    real speed, and its torques are scaled by ρ, so that the ground force it plans,
    $\tau/R_0$, is the one the plant's wheel of radius R produces. The wheels'
    own rotational inertia and the motor-speed limit stay in the controller's units
    (the limit then holds for ρθ̇, not θ̇).

    Args:
        controller: The wrapped controller (nominal parameters).
        nominal_radius: R_0, the controller's wheel radius, in [m].
        radius: The plant's radius in [m]: a number, or an object whose
            ``wheel_radius`` attribute is read each tick (an estimator such as
            [`twip.estimation.SensorEstimator`][twip.estimation.SensorEstimator] with
            ``estimate_wheel_radius``).
    """

    def __init__(self, controller: Controller, nominal_radius: float,
                 radius: float | object) -> None:
        if not (math.isfinite(nominal_radius) and nominal_radius > 0.0):
            raise ParameterError("nominal_radius", nominal_radius, "a radius > 0 m")
        if not isinstance(radius, (int, float)) and not hasattr(radius, "wheel_radius"):
            raise ParameterError("radius", radius,
                                 "a radius in m or an object with a wheel_radius attribute")
        super().__init__(controller)
        self.nominal_radius = float(nominal_radius)
        self.radius = radius
        self.ratio = 1.0

    def _ratio(self) -> float:
        radius = self.radius
        value = float(radius if isinstance(radius, (int, float))
                      else radius.wheel_radius)  # type: ignore[attr-defined]
        return value / self.nominal_radius if math.isfinite(value) and value > 0.0 else 1.0

    def control(self, observation: Observation, reference: ReferenceGenerator) -> FloatArray:
        """Scale the wheel angles and rates by ρ, control, scale the torques by ρ."""
        rho = self.ratio = self._ratio()
        state = np.array(observation.state, dtype=np.float64)
        state[_WHEEL_ENTRIES] *= rho
        scaled = Observation(time=observation.time, state=state, ground=observation.ground,
                             slip=observation.slip,
                             applied_torque=np.asarray(observation.applied_torque) / rho)
        return rho * np.asarray(self.controller.control(scaled, reference), dtype=np.float64)


def wrap_model_error(controller: Controller, params: RobotParams, *, observer: bool = True,
                     inertia_correction: bool = False, delay: float | None = None,
                     sensing: object = None, tuning: Tuning | None = None) -> Controller:
    """Wrap a controller in the model-error wrappers, in their order.

    The [`DisturbanceObserver`][twip.compensation.DisturbanceObserver] around the controller (if
    ``observer``), then, when
    ``sensing`` estimates the wheel radius (a [`SensorEstimator`][twip.estimation.SensorEstimator]
    with ``estimate_wheel_radius``), the
    [`WheelRadiusCorrection`][twip.compensation.WheelRadiusCorrection] outermost, where
    the estimator's view comes in.

    Args:
        controller: The controller (wrapped by a
            [`LatencyCompensator`][twip.compensation.LatencyCompensator] already,
            when the loop compensates a delay).
        params: The controller's (nominal) parameters (its wheel radius is R_0).
        observer: Whether to add the disturbance observer.
        inertia_correction: The observer's mass-matrix corrections.
        delay: The known delay of the observer in [s] (actuation delay + latency); None:
            the delay ``controller`` compensates when it is a
            [`LatencyCompensator`][twip.compensation.LatencyCompensator],
            else 0.
        sensing: The loop's sensing, or None.
        tuning: The observer's time constant and bounds, a
            [`Tuning`][twip.tuning.Tuning]; None: the one of ``params``
            ([`default_tuning`][twip.tuning.default_tuning]).
    """
    if delay is None:
        delay = (controller.measurement_latency + controller.actuation_delay
                 if isinstance(controller, LatencyCompensator) else 0.0)
    wrapped = controller
    if observer:
        tuning = tuning if tuning is not None else default_tuning(params)
        wrapped = DisturbanceObserver(controller, params, inertia_correction=inertia_correction,
                                      delay=delay, **tuning.observer_settings())
    if getattr(sensing, "radius_estimator", None) is not None:
        wrapped = WheelRadiusCorrection(wrapped, params.wheel_radius, sensing)
    return wrapped
