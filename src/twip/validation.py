"""Checks of array and number arguments shared by the plants and the controllers."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twip.exceptions import ParameterError, ShapeError
from twip.references import check_body_reference

FloatArray = NDArray[np.float64]

#: Size of the plant state a controller observes: ``[x, y, ψ, φ, θ_r, θ_l, φ̇, θ̇_r, θ̇_l]``
#: (see [`twip.model.State`][twip.model.State]).
OBSERVED_STATE_SIZE: int = 9
#: Largest magnitude of a finite state or reference entry a controller accepts, in SI
#: units ([m], [rad], [m/s], [rad/s]): 1e9 rad of wheel angle is 1e8 m on a 0.1 m
#: wheel. Beyond about 1e150 the whole-body MPC's squares overflow.
MAX_STATE_MAGNITUDE: float = 1.0e9


def as_time(value: object, name: str, *, duration: bool = False) -> float:
    """Return a time or a duration in [s] as a float, or raise ParameterError.

    Args:
        value: The argument: a finite real number (a duration also > 0).
        name: Its name in the message (e.g. ``"time"``, ``"duration"``).
        duration: Require a duration > 0 s rather than any finite time.

    Raises:
        ParameterError: Naming ``name``, the value and what is accepted.
    """
    expected = "a step duration > 0 s (finite)" if duration else "a finite time in [s]"
    if type(value) is float:  # the common case, checked without a numpy call
        number = value
    elif (isinstance(value, (bool, str, bytes)) or not isinstance(value, (int, float, np.number))
            or np.iscomplexobj(value)):
        raise ParameterError(name, value, expected)
    else:
        number = float(value)  # type: ignore[arg-type]
    if not math.isfinite(number) or (duration and not number > 0.0):
        raise ParameterError(name, value, expected)
    return number


def check_magnitude(value: ArrayLike, name: str, limit: float = MAX_STATE_MAGNITUDE) -> None:
    """Raise ShapeError if a finite entry of ``value`` exceeds ``limit`` in magnitude.

    A value holding NaN or inf is left to the caller (a controller may hold its last
    plan on it); a value that is not an array of numbers is left to the shape checks.

    Args:
        value: An array argument (a state, a reference).
        name: Its name in the message.
        limit: The largest magnitude accepted, in the argument's SI units.

    Raises:
        ShapeError: Naming the argument, its largest entry and the limit.
    """
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return
    flat = array.ravel()
    squares = float(flat.dot(flat))  # one dot product a call: it runs each tick
    if squares <= limit * limit:  # every |entry| <= sqrt(squares) <= limit
        return
    # a NaN or inf maximum means a non-finite entry: the caller handles it before any
    # arithmetic
    largest = float(np.abs(flat).max())
    if limit < largest < math.inf:
        raise ShapeError(
            f"{name} holds {largest:g} in magnitude; expected finite entries of at most "
            f"{limit:g} (SI units: m, rad, m/s, rad/s)"
        )


def as_vector(value: ArrayLike, size: int, name: str, *, finite: bool = True) -> FloatArray:
    """Return ``value`` as a float array of shape (size,), or raise `ShapeError`.

    Args:
        value: The argument.
        size: Its expected length.
        name: Its name in the error message.
        finite: Also reject NaN and inf.
    """
    if isinstance(value, np.ndarray) and value.dtype == np.float64 and value.shape == (size,):
        if finite and not np.isfinite(value.sum()):  # NaN or inf anywhere: name it below
            raise ShapeError(f"{name} = {value} holds NaN or inf; expected finite values")
        return value  # the per-tick case: already a real vector of the right shape
    if np.iscomplexobj(value):  # np.asarray(..., float64) would drop the imaginary part
        raise ShapeError(f"{name} = {value!r} is complex; expected real numbers")
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ShapeError(f"{name} = {value!r} is not an array of numbers") from None
    if array.shape != (size,):
        raise ShapeError(f"{name} of shape {array.shape} does not match expected shape ({size},)")
    if finite and not np.all(np.isfinite(array)):
        raise ShapeError(f"{name} = {array} holds NaN or inf; expected finite values")
    return array


def plant_step_inputs(tau: ArrayLike, duration: object, max_torque: float | None
                      ) -> tuple[FloatArray, float]:
    """Validate a plant step's torques and duration; clip the torques when asked.

    The one check of every plant's ``step(tau, duration, pushes)``.

    Args:
        tau: Motor torques ``[τ_r, τ_l]`` in [N·m] (right wheel first).
        duration: The step's length in [s], finite and > 0.
        max_torque: Clip the torques to ±``max_torque`` in [N·m] (a saturating plant);
            None: keep them.

    Returns:
        The torques as a (2,) float array and the duration as a float.

    Raises:
        ShapeError: If ``tau`` is not two finite numbers.
        ParameterError: If ``duration`` is not a finite number > 0.
    """
    try:
        torque = np.array(tau, dtype=np.float64)
    except (TypeError, ValueError):
        raise ShapeError(f"torques {tau!r}: expected 2 numbers [tau_r, tau_l] in N·m") from None
    if torque.shape != (2,) or not (math.isfinite(torque[0]) and math.isfinite(torque[1])):
        raise ShapeError(f"torques {torque!r}: expected 2 finite numbers [tau_r, tau_l] in N·m")
    seconds = as_time(duration, "duration", duration=True)
    if max_torque is not None and not (-max_torque <= torque[0] <= max_torque
                                       and -max_torque <= torque[1] <= max_torque):
        torque = np.minimum(np.maximum(torque, -max_torque), max_torque)  # else unchanged
    return torque, seconds


def controller_inputs(q: ArrayLike, dq: ArrayLike, x_ref: ArrayLike, yaw: float | None,
                      horizon: int) -> tuple[FloatArray, FloatArray, FloatArray, float | None]:
    """Validate a controller step's ``q`` (3,), ``dq`` (3,), ``x_ref`` (N, 8) and ``yaw``."""
    q = as_vector(q, 3, "q = [phi, theta_r, theta_l]")
    dq = as_vector(dq, 3, "dq = [dphi, dtheta_r, dtheta_l]")
    x_ref = check_body_reference(x_ref, horizon)
    yaw = as_yaw(yaw)
    if yaw is not None and not math.isfinite(yaw):
        raise ShapeError(f"yaw = {yaw!r} is not finite")
    return q, dq, x_ref, yaw


