r"""The MuJoCo plants' external forces of one substep, compiled: pushes and rolling resistance.

Before every MuJoCo substep the plant writes two kinds of wrench into
``data.xfrc_applied`` (world axes; force in [N], torque in [N·m] about the body's CoM):

* **pushes** on the robot's body: each push row ``[force, point]`` of
  [`twip.model.push_array`][twip.model.push_array] has its force in the heading frame (forward,
  left, up:
  it turns with the yaw, not with the pitch) and its point in the push frame of the
  body, whose origin is fixed in the body. The wrench at the body's CoM is
  $(F, (p - c)\times F)$;
* **rolling resistance** on each wheel touching the floor: the couple $-R F_j$
  about the axle ([`twip.plants.mujoco.ground`][twip.plants.mujoco.ground]), evaluated at the
  velocities
  ``lead`` seconds ahead.

One call of [`substep_wrenches`][twip.plants.mujoco.forces.substep_wrenches] does both from MuJoCo's
arrays in place, and
[`step_with_wrenches`][twip.plants.mujoco.forces.step_with_wrenches] loops over the substeps of an
interval in compiled code,
calling MuJoCo's C ``mj_step`` itself ([`c_mj_step`][twip.plants.mujoco.forces.c_mj_step]): the
plant's Python work is
then one call per interval of a step, not two per substep. The plant-specific
geometry travels in two small arrays: ``ids`` (`ID_BODY`, ...) and ``geometry``
(`G_PLANE`, ...).
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip._jit import ENABLED, jit

FloatArray = NDArray[np.float64]

#: Indices into ``ids`` (int64): the body, the wheel bodies [right, left], the hinges'
#: DoF addresses [right, left], and whether rolling resistance is on (1) or off (0).
ID_BODY, ID_WHEEL_R, ID_WHEEL_L, ID_DOF_R, ID_DOF_L, ID_ROLLING = range(6)
#: Length of ``ids``.
ID_SIZE: int = 6
#: Slices of ``geometry`` (float64): P, the floor's axes as world columns (9, row-major);
#: F, the push frame's axes in the body frame (9, row-major; identity on twip's model);
#: o, the push frame's origin in the body frame in [m] (3); then the wheel radius R in
#: [m], c_v in [N·s/m], the Coulomb part in [N] and v_ε in [m/s] of the rolling law.
G_PLANE, G_FRAME, G_ORIGIN = slice(0, 9), slice(9, 18), slice(18, 21)
G_RADIUS, G_VISCOUS, G_COULOMB, G_SPEED = 21, 22, 23, 24
#: Length of ``geometry``.
GEOMETRY_SIZE: int = 25


def build_geometry(plane: FloatArray, frame: FloatArray, origin: FloatArray, radius: float,
                   viscous: float, coulomb: float, speed: float) -> FloatArray:
    """Return the (25,) ``geometry`` array of the kernels (see the module docstring).

    Args:
        plane: P (3, 3), the floor's axes (uphill, left, normal) as world columns.
        frame: F (3, 3), the push frame's axes as columns in the body frame.
        origin: o (3,), the push frame's origin in the body frame in [m].
        radius: Wheel radius R in [m].
        viscous: Viscous rolling-resistance coefficient c_v in [N·s/m].
        coulomb: Coulomb part of the rolling resistance in [N].
        speed: Transition speed v_ε in [m/s] (> 0).
    """
    geometry = np.zeros(GEOMETRY_SIZE)
    geometry[G_PLANE] = np.asarray(plane, dtype=np.float64).reshape(-1)
    geometry[G_FRAME] = np.asarray(frame, dtype=np.float64).reshape(-1)
    geometry[G_ORIGIN] = origin
    geometry[G_RADIUS], geometry[G_VISCOUS] = radius, viscous
    geometry[G_COULOMB], geometry[G_SPEED] = coulomb, speed
    return geometry


@jit
def _mat3(flat, offset):
    """The 3×3 matrix stored row-major in ``flat[offset:offset + 9]``."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = flat[offset + 3 * i + j]
    return out


