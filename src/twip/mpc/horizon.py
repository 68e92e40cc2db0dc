"""What one control tick hands to either QP formulation: the frozen-pitch model and data."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip._jit import jit
from twip.decomposition import fill_acceleration, fill_kinematics, fill_measured_state
from twip.params import RobotParams

FloatArray = NDArray[np.float64]


@dataclass
class TickData:
    """Numbers that change every tick, shared by the condensed and the sparse QP.

    Attributes:
        phi_c: Measured pitch φ_c in [rad], frozen over the horizon.
        gain_z: OLQP gain a* of (22g) in [m/rad].
        gain_s: OLQP gain b* of (22i) in [m/rad].
        state: Measured stacked state (20,) ``[x_b, x_r, x_l]``, the initial condition (20).
        reference: Body reference (N, 8) for k = 1..N, its pitch column from (19).
        acceleration: (10, 10) map from the stacked input to the accelerations, at φ_c.
        kinematics: (m, 10) kinematic relations (22) on the coordinates, at φ_c.
    """

    phi_c: float
    gain_z: float
    gain_s: float
    state: FloatArray
    reference: FloatArray
    acceleration: FloatArray
    kinematics: FloatArray


def mismatch_schedule(form: str, steps: int) -> FloatArray:
    r"""Return γ_k, how the measurement's kinematic mismatch enters step k = 1..N−1.

    With the velocity form imposed for k = 2..N, the first step absorbs the mismatch
    $K\dot p_1$ of the measured rates: γ = (1, 0, 0, ...). With the position
    form, $K\dot p_{k+1} = -K\dot p_k$, so γ_k = 2(−1)^{k−1}.
    """
    if form == "velocity":
        gamma = np.zeros(steps)
        gamma[0] = 1.0
        return gamma
    return np.asarray(2.0 * (-1.0) ** np.arange(steps), dtype=np.float64)


def pitch_settings(config: Any, params: RobotParams) -> FloatArray:
    """Return the settings array of `fill_body_reference` for an MPC config.

    ``[use (19) (0/1), k_p, k_d, lean limit, position-error limit, lean offset,
    feedback-lean limit]``; the lean limit is inf when unset and atan(μ_s) for
    ``"friction"``, the position-error limit inf when unset, the feedback-lean limit
    inf until a lean offset is taken
    ([`feedback_lean_bound`][twip.mpc.horizon.feedback_lean_bound]), and the lean offset
    (the equilibrium lean against an assumed disturbance,
    [`twip.mpc.DMDMPC.set_disturbance`][twip.mpc.controller.DMDMPC.set_disturbance])
    starts at 0. (Whether positions
    are relative is the reference generator's business:
    [`twip.references.CommandReference.position_reference`][twip.references.CommandReference].)
    """
    limit = config.pitch_reference_limit
    if limit is None:
        limit = math.inf
    elif limit == "friction":
        limit = math.atan(params.friction_coefficient)
    position_limit = config.position_error_limit
    return np.array([float(config.pitch_reference), config.pitch_gain_p, config.pitch_gain_d,
                     float(limit), math.inf if position_limit is None else float(position_limit),
                     0.0, math.inf])


def feedback_lean_bound(config: Any) -> float:
    """Return the bound B in [rad] on (19)'s feedback part around the lean offset (inf: none).

    It is ``config.feedback_lean_limit`` (inf when unset, or for a config without the
    field). [`pitch_settings`][twip.mpc.horizon.pitch_settings] starts it at inf: it
    bounds the feedback only around a lean offset, so a controller puts it in the
    settings when it takes one
    ([`DMDMPC.set_disturbance`][twip.mpc.controller.DMDMPC.set_disturbance]). Without
    an offset the feedback part is the whole lean, the one that holds a steady force,
    and stays as (19) prints it.
    """
    limit = getattr(config, "feedback_lean_limit", None)
    return math.inf if limit is None else float(limit)


@jit
def fill_body_reference(reference, x_ref, s_b, ds_b, elapsed, pitch):
    """Write the tick's body reference into ``reference`` (N, 8).

    The position column is used as given; with (19) on, the pitch column becomes
    φ_d + f[k], clipped at the lean limit, with the feedback
    f[k] = k_p e[k] + k_d (ṡ_ref[k] − ṡ_b) clipped at ±B where it leans the offset's way
    (f φ_d ≥ 0) and left as it is where it leans against it (it brakes against an offset
    that outlived its push); e[k] = s_ref[k] − s_b − ṡ_b (k − 1)Δt is clipped at the
    position-error limit, φ_d is the lean offset and B the feedback-lean limit (all
    beyond the paper; inf, 0 and inf give (19) as printed, and B = inf the sum
    unclipped, operation for operation).

    Args:
        reference: Output (N, 8).
        x_ref: The given body reference (N, 8).
        s_b: Measured body position (4c) in [m].
        ds_b: Its rate in [m/s].
        elapsed: (N,) times (k − 1)Δt in [s].
        pitch: Settings from [`pitch_settings`][twip.mpc.horizon.pitch_settings].
    """
    reference[:, :] = x_ref
    if pitch[0] > 0.5:  # eq. (19)
        limit, position_limit, offset = pitch[3], pitch[4], pitch[5]
        feedback_limit = pitch[6]
        for k in range(reference.shape[0]):
            error = reference[k, 0] - s_b - ds_b * elapsed[k]
            error = min(max(error, -position_limit), position_limit)
            if feedback_limit < np.inf:  # bound the feedback part around the offset
                feedback = pitch[1] * error + pitch[2] * (reference[k, 4] - ds_b)
                if feedback * offset >= 0.0:  # adding to the offset's lean: bounded
                    feedback = min(max(feedback, -feedback_limit), feedback_limit)
                value = offset + feedback
            else:  # (19) as before, summed in the same order
                value = offset + pitch[1] * error + pitch[2] * (reference[k, 4] - ds_b)
            reference[k, 3] = min(max(value, -limit), limit)
    return reference


@jit
def inputs_finite(q, dq, yaw, x_ref):
    """Return whether ``q``, ``dq``, ``yaw`` and ``x_ref`` are all finite (one sum, no copy)."""
    total = yaw
    for i in range(3):
        total += q[i] + dq[i]
    for k in range(x_ref.shape[0]):
        for j in range(x_ref.shape[1]):
            total += x_ref[k, j]
    return np.isfinite(total)


@jit
def fill_tick(q, dq, yaw, use_yaw, x_ref, geometry, pitch, elapsed, acc_template,
              kinematics_template, state, reference, acc, kinematics):
    """Prepare one tick in place; return (φ_c, a*, b*), or NaNs if an input is not finite.

    Writes the measured stacked state (4), (12), the body reference with the pitch
    reference (19), the acceleration map at φ_c and the kinematic relations (22) with
    the OLQP gains.

    Args:
        q: ``[φ, θ_r, θ_l]`` in [rad].
        dq: Their rates in [rad/s].
        yaw: Measured yaw in [rad], used if ``use_yaw``.
        use_yaw: Take ``yaw`` rather than R/W (θ_r − θ_l).
        x_ref: Body reference (N, 8) as given.
        geometry: ``[R, W, L, I_yy, I_xx, I_zz, κ]`` (κ the OLQP shrink factor).
        pitch: Settings from [`pitch_settings`][twip.mpc.horizon.pitch_settings].
        elapsed: (N,) times (k − 1)Δt in [s].
        acc_template: Constant entries of the acceleration map.
        kinematics_template: Gain-independent entries of the kinematic relations.
        state: Output (20,) stacked state.
        reference: Output (N, 8) reference.
        acc: Output (10, 10) acceleration map.
        kinematics: Output (m, 10) kinematic relations.
    """
    R, W, L = geometry[0], geometry[1], geometry[2]
    if not inputs_finite(q, dq, yaw, x_ref):
        return np.nan, np.nan, np.nan
    fill_measured_state(state, q, dq, yaw, use_yaw, R, W, L)
    fill_body_reference(reference, x_ref, state[0], state[4], elapsed, pitch)
    phi_c = q[0]
    gain_z = -L * np.sin(phi_c) * geometry[6]  # OLQP gains of (22g), (22i)
    gain_s = L * np.cos(phi_c) * geometry[6]
    fill_acceleration(acc, acc_template, phi_c, L, geometry[3], 0.5 * W, geometry[4], geometry[5])
    fill_kinematics(kinematics, kinematics_template, gain_z, gain_s)
    return phi_c, gain_z, gain_s
