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


#: Index of the lean offset φ_d [rad] in the pitch settings
#: ([`pitch_settings`][twip.mpc.horizon.pitch_settings]).
LEAN_OFFSET: int = 5
#: Index of the bound B [rad] on (19)'s feedback (inf: none).
FEEDBACK_LIMIT: int = 6
#: Index of the feedback's low-pass coefficient α = 1 − exp(−h/τ_f) per tick (0: the
#: one-sided bound around φ_d, the former rule).
FEEDBACK_FILTER: int = 7
#: Index of the feedback's slow part s [rad], the low-passed feedback (state).
FEEDBACK_SLOW: int = 8
#: Index of the lean handoff's low-pass coefficient β = 1 − exp(−h/τ_h) per tick (0: the
#: lean offset φ_d taken as it is).
LEAN_FILTER: int = 9
#: Index of the handed-over lean φ̄_d [rad], φ_d low-passed (state).
LEAN_HANDED: int = 10
#: Index of the handoff's coefficient where φ̄_d moves back toward upright, with
#: τ_h × [`LEAN_RELEASE_RATIO`][twip.mpc.horizon.LEAN_RELEASE_RATIO].
LEAN_RELEASE: int = 11
#: How much faster the handed-over lean is given back than taken (a ratio of time
#: constants): a force that ends, or an estimate that turns, lets go of (19) within
#: a tenth of τ_h.
LEAN_RELEASE_RATIO: float = 0.1
#: Index of the reach C in [rad] of the one-sided bound (0: it does not follow the body).
FEEDBACK_REACH: int = 12
#: Index of the body's lean φ̄ the bound follows: the measured pitch low-passed with
#: ``body_lean_time_constant`` (a state, advanced once a tick while the reach is on).
BODY_LEAN: int = 13
#: Index of that low-pass's coefficient γ = 1 − exp(−h/τ_φ) per tick.
BODY_LEAN_FILTER: int = 14


def pitch_settings(config: Any, params: RobotParams) -> FloatArray:
    """Return the settings array of `fill_body_reference` for an MPC config.

    ``[use (19) (0/1), k_p, k_d, lean limit, position-error limit, lean offset,
    feedback-lean limit, feedback filter α, feedback slow part s, handoff filter β,
    handed-over lean φ̄_d, handoff release filter, feedback-lean reach, body lean φ̄,
    body-lean filter γ]`` (the indices are
    [`LEAN_OFFSET`][twip.mpc.horizon.LEAN_OFFSET] ...
    [`BODY_LEAN_FILTER`][twip.mpc.horizon.BODY_LEAN_FILTER]; the reach is 0 when unset or
    the config has no such field, γ of
    [`body_lean_coefficient`][twip.mpc.horizon.body_lean_coefficient], φ̄ starts at 0);
    the lean limit is inf when unset
    and atan(μ_s) for ``"friction"``, the position-error limit inf when unset, the
    feedback-lean limit inf until a lean offset is taken
    ([`feedback_lean_bound`][twip.mpc.horizon.feedback_lean_bound]), and the lean offset
    (the equilibrium lean against an assumed disturbance,
    [`twip.mpc.DMDMPC.set_disturbance`][twip.mpc.controller.DMDMPC.set_disturbance])
    starts at 0. The filters are 1 − exp(−h/τ) for the control period h and
    ``config.feedback_lean_time_constant`` τ_f (α), ``config.lean_handoff_time_constant``
    τ_h (β) and τ_h × [`LEAN_RELEASE_RATIO`][twip.mpc.horizon.LEAN_RELEASE_RATIO]; each
    is 0 when its time constant is unset (or the config has no such field: α = 0 is the
    one-sided bound); the two states start at 0. (Whether positions
    are relative is the reference generator's business:
    [`twip.references.CommandReference.position_reference`][twip.references.CommandReference].)
    """
    limit = config.pitch_reference_limit
    if limit is None:
        limit = math.inf
    elif limit == "friction":
        limit = math.atan(params.friction_coefficient)
    position_limit = config.position_error_limit
    handoff_time = getattr(config, "lean_handoff_time_constant", None)
    handoff = (filter_coefficient(config.control_period, handoff_time),
               filter_coefficient(config.control_period, None if handoff_time is None
                                  else handoff_time * LEAN_RELEASE_RATIO))
    reach = getattr(config, "feedback_lean_reach", None)
    return np.array([float(config.pitch_reference), config.pitch_gain_p, config.pitch_gain_d,
                     float(limit), math.inf if position_limit is None else float(position_limit),
                     0.0, math.inf, feedback_filter_coefficient(config), 0.0,
                     handoff[0], 0.0, handoff[1], 0.0 if reach is None else float(reach),
                     0.0, body_lean_coefficient(config)])


