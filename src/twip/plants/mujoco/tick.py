r"""The MuJoCo plant's step in one compiled call: substeps, end-of-step forward, observation.

[`MujocoPlant.step`][twip.plants.mujoco.plant.MujocoPlant.step] makes, on a step with no
push edge inside it, one call of [`tick_arrays`][twip.plants.mujoco.tick.tick_arrays]: the
torques written into ``data.ctrl``, the substeps with their wrenches
([`step_with_wrenches`][twip.plants.mujoco.forces.step_with_wrenches]), MuJoCo's
instability warnings and clock checked, the end-of-step ``mj_forward`` under the pushes
acting from then on
([`forward_with_wrenches`][twip.plants.mujoco.forces.forward_with_wrenches]) and the
observation ([`observe_arrays`][twip.plants.mujoco.observation.observe_arrays]): the same
kernels, in the same order, on the same arrays as the plant's three calls from Python,
so the same numbers. What it saves is the Python between them (MuJoCo's ``data.contact``
views are built afresh by the bindings on every access, and each kernel call unboxes
its arguments).

The kernel reads MuJoCo's arrays, the number of contacts, the contact array and the
clock through their addresses, found once per process by
[`data_layout`][twip.plants.mujoco.tick.data_layout] from the bindings' own views and
``mujoco.introspect`` (the structs' field order) and checked against the bindings'
values; where a check fails the plant keeps its three calls.
"""

from __future__ import annotations

import ctypes
import math
import threading
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from twip._jit import ENABLED, jit
from twip.model import State
from twip.plants.mujoco.forces import c_address, forward_with_wrenches, step_with_wrenches
from twip.plants.mujoco.observation import observe_arrays

#: Indices into the kernel's ``layout`` (int64): the addresses of the ``mjModel`` and
#: ``mjData``, of ``d.ncon`` (int), ``d.time`` (double) and the ``d.contact`` pointer;
#: the size in bytes of one ``mjContact`` and the offsets in it of ``pos``, ``frame`` and
#: ``geom``; the addresses of ``qpos``, ``qvel``, ``qacc``, ``xmat``, ``xpos``, ``xipos``,
#: ``xfrc_applied``, ``cvel``, ``subtree_com``, ``qacc_warmstart``, ``ctrl``, of the
#: ``number`` of the first ``mjWarningStat`` and the stride of those in bytes; the sizes
#: nq, nv, nbody; the address of the ``force6`` scratch of ``mj_contactForce``; the
#: address of the model's ``opt.timestep`` (double).
(L_MODEL, L_DATA, L_NCON, L_TIME, L_CONTACT, L_CONTACT_SIZE, L_POS, L_FRAME, L_GEOM,
 L_QPOS, L_QVEL, L_QACC, L_XMAT, L_XPOS, L_XIPOS, L_XFRC, L_CVEL, L_SUBTREE_COM,
 L_WARMSTART, L_CTRL, L_WARNING, L_WARNING_STRIDE, L_NQ, L_NV, L_NBODY, L_FORCE6,
 L_TIMESTEP) = range(27)
#: Length of ``layout``.
LAYOUT_SIZE: int = 27
#: Indices into the kernel's ``values`` (float64): the torques [τ_r, τ_l] in [N·m] (as
#: applied, clipped), the step's start and end times t0, t1 in [s], the plant's timestep
#: in [s] (the largest substep: the step is cut into equal substeps no longer than it),
#: and the last pitch and yaw read in [rad] (φ and ψ are unwrapped against them; the
#: kernel writes the new ones).
V_TAU_R, V_TAU_L, V_START, V_END, V_TIMESTEP, V_PHI, V_PSI = range(7)
#: Length of ``values``.
VALUES_SIZE: int = 7
#: What [`tick_arrays`][twip.plants.mujoco.tick.tick_arrays] returns: the observation is
#: in ``out``; the integration diverged (nothing done after the substeps). Where there
#: were more contacts than the scratch holds: nothing done (step from Python); the
#: substeps done and the clock set (the forward and the observation from Python); all
#: done but the observation (observe from Python).
TICK_OK, TICK_DIVERGED, TICK_SKIPPED, TICK_FORWARD, TICK_OBSERVE = 0, 1, 2, 3, 4
_PHI, _PSI = int(State.PHI), int(State.PSI)
#: Contacts the kernel's scratch holds (twip's robot on its floor makes 2 to 4).
CONTACT_CAPACITY: int = 64
#: Which of MuJoCo's warnings mean a diverged integration (bad qpos, qvel, qacc).
_DIVERGED = (int(mujoco.mjtWarning.mjWARN_BADQPOS), int(mujoco.mjtWarning.mjWARN_BADQVEL),
             int(mujoco.mjtWarning.mjWARN_BADQACC))
