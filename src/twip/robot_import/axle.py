r"""The wheels' common axle: how far a model's hinge axes are from one, and the fix.

A model file's two wheel hinges need not be exactly coaxial: a URDF rounded to the
millimetre may put one hinge 2 mm ahead of the other, or turn it by a fraction of a
degree. twip's models have one axle. [`align_axle`][twip.robot_import.axle.align_axle]
measures the angle between the two hinge axes and the offset between the two axis
lines (normal to their mean direction), then

* within [`AXLE_ANGLE_TOLERANCE`][twip.robot_import.axle.AXLE_ANGLE_TOLERANCE] (2°) and
  [`AXLE_OFFSET_TOLERANCE`][twip.robot_import.axle.AXLE_OFFSET_TOLERANCE] (5 mm): turns
  each wheel body about its centre onto the mean axis direction and moves it onto the
  common axle line through the two centres' midpoint (each moves by half the offset),
  so the import and the plant both see one axle; the import reports the sizes;
* beyond either: refuses with a [`RobotImportError`][twip.exceptions.RobotImportError]
  giving both sizes (camber, steering and a bent axle are not supported).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip.exceptions import RobotImportError
from twip.robot_import.conventions import AxleAlignment
from twip.robot_import.geometry import WheelBody, read_wheel
from twip.robot_import.loading import _mujoco, compile_spec, set_relative_pose

FloatArray = NDArray[np.float64]

#: Largest angle in [rad] between the two wheel hinge axes that is aligned (2°).
AXLE_ANGLE_TOLERANCE: float = math.radians(2.0)
#: Largest offset in [m] between the two hinge axis lines that is aligned (5 mm).
AXLE_OFFSET_TOLERANCE: float = 0.005
#: Below both of these (rad, m) the axes count as coaxial and nothing is moved.
COAXIAL_TOLERANCE: float = 1e-9


def _rotation_between(u: FloatArray, v: FloatArray) -> FloatArray:
    """Return the smallest rotation (3, 3) that turns unit ``u`` onto unit ``v`` (u·v > 0)."""
    k = np.cross(u, v)
    c = float(u @ v)
    skew = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + skew + skew @ skew / (1.0 + c)


def measure_axle(right: WheelBody, left: WheelBody, up: FloatArray
                 ) -> tuple[AxleAlignment, FloatArray]:
    """Return the skew of the two hinges and the mean axis direction (right to left).

    Args:
        right: The right wheel.
        left: The left wheel.
        up: The body frame's z axis (3,) in world coordinates.
    """
    a_r = right.axis
    a_l = left.axis * (1.0 if right.axis @ left.axis >= 0.0 else -1.0)
    angle = math.atan2(float(np.linalg.norm(np.cross(a_r, a_l))), float(a_r @ a_l))
    n = a_r + a_l
    n /= np.linalg.norm(n)
    d = left.centre - right.centre
    if d @ n < 0.0:
        n = -n
    offset = d - (d @ n) * n
    u = up - (up @ n) * n
    norm = float(np.linalg.norm(u))
    u = u / norm if norm > 1e-9 else np.zeros(3)
    f = np.cross(n, u)
    return AxleAlignment(angle=angle, offset=float(np.linalg.norm(offset)),
                         forward=float(offset @ f), up=float(offset @ u)), n


def align_axle(spec: Any, path: Path, raw_order: tuple[str, str], body: str) -> AxleAlignment:
    """Measure the wheel hinges' skew in ``spec`` and align them onto one axle in place.

    Args:
        spec: The locked model spec (changed in place when the axle is aligned).
        path: The model file (for messages).
        raw_order: The two wheel joint names in the file's order.
        body: Name of the body (its z axis is "up" and its y axis "left").

    Returns:
        The skew as measured before the correction, and whether it was corrected.

    Raises:
        RobotImportError: If the skew is beyond the tolerances (both sizes given).
    """
    mujoco = _mujoco()
    model = compile_spec(spec, path, "the locked model of")
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    rot = data.xmat[model.body(body).id].reshape(3, 3)
    first, second = (read_wheel(model, data, model.joint(w).id) for w in raw_order)
    side = float((second.centre - first.centre) @ rot[:, 1])
    right, left = (first, second) if side > 0 else (second, first)
    names = [model.joint(w.joint).name for w in (right, left)]
    alignment, n = measure_axle(right, left, rot[:, 2])
    if alignment.angle > AXLE_ANGLE_TOLERANCE or alignment.offset > AXLE_OFFSET_TOLERANCE:
        raise RobotImportError(
            f"{path.name}: the wheel axes of {names[0]!r} and {names[1]!r} are not coaxial: "
            f"{alignment.angle:.4g} rad ({math.degrees(alignment.angle):.3g} deg) between "
            f"them, the left axis {alignment.offset * 1000:.3g} mm off the right one "
            f"({alignment.forward * 1000:+.3g} mm forward, {alignment.up * 1000:+.3g} mm up); "
            f"at most {AXLE_ANGLE_TOLERANCE:.4g} rad ({math.degrees(AXLE_ANGLE_TOLERANCE):g} "
            f"deg) and {AXLE_OFFSET_TOLERANCE * 1000:g} mm are aligned (camber, steering or a "
            "bent axle is not supported): fix the model")
    if alignment.angle <= COAXIAL_TOLERANCE and alignment.offset <= COAXIAL_TOLERANCE:
        return alignment
    mid = 0.5 * (right.centre + left.centre)
    for wheel in (right, left):
        target = n if wheel.axis @ n >= 0.0 else -n
        turn = _rotation_between(wheel.axis, target)
        centre = mid + ((wheel.centre - mid) @ n) * n
        b = int(model.jnt_bodyid[wheel.joint])
        position = centre + turn @ (data.xpos[b] - wheel.centre)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, (turn @ data.xmat[b].reshape(3, 3)).reshape(-1))
        set_relative_pose(spec, model, data, b, position, quat, path,
                          "a wheel, aligned onto the common axle")
    compile_spec(spec, path, "the aligned model of")
    return AxleAlignment(alignment.angle, alignment.offset, alignment.forward, alignment.up,
                         corrected=True)