def body_lean_coefficient(config: Any) -> float:
    """Return γ = 1 − exp(−h/τ_φ), the per-tick low-pass of the body lean the reach follows.

    h is ``config.control_period`` in [s] and τ_φ ``config.body_lean_time_constant`` in
    [s]; 1 (the measured pitch itself) when τ_φ is unset or the config has no such field.
    """
    time_constant = getattr(config, "body_lean_time_constant", None)
    return 1.0 if time_constant is None else filter_coefficient(config.control_period,
                                                                time_constant)


def feedback_filter_coefficient(config: Any) -> float:
    """Return α = 1 − exp(−h/τ_f), the per-tick low-pass of (19)'s feedback (0: none).

    h is ``config.control_period`` in [s] and τ_f ``config.feedback_lean_time_constant``
    in [s]; 0 when τ_f is unset (or the config has no such field): then the bound is the
    one-sided one around φ_d
    ([`fill_body_reference`][twip.mpc.horizon.fill_body_reference]).
    """
    return filter_coefficient(config.control_period,
                              getattr(config, "feedback_lean_time_constant", None))


def filter_coefficient(period: float, time_constant: float | None) -> float:
    """Return 1 − exp(−h/τ), a first-order low-pass's step for period h and τ in [s] (0: none)."""
    if time_constant is None:
        return 0.0
    return -math.expm1(-float(period) / float(time_constant))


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
def update_slow_parts(pitch, feedback):
    """One tick of the duration split; return (s [rad], the lean offset (19) takes [rad]).

    The feedback's slow part s steps toward ``feedback`` (f[1] in [rad]) by the low-pass
    α. With the lean handoff β > 0 the offset (19) takes, φ̄_d, steps toward φ_d: by β
    (τ_h) where that leans it further from upright, so that it builds up while φ_d
    persists, and by the release coefficient (τ_h ×
    [`LEAN_RELEASE_RATIO`][twip.mpc.horizon.LEAN_RELEASE_RATIO]) where it brings it back
    toward upright, so that it lets go soon after the estimate does (continuous in φ_d:
    both steps vanish at φ̄_d = φ_d). Both are updated in ``pitch``.
    """
    slow = pitch[FEEDBACK_SLOW]
    slow = slow + pitch[FEEDBACK_FILTER] * (feedback - slow)
    pitch[FEEDBACK_SLOW] = slow
    offset = pitch[LEAN_OFFSET]
    if pitch[LEAN_FILTER] > 0.0:  # the lean handed over once it has persisted
        handed = pitch[LEAN_HANDED]
        gap = offset - handed
        # away from upright: with τ_h; back toward it: with τ_h × LEAN_RELEASE_RATIO
        step = pitch[LEAN_FILTER] if gap * handed >= 0.0 else pitch[LEAN_RELEASE]
        handed = handed + step * gap
        pitch[LEAN_HANDED] = handed
        offset = handed
    return slow, offset