#: The mjWarningStat indices of `_DIVERGED` in a kernel-friendly form.
W_BADQPOS, W_BADQVEL, W_BADQACC = _DIVERGED


def _build_pointers() -> tuple[Any, Any, Any, Any]:
    """Numba intrinsics: an int64 address as a pointer to float64, int32 or int64; ``carray``."""
    from llvmlite import ir  # noqa: F401 - numba's code generator needs it loaded
    from numba import carray, types
    from numba.extending import intrinsic

    def pointer_to(kind: Any) -> Any:
        @intrinsic
        def as_pointer(typingctx, address):  # type: ignore[no-untyped-def]
            signature = types.CPointer(kind)(types.int64)

            def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
                return builder.inttoptr(args[0], context.get_value_type(sig.return_type))

            return signature, codegen

        return as_pointer

    return pointer_to(types.float64), pointer_to(types.int32), pointer_to(types.int64), carray


def _unavailable(*_: Any) -> Any:
    raise RuntimeError("twip.plants.mujoco.tick needs numba")  # pragma: no cover


#: ``float_pointer(address)``, ``int_pointer(address)``, ``word_pointer(address)``: the
#: memory at an address as float64, int32 or int64 (inside kernels); ``carray(pointer,
#: shape)``: an array view of it.
float_pointer, int_pointer, word_pointer, carray = (
    _build_pointers() if ENABLED else (_unavailable,) * 4)


@jit
def _float_view(layout, index, rows, columns):
    """The (rows, columns) float64 array at ``layout[index]``."""
    return carray(float_pointer(layout[index]), (rows, columns))


@jit
def _vector(layout, index, size):
    """The (size,) float64 array at ``layout[index]``."""
    return carray(float_pointer(layout[index]), size)


@jit
def _warnings(layout):
    """Return how many times MuJoCo warned of bad positions, velocities or accelerations."""
    total = 0
    for kind in (W_BADQPOS, W_BADQVEL, W_BADQACC):
        total += int_pointer(layout[L_WARNING] + kind * layout[L_WARNING_STRIDE])[0]
    return total


@jit
def read_contacts(layout, pairs, positions, frames):
    """Copy MuJoCo's contacts' ``geom``, ``pos`` and ``frame`` into the scratch; return ncon.

    Returns -1 (nothing copied) when there are more contacts than the scratch rows.
    """
    count = int_pointer(layout[L_NCON])[0]
    if count > pairs.shape[0]:
        return -1
    base = word_pointer(layout[L_CONTACT])[0]
    size = layout[L_CONTACT_SIZE]
    for i in range(count):
        contact = base + i * size
        geom = int_pointer(contact + layout[L_GEOM])
        pairs[i, 0], pairs[i, 1] = geom[0], geom[1]
        pos = float_pointer(contact + layout[L_POS])
        for k in range(3):
            positions[i, k] = pos[k]
        frame = float_pointer(contact + layout[L_FRAME])
        for k in range(9):
            frames[i, k] = frame[k]
    return count


