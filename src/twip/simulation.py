"""Plants: what the controller acts on, behind one small protocol.

A [`Plant`][twip.simulation.Plant] is reset to a state, stepped over a control period with torques
held
constant (zero-order hold) and a list of pushes, and observed.
[`TWIPPlant`][twip.simulation.TWIPPlant] is
the built-in plant: the full-order model of [`twip.model`][twip.model] integrated by the
Dormand–Prince RK45 method (the paper's ode45), compiled by default (``solve_ivp``'s
RK45 and its other methods are selectable; the two RK45 agree to 1e-6), with every
push start and end on an integration boundary so that a 100 ms push lasts exactly
100 ms. Other plants (MuJoCo, a real robot) implement the same protocol.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import pairwise
from typing import Protocol, TypeVar, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from twip._jit import announce_compilation
from twip.disturbances import Push, breakpoints, push_rows
from twip.exceptions import ParameterError, ShapeError, TwipError
from twip.logged_step import (
    OBSERVED_APPLIED,
    OBSERVED_CONTACT,
    OBSERVED_GROUND,
    OBSERVED_SIZE,
    OBSERVED_SLIP,
    OBSERVED_STATE,
    logged_step,
)
from twip.model import (
    DQ_SLICE,
    PUSH_TABLE_WIDTH,
    Q_SLICE,
    STATE_SIZE,
    GroundForces,
    State,
    TWIPModel,
    advance_plant,
    ground_forces_of,
)
from twip.params import RobotParams
from twip.validation import as_time, plant_step_inputs

FloatArray = NDArray[np.float64]
_Record = TypeVar("_Record")


# the defaults of Observation's pairs, copied (np.full costs ten times a copy per tick)
_ZERO_PAIR: FloatArray = np.zeros(2)
_FLOAT64 = np.dtype(np.float64)
_UNKNOWN_PAIR: FloatArray = np.full(2, np.nan)
_STATE, _GROUND, _APPLIED = OBSERVED_STATE, OBSERVED_GROUND, OBSERVED_APPLIED


def wheel_contact(observation: object) -> tuple[bool, bool] | None:
    """Return whether each wheel ``(right, left)`` touches the ground, or None if unknown.

    From the observation's ``contact`` flags ([`Observation`][twip.simulation.Observation]:
    1.0 touching, 0.0 in the air): a wheel touches while its flag is above 0.5. None when
    the observation has no (2,) flags or one of them is not finite (a plant, or a sensing
    stage, that cannot tell).
    """
    contact = getattr(observation, "contact", None)
    if not (isinstance(contact, np.ndarray) and contact.shape == (2,)):
        return None
    right, left = float(contact[0]), float(contact[1])
    if not (math.isfinite(right) and math.isfinite(left)):
        return None
    return right > 0.5, left > 0.5


@dataclass(frozen=True)
class Observation:
    """What a plant reports after a step, in the paper's conventions.

    Attributes:
        time: Plant time in [s].
        state: Full state (9,) ordered as [`twip.model.State`][twip.model.State]: x, y in [m],
            ψ, φ, θ_r, θ_l in [rad], then φ̇, θ̇_r, θ̇_l in [rad/s].
        ground: Ground reaction forces at the end of the step, or None if unknown.
        slip: Slip speed of each wheel's contact ``[right, left]`` in [m/s]
            (zero on the ideal rolling model).
        applied_torque: Torques the plant actually applied (after saturation) in [N·m].
        contact: Whether each wheel ``[right, left]`` touches the ground: 1.0 touching,
            0.0 in the air, NaN unknown (a plant that cannot tell).
        body_velocity: ``[v, ψ̇]``: the axle midpoint's speed along the heading in [m/s]
            and the yaw rate in [rad/s], as the body moves, from a plant whose wheels can
            slip or leave the floor; None on a rolling plant, where both follow from the
            wheel rates (v = R(θ̇_r + θ̇_l)/2, ψ̇ = R(θ̇_r − θ̇_l)/W). The simulated IMU
            measures this motion ([`twip.sensors.SensorSuite`][twip.sensors.SensorSuite]).
    """

    time: float
    state: FloatArray
    ground: GroundForces | None = None
    slip: FloatArray = field(default_factory=lambda: _ZERO_PAIR.copy())
    applied_torque: FloatArray = field(default_factory=lambda: _ZERO_PAIR.copy())
    contact: FloatArray = field(default_factory=lambda: _UNKNOWN_PAIR.copy())
    body_velocity: FloatArray | None = None

    @property
    def q(self) -> FloatArray:
        """Generalized coordinates ``[φ, θ_r, θ_l]`` in [rad]."""
        return self.state[Q_SLICE]

    @property
    def dq(self) -> FloatArray:
        """Generalized velocities in [rad/s]."""
        return self.state[DQ_SLICE]

    @property
    def phi(self) -> float:
        """Pitch in [rad]; positive leans forward."""
        return float(self.state[State.PHI])

    @property
    def psi(self) -> float:
        """Yaw in [rad]; positive counter-clockwise seen from above."""
        return float(self.state[State.PSI])

    @property
    def position(self) -> FloatArray:
        """Axle-midpoint position ``[x, y]`` in [m]."""
        return self.state[[State.X, State.Y]]


@runtime_checkable
class Plant(Protocol):
    """The protocol every plant implements (built-in model, MuJoCo, a real robot)."""

    params: RobotParams

    @property
    def time(self) -> float:
        """Current plant time in [s]."""
        ...

    def reset(self, state: ArrayLike, time: float = 0.0) -> Observation:
        """Put the plant in ``state`` (9,) at ``time`` in [s] and observe it."""
        ...

    def step(self, tau: ArrayLike, duration: float, pushes: Sequence[Push] = ()) -> Observation:
        """Apply torques ``tau`` in [N·m] for ``duration`` in [s] under ``pushes``."""
        ...

    def observe(self) -> Observation:
        """Return the current observation without advancing time."""
        ...


def make_state(
    phi: float = 0.0,
    *,
    x: float = 0.0,
    y: float = 0.0,
    psi: float = 0.0,
    theta: tuple[float, float] = (0.0, 0.0),
    dphi: float = 0.0,
    dtheta: tuple[float, float] = (0.0, 0.0),
) -> FloatArray:
    """Return a full state (9,): pitch ``phi`` in [rad], positions in [m], rates in [rad/s]."""
    state = np.zeros(STATE_SIZE)
    state[State.X], state[State.Y], state[State.PSI] = x, y, psi
    state[State.PHI] = phi
    state[State.THETA_R], state[State.THETA_L] = theta
    state[State.DPHI] = dphi
    state[State.DTHETA_R], state[State.DTHETA_L] = dtheta
    return state


def check_state(state: ArrayLike) -> FloatArray:
    """Return ``state`` as a finite (9,) float array or raise `ShapeError`."""
    try:
        array = np.array(state, dtype=np.float64)
    except (TypeError, ValueError):
        raise ShapeError(f"plant state {state!r} is not an array of numbers") from None
    if array.shape != (STATE_SIZE,):
        raise ShapeError(
            f"plant state of shape {array.shape} does not match the state size ({STATE_SIZE},): "
            "[x, y, psi, phi, theta_r, theta_l, dphi, dtheta_r, dtheta_l]"
        )
    if not np.all(np.isfinite(array)):
        raise ShapeError(f"plant state {array} holds NaN or inf")
    return array


def _new_record(cls: type[_Record], **fields: object) -> _Record:
    """Return a dataclass record of ``fields`` (all of them) without its ``__init__``.

    For the plant's hot path: a frozen dataclass's ``__init__`` sets each field through
    ``object.__setattr__``, three times the cost of filling its ``__dict__`` at once.
    The caller passes every field, of the right type, already checked.
    """
    record = object.__new__(cls)
    record.__dict__.update(fields)
    return record


#: Integration methods the plant accepts: ``solve_ivp``'s, and ``"RK45-compiled"``, the
#: same Dormand–Prince 5(4) method and step control as ``RK45``, compiled (about ten
#: times faster; agrees with ``solve_ivp`` to the integration tolerance).
METHODS: tuple[str, ...] = ("RK45", "RK45-compiled", "DOP853", "RK23", "Radau", "BDF", "LSODA")


class IntegrationError(TwipError, RuntimeError):
    """The plant's ODE integration failed."""