@jit
def fill_body_reference(reference, x_ref, s_b, ds_b, elapsed, pitch, phi):
    r"""Write the tick's body reference into ``reference`` (N, 8).

    The position column is used as given; with (19) on, the pitch column becomes the
    lean offset plus the feedback f[k] = k_p e[k] + k_d (ṡ_ref[k] − ṡ_b), bounded, and
    clipped at the lean limit; e[k] = s_ref[k] − s_b − ṡ_b (k − 1)Δt is clipped at the
    position-error limit, φ_d is the lean offset and B the feedback-lean limit (all
    beyond the paper; inf, 0 and inf give (19) as printed, and B = inf the sum
    unclipped, operation for operation). With a finite B (once a lean offset is taken)
    the feedback is bounded in one of two ways:

    - filter coefficient α = 0 (the one-sided rule): f[k] clipped at ±b where it leans
      the offset's way (f φ_d ≥ 0), left as it is where it leans against it; b = B, or,
      with a reach C > B, b = min(max(B, B + d), C), d = (φ̄ − φ_d) sign f[k] the body's
      own lean past the offset in the feedback's direction, φ̄ the measured pitch φ
      low-passed with τ_φ (``body_lean_time_constant``, a step γ once a call): the
      bound follows a body that has come to lean into the feedback, B ahead of it, and
      not the swing of a catch through it;
    - α > 0, a push told from a steady force by its duration: once a call (a tick)
      [`update_slow_parts`][twip.mpc.horizon.update_slow_parts] steps the feedback's
      slow part s (f[1] low-passed with τ_f) and the handed-over lean φ̄_d (φ_d
      low-passed, with τ_h away from upright and ten times faster back toward it; φ_d
      itself without a handoff), and

    $$
    \phi_{ref}[k] = \bar\phi_d + s + \mathrm{clip}(f[k] - s, \pm B),
    $$

    continuous in every input and the same whatever φ_d's sign: what lasts (a steady
    force's lean, the braking it needs under model error) passes, and a push's
    fast feedback adds at most B to it.

    Args:
        reference: Output (N, 8).
        x_ref: The given body reference (N, 8).
        s_b: Measured body position (4c) in [m].
        ds_b: Its rate in [m/s].
        elapsed: (N,) times (k − 1)Δt in [s].
        pitch: Settings from [`pitch_settings`][twip.mpc.horizon.pitch_settings] (its
            slow parts updated in place).
        phi: The measured pitch φ in [rad] (low-passed into the body lean φ̄).
    """
    reference[:, :] = x_ref
    if pitch[FEEDBACK_REACH] > 0.0:  # the body's lean the bound follows, once a tick
        pitch[BODY_LEAN] += pitch[BODY_LEAN_FILTER] * (phi - pitch[BODY_LEAN])
    if pitch[0] > 0.5:  # eq. (19)
        limit, position_limit, offset = pitch[3], pitch[4], pitch[LEAN_OFFSET]
        feedback_limit, split = pitch[FEEDBACK_LIMIT], pitch[FEEDBACK_FILTER] > 0.0
        slow = 0.0
        if feedback_limit < np.inf and split:  # the slow parts, once a tick
            error = reference[0, 0] - s_b - ds_b * elapsed[0]
            error = min(max(error, -position_limit), position_limit)
            slow, offset = update_slow_parts(
                pitch, pitch[1] * error + pitch[2] * (reference[0, 4] - ds_b))
        for k in range(reference.shape[0]):
            error = reference[k, 0] - s_b - ds_b * elapsed[k]
            error = min(max(error, -position_limit), position_limit)
            if feedback_limit < np.inf:  # bound the feedback part around the offset
                feedback = pitch[1] * error + pitch[2] * (reference[k, 4] - ds_b)
                if split:  # the slow part free, the fast rest bounded
                    fast = min(max(feedback - slow, -feedback_limit), feedback_limit)
                    value = offset + (slow + fast)
                else:
                    if feedback * offset >= 0.0:  # adding to the offset's lean: bounded
                        bound = feedback_limit
                        if pitch[FEEDBACK_REACH] > bound:  # B ahead of the body, up to C
                            lean = pitch[BODY_LEAN]
                            past = lean - offset if feedback >= 0.0 else offset - lean
                            bound = min(max(bound, bound + past), pitch[FEEDBACK_REACH])
                        feedback = min(max(feedback, -bound), bound)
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
    fill_body_reference(reference, x_ref, state[0], state[4], elapsed, pitch, q[0])
    phi_c = q[0]
    gain_z = -L * np.sin(phi_c) * geometry[6]  # OLQP gains of (22g), (22i)
    gain_s = L * np.cos(phi_c) * geometry[6]
    fill_acceleration(acc, acc_template, phi_c, L, geometry[3], 0.5 * W, geometry[4], geometry[5])
    fill_kinematics(kinematics, kinematics_template, gain_z, gain_s)
    return phi_c, gain_z, gain_s
