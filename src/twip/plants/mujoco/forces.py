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
#: DoF addresses [right, left], whether rolling resistance is on (1) or off (0), the
#: floor geom and the wheels' contact geoms [right, left] (whose floor contacts switch
#: a wheel's rolling couple on).
ID_BODY, ID_WHEEL_R, ID_WHEEL_L, ID_DOF_R, ID_DOF_L, ID_ROLLING, ID_FLOOR, ID_GEOM_R, ID_GEOM_L = (
    range(9))
#: Length of ``ids``.
ID_SIZE: int = 9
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


def _call_model_data_python(function: int, model: int, data: int) -> None:
    prototype = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)
    prototype(function)(ctypes.c_void_p(model), ctypes.c_void_p(data))


def _call_contact_force_python(function: int, model: int, data: int, index: int,
                               result: int) -> None:
    prototype = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int,
                                 ctypes.c_void_p)
    prototype(function)(ctypes.c_void_p(model), ctypes.c_void_p(data), int(index),
                        ctypes.c_void_p(result))


def _build_callers() -> tuple[Any, Any]:
    """Numba intrinsics: call ``void f(m, d)`` and ``void f(m, d, int, result)`` at an address."""
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic

    pointer = ir.IntType(8).as_pointer()

    @intrinsic
    def call_model_data(typingctx, function, model, data):  # type: ignore[no-untyped-def]
        signature = types.void(types.int64, types.int64, types.int64)

        def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
            prototype = ir.FunctionType(ir.VoidType(), [pointer, pointer])
            target = builder.inttoptr(args[0], prototype.as_pointer())
            builder.call(target, [builder.inttoptr(value, pointer) for value in args[1:]])
            return context.get_dummy_value()

        return signature, codegen

    @intrinsic
    def call_contact_force(typingctx, function, model, data, index,  # type: ignore[no-untyped-def]
                           result):
        signature = types.void(types.int64, types.int64, types.int64, types.int64, types.int64)

        def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
            prototype = ir.FunctionType(ir.VoidType(),
                                        [pointer, pointer, ir.IntType(32), pointer])
            target = builder.inttoptr(args[0], prototype.as_pointer())
            builder.call(target, [builder.inttoptr(args[1], pointer),
                                  builder.inttoptr(args[2], pointer),
                                  builder.trunc(args[3], ir.IntType(32)),
                                  builder.inttoptr(args[4], pointer)])
            return context.get_dummy_value()

        return signature, codegen

    return call_model_data, call_contact_force


#: ``call_model_data(function, model, data)``: call MuJoCo's ``mj_step`` or ``mj_forward``
#: at the address ``function`` on the model and data at those addresses, and
#: ``call_contact_force(function, model, data, index, result)`` its ``mj_contactForce``
#: (callable from compiled kernels; plain ctypes when numba is off).
call_model_data, call_contact_force = (
    _build_callers() if ENABLED else (_call_model_data_python, _call_contact_force_python))


@jit
def _product(a, ao, b, bo, out, oo):
    """``out[oo:oo + 9]`` = A B of the 3×3 row-major A = ``a[ao:ao + 9]``, B = ``b[bo:bo + 9]``.

    By loops into a caller's array: no BLAS call and no allocation on such small arrays.
    """
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += a[ao + 3 * i + k] * b[bo + 3 * k + j]
            out[oo + 3 * i + j] = acc


@jit
def _product_vector(a, ao, x, xo, out, oo):
    """``out[oo:oo + 3]`` = A x of the 3×3 row-major A = ``a[ao:ao + 9]``, x = ``x[xo:xo + 3]``."""
    for i in range(3):
        acc = 0.0
        for k in range(3):
            acc += a[ao + 3 * i + k] * x[xo + k]
        out[oo + i] = acc