@jit
def tick_arrays(functions, layout, ids, observe_ids, geometry, plane, in_contact, rows,
                end_rows, values, force6, scratch, pairs, positions, frames, out):
    """Run one plant step of one interval and observe its end; return a ``TICK_*`` code.

    Args:
        functions: The addresses of MuJoCo's C ``mj_step``, ``mj_forward`` and
            ``mj_contactForce`` (int64, this process's; see
            [`c_address`][twip.plants.mujoco.forces.c_address]).
        layout: The ``L_*`` addresses, offsets and sizes (int64, `LAYOUT_SIZE`).
        ids: The forces' ids (`twip.plants.mujoco.forces.ID_SIZE`).
        observe_ids: The observation's ids
            ([`twip.plants.mujoco.observation.OBSERVE_ID_SIZE`][twip.plants.mujoco.observation.OBSERVE_ID_SIZE]).
        geometry: The forces' geometry
            ([`twip.plants.mujoco.forces.GEOMETRY_SIZE`][twip.plants.mujoco.forces.GEOMETRY_SIZE]).
        plane: P (3, 3), the floor's axes as world columns.
        in_contact: The rolling law's contact flags ``[right, left]`` (2,), updated.
        rows: The pushes' rows (k, 6) over the step.
        end_rows: The pushes' rows (k, 6) acting from the step's end on.
        values: The ``V_*`` values (float64, `VALUES_SIZE`).
        force6: Scratch (6,) of ``mj_contactForce`` (its address is ``layout[L_FORCE6]``).
        scratch: Scratch (nv,) for ``qacc_warmstart`` over the forward.
        pairs: Scratch (`CONTACT_CAPACITY`, 2) int32 for the contacts' geoms.
        positions: Scratch (`CONTACT_CAPACITY`, 3) for the contacts' positions.
        frames: Scratch (`CONTACT_CAPACITY`, 9) for the contacts' frames.
        out: The observation
            ([`twip.plants.mujoco.observation.OBSERVATION_SIZE`][twip.plants.mujoco.observation.OBSERVATION_SIZE]),
            written on `TICK_OK`.
    """
    model, data = layout[L_MODEL], layout[L_DATA]
    nq, nv, nbody = layout[L_NQ], layout[L_NV], layout[L_NBODY]
    qpos = _vector(layout, L_QPOS, nq)
    qvel = _vector(layout, L_QVEL, nv)
    qacc = _vector(layout, L_QACC, nv)
    warmstart = _vector(layout, L_WARMSTART, nv)
    xmat = _float_view(layout, L_XMAT, nbody, 9)
    xpos = _float_view(layout, L_XPOS, nbody, 3)
    xipos = _float_view(layout, L_XIPOS, nbody, 3)
    xfrc = _float_view(layout, L_XFRC, nbody, 6)
    cvel = _float_view(layout, L_CVEL, nbody, 6)
    subtree_com = _float_view(layout, L_SUBTREE_COM, nbody, 3)
    count = read_contacts(layout, pairs, positions, frames)
    if count < 0:
        return TICK_SKIPPED
    ctrl = _vector(layout, L_CTRL, 2)
    ctrl[0], ctrl[1] = values[V_TAU_R], values[V_TAU_L]
    before = _warnings(layout)
    start, end = values[V_START], values[V_END]
    substeps = max(1, math.ceil((end - start) / values[V_TIMESTEP] - 1e-9))
    substep = (end - start) / substeps
    timestep = float_pointer(layout[L_TIMESTEP])
    timestep[0] = substep
    total = step_with_wrenches(functions[0], model, data, substeps, xfrc, xmat, xpos, xipos,
                               qvel, qacc, geometry, ids, rows, in_contact, pairs[:count],
                               0.5 * substep)
    timestep[0] = values[V_TIMESTEP]
    clock = float_pointer(layout[L_TIME])
    if _warnings(layout) > before or abs(clock[0] - end) > 1e-6 or not np.isfinite(total):
        return TICK_DIVERGED
    clock[0] = end
    count = read_contacts(layout, pairs, positions, frames)
    if count < 0:
        return TICK_FORWARD
    forward_with_wrenches(functions[1], model, data, xfrc, xmat, xpos, xipos, qvel, qacc,
                          warmstart, scratch, geometry, ids, end_rows, in_contact,
                          pairs[:count])
    count = read_contacts(layout, pairs, positions, frames)
    if count < 0:
        return TICK_OBSERVE
    observe_arrays(functions[2], model, data, qpos, qvel, xmat, xpos, cvel, subtree_com,
                   pairs[:count], positions[:count], frames[:count], plane, observe_ids,
                   values[V_PHI], values[V_PSI], force6, layout[L_FORCE6], out)
    values[V_PHI], values[V_PSI] = out[_PHI], out[_PSI]
    return TICK_OK


def _word(address: int) -> int:
    return int(ctypes.c_uint64.from_address(address).value)


def _struct_layout(name: str, stop: str | None = None) -> tuple[int, dict[str, int]]:
    """Return (size, field offsets) in bytes of the MuJoCo struct ``name``, from introspect.

    A ctypes mirror of the fields (numbers and arrays of numbers), so the C compiler's
    rules of alignment and padding. With ``stop``, only the fields before ``stop``, then
    ``stop`` as one double (the first field of ``mjModel.opt``, ``timestep``).
    """
    from mujoco.introspect import structs

    kinds = {"mjtNum": ctypes.c_double, "int": ctypes.c_int, "mjtByte": ctypes.c_ubyte,
             "mjtBool": ctypes.c_ubyte, "float": ctypes.c_float, "mjtSize": ctypes.c_int64}
    fields: list[tuple[str, Any]] = []
    for field in structs.STRUCTS[name].fields:
        if field.name == stop:
            fields.append((field.name, ctypes.c_double))
            break
        kind: Any = field.type
        extents: tuple[int, ...] = ()
        if type(kind).__name__ == "ArrayType":
            kind, extents = kind.inner_type, kind.extents
        ctype: Any = kinds[kind.name]
        for extent in reversed(extents):
            ctype = ctype * int(extent)
        fields.append((field.name, ctype))
    mirror = type(name, (ctypes.Structure,), {"_fields_": fields})
    return ctypes.sizeof(mirror), {n: getattr(mirror, n).offset for n, _ in fields}


