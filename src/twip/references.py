r"""Commands turned into the body reference over the MPC horizon.

The body reference is the paper's body state (3),
``[s_b, z_b, ψ, φ, ṡ_b, ż_b, ψ̇, φ̇]``, sampled at the horizon's times. Commands are
piecewise-linear [`Profile`][twip.references.Profile] s of time (a step is two knots at the same
time), so
that a scenario is plain data and the integrals (position along the path from the
forward velocity, yaw from the yaw rate) are exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from itertools import pairwise
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twip._jit import announce_compilation, jit
from twip.exceptions import ParameterError, ShapeError

FloatArray = NDArray[np.float64]


class Body(IntEnum):
    """Indices of the body state x_b of eq. (3)."""

    S = 0  #: straight-line position of the body CoM s_b [m]
    Z = 1  #: CoM height z_b [m]
    PSI = 2  #: yaw ψ [rad]
    PHI = 3  #: pitch φ [rad]
    DS = 4  #: ṡ_b [m/s]
    DZ = 5  #: ż_b [m/s]
    DPSI = 6  #: ψ̇ [rad/s]
    DPHI = 7  #: φ̇ [rad/s]


#: Length of the body state.
BODY_STATE_SIZE: int = len(Body)


@dataclass(frozen=True)
class Profile:
    """A piecewise-linear function of time, constant before the first and after the last knot.

    A step is written as two knots at the same time: ``times=(0, 2, 2)`` with
    ``values=(0, 0, 0.45)`` is 0 until 2 s, then 0.45.

    Attributes:
        times: Knot times in [s], non-decreasing.
        values: Values at the knots (units of the quantity, e.g. [m/s]).
    """

    times: tuple[float, ...] = (0.0,)
    values: tuple[float, ...] = (0.0,)

    def __post_init__(self) -> None:
        try:
            t = tuple(float(v) for v in self.times)
            y = tuple(float(v) for v in self.values)
        except (TypeError, ValueError):
            raise ParameterError(
                "Profile", (self.times, self.values), "sequences of numbers"
            ) from None
        if len(t) == 0 or len(t) != len(y):
            raise ParameterError(
                "Profile.times", self.times,
                f"as many knot times as values ({len(y)}), at least one",
            )
        if any(b < a for a, b in pairwise(t)):
            raise ParameterError("Profile.times", self.times, "non-decreasing knot times")
        if not all(math.isfinite(v) for v in t + y):
            raise ParameterError("Profile", (self.times, self.values), "finite numbers")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "values", y)
        # cumulative integral at the knots (trapezoids are exact for linear pieces), and
        # the slope of the piece that starts at each knot (0 after the last one and on
        # the zero-length pieces of steps)
        tt, yy = np.array(t), np.array(y)
        areas = 0.5 * (yy[1:] + yy[:-1]) * np.diff(tt)
        spans = np.diff(tt)
        slopes = np.zeros(len(tt))
        slopes[:-1] = np.divide(np.diff(yy), spans, out=np.zeros(len(spans)), where=spans > 0)
        object.__setattr__(self, "_t", tt)
        object.__setattr__(self, "_y", yy)
        object.__setattr__(self, "_slope", slopes)
        object.__setattr__(self, "_cum", np.concatenate([[0.0], np.cumsum(areas)]) + yy[0] * tt[0])
        # the same four arrays as one (4, knots) table, for the compiled evaluation
        object.__setattr__(self, "_table", np.ascontiguousarray(
            np.vstack([tt, yy, slopes, self._cum])))  # type: ignore[attr-defined]

    @classmethod
    def constant(cls, value: float) -> Profile:
        """Return a profile that is ``value`` at all times."""
        return cls((0.0,), (float(value),))

    def _locate(self, t: ArrayLike) -> tuple[FloatArray, NDArray[np.intp], FloatArray]:
        """Return (t, index of the last knot <= t (0 before the first), time since it)."""
        t = np.asarray(t, dtype=np.float64)
        tt = self._t  # type: ignore[attr-defined]
        index = np.maximum(np.searchsorted(tt, t, side="right") - 1, 0)
        return t, index, np.maximum(t - tt[index], 0.0)

    def __call__(self, t: ArrayLike) -> FloatArray:
        """Evaluate at times ``t`` in [s] (right-continuous at steps)."""
        _, index, since = self._locate(t)
        return self._y[index] + self._slope[index] * since  # type: ignore[attr-defined]

    def integral(self, t: ArrayLike) -> FloatArray:
        """Return the exact integral of the profile from 0 to ``t`` in [s] (units·s)."""
        return self.value_and_integral(t)[1]

    def value_and_integral(self, t: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Return the profile and its integral from 0 at times ``t`` in [s], in one pass."""
        t, index, since = self._locate(t)
        y, slope, cum = self._y[index], self._slope[index], self._cum[index]  # type: ignore[attr-defined]
        value = y + slope * since
        inside = cum + 0.5 * (y + value) * since
        before = self._y[0] * t  # type: ignore[attr-defined]
        integral = np.where(t < self._t[0], before, inside)  # type: ignore[attr-defined]
        return np.asarray(value, dtype=np.float64), np.asarray(integral, dtype=np.float64)

    @property
    def change_times(self) -> tuple[float, ...]:
        """Knot times where the profile's value or slope changes, in [s]."""
        return tuple(sorted(set(self.times)))


