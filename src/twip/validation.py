"""Checks of array arguments shared by the model and the controllers."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twip.exceptions import ShapeError
from twip.references import check_body_reference

FloatArray = NDArray[np.float64]


def as_vector(value: ArrayLike, size: int, name: str, *, finite: bool = True) -> FloatArray:
    """Return ``value`` as a float array of shape (size,), or raise :class:`ShapeError`.

    Args:
        value: The argument.
        size: Its expected length.
        name: Its name in the error message.
        finite: Also reject NaN and inf.
    """
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ShapeError(f"{name} = {value!r} is not an array of numbers") from None
    if array.shape != (size,):
        raise ShapeError(f"{name} of shape {array.shape} does not match expected shape ({size},)")
    if finite and not np.all(np.isfinite(array)):
        raise ShapeError(f"{name} = {array} holds NaN or inf; expected finite values")
    return array


def controller_inputs(q: ArrayLike, dq: ArrayLike, x_ref: ArrayLike, yaw: float | None,
                      horizon: int) -> tuple[FloatArray, FloatArray, FloatArray, float | None]:
    """Validate a controller step's ``q`` (3,), ``dq`` (3,), ``x_ref`` (N, 8) and ``yaw``."""
    q = as_vector(q, 3, "q = [phi, theta_r, theta_l]")
    dq = as_vector(dq, 3, "dq = [dphi, dtheta_r, dtheta_l]")
    x_ref = check_body_reference(x_ref, horizon)
    if yaw is not None:
        yaw = float(yaw)
        if not math.isfinite(yaw):
            raise ShapeError(f"yaw = {yaw!r} is not finite")
    return q, dq, x_ref, yaw