@jit
def _times(A, B):
    """A B of two 3×3 matrices, by loops (no BLAS call on such small arrays)."""
    out = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            for k in range(3):
                out[i, j] += A[i, k] * B[k, j]
    return out


@jit
def _apply(A, x):
    """A x of a 3×3 matrix and a 3-vector, by loops."""
    out = np.zeros(3)
    for i in range(3):
        for k in range(3):
            out[i] += A[i, k] * x[k]
    return out


@jit
def push_wrench(xfrc, xmat, xpos, xipos, geometry, ids, rows):
    """Set the body's row of ``xfrc`` (nbody, 6) to the wrench of the push ``rows`` (k, 6).

    ``xmat``, ``xpos``, ``xipos`` are MuJoCo's (nbody, 9), (nbody, 3), (nbody, 3)
    arrays. The heading is the yaw of the push frame's y axis (the axle) in the floor's
    frame: ψ = atan2(−a_x, a_y).
    """
    body = ids[ID_BODY]
    for i in range(6):
        xfrc[body, i] = 0.0
    if rows.shape[0] == 0:
        return
    rotation = _mat3(xmat[body], 0)
    plane = _mat3(geometry, G_PLANE.start)
    frame = _times(rotation, _mat3(geometry, G_FRAME.start))
    axle = _apply(plane.T, frame[:, 1])
    psi = np.arctan2(-axle[0], axle[1])
    c, s = np.cos(psi), np.sin(psi)
    yaw = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    heading = _times(plane, yaw)
    offset = _apply(rotation, geometry[G_ORIGIN])
    arm = np.empty(3)
    for k in range(rows.shape[0]):
        force = _apply(heading, rows[k, 0:3])
        point = _apply(frame, rows[k, 3:6])
        for i in range(3):  # element by element: no broadcasting to compile
            arm[i] = (xpos[body, i] + offset[i]) + point[i] - xipos[body, i]
        xfrc[body, 0] += force[0]
        xfrc[body, 1] += force[1]
        xfrc[body, 2] += force[2]
        xfrc[body, 3] += arm[1] * force[2] - arm[2] * force[1]
        xfrc[body, 4] += arm[2] * force[0] - arm[0] * force[2]
        xfrc[body, 5] += arm[0] * force[1] - arm[1] * force[0]


@jit
def rolling_forces(xmat, qvel, qacc, geometry, ids, lead):
    """Return ``[F_r, F_l]`` in [N], the rolling law at the velocities ``qvel + lead·qacc``.

    The wheel's rolling speed is R times its angular rate about the axle: the body's
    rate about its y axis (the free joint's local angular velocity in ``qvel[3:6]``)
    plus the hinge's rate.
    """
    body = ids[ID_BODY]
    rotation = _mat3(xmat[body], 0)
    axle = rotation[:, 1]
    rates = np.empty(3)
    for i in range(3):
        rates[i] = qvel[3 + i] + lead * qacc[3 + i]
    omega = _apply(rotation, rates)
    body_rate = axle[0] * omega[0] + axle[1] * omega[1] + axle[2] * omega[2]
    radius, viscous = geometry[G_RADIUS], geometry[G_VISCOUS]
    coulomb, speed = geometry[G_COULOMB], geometry[G_SPEED]
    out = np.empty(2)
    for j in range(2):
        dof = ids[ID_DOF_R + j]
        v = radius * (body_rate + (qvel[dof] + lead * qacc[dof]))
        out[j] = viscous * v + coulomb * np.tanh(v / speed)
    return out