class RobotScales(Protocol):
    """What a reference needs of the robot: [`RobotParams`][twip.params.RobotParams] has it."""

    @property
    def axle_to_com(self) -> float:
        """L, the axle-to-CoM distance, in [m]."""
        ...

    @property
    def wheel_radius(self) -> float:
        """R, the wheel radius, in [m]."""
        ...


class ReferenceGenerator(Protocol):
    """Gives the body reference at future times; may use the current observation."""

    def body_reference(self, times: FloatArray, state: FloatArray) -> FloatArray:
        """Return the (len(times), 8) body reference at ``times`` in [s].

        Args:
            times: Sample times in [s]; ``times[0]`` is now.
            state: The plant's full state (9,), for generators with feedback.
        """
        ...


#: How a command reference gives positions
#: ([`CommandReference.position_reference`][twip.references.CommandReference]).
POSITION_REFERENCES: tuple[str, ...] = ("relative", "absolute")
#: Indices of φ, θ_r, θ_l in the plant's full state (as [`twip.model.State`][twip.model.State],
#: which
#: this module cannot import: twip.model depends on it through twip.validation).
_STATE_PHI, _STATE_THETA_R, _STATE_THETA_L = 3, 4, 5


def measured_body_position(state: FloatArray, wheel_radius: float, com_height: float) -> float:
    r"""Return the body CoM position (4c) $s_b = \tfrac R2(\theta_r+\theta_l) + L\sin\phi$.

    Args:
        state: The plant's full state (9,) ordered as [`twip.model.State`][twip.model.State].
        wheel_radius: R in [m].
        com_height: L, the axle-to-CoM distance, in [m].
    """
    return 0.5 * wheel_radius * (state[_STATE_THETA_R] + state[_STATE_THETA_L]) + (
        com_height * math.sin(state[_STATE_PHI]))


