r"""The MuJoCo plant's observation, compiled: state, ground forces, slip, contact, body velocity.

[`observe_arrays`][twip.plants.mujoco.observation.observe_arrays] computes in one
compiled call, from MuJoCo's arrays after ``mj_forward``, what
[`MujocoPlant.observe`][twip.plants.mujoco.plant.MujocoPlant.observe] reports, in the same
conventions and by the same formulas as the plant's Python methods (which stay the
reference, and the path without numba or MuJoCo's C library):

* the state: pitch φ and yaw ψ of the body frame $P^\top R$ in the floor's frame
  (unwrapped against the last reading), the pitch rate about the heading's left axis
  over the roll's cosine, the axle midpoint's position, θ_j = φ + hinge angle;
* the floor's force on each wheel, summed over its contacts (MuJoCo's
  ``mj_contactForce``, called as C), resolved in the heading frame (forward, left, up);
* each wheel's slip: the speed of its material point at its first contact, normal
  component removed;
* the body velocity ``[v, ψ̇]`` of the axle midpoint.

The point velocities come from MuJoCo's com-based body velocities ``cvel`` (angular,
linear, about the root's subtree centre of mass): $v = v_c + \omega\times(p - c)$,
which is what ``mj_jac(p) @ qvel`` sums, in another order (the two agree to rounding).
The answer is one (`OBSERVATION_SIZE`,) float64 array laid out as the ``O_*`` slices.
"""

from __future__ import annotations

import math

import numpy as np

from twip._jit import jit
from twip.model import State
from twip.plants.mujoco.forces import call_contact_force

#: Layout of the output of [`observe_arrays`][twip.plants.mujoco.observation.observe_arrays]: the
#: state (9, [`twip.model.State`][twip.model.State] order), the tangential and normal ground forces
#: ``[right, left]`` in [N], the lateral force in [N], the slip speeds in [m/s], the contact flags
#: (1.0 / 0.0) and the body velocity ``[v, ψ̇]`` in [m/s] and [rad/s].
O_STATE, O_TANGENTIAL, O_NORMAL = slice(0, 9), slice(9, 11), slice(11, 13)
O_LATERAL, O_SLIP, O_CONTACT, O_BODY_VELOCITY = 13, slice(14, 16), slice(16, 18), slice(18, 20)
#: Length of the output.
OBSERVATION_SIZE: int = 20
#: Indices into the kernel's ``ids`` (int64): the body, the wheel bodies [right, left],
#: the hinges' qpos and DoF addresses [right, left], the floor geom, the wheels'
#: contact geoms [right, left] and the bodies' root (the free body).
(I_BODY, I_WHEEL_R, I_WHEEL_L, I_QPOS_R, I_QPOS_L, I_DOF_R, I_DOF_L, I_FLOOR, I_GEOM_R,
 I_GEOM_L, I_ROOT) = range(11)
#: Length of ``ids``.
OBSERVE_ID_SIZE: int = 11

_X, _Y, _PSI, _PHI, _DPHI = int(State.X), int(State.Y), int(State.PSI), int(State.PHI), int(
    State.DPHI)
_THETA = (int(State.THETA_R), int(State.THETA_L))
_DTHETA = (int(State.DTHETA_R), int(State.DTHETA_L))
_TWO_PI: float = 2.0 * math.pi


@jit
def _unwrap(angle, last):
    """``angle`` in [rad] moved by whole turns to within π of ``last`` (the plant's ``_wrap``)."""
    return last + ((angle - last + math.pi) % _TWO_PI - math.pi)


@jit
def _point_velocity(cvel, subtree_com, body, root, point):
    """Velocity in [m/s] (world axes) of the material point ``point`` of ``body``."""
    out = np.empty(3)
    w0, w1, w2 = cvel[body, 0], cvel[body, 1], cvel[body, 2]
    r0 = point[0] - subtree_com[root, 0]
    r1 = point[1] - subtree_com[root, 1]
    r2 = point[2] - subtree_com[root, 2]
    out[0] = cvel[body, 3] + (w1 * r2 - w2 * r1)
    out[1] = cvel[body, 4] + (w2 * r0 - w0 * r2)
    out[2] = cvel[body, 5] + (w0 * r1 - w1 * r0)
    return out


@jit
def _attitude(plane, xmat, qvel, body, phi_last, psi_last, out):
    """Write ψ, φ and φ̇ into ``out``; return (cos ψ, sin ψ) of the heading."""
    upright = np.zeros((3, 3))  # P^T R: the body's axes in the floor's frame
    for i in range(3):
        for j in range(3):
            for k in range(3):
                upright[i, j] += plane[k, i] * xmat[body, 3 * k + j]
    omega = np.zeros(3)  # the body's angular velocity in the floor's frame
    for i in range(3):
        for k in range(3):
            omega[i] += upright[i, k] * qvel[3 + k]
    psi = _unwrap(math.atan2(-upright[0, 1], upright[1, 1]), psi_last)
    c, s = math.cos(psi), math.sin(psi)
    # R = R_z(ψ) R_x(ρ) R_y(φ): the first row of R_z(ψ)ᵀR is (cos φ, 0, sin φ)
    top0 = c * upright[0, 0] + s * upright[1, 0] + 0.0 * upright[2, 0]
    top2 = c * upright[0, 2] + s * upright[1, 2] + 0.0 * upright[2, 2]
    out[_PSI] = psi
    out[_PHI] = _unwrap(math.atan2(top2, top0), phi_last)
    roll_cos = math.sqrt(max(1.0 - upright[2, 1] ** 2, 1e-12))
    out[_DPHI] = (-s * omega[0] + c * omega[1] + 0.0 * omega[2]) / roll_cos
    return c, s


