r"""The offset-free tick in one compiled call: observer update, assumed wrench, DMD-MPC tick.

[`DisturbanceObserver`][twip.compensation.DisturbanceObserver] around a condensed
[`DMDMPC`][twip.mpc.DMDMPC] solved by DAQP's C function runs, per tick, one compiled
call ([`tick_solve_offset_free`][twip.mpc.fused_observer.tick_solve_offset_free]):

1. the observer's update ([`observer_update`][twip.mpc.fused_observer.observer_update]:
   the full model integrated over the last tick, the residual generalized force, its
   low-passed least-squares fit by a force at the CoM and a pitch couple), unless the
   observer is ``frozen`` or this is its first tick; then the measured state and time are
   kept for the next update;
2. the estimate written as the controller's assumed wrench
   ([`write_wrench`][twip.mpc.fused_observer.write_wrench]: what
   [`DMDMPC.set_disturbance`][twip.mpc.controller.DMDMPC.set_disturbance] writes);
3. the DMD-MPC's compiled tick
   ([`tick_solve_condensed`][twip.mpc.fused.tick_solve_condensed]).

The observer's numbers live in one float64 array laid out by
[`OBSERVER_BLOCKS`][twip.mpc.fused_observer.OBSERVER_BLOCKS]; the controller's assumed
wrench in one laid out by [`WRENCH_BLOCKS`][twip.mpc.fused_observer.WRENCH_BLOCKS]. The
arithmetic is that of the separate calls (the same kernels), so the torques are
bit-identical to the observer's update followed by ``set_disturbance`` and the step.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from twip._jit import jit
from twip.decomposition import Coordinate
from twip.model import (
    K_J,
    K_KXZ,
    K_MBL,
    K_MV,
    K_NORMAL_WEIGHT,
    K_YAW0,
    State,
    integrate_dopri,
    push_on_speeds,
)
from twip.mpc.fused import CONSTANT_ACCELERATION, PITCH, WRENCH, _vector, tick_solve_condensed

FloatArray = NDArray[np.float64]

_PHI, _DQ0 = int(State.PHI), int(State.DPHI)
_S_B, _PHI_COORDINATE = int(Coordinate.S_B), int(Coordinate.PHI)
#: Index of the lean (19) adds for an assumed wrench in the pitch settings
#: (`twip.mpc.horizon.pitch_settings`).
_LEAN: int = 5


def _offsets(blocks: tuple[tuple[str, int], ...]) -> dict[str, int]:
    offsets, at = {}, 0
    for name, size in blocks:
        offsets[name] = at
        at += size
    return offsets


#: The observer's data, in order: (name, length). ``t0`` [s] and ``x0`` (9,) are the
#: last tick's time and measured state, ``tau`` [N·m] (2,) the torques applied since;
#: ``t1`` [s] and ``measured`` (9,) this tick's; ``pending`` 1 while a tick of the
#: observer waits for the compiled call; ``frozen`` 1 holds the estimate; ``has_last`` 1
#: once a tick was recorded; ``estimate`` [F [N], M [N·m]]; ``settings`` [L [m], τ_d [s],
#: max |F| [N], max |M| [N·m], the prediction's first step [s]]; ``speed_map`` the
#: model's (3, 3) speed map and ``units`` the (3, 6) unit push rows of `observer_update`,
#: row-major; ``model`` the observer model's constants (`twip.model.TWIPModel.constants`).
OBSERVER_BLOCKS: tuple[tuple[str, int], ...] = (
    ("t0", 1), ("t1", 1), ("pending", 1), ("frozen", 1), ("has_last", 1), ("x0", 9),
    ("tau", 2), ("measured", 9), ("estimate", 2), ("settings", 5), ("speed_map", 9),
    ("units", 18), ("model", K_NORMAL_WEIGHT + 1),
)
OBSERVER_OFFSETS: dict[str, int] = _offsets(OBSERVER_BLOCKS)
OBSERVER_SIZE: int = sum(size for _, size in OBSERVER_BLOCKS)
(_T0, _T1, _PENDING, _FROZEN, _HAS_LAST, _X0, _TAU, _MEASURED, _ESTIMATE, _SETTINGS, _SPEED_MAP,
 _UNITS, _MODEL) = (OBSERVER_OFFSETS[name] for name, _ in OBSERVER_BLOCKS)
_MODEL_SIZE: int = K_NORMAL_WEIGHT + 1
#: ``pending`` after `tick_solve_offset_free` ran the observer's tick and its DMD-MPC
#: tick succeeded: the tick's torques are in ``tau`` already (1 while the tick waits, 0
#: otherwise).
TAU_WRITTEN: float = -1.0

#: A controller's assumed wrench, in order: (name, length). ``force`` F [N] and
#: ``torque`` M [N·m] (`DMDMPC.set_disturbance`); ``acceleration`` their s̈_b = F/m_b
#: [m/s²] and φ̈ = M/I_yy [rad/s²]; ``body`` [m_b [kg], I_yy [kg·m²], m_b g [N],
#: R [m], L [m], lean (1: the pitch reference leans against the wrench, 0: not)];
#: ``gravity`` the coordinates' constant accelerations without a wrench (10,).
WRENCH_BLOCKS: tuple[tuple[str, int], ...] = (
    ("force", 1), ("torque", 1), ("acceleration", 2), ("body", 6), ("gravity", 10),
)
WRENCH_OFFSETS: dict[str, int] = _offsets(WRENCH_BLOCKS)
WRENCH_SIZE: int = sum(size for _, size in WRENCH_BLOCKS)
_W_FORCE, _W_TORQUE, _W_ACC, _W_BODY, _W_GRAVITY = (WRENCH_OFFSETS[name]
                                                   for name, _ in WRENCH_BLOCKS)


def build_wrench(body_mass: float, body_inertia_yy: float, gravity: float, wheel_radius: float,
                 axle_to_com: float, lean: bool, constant_acceleration: FloatArray) -> FloatArray:
    """Return a zero assumed wrench laid out by `WRENCH_BLOCKS`.

    Args:
        body_mass: m_b in [kg].
        body_inertia_yy: I_yy in [kg·m²].
        gravity: g in [m/s²].
        wheel_radius: R in [m].
        axle_to_com: L in [m].
        lean: Whether the pitch reference leans against the wrench.
        constant_acceleration: The coordinates' constant accelerations without a wrench
            (10,) (`twip.decomposition.StackedModel.gravity`).
    """
    wrench = np.zeros(WRENCH_SIZE)
    wrench[_W_BODY : _W_BODY + 6] = (body_mass, body_inertia_yy, body_mass * gravity,
                                     wheel_radius, axle_to_com, float(lean))
    wrench[_W_GRAVITY : _W_GRAVITY + 10] = constant_acceleration
    return wrench


@jit
def balancing_lean(weight, axle_to_com, wheel_radius, force, torque):
    """The pitch in [rad] at which a wrench balances, `twip.mpc.controller.equilibrium_lean`.

    Args:
        weight: m_b g in [N].
        axle_to_com: L in [m].
        wheel_radius: R in [m].
        force: F in [N] at the CoM, forward +.
        torque: M in [N·m] on the body, + leans forward.
    """
    r = axle_to_com * math.hypot(weight, force)
    alpha = math.atan2(force, weight)
    ratio = -(force * wheel_radius + torque) / r
    return math.asin(min(max(ratio, -1.0), 1.0)) - alpha


@jit
def write_wrench(wrench, force, torque, W, layout):
    """Assume the wrench (F [N], M [N·m]) in the condensed QP's data, as `set_disturbance`.

    Writes ``wrench``'s force, torque and accelerations, the workspace's constant
    accelerations (gravity plus s̈_b and φ̈) and the pitch settings' lean.
    """
    acc_s = force / wrench[_W_BODY]
    acc_phi = torque / wrench[_W_BODY + 1]
    wrench[_W_FORCE], wrench[_W_TORQUE] = force, torque
    wrench[_W_ACC], wrench[_W_ACC + 1] = acc_s, acc_phi
    lean = 0.0
    if wrench[_W_BODY + 5] > 0.5:
        lean = balancing_lean(wrench[_W_BODY + 2], wrench[_W_BODY + 4], wrench[_W_BODY + 3],
                              force, torque)
    _vector(W, layout, PITCH)[_LEAN] = lean
    acc = _vector(W, layout, CONSTANT_ACCELERATION)
    for i in range(acc.shape[0]):
        acc[i] = wrench[_W_GRAVITY + i]
    acc[_S_B] += acc_s
    acc[_PHI_COORDINATE] += acc_phi


@jit
def observer_update(k, x0, t0, t1, tau, state, T, units, estimate, settings):
    """One update of `DisturbanceObserver`'s low-passed fit, in place; return whether done.

    The default observer (no delay, no inertia correction): integrate the model over
    the tick from ``x0`` under ``tau`` and the current estimate, take the residual
    generalized force M(φ)(q̇ − q̂̇)/T, fit the two disturbance directions by least
    squares and low-pass the fit into ``estimate`` = [F [N], M [N·m]], clipped.

    Args:
        k: The model's constants (`twip.model.TWIPModel.constants`).
        x0: The last tick's full state (9,).
        t0: Its time in [s].
        t1: This tick's time in [s] (> t0).
        tau: The torques (2,) applied over the tick in [N·m].
        state: This tick's measured full state (9,).
        T: The model's (3, 3) speed map.
        units: (3, 6) push rows of a unit force at the CoM, and of the couple's force
            at the top and at the axle.
        estimate: [F, M], updated in place.
        settings: [L [m], τ_d [s], max |F| [N], max |M| [N·m], the prediction's first
            step [s]].
    """
    L = settings[0]
    force, torque = estimate[0], estimate[1]
    rows = np.zeros((3 if torque else 1, 6))
    rows[0, 0], rows[0, 5] = force, L
    if torque:
        f = torque / L
        rows[1, 0], rows[1, 5] = f, 2.0 * L
        rows[2, 0], rows[2, 5] = -f, L
    dt = t1 - t0
    predicted, _, ok = integrate_dopri(k, x0, t0, t1, tau, rows, 1e-6, 1e-8,
                                       min(settings[4], dt))
    total = 0.0
    for i in range(predicted.shape[0]):
        total += predicted[i] + state[i]
    if not ok or not np.isfinite(total):
        return False
    phi = state[_PHI]
    s, c = np.sin(phi), np.cos(phi)
    a_ = k[K_MBL] * c
    # the residual M(φ) e / dt with M = Tᵀ M_u T, as Tᵀ (M_u (T e)): 3-vectors, no BLAS
    e0 = state[_DQ0] - predicted[_DQ0]
    e1 = state[_DQ0 + 1] - predicted[_DQ0 + 1]
    e2 = state[_DQ0 + 2] - predicted[_DQ0 + 2]
    w0 = T[0, 0] * e0 + T[0, 1] * e1 + T[0, 2] * e2
    w1 = T[1, 0] * e0 + T[1, 1] * e1 + T[1, 2] * e2
    w2 = T[2, 0] * e0 + T[2, 1] * e1 + T[2, 2] * e2
    u0 = k[K_MV] * w0 + a_ * w2
    u1 = (k[K_YAW0] + k[K_KXZ] * s * s) * w1
    u2 = a_ * w0 + k[K_J] * w2
    pushed = push_on_speeds(phi, units[0:1])
    top, axle = push_on_speeds(phi, units[1:2]), push_on_speeds(phi, units[2:3])
    a = b = cc = r0 = r1 = 0.0
    for i in range(3):  # row i of Tᵀ: the force's, the couple's and the residual's entries
        residual = (T[0, i] * u0 + T[1, i] * u1 + T[2, i] * u2) / dt
        force_u = T[0, i] * pushed[0] + T[1, i] * pushed[1] + T[2, i] * pushed[2]
        torque_u = (T[0, i] * (top[0] - axle[0]) + T[1, i] * (top[1] - axle[1])
                    + T[2, i] * (top[2] - axle[2]))
        a += force_u * force_u
        b += force_u * torque_u
        cc += torque_u * torque_u
        r0 += force_u * residual
        r1 += torque_u * residual
    det = a * cc - b * b
    if not det > 1e-12 * max(a * cc, 1e-300):
        return False
    gain = min(dt / settings[1], 1.0)
    force = force + gain * ((cc * r0 - b * r1) / det)
    torque = torque + gain * ((a * r1 - b * r0) / det)
    estimate[0] = min(max(force, -settings[2]), settings[2])
    estimate[1] = min(max(torque, -settings[3]), settings[3])
    return True


@jit
def observer_tick(data):
    """The observer's tick on its data (`OBSERVER_BLOCKS`): update, then keep this tick.

    The update (`observer_update`, with the model's constants of the ``model`` block)
    runs when a tick was recorded before, the time advanced and the observer is not
    ``frozen``; the measured state and time are then kept as the next update's start.
    Returns whether the estimate was updated.
    """
    k = data[_MODEL : _MODEL + _MODEL_SIZE]
    t1 = data[_T1]
    measured = data[_MEASURED : _MEASURED + 9]
    x0 = data[_X0 : _X0 + 9]
    updated = False
    if data[_HAS_LAST] > 0.5 and data[_FROZEN] < 0.5 and t1 - data[_T0] > 0.0:
        updated = observer_update(
            k, x0, data[_T0], t1, data[_TAU : _TAU + 2], measured,
            data[_SPEED_MAP : _SPEED_MAP + 9].reshape((3, 3)),
            data[_UNITS : _UNITS + 18].reshape((3, 6)), data[_ESTIMATE : _ESTIMATE + 2],
            data[_SETTINGS : _SETTINGS + 5])
    for i in range(9):
        x0[i] = measured[i]
    data[_T0] = t1
    data[_HAS_LAST] = 1.0
    return updated


@jit
def tick_solve_offset_free(data, state, q, dq, yaw, use_yaw, x_ref, W, layout, velocity_index,
                           sense, function, structs, result, x, snapshot, limit, reduced, plan):
    """The observer's tick, its estimate assumed, then `tick_solve_condensed`, in one call.

    When ``data``'s ``pending`` is set (the observer's
    [`control`][twip.compensation.DisturbanceObserver.control] set it for this tick) it
    is cleared, ``state`` is kept as the tick's measured state, `observer_tick` runs and
    the estimate is written by `write_wrench`;
    otherwise (the controller ticked on its own) nothing but the DMD-MPC's tick runs.
    When the observer's tick ran and the DMD-MPC's tick succeeded (status 0), its
    torques are written into ``data``'s ``tau`` (the ones the next update assumes) and
    ``pending`` is set to `TAU_WRITTEN`. The controller's assumed wrench is the
    workspace's ``wrench`` block (`WRENCH_BLOCKS`).

    Args:
        data: The observer's data (`OBSERVER_BLOCKS`).
        state: The tick's measured full state (9,) (read only when ``pending``).
        q: Then the arguments of `twip.mpc.fused.tick_solve_condensed`, and its returns.
        dq: As `tick_solve_condensed`.
        yaw: As `tick_solve_condensed`.
        use_yaw: As `tick_solve_condensed`.
        x_ref: As `tick_solve_condensed`.
        W: As `tick_solve_condensed`.
        layout: As `tick_solve_condensed`.
        velocity_index: As `tick_solve_condensed`.
        sense: As `tick_solve_condensed`.
        function: As `tick_solve_condensed`.
        structs: As `tick_solve_condensed`.
        result: As `tick_solve_condensed`.
        x: As `tick_solve_condensed`.
        snapshot: As `tick_solve_condensed`.
        limit: As `tick_solve_condensed`.
        reduced: As `tick_solve_condensed`.
        plan: As `tick_solve_condensed`.

    Returns:
        What `tick_solve_condensed` returns, then the assumed wrench's accelerations
        (s̈_b [m/s²], φ̈ [rad/s²]).
    """
    wrench = _vector(W, layout, WRENCH)
    observed = data[_PENDING] > 0.5
    if observed:
        data[_PENDING] = 0.0
        for i in range(9):
            data[_MEASURED + i] = state[i]
        observer_tick(data)
        write_wrench(wrench, data[_ESTIMATE], data[_ESTIMATE + 1], W, layout)
    status, phi_c, exitflag, iterations, tau_r, tau_l = tick_solve_condensed(
        q, dq, yaw, use_yaw, x_ref, W, layout, velocity_index, sense, function, structs,
        result, x, snapshot, limit, reduced, plan)
    if observed and status == 0:
        data[_TAU], data[_TAU + 1] = tau_r, tau_l
        data[_PENDING] = TAU_WRITTEN
    return (status, phi_c, exitflag, iterations, tau_r, tau_l, wrench[_W_ACC],
            wrench[_W_ACC + 1])