#: Where `push_wrench` keeps its 3×3 matrices and 3-vectors in its one scratch array.
_W_FRAME, _W_YAW, _W_HEADING, _W_OFFSET, _W_FORCE, _W_POINT, _W_SIZE = 0, 9, 18, 27, 30, 33, 36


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
    rotation = xmat[body]
    w = np.empty(_W_SIZE)
    _product(rotation, 0, geometry, G_FRAME.start, w, _W_FRAME)  # the push frame R F
    axle_x, axle_y = 0.0, 0.0  # Pᵀ times the frame's y axis
    for k in range(3):
        axle_x += geometry[G_PLANE.start + 3 * k] * w[_W_FRAME + 3 * k + 1]
        axle_y += geometry[G_PLANE.start + 3 * k + 1] * w[_W_FRAME + 3 * k + 1]
    psi = np.arctan2(-axle_x, axle_y)
    c, s = np.cos(psi), np.sin(psi)
    for i in range(9):
        w[_W_YAW + i] = 0.0
    w[_W_YAW], w[_W_YAW + 1], w[_W_YAW + 3], w[_W_YAW + 4] = c, -s, s, c
    w[_W_YAW + 8] = 1.0
    _product(geometry, G_PLANE.start, w, _W_YAW, w, _W_HEADING)  # the heading frame P R_z(ψ)
    _product_vector(rotation, 0, geometry, G_ORIGIN.start, w, _W_OFFSET)
    for k in range(rows.shape[0]):
        row = rows[k]
        _product_vector(w, _W_HEADING, row, 0, w, _W_FORCE)
        _product_vector(w, _W_FRAME, row, 3, w, _W_POINT)
        arm0 = (xpos[body, 0] + w[_W_OFFSET]) + w[_W_POINT] - xipos[body, 0]
        arm1 = (xpos[body, 1] + w[_W_OFFSET + 1]) + w[_W_POINT + 1] - xipos[body, 1]
        arm2 = (xpos[body, 2] + w[_W_OFFSET + 2]) + w[_W_POINT + 2] - xipos[body, 2]
        f0, f1, f2 = w[_W_FORCE], w[_W_FORCE + 1], w[_W_FORCE + 2]
        xfrc[body, 0] += f0
        xfrc[body, 1] += f1
        xfrc[body, 2] += f2
        xfrc[body, 3] += arm1 * f2 - arm2 * f1
        xfrc[body, 4] += arm2 * f0 - arm0 * f2
        xfrc[body, 5] += arm0 * f1 - arm1 * f0


@jit
def _rolling_pair(xmat, qvel, qacc, geometry, ids, lead):
    """Return ``(F_r, F_l)`` of [`rolling_forces`][twip.plants.mujoco.forces.rolling_forces]."""
    r = xmat[ids[ID_BODY]]  # the body's rotation, row-major; its axle is the column 1
    rate0 = qvel[3] + lead * qacc[3]
    rate1 = qvel[4] + lead * qacc[4]
    rate2 = qvel[5] + lead * qacc[5]
    omega0 = r[0] * rate0 + r[1] * rate1 + r[2] * rate2
    omega1 = r[3] * rate0 + r[4] * rate1 + r[5] * rate2
    omega2 = r[6] * rate0 + r[7] * rate1 + r[8] * rate2
    body_rate = r[1] * omega0 + r[4] * omega1 + r[7] * omega2
    radius, viscous = geometry[G_RADIUS], geometry[G_VISCOUS]
    coulomb, speed = geometry[G_COULOMB], geometry[G_SPEED]
    v_r = radius * (body_rate + (qvel[ids[ID_DOF_R]] + lead * qacc[ids[ID_DOF_R]]))
    v_l = radius * (body_rate + (qvel[ids[ID_DOF_L]] + lead * qacc[ids[ID_DOF_L]]))
    return (viscous * v_r + coulomb * np.tanh(v_r / speed),
            viscous * v_l + coulomb * np.tanh(v_l / speed))


@jit
def rolling_forces(xmat, qvel, qacc, geometry, ids, lead):
    """Return ``[F_r, F_l]`` in [N], the rolling law at the velocities ``qvel + lead·qacc``.

    The wheel's rolling speed is R times its angular rate about the axle: the body's
    rate about its y axis (the free joint's local angular velocity in ``qvel[3:6]``)
    plus the hinge's rate.
    """
    force_r, force_l = _rolling_pair(xmat, qvel, qacc, geometry, ids, lead)
    out = np.empty(2)
    out[0], out[1] = force_r, force_l
    return out


@jit
def rolling_couples(xfrc, xmat, qvel, qacc, geometry, ids, in_contact, lead):
    """Set the wheels' rows of ``xfrc`` to the rolling-resistance couples −R F_j about the axle.

    Zero for a wheel with ``in_contact[j] == 0``. ``lead`` in [s] as in
    [`rolling_forces`][twip.plants.mujoco.forces.rolling_forces].
    """
    force_r, force_l = _rolling_pair(xmat, qvel, qacc, geometry, ids, lead)
    r = xmat[ids[ID_BODY]]
    radius = geometry[G_RADIUS]
    for j in range(2):
        wheel = ids[ID_WHEEL_R + j]
        for i in range(6):
            xfrc[wheel, i] = 0.0
        if in_contact[j] != 0.0:
            force = force_r if j == 0 else force_l
            for i in range(3):
                xfrc[wheel, 3 + i] = -radius * force * r[3 * i + 1]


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
def update_contacts(pairs, ids, in_contact):
    """Set ``in_contact`` in place to [`floor_contacts`][twip.plants.mujoco.forces.floor_contacts].

    Only with rolling resistance on (the flags switch nothing else); ``pairs`` is
    ``data.contact.geom``.
    """
    if ids[ID_ROLLING] != 0:
        found = floor_contacts(pairs, ids[ID_FLOOR], ids[ID_GEOM_R], ids[ID_GEOM_L])
        in_contact[0], in_contact[1] = found[0], found[1]