def _probe_timestep(model: mujoco.MjModel) -> int | None:
    """Return the offset of ``opt.timestep`` in ``mjModel``, or None if it fails the check.

    From the mirror of the fields before ``opt`` (``opt.timestep`` is ``mjOption``'s first
    field), checked by writing two sentinel values through the bindings.
    """
    from mujoco.introspect import structs

    if structs.STRUCTS["mjOption"].fields[0].name != "timestep":
        return None
    offset = _struct_layout("mjModel", stop="opt")[1]["opt"]
    address, saved = int(model._address) + offset, model.opt.timestep
    try:
        for sentinel in (1234.5678125, 0.000123):
            model.opt.timestep = sentinel
            if ctypes.c_double.from_address(address).value != sentinel:
                return None
    finally:
        model.opt.timestep = saved
    return offset


def _probe_data(data: mujoco.MjData) -> tuple[int, int, int] | None:
    """Return the offsets in ``mjData`` of ncon, time and the contact pointer, or None.

    ``ncon`` follows the ``timer`` array (whose first element's address the bindings
    give); ``time`` is found by writing two sentinel values through the bindings; the
    contact pointer is the word after the pointer to ``cfrc_ext``'s data (found by its
    value), and holds the first contact's address, with ``efc_type``'s after it. Needs a
    contact (``data.ncon`` > 0).
    """
    from mujoco.introspect import structs

    names = [f.name for f in structs.STRUCTS["mjData"].fields]
    base = int(data._address)
    timer = data.timer.duration
    if names[names.index("timer") + 1] != "ncon" or timer.ndim != 1:
        return None
    ncon = int(timer.ctypes.data) + timer.shape[0] * timer.strides[0] - base
    if ctypes.c_int.from_address(base + ncon).value != data.ncon:
        return None
    saved, hits = data.time, []
    try:
        for sentinel in (1234.5678125, -8765.4321875):
            data.time = sentinel
            hits.append({k for k in range(ncon, ncon + 512, 8)
                         if ctypes.c_double.from_address(base + k).value == sentinel})
    finally:
        data.time = saved
    found = hits[0] & hits[1]
    if len(found) != 1:
        return None
    time = found.pop()
    # the contact pointer follows cfrc_ext's (by the header; introspect's list of the
    # pointers between may differ from the library's by a field or two, so it is found
    # by its value, reading no further than twice introspect's distance from the clock)
    if names[names.index("contact") - 1] != "cfrc_ext" or data.ncon == 0:
        return None
    reach = time + 2 * 8 * (names.index("contact") - names.index("time")) + 256
    target, after = int(data.cfrc_ext.ctypes.data), None
    for k in range(time, reach, 8):
        if _word(base + k) == target:
            after = k + 8
            break
    if (after is None or _word(base + after) != data.contact.dist.ctypes.data
            or (data.nefc > 0 and _word(base + after + 8) != data.efc_type.ctypes.data)):
        return None
    contact = after
    return ncon, time, contact


#: The probed offsets of this process's MuJoCo: (ncon, time, contact pointer, contact
#: size, pos, frame, geom) in bytes, or None where they could not be checked.
_OFFSETS: list[tuple[int, ...] | None] = []

#: Guards the probe and the process caches (`_OFFSETS`, `_FUNCTIONS`): plants built in
#: several threads at once probe one at a time, and every one of them reads the first
#: result. The probe writes its sentinels only into the calling plant's own model and
#: data (and puts the values back), which no other plant shares.
_PROBE_LOCK = threading.Lock()


def _offsets(data: mujoco.MjData) -> tuple[int, ...] | None:
    """Return the probed offsets (see `_OFFSETS`), probing on ``data`` the first time.

    The probe needs two contacts or more to check the contact struct's layout; until a
    data has them, nothing is cached and None is returned.
    """
    if _OFFSETS:
        return _OFFSETS[0]
    with _PROBE_LOCK:
        return _offsets_locked(data)