@dataclass(frozen=True)
class CommandReference:
    """Body reference from a forward-velocity and a yaw-rate command.

    The yaw reference is the integral of the yaw-rate command (plus ``initial_yaw``).
    The position reference depends on [`position_reference`][twip.references.CommandReference]:

    - ``"relative"`` (the default): ``s_ref[k] = s_b + ∫_{t_1}^{t_k} ṡ_ref dt``, the
      measured body position (4c) of the ``state`` argument plus the commanded
      increments from now; the position term of (18)–(19) then penalizes only the
      deviation from the commanded motion over the horizon (no position memory);
    - ``"absolute"``: ``s_ref[k] = ∫_0^{t_k} ṡ_ref dt``, the integral of the command
      since t = 0, so that the MPC's position weight acts as integral action (the
      robot returns to where it was pushed from).

    The pitch column is left at zero: the controller replaces it by eq. (19).

    The robot's scales come from its parameters: build it with
    [`for_robot`][twip.references.CommandReference.for_robot] (``CommandReference.for_robot(
    params, forward_velocity=...)``), or give both ``com_height`` and ``wheel_radius``.
    Nothing is assumed: a reference without either is refused (it used to default to
    the paper's robot: ``CommandReference(com_height=L)`` silently took R = 0.1 m, and
    on a robot with another wheel radius the relative position reference drifted).

    Attributes:
        forward_velocity: Forward velocity command ṡ_b^ref in [m/s].
        yaw_rate: Yaw-rate command ψ̇^ref in [rad/s].
        initial_yaw: Yaw reference at t = 0 in [rad].
        com_height: Body CoM height reference z_b^ref in [m] (the axle-to-CoM distance
            L, also used for s_b in the relative mode). Required.
        position_reference: ``"relative"`` or ``"absolute"`` (see above).
        wheel_radius: Wheel radius R in [m], for s_b in the relative mode. Required.

    Raises:
        ParameterError: If ``com_height`` or ``wheel_radius`` is missing or not a finite
            number > 0, or ``position_reference`` is unknown.

    Examples:
        >>> from twip import RobotParams
        >>> reference = CommandReference.for_robot(RobotParams(wheel_radius=0.08))
        >>> reference.wheel_radius
        0.08
    """

    forward_velocity: Profile = Profile()
    yaw_rate: Profile = Profile()
    initial_yaw: float = 0.0
    com_height: float | None = None
    position_reference: str = "relative"
    wheel_radius: float | None = None

    @classmethod
    def for_robot(cls, params: RobotScales, forward_velocity: Profile | None = None,
                  yaw_rate: Profile | None = None, *, initial_yaw: float = 0.0,
                  position_reference: str = "relative") -> CommandReference:
        """Return the command reference of the robot of ``params``.

        Args:
            params: The robot's parameters ([`RobotParams`][twip.params.RobotParams]):
                its ``axle_to_com`` L in [m] is the CoM height reference, its
                ``wheel_radius`` R in [m] gives the measured body position (4c).
            forward_velocity: Forward velocity command in [m/s] (default: 0).
            yaw_rate: Yaw-rate command in [rad/s] (default: 0).
            initial_yaw: Yaw reference at t = 0 in [rad].
            position_reference: ``"relative"`` or ``"absolute"``.
        """
        height = getattr(params, "axle_to_com", None)
        radius = getattr(params, "wheel_radius", None)
        if height is None or radius is None:
            raise ParameterError("params", params,
                                 "the robot's RobotParams (with axle_to_com and wheel_radius)")
        return cls(forward_velocity if forward_velocity is not None else Profile(),
                   yaw_rate if yaw_rate is not None else Profile(), initial_yaw,
                   com_height=height, position_reference=position_reference,
                   wheel_radius=radius)

    def __post_init__(self) -> None:
        if self.position_reference not in POSITION_REFERENCES:
            raise ParameterError("position_reference", self.position_reference,
                                 f"one of {', '.join(POSITION_REFERENCES)}")
        for name, meaning in (("com_height", "the robot's axle-to-CoM distance L in [m]"),
                              ("wheel_radius", "the robot's wheel radius R in [m]")):
            value = getattr(self, name)
            if value is None:
                raise ParameterError(
                    f"CommandReference.{name}", None,
                    f"{meaning}: build the reference with CommandReference.for_robot(params) "
                    "(no default robot is assumed; CommandReference(com_height=L) used to "
                    "take the paper's R = 0.1 m silently)")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    math.isfinite(value) and value > 0.0):
                raise ParameterError(f"CommandReference.{name}", value,
                                     f"{meaning}, a finite number > 0")
        for name in ("initial_yaw", "com_height", "wheel_radius"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    math.isfinite(value)):
                raise ParameterError(name, value, "a finite number")
            object.__setattr__(self, name, float(value))
        settings = np.array([self.initial_yaw, self.com_height, self.wheel_radius,
                             float(self.position_reference == "relative")])
        object.__setattr__(self, "_settings", settings)
        announce_compilation(fill_command_reference)

    def body_reference(self, times: FloatArray, state: FloatArray) -> FloatArray:
        """Return the (len(times), 8) body reference at ``times`` in [s].

        Args:
            times: Sample times in [s], ``times[0]`` now.
            state: The plant's full state (9,) (used by the relative mode).
        """
        if not (isinstance(times, np.ndarray) and times.dtype == np.float64
                and times.ndim == 1):
            times = np.atleast_1d(np.asarray(times, dtype=np.float64))
        if not (isinstance(state, np.ndarray) and state.dtype == np.float64):
            state = np.asarray(state, dtype=np.float64)
        out = np.empty((len(times), BODY_STATE_SIZE))
        fill_command_reference(out, times, self.forward_velocity._table,  # type: ignore[attr-defined]
                               self.yaw_rate._table, self._settings, state)  # type: ignore[attr-defined]
        return out


@jit
def _profile_at(table, t):
    """Return (value, integral from 0) of a profile table (see `Profile`) at ``t``."""
    knots = table.shape[1]
    index = 0  # the last knot <= t (0 before the first), as searchsorted(side="right") - 1
    while index + 1 < knots and table[0, index + 1] <= t:
        index += 1
    since = max(t - table[0, index], 0.0)
    y = table[1, index]
    value = y + table[2, index] * since
    if t < table[0, 0]:
        return value, table[1, 0] * t
    return value, table[3, index] + 0.5 * (y + value) * since