@jit
def _ground(contact_force, model, data, pairs, frames, plane, ids, c, s, force6, result, out):
    """Write the floor's forces on the wheels (heading frame) and the contact flags."""
    floor = ids[I_FLOOR]
    # to_heading = Hᵀ Pᵀ, H = [forward, left, up] = R_z(ψ)
    heading = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    to_heading = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            for k in range(3):
                to_heading[i, j] += heading[k, i] * plane[j, k]
    lateral = 0.0
    force = np.empty(3)
    for wheel in range(2):
        geom = ids[I_GEOM_R + wheel]
        tangential, normal, touching = 0.0, 0.0, 0.0
        for i in range(pairs.shape[0]):
            a, b = pairs[i, 0], pairs[i, 1]
            if (a != floor and b != floor) or (a != geom and b != geom):
                continue
            touching = 1.0
            call_contact_force(contact_force, model, data, i, result)  # into force6
            sign = 1.0 if a == floor else -1.0  # the floor's force on the wheel
            for k in range(3):  # frame rows: normal, tangent 1, tangent 2
                force[k] = sign * (frames[i, k] * force6[0] + frames[i, 3 + k] * force6[1]
                                   + frames[i, 6 + k] * force6[2])
            local = np.zeros(3)
            for r in range(3):
                for k in range(3):
                    local[r] += to_heading[r, k] * force[k]
            tangential += local[0]
            lateral += local[1]
            normal += local[2]
        out[O_TANGENTIAL.start + wheel] = tangential
        out[O_NORMAL.start + wheel] = normal
        out[O_CONTACT.start + wheel] = touching
    out[O_LATERAL] = lateral


@jit
def observe_arrays(contact_force, model, data, qpos, qvel, xmat, xpos, cvel, subtree_com, pairs,
                   positions, frames, plane, ids, phi_last, psi_last, force6, result, out):
    """Fill ``out`` (`OBSERVATION_SIZE`,) with the observation (see the module docstring).

    Args:
        contact_force: Address of MuJoCo's C ``mj_contactForce`` (see
            [`c_address`][twip.plants.mujoco.forces.c_address]).
        model: Address of the ``mjModel``.
        data: Address of the ``mjData`` the arrays are views of.
        qpos: MuJoCo's ``data.qpos`` (nq,), after ``mj_forward`` as all of these.
        qvel: ``data.qvel`` (nv,).
        xmat: ``data.xmat`` (nbody, 9), the bodies' rotations, row-major.
        xpos: ``data.xpos`` (nbody, 3) in [m].
        cvel: ``data.cvel`` (nbody, 6), com-based velocities (angular, linear).
        subtree_com: ``data.subtree_com`` (nbody, 3) in [m].
        pairs: ``data.contact.geom`` (ncon, 2).
        positions: ``data.contact.pos`` (ncon, 3) in [m].
        frames: ``data.contact.frame`` (ncon, 9).
        plane: P (3, 3), the floor's axes as world columns.
        ids: The ``I_*`` ids (`OBSERVE_ID_SIZE`,).
        phi_last: The last pitch read in [rad] (φ is unwrapped against it).
        psi_last: The last yaw read in [rad].
        force6: Scratch (6,) for ``mj_contactForce``.
        result: The address of ``force6``'s data.
        out: The output (`OBSERVATION_SIZE`,), overwritten.
    """
    body, root = ids[I_BODY], ids[I_ROOT]
    c, s = _attitude(plane, xmat, qvel, body, phi_last, psi_last, out)
    phi, dphi = out[_PHI], out[_DPHI]
    for i in range(2):
        out[_X + i] = plane[0, i] * qpos[0] + plane[1, i] * qpos[1] + plane[2, i] * qpos[2]
    for wheel in range(2):
        out[_THETA[wheel]] = phi + qpos[ids[I_QPOS_R + wheel]]
        out[_DTHETA[wheel]] = dphi + qvel[ids[I_DOF_R + wheel]]
    _ground(contact_force, model, data, pairs, frames, plane, ids, c, s, force6, result, out)
    floor = ids[I_FLOOR]
    for wheel in range(2):  # the slip at each wheel's first contact with the floor
        geom = ids[I_GEOM_R + wheel]
        out[O_SLIP.start + wheel] = 0.0
        for i in range(pairs.shape[0]):
            a, b = pairs[i, 0], pairs[i, 1]
            if (a != floor and b != floor) or (a != geom and b != geom):
                continue
            v = _point_velocity(cvel, subtree_com, ids[I_WHEEL_R + wheel], root, positions[i])
            along = v[0] * frames[i, 0] + v[1] * frames[i, 1] + v[2] * frames[i, 2]
            t0 = v[0] - along * frames[i, 0]
            t1 = v[1] - along * frames[i, 1]
            t2 = v[2] - along * frames[i, 2]
            out[O_SLIP.start + wheel] = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
            break
    v = _point_velocity(cvel, subtree_com, body, root, xpos[body])
    forward = 0.0
    yaw_rate = 0.0
    for k in range(3):  # Pᵀ v and Pᵀ ω: along the heading's forward axis, about the normal
        forward += (c * plane[k, 0] + s * plane[k, 1]) * v[k]
        yaw_rate += plane[k, 2] * cvel[body, k]
    out[O_BODY_VELOCITY.start] = forward
    out[O_BODY_VELOCITY.start + 1] = yaw_rate