def as_yaw(yaw: object) -> float | None:
    """Return the measured yaw ψ in [rad] as a float (None stays None), or raise ShapeError.

    NaN and inf pass (a controller may hold its last plan on them); a string, a complex
    number or an array is refused.
    """
    if yaw is None:
        return None
    if isinstance(yaw, (bool, str, bytes, complex)) or np.iscomplexobj(yaw):  # type: ignore[arg-type]
        raise ShapeError(f"yaw = {yaw!r} is not a real number; expected the yaw in [rad]")
    try:
        return float(yaw)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ShapeError(f"yaw = {yaw!r} is not a real number; expected the yaw in [rad]") from None


_OBSERVED_SHAPE = (OBSERVED_STATE_SIZE,)


def check_control_inputs(observation: Any, reference: Any) -> None:
    """Check the arguments of ``Controller.control(observation, reference)``.

    Args:
        observation: A [`twip.simulation.Observation`][twip.simulation.Observation]: its ``time`` in
            [s] must be
            a finite real number.
        reference: A reference generator: anything with ``body_reference(times, state)``
            ([`twip.references.CommandReference`][twip.references.CommandReference], a path
            follower, ...).

    Raises:
        ParameterError: If the reference has no ``body_reference`` or the time is not a
            finite real number.
        ShapeError: If ``observation.state`` is not of shape (9,).
    """
    state = getattr(observation, "state", None)
    time = getattr(observation, "time", None)
    if (isinstance(time, float) and math.isfinite(time) and type(state) is np.ndarray
            and state.shape == _OBSERVED_SHAPE and callable(getattr(reference, "body_reference",
                                                                     None))):
        return  # the common case, a plant's own observation: nothing more to check
    if not callable(getattr(reference, "body_reference", None)):
        raise ParameterError(
            "reference", reference,
            "a reference generator with body_reference(times, state), e.g. "
            "twip.references.CommandReference.for_robot(params)",
        )
    time = getattr(observation, "time", None)
    if (isinstance(time, (bool, str, bytes)) or not isinstance(time, (int, float, np.number))
            or np.iscomplexobj(time) or not math.isfinite(float(time))):
        raise ParameterError("observation.time", time, "a finite time in [s]")
    state = getattr(observation, "state", None)
    shape = None if state is None else np.shape(state)
    if shape != (OBSERVED_STATE_SIZE,):
        raise ShapeError(
            f"observation.state of shape {shape} does not match the plant state's shape "
            f"({OBSERVED_STATE_SIZE},): [x, y, psi, phi, theta_r, theta_l, dphi, dtheta_r, "
            "dtheta_l]"
        )
