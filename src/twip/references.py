r"""Commands turned into the body reference over the MPC horizon.

The body reference is the paper's body state (3),
``[s_b, z_b, ψ, φ, ṡ_b, ż_b, ψ̇, φ̇]``, sampled at the horizon's times. Commands are
piecewise-linear :class:`Profile` s of time (a step is two knots at the same time), so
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


class ReferenceGenerator(Protocol):
    """Gives the body reference at future times; may use the current observation."""

    def body_reference(self, times: FloatArray, state: FloatArray) -> FloatArray:
        """Return the (len(times), 8) body reference at ``times`` in [s].

        Args:
            times: Sample times in [s]; ``times[0]`` is now.
            state: The plant's full state (9,), for generators with feedback.
        """
        ...


@dataclass(frozen=True)
class CommandReference:
    """Body reference from a forward-velocity and a yaw-rate command.

    The position reference is the integral of the velocity command and the yaw
    reference the integral of the yaw-rate command (plus ``initial_yaw``), so that the
    MPC's position and yaw weights act as integral action on the commands. The pitch
    column is left at zero: the controller replaces it by eq. (19).

    Attributes:
        forward_velocity: Forward velocity command ṡ_b^ref in [m/s].
        yaw_rate: Yaw-rate command ψ̇^ref in [rad/s].
        initial_yaw: Yaw reference at t = 0 in [rad].
        com_height: Body CoM height reference z_b^ref in [m] (the axle-to-CoM distance).
    """

    forward_velocity: Profile = Profile()
    yaw_rate: Profile = Profile()
    initial_yaw: float = 0.0
    com_height: float = 0.5

    def body_reference(self, times: FloatArray, state: FloatArray) -> FloatArray:
        """Return the (len(times), 8) body reference at ``times`` in [s]."""
        del state
        times = np.asarray(times, dtype=np.float64)
        out = np.zeros((len(times), len(Body)))
        out[:, Body.DS], out[:, Body.S] = self.forward_velocity.value_and_integral(times)
        out[:, Body.Z] = self.com_height
        out[:, Body.DPSI], yaw = self.yaw_rate.value_and_integral(times)
        out[:, Body.PSI] = self.initial_yaw + yaw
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
    """Return ``x_ref`` as a finite (N, 8) array or raise :class:`ShapeError`."""
    array = np.asarray(x_ref, dtype=np.float64)
    if array.shape != (horizon, len(Body)):
        raise ShapeError(
            f"body reference of shape {array.shape} does not match (N, 8) = ({horizon}, 8): "
            "rows k = 1..N of [s_b, z_b, psi, phi, ds_b, dz_b, dpsi, dphi]"
        )
    if not np.all(np.isfinite(array)):
        raise ShapeError("body reference holds NaN or inf")
    return array
