r"""One compiled call per tick, from the measurement to the condensed QP's data.

The per-tick work of the condensed DMD-MPC is three steps
([`twip.mpc.horizon.fill_tick`][twip.mpc.horizon.fill_tick],
[`twip.mpc.condensed.condense`][twip.mpc.condensed.condense], and the clamping of the bounds that
DAQP takes). Each
compiled call costs about 0.15 µs per argument to dispatch, and ``condense`` alone has 31.
[`TickWorkspace`][twip.mpc.fused.TickWorkspace] keeps every array these steps read or write as a
view into one
contiguous float64 array, so that [`tick_condensed`][twip.mpc.fused.tick_condensed] runs all three
with nine
arguments; the numbers it computes are those of the separate kernels (the same source).

The QP's arrays (``H``, ``g``, ``C``, ``lower``, ``upper``) stay numpy arrays — views into
the workspace — that are read at every tick: writing ``qp.lower[2::3] = qp.upper[2::3] =
value`` fixes the load split $v_r - v_l$ of every step for the following solves.
A simple bound with ``lower == upper`` is handed to DAQP as an equality (sense 5).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip._jit import jit
from twip.decomposition import fill_acceleration, fill_kinematics, fill_measured_state
from twip.mpc.condensed import condense_compiled
from twip.mpc.horizon import fill_body_reference, inputs_finite
from twip.mpc.reduced import solve_condensed_qp

FloatArray = NDArray[np.float64]

#: Stand-in for an infinite bound, for DAQP (which takes no inf); as twip.solvers.BIG.
BIG: float = 1.0e20
#: DAQP's sense flag of an equality constraint.
DAQP_EQUALITY: int = 5

#: The workspace's blocks, in order; their index is the kernel's handle on them.
BLOCKS: tuple[str, ...] = (
    # tick preparation
    "geometry", "pitch", "elapsed", "acc_template", "kin_template", "state", "reference",
    "acceleration", "kinematics",
    # condensation
    "F_free", "F_rest", "F_all", "constant_acceleration", "gamma", "elapsed_steps", "S_p",
    "S_v", "q_pos", "q_vel", "SpTSp", "SvTSv", "H_input", "G_friction", "M_motor", "scalars",
    "H", "g", "C", "N", "u_bar", "lower", "upper",
    # what DAQP is handed
    "daqp_lower", "daqp_upper",
    # the assumed wrench (twip.mpc.fused_observer.WRENCH_BLOCKS), which a fused kernel sets
    "wrench",
)
(GEOMETRY, PITCH, ELAPSED, ACC_TEMPLATE, KIN_TEMPLATE, STATE, REFERENCE, ACCELERATION,
 KINEMATICS, F_FREE, F_REST, F_ALL, CONSTANT_ACCELERATION, GAMMA, ELAPSED_STEPS, S_P, S_V,
 Q_POS, Q_VEL, SPTSP, SVTSV, H_INPUT, G_FRICTION, M_MOTOR, SCALARS, H, G, C, N, U_BAR, LOWER,
 UPPER, DAQP_LOWER, DAQP_UPPER, WRENCH) = range(len(BLOCKS))


class TickWorkspace:
    """Named float64 arrays stored as views into one contiguous array.

    Args:
        arrays: Name -> initial value (1-D or 2-D), for every name of
            [`BLOCKS`][twip.mpc.fused.BLOCKS].

    Attributes:
        data: The contiguous array.
        layout: (blocks, 3) int64 ``[offset, rows, columns]`` (columns 0 for a 1-D block).
        views: Name -> the view into [`data`][twip.mpc.fused.TickWorkspace].
    """

    def __init__(self, arrays: dict[str, Any]) -> None:
        missing = [name for name in BLOCKS if name not in arrays]
        if missing:
            raise KeyError(f"workspace blocks missing: {', '.join(missing)}")
        values = [np.asarray(arrays[name], dtype=np.float64) for name in BLOCKS]
        sizes = [v.size for v in values]
        self.data = np.zeros(max(sum(sizes), 1))
        self.layout = np.zeros((len(BLOCKS), 3), dtype=np.int64)
        self.views: dict[str, FloatArray] = {}
        offset = 0
        for index, (name, value) in enumerate(zip(BLOCKS, values, strict=True)):
            if value.ndim > 2:
                raise ValueError(f"block {name} has {value.ndim} dimensions; at most 2")
            rows = value.shape[0] if value.ndim else 1
            columns = value.shape[1] if value.ndim == 2 else 0
            view = self.data[offset : offset + value.size].reshape(value.shape)
            view[...] = value
            self.layout[index] = (offset, rows, columns)
            self.views[name] = view
            offset += value.size


@jit
def _matrix(W, layout, index):
    """The 2-D block ``index`` of the workspace."""
    offset, rows, columns = layout[index, 0], layout[index, 1], layout[index, 2]
    return W[offset : offset + rows * columns].reshape((rows, columns))


@jit
def _vector(W, layout, index):
    """The 1-D block ``index`` of the workspace."""
    offset, rows = layout[index, 0], layout[index, 1]
    return W[offset : offset + rows]


@jit
def tick_condensed(q, dq, yaw, use_yaw, x_ref, W, layout, velocity_index, sense):
    """Prepare the tick and fill the condensed QP and DAQP's bounds; return (status, φ_c).

    Status 0: done; 1: an input is not finite (nothing written but the check); 2: the
    kinematics cannot be solved at this φ_c. See
    [`twip.mpc.horizon.fill_tick`][twip.mpc.horizon.fill_tick]
    and [`twip.mpc.condensed.condense`][twip.mpc.condensed.condense] for the numbers written.
    """
    if not inputs_finite(q, dq, yaw, x_ref):  # NaN or inf anywhere in the inputs
        return 1, np.nan
    geometry = _vector(W, layout, GEOMETRY)
    state = _vector(W, layout, STATE)
    reference = _matrix(W, layout, REFERENCE)
    acc = _matrix(W, layout, ACCELERATION)
    kinematics = _matrix(W, layout, KINEMATICS)
    R, Wd, L = geometry[0], geometry[1], geometry[2]
    # the tick preparation, as fill_tick
    fill_measured_state(state, q, dq, yaw, use_yaw, R, Wd, L)
    fill_body_reference(reference, x_ref, state[0], state[4], _vector(W, layout, ELAPSED),
                        _vector(W, layout, PITCH), q[0])
    phi_c = q[0]
    gain_z = -L * np.sin(phi_c) * geometry[6]  # OLQP gains of (22g), (22i)
    gain_s = L * np.cos(phi_c) * geometry[6]
    fill_acceleration(acc, _matrix(W, layout, ACC_TEMPLATE), phi_c, L, geometry[3], 0.5 * Wd,
                      geometry[4], geometry[5])
    fill_kinematics(kinematics, _matrix(W, layout, KIN_TEMPLATE), gain_z, gain_s)
    # the condensation
    scalars = _vector(W, layout, SCALARS)
    lower = _vector(W, layout, LOWER)
    upper = _vector(W, layout, UPPER)
    n = layout[H, 1]
    status = condense_compiled(
        acc, kinematics, state, reference, _matrix(W, layout, F_FREE),
        _matrix(W, layout, F_REST), _matrix(W, layout, F_ALL),
        _vector(W, layout, CONSTANT_ACCELERATION), velocity_index, _vector(W, layout, GAMMA),
        _vector(W, layout, ELAPSED_STEPS), _matrix(W, layout, S_P), _matrix(W, layout, S_V),
        _vector(W, layout, Q_POS), _vector(W, layout, Q_VEL), _matrix(W, layout, SPTSP),
        _matrix(W, layout, SVTSV), _matrix(W, layout, H_INPUT), _matrix(W, layout, G_FRICTION),
        _matrix(W, layout, M_MOTOR), scalars[0] > 0.5, scalars[1] > 0.5, scalars[2], scalars[3],
        _matrix(W, layout, H), _vector(W, layout, G), _matrix(W, layout, C), lower[n:],
        upper[n:], _matrix(W, layout, N), _matrix(W, layout, U_BAR),
    )
    if status != 0:
        return 2, phi_c
    # DAQP takes no inf; a simple bound with lower == upper is an equality
    daqp_lower = _vector(W, layout, DAQP_LOWER)
    daqp_upper = _vector(W, layout, DAQP_UPPER)
    for i in range(lower.shape[0]):
        daqp_lower[i] = max(lower[i], -BIG)
        daqp_upper[i] = min(upper[i], BIG)
        sense[i] = DAQP_EQUALITY if (i < n and lower[i] == upper[i]) else 0
    return 0, phi_c


#: Status of `tick_solve_condensed` (0 done; 1, 2 as `tick_condensed`).
SOLVE_FAILED: int = 3
#: Status of `tick_solve_condensed`: DAQP's solution or torques are not finite.
SOLUTION_NOT_FINITE: int = 4
#: The body reference's pitch column (as ``twip.references.Body.PHI``).
_PITCH_COLUMN: int = 3


def snapshot_size(layout: NDArray[np.int64]) -> int:
    """Length of the per-tick snapshot of `tick_solve_condensed` for ``layout``.

    ``[ξ (n), N (10 × n_f), ū (N−1 × 10), stacked state (20), pitch reference (N)]``.
    """
    sizes = [layout[H, 1], layout[N, 1] * layout[N, 2], layout[U_BAR, 1] * layout[U_BAR, 2],
             layout[STATE, 1], layout[REFERENCE, 1]]
    return int(sum(int(v) for v in sizes))


@jit
def tick_solve_condensed(q, dq, yaw, use_yaw, x_ref, W, layout, velocity_index, sense,
                         function, structs, result, x, snapshot, limit, reduced, plan):
    """`tick_condensed`, DAQP's C solve and the clip, in one call.

    Args:
        q: ``[φ, θ_r, θ_l]`` in [rad] (as `tick_condensed`).
        dq: Their rates in [rad/s].
        yaw: Measured yaw ψ in [rad] (used when ``use_yaw``).
        use_yaw: Whether to use ``yaw`` (else R/W (θ_r − θ_l)).
        x_ref: Body reference (N, 8).
        W: The workspace's data (`TickWorkspace.data`).
        layout: The workspace's layout.
        velocity_index: The coordinates' velocity indices (``VELOCITY_INDEX``).
        sense: (n + m,) int32 DAQP sense flags, written.
        function: Address of ``daqp_quadprog``.
        structs: (3,) int64 addresses of its result, problem and settings
            (`twip.mpc.daqp_c.DaqpCall`).
        result: The int64 view of the result struct (exit flag and iterations).
        x: (n,) DAQP's solution buffer.
        snapshot: Output (`snapshot_size`,): ξ, N, ū, the stacked state and the
            pitch reference of this tick, for the tick's record.
        limit: Torque limit τ_max in [N·m].
        reduced: The reduced QP's arrays (`twip.mpc.reduced.ReducedQP.data`).
        plan: Its plan (`twip.mpc.reduced.ReducedQP.plan`): the QP is solved by
            `twip.mpc.reduced.solve_condensed_qp`, the reduced QP first.

    Returns:
        (status, φ_c [rad], DAQP exit flag, iterations, τ_r, τ_l [N·m]): status 0 done
        (the torques ξ[0:2] clipped to ±limit); 1, 2 as `tick_condensed`;
        `SOLVE_FAILED` when DAQP reports no solution; `SOLUTION_NOT_FINITE`.
    """
    status, phi_c = tick_condensed(q, dq, yaw, use_yaw, x_ref, W, layout, velocity_index,
                                   sense)
    if status != 0:
        return status, phi_c, 0, -1, np.nan, np.nan
    exitflag, iterations = solve_condensed_qp(
        _matrix(W, layout, H), _vector(W, layout, G), _matrix(W, layout, C),
        _vector(W, layout, DAQP_UPPER), _vector(W, layout, DAQP_LOWER), sense, function,
        structs, result, x, reduced, plan)
    if exitflag != 1 and exitflag != 2:  # 1 optimal, 2 soft-optimal
        return SOLVE_FAILED, phi_c, exitflag, iterations, np.nan, np.nan
    total = 0.0
    for i in range(x.shape[0]):
        total += x[i] * x[i]
    if not total - total == 0.0:  # NaN or inf anywhere (as solution_is_usable)
        return SOLUTION_NOT_FINITE, phi_c, exitflag, iterations, np.nan, np.nan
    at = 0
    for i in range(x.shape[0]):
        snapshot[at + i] = x[i]
    at += x.shape[0]
    for block in (N, U_BAR):
        values = _matrix(W, layout, block)
        for i in range(values.shape[0]):
            for j in range(values.shape[1]):
                snapshot[at] = values[i, j]
                at += 1
    state = _vector(W, layout, STATE)
    for i in range(state.shape[0]):
        snapshot[at + i] = state[i]
    at += state.shape[0]
    reference = _matrix(W, layout, REFERENCE)
    for k in range(reference.shape[0]):
        snapshot[at + k] = reference[k, _PITCH_COLUMN]
    tau_r = min(max(x[0], -limit), limit)
    tau_l = min(max(x[1], -limit), limit)
    return 0, phi_c, exitflag, iterations, tau_r, tau_l


def entry_point(kernel: Any, *example: Any) -> Any:
    """Return ``kernel``'s compiled entry for the types of ``example`` (the kernel if not compiled).

    Calling the entry skips numba's dispatch on the argument types (about 0.15 µs an
    argument); the caller must then pass arguments of exactly those types, layouts
    (C-contiguous arrays) and dimensions.
    """
    if not hasattr(kernel, "compile"):  # numba off: the plain function
        return kernel
    import numba

    return kernel.compile(tuple(numba.typeof(value) for value in example))


def build_workspace(controller: Any) -> TickWorkspace:
    """Return the workspace of a condensed `twip.mpc.DMDMPC` and rebind its arrays.

    The controller's tick buffers and its [`CondensedQP`][twip.mpc.condensed.CondensedQP]'s
    arrays become views into the workspace, so the separate kernels (``_tick``,
    ``qp.update``) and [`tick_condensed`][twip.mpc.fused.tick_condensed] read and write the same
    numbers.
    """
    qp, b, model = controller.qp, controller._buffers, controller.model
    cfg, params = controller.config, controller.params
    arrays = {
        "geometry": controller._geometry, "pitch": controller._pitch_settings,
        "elapsed": controller._elapsed, "acc_template": model.acceleration_template,
        "kin_template": model.kinematics_template, "state": b["state"],
        "reference": b["reference"], "acceleration": b["acceleration"],
        "kinematics": b["kinematics"], "F_free": qp.F_free, "F_rest": qp.F_rest,
        "F_all": qp.F_all, "constant_acceleration": qp.constant_acceleration,
        "gamma": qp.gamma, "elapsed_steps": qp.elapsed, "S_p": qp.S_p, "S_v": qp.S_v,
        "q_pos": qp.q_pos, "q_vel": qp.q_vel, "SpTSp": qp.SpTSp, "SvTSv": qp.SvTSv,
        "H_input": qp.H_input, "G_friction": qp.G_friction, "M_motor": qp.M_motor,
        "scalars": np.array([float(cfg.friction_cone), float(cfg.motor_speed_limit),
                             params.max_motor_speed, qp.dt]),
        "H": qp.H, "g": qp.g, "C": qp.C, "N": qp.N, "u_bar": qp.u_bar,
        "lower": qp.lower, "upper": qp.upper,
        "daqp_lower": np.maximum(qp.lower, -BIG), "daqp_upper": np.minimum(qp.upper, BIG),
        "wrench": controller._wrench,
    }
    workspace = TickWorkspace(arrays)
    v = workspace.views
    for name in ("state", "reference", "acceleration", "kinematics"):
        b[name] = v[name]
    controller._geometry, controller._pitch_settings = v["geometry"], v["pitch"]
    controller._elapsed, controller._wrench = v["elapsed"], v["wrench"]
    qp.bind(v)
    return workspace