@jit
def step_with_wrenches(mj_step, model, data, count, xfrc, xmat, xpos, xipos, qvel, qacc,
                       geometry, ids, rows, in_contact, pairs, lead):
    """Run ``count`` MuJoCo substeps, setting the wrenches before each: the compiled loop.

    ``mj_step`` is the address of MuJoCo's C function (see
    [`c_address`][twip.plants.mujoco.forces.c_address]), ``model`` and ``data`` the
    addresses of the ``MjModel`` and ``MjData`` whose arrays the others are; which
    wheels touch the floor is sampled first from ``pairs`` (``data.contact.geom``, see
    [`update_contacts`][twip.plants.mujoco.forces.update_contacts]); the rest as
    [`substep_wrenches`][twip.plants.mujoco.forces.substep_wrenches]. Returns the sum
    of ``qvel`` at the end (not finite: the integration diverged).
    """
    update_contacts(pairs, ids, in_contact)
    for _ in range(count):
        substep_wrenches(xfrc, xmat, xpos, xipos, qvel, qacc, geometry, ids, rows, in_contact,
                         lead)
        call_model_data(mj_step, model, data)
    total = 0.0
    for i in range(qvel.shape[0]):
        total += qvel[i]
    return total


@jit
def forward_with_wrenches(mj_forward, model, data, xfrc, xmat, xpos, xipos, qvel, qacc,
                          warmstart, scratch, geometry, ids, rows, in_contact, pairs):
    """Set the wrenches of the pushes ``rows`` (no lead), then MuJoCo's C ``mj_forward``.

    The end of a plant step: the forward dynamics at the step's end under the pushes
    acting from then on, for the observation. ``warmstart`` (MuJoCo's
    ``qacc_warmstart``) is kept over the call (``scratch`` of its size holds it), so that
    the next substep starts from the last substep's accelerations, as without the call.
    The rest as [`step_with_wrenches`][twip.plants.mujoco.forces.step_with_wrenches].
    """
    update_contacts(pairs, ids, in_contact)
    substep_wrenches(xfrc, xmat, xpos, xipos, qvel, qacc, geometry, ids, rows, in_contact, 0.0)
    scratch[:] = warmstart
    call_model_data(mj_forward, model, data)
    warmstart[:] = scratch


#: The C functions of MuJoCo the compiled kernels call, with their argument types
#: (pointers as ``size_t``): ``mj_step(m, d)``, ``mj_forward(m, d)``,
#: ``mj_contactForce(m, d, id, result)``.
_C_SIGNATURES: dict[str, list[Any]] = {
    "mj_step": [ctypes.c_size_t, ctypes.c_size_t],
    "mj_forward": [ctypes.c_size_t, ctypes.c_size_t],
    "mj_contactForce": [ctypes.c_size_t, ctypes.c_size_t, ctypes.c_int, ctypes.c_size_t],
}
_C_FUNCTIONS: dict[str, Any] = {}
#: The functions' addresses (ints), or None: what the kernels take (see `c_address`).
C_ADDRESSES: dict[str, int | None] = {}


def _mujoco_library() -> Any:
    """Return the C library the ``mujoco`` package loaded, as a ``ctypes.CDLL``, or None."""
    import mujoco

    folder = Path(mujoco.__file__).parent
    candidates = sorted([*folder.glob("libmujoco.so*"), *folder.glob("libmujoco*.dylib"),
                         *folder.glob("mujoco.dll")])
    for candidate in candidates:
        try:
            library = ctypes.CDLL(str(candidate))
            library.mj_step  # noqa: B018 - a library without it is not MuJoCo's
        except (OSError, AttributeError):
            continue
        return library
    return None


def c_function(name: str) -> Any:
    """Return MuJoCo's C function ``name`` (a key of ``_C_SIGNATURES``) via ctypes, or None.

    It is from the library the ``mujoco`` package loaded (the file beside its bindings),
    so that the compiled kernels step and read the very model and data the bindings
    hold. None when that library cannot be found or loaded (the plant then works
    through the Python bindings) or with ``TWIP_NO_NUMBA``.
    """
    if name not in _C_FUNCTIONS:
        library = _mujoco_library() if ENABLED else None
        function = None if library is None else getattr(library, name)
        if function is not None:
            function.argtypes = _C_SIGNATURES[name]
            function.restype = None
        _C_FUNCTIONS[name] = function
        C_ADDRESSES[name] = (None if function is None
                             else ctypes.cast(function, ctypes.c_void_p).value)
    return _C_FUNCTIONS[name]


def c_address(name: str) -> int | None:
    """Return the address of MuJoCo's C function ``name`` (see `c_function`), or None.

    The compiled kernels take the address as an integer and call it through
    `call_model_data` / `call_contact_force` (a ctypes object as a kernel argument
    costs a few µs per call to type; an integer nothing). It is valid in this process
    only: the plants look it up on each use, never keep it.
    """
    if name not in C_ADDRESSES:
        c_function(name)
    return C_ADDRESSES[name]


def c_mj_step() -> Any:
    """Return MuJoCo's C ``mj_step(const mjModel*, mjData*)`` as a ctypes function, or None.

    See [`c_function`][twip.plants.mujoco.forces.c_function].
    """
    return c_function("mj_step")
