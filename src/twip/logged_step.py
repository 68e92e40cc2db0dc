r"""The built-in plant's step and the numbers of its log row, in one compiled call.

[`logged_step`][twip.logged_step.logged_step] is the tick of the closed loop on the
built-in plant ([`TWIPPlant.step_logged`][twip.simulation.TWIPPlant.step_logged]) when
nothing between the plant and the controller needs Python per tick: it clips the
commanded torques as the plant's motors do, integrates over the control period
([`advance_plant`][twip.model.advance_plant]: every push edge on a piece boundary, the
ground forces at the end), writes the applied torques into the tick's row and the next
observation's columns into the next row, and says whether the next row might show a
fall. The numbers are those of the Python path to the last bit (the same compiled
integrator and ground forces, the same expressions for the derived columns, the push
force summed in the same order): only the per-tick Python is gone.

Where each number goes is the caller's: ``layout`` holds the column of each entry of
[`LoggedColumns`][twip.logged_step.LoggedColumns] (the loop passes its
[`twip.closed_loop.LOG_SCHEMA`][twip.closed_loop.LOG_SCHEMA] columns), so that this
module knows nothing of the log's schema.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from twip._jit import jit
from twip.model import advance_plant

FloatArray = NDArray[np.float64]


class LoggedColumns(IntEnum):
    """Entries of the ``layout`` of [`logged_step`][twip.logged_step.logged_step]: what it writes.

    ``TIME`` and ``STATE`` (9 columns from there, in [`twip.model.State`][twip.model.State]
    order), ``SPEED`` and ``YAW_RATE`` (R(θ̇_r + θ̇_l)/2 in [m/s], R(θ̇_r − θ̇_l)/W in
    [rad/s]), ``GROUND`` (``[f_r, f_l, n_r, n_l]`` in [N]), ``CONTACT`` (2: 1.0 where the
    normal force is > 0), ``SLIP`` (2: 0.0, the rolling model), ``PUSH`` (the summed push
    force (3,) in [N] at the row's time), ``MEASURED`` (``[x, y, ψ, φ, φ̇, v, ψ̇,
    rejected]``: the perfect sensing's view, rejected 0) go to the next row;
    ``APPLIED`` (2, the clipped torques in [N·m]) to the tick's row.
    """

    TIME = 0
    STATE = 1
    SPEED = 2
    YAW_RATE = 3
    GROUND = 4
    CONTACT = 5
    SLIP = 6
    PUSH = 7
    MEASURED = 8
    APPLIED = 9


#: Entries of the ``observed`` array of [`logged_step`][twip.logged_step.logged_step], the
#: observation at t1: the state (9, [`twip.model.State`][twip.model.State] order), the
#: ground forces (5, ``[f_r, f_l, n_r, n_l, lateral]`` in [N]), the applied torques (2,
#: in [N·m]), the contact flags (2) and the slip speeds (2, 0.0 in [m/s]).
OBSERVED_STATE, OBSERVED_GROUND, OBSERVED_APPLIED, OBSERVED_CONTACT, OBSERVED_SLIP = (
    0, 9, 14, 16, 18)
#: Length of the ``observed`` array.
OBSERVED_SIZE: int = 20

#: Flags returned by [`logged_step`][twip.logged_step.logged_step]: the next state is finite;
#: the next row might show a fall (|φ| beyond the limit, a normal force < 0, or φ not
#: finite: the loop's `twip.closed_loop.fall_reason` decides).
FLAG_FINITE: int = 1
FLAG_MAYBE_FALLEN: int = 2


@jit
def logged_step(k, y, t0, t1, tau, max_torque, table, rtol, atol, step_size, R, W,
                fall_pitch, layout, row, next_row, observed, applied):
    """Step the built-in plant over [t0, t1] and write the log's numbers (see the module).

    Args:
        k: [`TWIPModel.constants`][twip.model.TWIPModel].
        y: Full state (9,) at t0; overwritten by the state at t1 on success.
        t0: Start time in [s].
        t1: End time in [s].
        tau: Commanded torques (2,) in [N·m], finite.
        max_torque: Torque limit in [N·m] (inf: no saturation).
        table: Pushes (n, 8) of [`advance_plant`][twip.model.advance_plant].
        rtol: Relative tolerance.
        atol: Absolute tolerance.
        step_size: Last accepted step size in [s], or 0.
        R: Wheel radius in [m].
        W: Wheel distance in [m].
        fall_pitch: Pitch in [rad] beyond which the next row is flagged.
        layout: Column (int64) of each [`LoggedColumns`][twip.logged_step.LoggedColumns] entry.
        row: The tick's log row (the applied torques go there).
        next_row: The next row (the observation at t1 goes there).
        observed: Out: the observation at t1 (`OBSERVED_SIZE`,), at the `OBSERVED_STATE`
            ... `OBSERVED_SLIP` entries; the ground forces as
            [`ground_reaction`][twip.model.ground_reaction].
        applied: Out: the applied (clipped) torques (2,) in [N·m], on success.

    Neither the rows, ``y`` nor ``applied`` is written when the integration fails. The
    results go to the caller's arrays, not to new ones: numba boxes each array a kernel
    returns at a cost (a call of its unpickler), about a microsecond apiece.

    Returns:
        (last accepted step size, success, start and end in [s] of the piece that
        failed, flags: `FLAG_FINITE` |
        `FLAG_MAYBE_FALLEN`).
    """
    clipped = observed[OBSERVED_APPLIED : OBSERVED_APPLIED + 2]
    for i in range(2):  # as numpy's minimum(maximum(tau, -limit), limit)
        clipped[i] = min(max(tau[i], -max_torque), max_torque)
    end, step, ok, a, b, forces = advance_plant(k, y, t0, t1, clipped, table, rtol, atol,
                                                step_size)
    if not ok:
        return step, ok, a, b, 0
    for i in range(9):
        y[i] = end[i]
        observed[OBSERVED_STATE + i] = end[i]
    for i in range(5):
        observed[OBSERVED_GROUND + i] = forces[i]
    ground = observed[OBSERVED_GROUND : OBSERVED_GROUND + 5]
    applied[0] = clipped[0]
    applied[1] = clipped[1]
    observed[OBSERVED_CONTACT] = 1.0 if ground[2] > 0.0 else 0.0
    observed[OBSERVED_CONTACT + 1] = 1.0 if ground[3] > 0.0 else 0.0
    observed[OBSERVED_SLIP] = 0.0
    observed[OBSERVED_SLIP + 1] = 0.0
    column = layout[9]
    row[column] = applied[0]
    row[column + 1] = applied[1]
    next_row[layout[0]] = t1
    column = layout[1]
    finite = True
    for i in range(9):
        next_row[column + i] = y[i]
        finite = finite and np.isfinite(y[i])
    v = 0.5 * R * (y[7] + y[8])
    w = R / W * (y[7] - y[8])
    next_row[layout[2]] = v
    next_row[layout[3]] = w
    column = layout[4]
    for i in range(4):
        next_row[column + i] = ground[i]
    next_row[layout[5]] = observed[OBSERVED_CONTACT]
    next_row[layout[5] + 1] = observed[OBSERVED_CONTACT + 1]
    next_row[layout[6]] = 0.0
    next_row[layout[6] + 1] = 0.0
    column = layout[7]
    started = False  # the sum starts from the first active push, as numpy's sum does
    for j in range(table.shape[0]):
        if table[j, 0] <= t1 < table[j, 1]:
            for i in range(3):
                if started:
                    next_row[column + i] += table[j, 2 + i]
                else:
                    next_row[column + i] = table[j, 2 + i]
            started = True
    if not started:
        for i in range(3):
            next_row[column + i] = 0.0
    column = layout[8]
    next_row[column] = y[0]
    next_row[column + 1] = y[1]
    next_row[column + 2] = y[2]
    next_row[column + 3] = y[3]
    next_row[column + 4] = y[6]
    next_row[column + 5] = v
    next_row[column + 6] = w
    next_row[column + 7] = 0.0
    flags = FLAG_FINITE if finite else 0
    if not abs(y[3]) <= fall_pitch or ground[2] < 0.0 or ground[3] < 0.0:
        flags |= FLAG_MAYBE_FALLEN
    return step, ok, a, b, flags