@jit
def rolling_couples(xfrc, xmat, qvel, qacc, geometry, ids, in_contact, lead):
    """Set the wheels' rows of ``xfrc`` to the rolling-resistance couples −R F_j about the axle.

    Zero for a wheel with ``in_contact[j] == 0``. ``lead`` in [s] as in
    [`rolling_forces`][twip.plants.mujoco.forces.rolling_forces].
    """
    forces = rolling_forces(xmat, qvel, qacc, geometry, ids, lead)
    axle = _mat3(xmat[ids[ID_BODY]], 0)[:, 1]
    radius = geometry[G_RADIUS]
    for j in range(2):
        wheel = ids[ID_WHEEL_R + j]
        for i in range(6):
            xfrc[wheel, i] = 0.0
        if in_contact[j] != 0.0:
            for i in range(3):
                xfrc[wheel, 3 + i] = -radius * forces[j] * axle[i]


@jit
def substep_wrenches(xfrc, xmat, xpos, xipos, qvel, qacc, geometry, ids, rows, in_contact,
                     lead):
    """Set every external wrench of a substep: the pushes, then the rolling couples."""
    push_wrench(xfrc, xmat, xpos, xipos, geometry, ids, rows)
    if ids[ID_ROLLING] != 0:
        rolling_couples(xfrc, xmat, qvel, qacc, geometry, ids, in_contact, lead)


@jit
def floor_contacts(pairs, floor, contact_r, contact_l):
    """Return ``[right, left]``: 1.0 where the wheel's geom touches the floor, else 0.0.

    ``pairs`` is MuJoCo's ``data.contact.geom`` (ncon, 2) of geom ids.
    """
    out = np.zeros(2)
    for i in range(pairs.shape[0]):
        a, b = pairs[i, 0], pairs[i, 1]
        if a != floor and b != floor:
            continue
        if a == contact_r or b == contact_r:
            out[0] = 1.0
        if a == contact_l or b == contact_l:
            out[1] = 1.0
    return out


@jit
def step_with_wrenches(mj_step, model, data, count, xfrc, xmat, xpos, xipos, qvel, qacc,
                       geometry, ids, rows, in_contact, lead):
    """Run ``count`` MuJoCo substeps, setting the wrenches before each: the compiled loop.

    ``mj_step`` is MuJoCo's C function (see [`c_mj_step`][twip.plants.mujoco.forces.c_mj_step]),
    ``model`` and ``data``
    the addresses of the ``MjModel`` and ``MjData`` whose arrays the others are; the
    rest as [`substep_wrenches`][twip.plants.mujoco.forces.substep_wrenches].
    """
    for _ in range(count):
        substep_wrenches(xfrc, xmat, xpos, xipos, qvel, qacc, geometry, ids, rows, in_contact,
                         lead)
        mj_step(model, data)


_C_MJ_STEP: list[Any] = []


def c_mj_step() -> Any:
    """Return MuJoCo's C ``mj_step(const mjModel*, mjData*)`` as a ctypes function, or None.

    It is the library the ``mujoco`` package loaded (the file beside its bindings), so
    that the compiled loop [`step_with_wrenches`][twip.plants.mujoco.forces.step_with_wrenches]
    steps the very model and data the
    bindings hold. None when that library cannot be found or loaded (the plant then
    loops over ``mujoco.mj_step`` in Python) or with ``TWIP_NO_NUMBA``.
    """
    if not _C_MJ_STEP:
        function = None
        if ENABLED:
            import mujoco

            folder = Path(mujoco.__file__).parent
            candidates = sorted([*folder.glob("libmujoco.so*"), *folder.glob("libmujoco*.dylib"),
                                 *folder.glob("mujoco.dll")])
            for candidate in candidates:
                try:
                    function = ctypes.CDLL(str(candidate)).mj_step
                except (OSError, AttributeError):
                    continue
                function.argtypes = [ctypes.c_size_t, ctypes.c_size_t]  # the two pointers
                function.restype = None
                break
        _C_MJ_STEP.append(function)
    return _C_MJ_STEP[0]