@jit
def fill_command_reference(out, times, velocity, yaw_rate, settings, state):
    """Write the body reference of `CommandReference` at ``times`` into ``out``.

    ``settings`` is ``[initial yaw, L, R, relative (0/1)]``; ``state`` the full state.
    Returns nothing: a compiled kernel that returns an array boxes it anew on each call
    (numba's unpickler, a few µs), which was most of this call's cost.
    """
    for k in range(times.shape[0]):
        v, s = _profile_at(velocity, times[k])
        w, yaw = _profile_at(yaw_rate, times[k])
        out[k, 0] = s
        out[k, 1] = settings[1]
        out[k, 2] = settings[0] + yaw
        out[k, 3] = 0.0
        out[k, 4] = v
        out[k, 5] = 0.0
        out[k, 6] = w
        out[k, 7] = 0.0
    if settings[3] > 0.5 and times.shape[0] > 0:
        # relative: s_b + the commanded increments from now
        s_b = 0.5 * settings[2] * (state[4] + state[5]) + settings[1] * np.sin(state[3])
        shift = s_b - out[0, 0]
        for k in range(times.shape[0]):
            out[k, 0] += shift


class RelativePositions:
    """Any reference generator with its position column made relative to the measurement.

    ``s_ref[k] ← s_ref[k] − s_ref[1] + s_b`` with s_b the measured body position (4c):
    the generator's increments from now, from where the body is.

    Args:
        generator: The reference generator to wrap.
        wheel_radius: R in [m].
        com_height: L, the axle-to-CoM distance, in [m].
    """

    def __init__(self, generator: ReferenceGenerator, wheel_radius: float,
                 com_height: float) -> None:
        self.generator = generator
        self.wheel_radius = float(wheel_radius)
        self.com_height = float(com_height)

    def __getattr__(self, name: str) -> object:
        return getattr(self.generator, name)

    def reset(self) -> None:
        """Reset the wrapped generator, if it has state."""
        reset = getattr(self.generator, "reset", None)
        if reset is not None:
            reset()

    def body_reference(self, times: FloatArray, state: FloatArray) -> FloatArray:
        """Return the wrapped generator's reference with relative positions."""
        out = self.generator.body_reference(times, state)
        shift = measured_body_position(state, self.wheel_radius, self.com_height) - out[0, 0]
        out[:, Body.S] += shift
        return out


def command_reference_horizon(
    forward_velocity: float,
    yaw_rate: float,
    horizon: int,
    sampling_period: float,
    *,
    position: float = 0.0,
    yaw: float = 0.0,
    com_height: float = 0.5,
) -> FloatArray:
    """Return an (N, 8) body reference for constant commands, ready for ``DMDMPC.step``.

    Args:
        forward_velocity: Forward velocity command in [m/s].
        yaw_rate: Yaw-rate command in [rad/s].
        horizon: Number of horizon states N (k = 1..N, k = 1 is now).
        sampling_period: MPC sampling period Δt in [s].
        position: Position reference s_b^ref at k = 1 in [m].
        yaw: Yaw reference at k = 1 in [rad].
        com_height: CoM height reference in [m].
    """
    if horizon < 2:
        raise ParameterError("horizon", horizon, "an integer >= 2")
    elapsed = sampling_period * np.arange(horizon)
    out = np.zeros((horizon, len(Body)))
    out[:, Body.S] = position + forward_velocity * elapsed
    out[:, Body.Z] = com_height
    out[:, Body.PSI] = yaw + yaw_rate * elapsed
    out[:, Body.DS] = forward_velocity
    out[:, Body.DPSI] = yaw_rate
    return out


def check_body_reference(x_ref: ArrayLike, horizon: int) -> FloatArray:
    """Return ``x_ref`` as a finite (N, 8) array or raise `ShapeError`."""
    array = np.asarray(x_ref, dtype=np.float64)
    if array.shape != (horizon, len(Body)):
        raise ShapeError(
            f"body reference of shape {array.shape} does not match (N, 8) = ({horizon}, 8): "
            "rows k = 1..N of [s_b, z_b, psi, phi, ds_b, dz_b, dpsi, dphi]"
        )
    if not np.all(np.isfinite(array)):
        raise ShapeError("body reference holds NaN or inf")
    return array