class TWIPPlant:
    """The built-in plant: the full-order model integrated with ``solve_ivp``.

    Args:
        params: Robot parameters.
        method: ``"RK45-compiled"`` (the default): the Dormand–Prince RK45 of
            ``solve_ivp`` (the paper's ode45), compiled; or a ``solve_ivp`` method
            such as ``"RK45"`` (see [`METHODS`][twip.simulation.METHODS]). Both RK45 agree to 1e-6
            on every
            built-in scenario (tested).
        rtol: Relative tolerance of the integrator.
        atol: Absolute tolerance of the integrator.
        saturate: Clip torques to ``±params.max_torque`` as a real motor would.
        incline: Slope of the ground in [rad] (0: flat). The plane rises along its x
            axis; the state is then in the plane's coordinates (x, y in the plane, ψ
            from its x axis, φ from its normal; see [`twip.model`][twip.model]).
    """

    def __init__(
        self,
        params: RobotParams | None = None,
        *,
        method: str = "RK45-compiled",
        rtol: float = 1e-6,
        atol: float = 1e-8,
        saturate: bool = True,
        incline: float = 0.0,
    ) -> None:
        if method == "RK45-compiled":
            announce_compilation(logged_step)  # the closed loop's step, before it compiles
        self.params = params if params is not None else RobotParams()
        self.model = TWIPModel(self.params, incline=incline)
        for name, tolerance in (("rtol", rtol), ("atol", atol)):
            if (isinstance(tolerance, bool) or not isinstance(tolerance, (int, float))
                    or not 0.0 < tolerance < 1.0):
                raise ParameterError(name, tolerance, "one of the positive tolerances < 1")
        if method not in METHODS:
            raise ParameterError("method", method, f"one of {', '.join(METHODS)}")
        self.method = method
        self.rtol = rtol
        self.atol = atol
        self.saturate = saturate
        self._state = np.zeros(STATE_SIZE)
        self._time = 0.0
        self._ground: GroundForces | None = None
        self._applied = np.zeros(2)
        self._table_of: Sequence[Push] | None = None
        self._table = np.empty((0, PUSH_TABLE_WIDTH))
        self._announced = False
        # step_logged's own state and applied torques, written in place by its kernel
        self._logged_state: FloatArray | None = None
        self._logged_applied = np.zeros(2)
        self.reset(self._state)

    @property
    def time(self) -> float:
        """Current plant time in [s]."""
        return self._time

    def reset(self, state: ArrayLike, time: float = 0.0) -> Observation:
        """Put the plant in ``state`` (9,) at ``time`` in [s].

        Raises:
            ShapeError: If ``state`` is not 9 finite numbers.
            ParameterError: If ``time`` is not a finite real number.
        """
        time = as_time(time, "time")
        self._state = check_state(state)
        self._time = time
        self._step_size: float | None = None
        self._applied = np.zeros(2)
        self._ground = self.model.ground_forces(
            self._state[Q_SLICE], self._state[DQ_SLICE], self._applied,
            psi=float(self._state[State.PSI]),
        )
        return self.observe()

    def observe(self) -> Observation:
        """Return the current observation."""
        ground = self._ground
        # the rolling model keeps both wheels on the ground while the normal force is > 0
        if ground is None:
            contact = _UNKNOWN_PAIR.copy()
        else:
            n_r, n_l = ground.normal.tolist()
            contact = np.array((1.0 if n_r > 0.0 else 0.0, 1.0 if n_l > 0.0 else 0.0))
        return Observation(
            time=self._time,
            state=self._state.copy(),
            ground=ground,
            applied_torque=self._applied.copy(),
            contact=contact,
        )

    def step(self, tau: ArrayLike, duration: float, pushes: Sequence[Push] = ()) -> Observation:
        """Integrate over ``duration`` in [s] with torques ``tau`` in [N·m] held constant.

        Raises:
            ShapeError: If ``tau`` is not two finite numbers.
            ParameterError: If ``duration`` is not a finite number > 0.
            IntegrationError: If the integrator fails.
        """
        tau, duration = plant_step_inputs(tau, duration,
                                          self.params.max_torque if self.saturate else None)
        t0, t1 = self._time, self._time + duration
        if self.method == "RK45-compiled":  # one compiled call: the pieces and the ground forces
            if not self._announced:  # the closed loop's compiled path uses step_logged instead
                announce_compilation(advance_plant)
                self._announced = True
            state, step, ok, a, b, ground = advance_plant(
                self.model.constants, self._state, t0, t1, tau, self._push_table(pushes),
                self.rtol, self.atol, self._step_size or 0.0)
            return self._stepped(state, t1, tau, ground, step, ok, a, b)
        state = self._state
        edges = breakpoints(pushes, t0, t1)
        for a, b in pairwise(edges):
            rows = push_rows(pushes, 0.5 * (a + b))
            # start from the last accepted step size: saves solve_ivp's initial-step search
            first = min(self._step_size, b - a) if self._step_size else None
            result = solve_ivp(
                self.model.state_derivative,
                (a, b),
                state,
                method=self.method,
                rtol=self.rtol,
                atol=self.atol,
                args=(tau, rows),
                first_step=first,
            )
            if not result.success:
                raise IntegrationError(f"integration failed on [{a}, {b}] s: {result.message}")
            state = result.y[:, -1]
            if len(result.t) > 2:
                self._step_size = float(np.max(np.diff(result.t)))
        self._state = state
        self._time = t1
        self._applied = tau
        # ground forces at the end of the step, under the pushes acting from then on
        self._ground = self.model.ground_forces_of_rows(
            state[Q_SLICE], state[DQ_SLICE], tau, push_rows(pushes, t1), float(state[State.PSI])
        )
        return self.observe()

    def _stepped(self, state: FloatArray, t1: float, tau: FloatArray, ground: FloatArray,
                 step: float, ok: bool, a: float, b: float) -> Observation:
        """Take the result of a compiled step over [.., t1] and return the observation.

        Raises:
            IntegrationError: If the step failed (``ok`` False) on the piece [a, b] in [s].
        """
        if not ok:
            raise IntegrationError(f"integration failed on [{a}, {b}] s")
        self._step_size = float(step)
        self._state = state
        self._time = t1
        self._applied = tau
        self._ground = ground_forces_of(ground)
        return self.observe()

    def step_logged(self, tau: FloatArray, duration: float, pushes: Sequence[Push],
                    layout: NDArray[np.int64], row: FloatArray, next_row: FloatArray,
                    fall_pitch: float) -> tuple[Observation, int]:
        """`step` and the numbers of the closed loop's log rows in one compiled call.

        The closed loop's tick on this plant
        ([`twip.logged_step.logged_step`][twip.logged_step.logged_step]): the same state,
        ground forces and observation as `step`; besides, the commanded and the applied
        torques are written into ``row`` and the new observation's columns into
        ``next_row`` at the columns of ``layout``. Only for the compiled method
        (``"RK45-compiled"``).

        Args:
            tau: Commanded torques ``[τ_r, τ_l]`` in [N·m] (checked as by `step`).
            duration: The step's length in [s], finite and > 0 (checked by the caller,
                once).
            pushes: The pushes (a tuple: its table is cached).
            layout: Columns of [`LoggedColumns`][twip.logged_step.LoggedColumns] (int64).
            row: The tick's log row.
            next_row: The next tick's log row (NaN where nothing is written).
            fall_pitch: Pitch in [rad] beyond which the next row is flagged as a
                possible fall.

        Returns:
            The observation at the end of the step and the flags of
            [`logged_step`][twip.logged_step.logged_step].

        Raises:
            ShapeError: If ``tau`` is not two finite numbers.
            IntegrationError: If the integrator fails.
        """
        if not (tau.shape == (2,) and math.isfinite(tau[0]) and math.isfinite(tau[1])):
            plant_step_inputs(tau, duration, None)  # raises the plant's own error
        flags = tau.flags
        if not (tau.dtype is _FLOAT64 and flags.c_contiguous and flags.writeable):
            tau = np.array(tau, dtype=np.float64)  # the kernel's one compiled signature
        t0 = self._time
        t1 = t0 + duration
        state = self._state  # written in place on success: the plant's own array
        if state is not self._logged_state:
            state = self._logged_state = state.copy()
        observed = np.empty(OBSERVED_SIZE)  # the observation's arrays are views of it
        params = self.params
        step, ok, a, b, written = logged_step(
            self.model.constants, state, t0, t1, tau,
            params.max_torque if self.saturate else math.inf,
            self._table if pushes is self._table_of else self._push_table(pushes),
            self.rtol, self.atol, self._step_size or 0.0, params.wheel_radius,
            params.wheel_distance, fall_pitch, layout, row, next_row, observed,
            self._logged_applied)
        if not ok:
            raise IntegrationError(f"integration failed on [{a}, {b}] s")
        self._step_size = float(step)
        self._state = state
        self._time = t1
        self._applied = self._logged_applied
        # as `_stepped` and `observe`, without their copies: ``observed`` is this tick's
        forces = self._ground = _new_record(
            GroundForces, tangential=observed[_GROUND : _GROUND + 2],
            normal=observed[_GROUND + 2 : _GROUND + 4], lateral=float(observed[_GROUND + 4]))
        observation = _new_record(
            Observation, time=t1, state=observed[_STATE : _STATE + STATE_SIZE], ground=forces,
            slip=observed[OBSERVED_SLIP:], applied_torque=observed[_APPLIED : _APPLIED + 2],
            contact=observed[OBSERVED_CONTACT : OBSERVED_CONTACT + 2], body_velocity=None)
        return observation, int(written)

    def _push_table(self, pushes: Sequence[Push]) -> FloatArray:
        """Return ``pushes`` as the (n, 8) table of `twip.model.advance_plant`.

        Cached for a tuple (a [`twip.disturbances.PushSchedule`][twip.disturbances.PushSchedule],
        which the loop
        hands over every tick): its pushes cannot change.
        """
        if pushes is self._table_of:
            return self._table
        table = np.array([(p.start, p.end, *p.force, *p.point) for p in pushes],
                         dtype=np.float64).reshape(-1, PUSH_TABLE_WIDTH)
        if isinstance(pushes, tuple):
            self._table_of, self._table = pushes, table
        return table