def _offsets_locked(data: mujoco.MjData) -> tuple[int, ...] | None:
    """`_offsets` under `_PROBE_LOCK`."""
    if _OFFSETS:
        return _OFFSETS[0]
    if data.ncon < 2:
        return None
    try:
        found = _probe_data(data)
        size, fields = _struct_layout("mjContact")
    except Exception:  # an unexpected binding or struct: keep the plant's three calls
        _OFFSETS.append(None)
        return None
    contact = data.contact
    start = int(contact.dist.ctypes.data)
    checks = (fields["dist"] == 0 and contact.dist.strides[0] == size
              and int(contact.pos.ctypes.data) - start == fields["pos"]
              and int(contact.frame.ctypes.data) - start == fields["frame"]
              and int(contact.geom.ctypes.data) - start == fields["geom"])
    _OFFSETS.append(None if found is None or not checks
                    else (*found, size, fields["pos"], fields["frame"], fields["geom"]))
    return _OFFSETS[0]


def layout_settled() -> bool:
    """Whether this process's probe has decided (a `data_layout` None will stay None)."""
    return bool(_OFFSETS)


#: MuJoCo's C functions' addresses as the kernel takes them (this process's; see
#: `function_addresses`).
_FUNCTIONS: list[NDArray[np.int64]] = []


def function_addresses() -> NDArray[np.int64]:
    """Return the int64 addresses of MuJoCo's ``mj_step``, ``mj_forward``, ``mj_contactForce``.

    Looked up once per process ([`c_address`][twip.plants.mujoco.forces.c_address]); the
    plant passes them on each call and never keeps them (a copy may live in another
    process). Only where all three are found (the plant's compiled loop).
    """
    if _FUNCTIONS:  # every tick after the first: no lock
        return _FUNCTIONS[0]
    with _PROBE_LOCK:
        if _FUNCTIONS:
            return _FUNCTIONS[0]
        addresses = [c_address(name) for name in ("mj_step", "mj_forward", "mj_contactForce")]
        _FUNCTIONS.append(np.array([a or 0 for a in addresses], dtype=np.int64))
    return _FUNCTIONS[0]


def data_layout(model: mujoco.MjModel, data: mujoco.MjData, force6: NDArray[np.float64]
                ) -> NDArray[np.int64] | None:
    """Return the kernel's ``layout`` of ``model`` and ``data``, or None (see the module).

    Args:
        model: The plant's ``MjModel``.
        data: The plant's ``MjData`` (with two contacts or more the first time in a
            process: the probe checks the contact struct on them).
        force6: The (6,) scratch of ``mj_contactForce`` the kernel passes.

    None when the offsets cannot be checked (yet): the plant then makes its three calls.
    """
    if model.nu != 2:
        return None
    offsets = _offsets(data)
    timestep = _probe_timestep(model) if offsets is not None else None
    if offsets is None or timestep is None:
        return None
    ncon, time, contact, size, pos, frame, geom = offsets
    base = int(data._address)
    warning = data.warning.number
    layout = np.zeros(LAYOUT_SIZE, dtype=np.int64)
    layout[L_MODEL], layout[L_DATA] = int(model._address), base
    layout[L_NCON], layout[L_TIME], layout[L_CONTACT] = base + ncon, base + time, base + contact
    layout[L_CONTACT_SIZE], layout[L_POS], layout[L_FRAME], layout[L_GEOM] = size, pos, frame, geom
    for index, array in ((L_QPOS, data.qpos), (L_QVEL, data.qvel), (L_QACC, data.qacc),
                         (L_XMAT, data.xmat), (L_XPOS, data.xpos), (L_XIPOS, data.xipos),
                         (L_XFRC, data.xfrc_applied), (L_CVEL, data.cvel),
                         (L_SUBTREE_COM, data.subtree_com), (L_WARMSTART, data.qacc_warmstart),
                         (L_CTRL, data.ctrl)):
        if not array.flags.c_contiguous:
            return None
        layout[index] = int(array.ctypes.data)
    layout[L_WARNING], layout[L_WARNING_STRIDE] = int(warning.ctypes.data), warning.strides[0]
    layout[L_NQ], layout[L_NV], layout[L_NBODY] = model.nq, model.nv, model.nbody
    layout[L_FORCE6] = int(force6.ctypes.data)
    layout[L_TIMESTEP] = int(model._address) + timestep
    return layout


__all__ = [
    "CONTACT_CAPACITY",
    "LAYOUT_SIZE",
    "TICK_DIVERGED",
    "TICK_FORWARD",
    "TICK_OBSERVE",
    "TICK_OK",
    "TICK_SKIPPED",
    "VALUES_SIZE",
    "data_layout",
    "function_addresses",
    "layout_settled",
    "read_contacts",
    "tick_arrays",
]
