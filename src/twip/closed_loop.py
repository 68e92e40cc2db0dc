r"""The closed loop: plant ← controller ← reference, one row of log per control tick.

Each tick of :func:`run_closed_loop`, at time :math:`t_k = k\,T`:

1. observe the plant (state, ground forces of the last step);
2. stop if the robot has fallen (:math:`|\phi| > 1.2` rad or a normal force < 0);
3. sample the reference at :math:`t_k` (for the log; the controller samples its own
   horizon);
4. ask the controller for the torques;
5. step the plant over one control period with the torques held, under the pushes.

Row k of the :class:`RunLog` holds the observation at :math:`t_k`, the reference at
:math:`t_k`, the torques commanded at :math:`t_k` (applied over
:math:`[t_k, t_{k+1})`), the ground forces reported with the observation (those at the
end of the previous step), the push force active at :math:`t_k`, and the
controller's report for that tick. The summary statistics are in :mod:`twip.metrics`.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twip.control import Controller
from twip.disturbances import Push, total_force
from twip.exceptions import ConfigError, ParameterError
from twip.model import State
from twip.paths import ArcPath
from twip.references import Body, ReferenceGenerator
from twip.simulation import Plant

FloatArray = NDArray[np.float64]

#: Pitch beyond which the robot counts as fallen, in [rad].
FALL_PITCH: float = 1.2

#: Numeric columns of the log, in order. Units: t [s]; x, y, x_ref, y_ref,
#: path_error [m]; psi, phi, theta_*, psi_ref, phi_ref, path_heading [rad]; dphi,
#: dtheta_*, dpsi, dpsi_ref [rad/s]; v, v_ref [m/s]; tau_* [N·m]; f_*, n_*, push_* [N];
#: qp_success, fallback 1 or 0; build_time_us, solve_time_us [µs].
LOG_COLUMNS: tuple[str, ...] = (
    "t",
    "x",
    "y",
    "psi",
    "phi",
    "theta_r",
    "theta_l",
    "dphi",
    "dtheta_r",
    "dtheta_l",
    "v",
    "dpsi",
    "v_ref",
    "dpsi_ref",
    "psi_ref",
    "phi_ref",
    "x_ref",
    "y_ref",
    "path_error",
    "path_heading",
    "tau_r",
    "tau_l",
    "f_r",
    "f_l",
    "n_r",
    "n_l",
    "push_fx",
    "push_fy",
    "push_fz",
    "qp_success",
    "fallback",
    "build_time_us",
    "solve_time_us",
)
#: Column index of each numeric column.
COLUMN: dict[str, int] = {name: i for i, name in enumerate(LOG_COLUMNS)}
#: Name of the text column holding the controller's status (``StepInfo.status``).
STATUS_COLUMN: str = "qp_status"

_STATE_COLUMNS: tuple[tuple[str, State], ...] = (
    ("x", State.X),
    ("y", State.Y),
    ("psi", State.PSI),
    ("phi", State.PHI),
    ("theta_r", State.THETA_R),
    ("theta_l", State.THETA_L),
    ("dphi", State.DPHI),
    ("dtheta_r", State.DTHETA_R),
    ("dtheta_l", State.DTHETA_L),
)


@dataclass
class RunLog:
    """Record of a closed-loop run: one row per control tick.

    Attributes:
        data: (rows, len(LOG_COLUMNS)) numeric columns, see :data:`LOG_COLUMNS`.
        qp_status: (rows,) controller status of each tick (``StepInfo.status``).
        control_period: Control period T in [s].
        duration: Requested duration in [s].
        controller: Name of the controller.
        fell: Whether the robot fell (the run then stopped early).
        fall_time: Time of the fall in [s], or None.
        fall_reason: Why the robot counted as fallen, or None.
        wall_time: Wall-clock time of the loop in [s].
    """

    data: FloatArray
    qp_status: NDArray[np.str_]
    control_period: float
    duration: float
    controller: str = ""
    fell: bool = False
    fall_time: float | None = None
    fall_reason: str | None = None
    wall_time: float = 0.0

    def __len__(self) -> int:
        return int(self.data.shape[0])

    def __getitem__(self, name: str) -> NDArray:
        """Return the column ``name`` (a view; ``"qp_status"`` is the text column)."""
        if name == STATUS_COLUMN:
            return self.qp_status
        try:
            return self.data[:, COLUMN[name]]
        except KeyError:
            raise KeyError(
                f"no log column {name!r}; columns are {', '.join(self.columns)}"
            ) from None

    @property
    def columns(self) -> tuple[str, ...]:
        """All column names, numeric and text."""
        return (*LOG_COLUMNS, STATUS_COLUMN)

    @property
    def simulated_time(self) -> float:
        """Simulated time covered by the log in [s] (ticks × period)."""
        return len(self) * self.control_period

    def write_csv(self, path: str | Path) -> None:
        """Write the log as CSV, a header row of column names then one row per tick."""
        with Path(path).open("w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(self.columns)
            for row, status in zip(self.data.tolist(), self.qp_status.tolist(), strict=True):
                writer.writerow([*(f"{v:.10g}" for v in row), status])

    @classmethod
    def read_csv(cls, path: str | Path, control_period: float | None = None) -> RunLog:
        """Read a log written by :meth:`write_csv` (run metadata is not in the file).

        Raises:
            ConfigError: If the file is missing or lacks a column.
        """
        path = Path(path)
        try:
            with path.open(newline="") as handle:
                rows = list(csv.reader(handle))
        except FileNotFoundError as exc:
            raise ConfigError(f"log file {str(path)!r} does not exist") from exc
        header, body = rows[0], rows[1:]
        missing = [c for c in (*LOG_COLUMNS, STATUS_COLUMN) if c not in header]
        if missing:
            raise ConfigError(f"log file {str(path)!r} lacks column(s) {', '.join(missing)}")
        index = [header.index(c) for c in LOG_COLUMNS]
        data = np.array([[float(r[i]) for i in index] for r in body]).reshape(-1, len(LOG_COLUMNS))
        status = np.array([r[header.index(STATUS_COLUMN)] for r in body], dtype=str)
        t = data[:, COLUMN["t"]]
        period = control_period if control_period else (float(t[1] - t[0]) if len(t) > 1 else 0.01)
        return cls(data=data, qp_status=status, control_period=period, duration=len(t) * period)


def fall_reason(phi: float, normal: ArrayLike | None) -> str | None:
    """Return why the robot counts as fallen, or None if it stands.

    Args:
        phi: Pitch in [rad].
        normal: Normal forces ``[n_r, n_l]`` in [N], or None if unknown.
    """
    if not math.isfinite(phi) or abs(phi) > FALL_PITCH:
        return f"|phi| = {abs(phi):.3g} rad > {FALL_PITCH} rad"
    if normal is not None:
        n = np.asarray(normal, dtype=np.float64)
        if np.any(n < 0.0):
            return f"normal force {float(np.min(n)):.3g} N < 0 (a wheel lifts off)"
    return None


def run_closed_loop(
    plant: Plant,
    controller: Controller,
    reference: ReferenceGenerator,
    duration: float,
    *,
    pushes: Sequence[Push] = (),
    initial_state: ArrayLike,
    control_period: float | None = None,
    progress: Callable[[float, float], None] | None = None,
    path: ArcPath | None = None,
) -> RunLog:
    """Run the closed loop for ``duration`` seconds and return its log.

    Args:
        plant: The plant (reset to ``initial_state`` at time 0).
        controller: The controller (reset first); called once per tick.
        reference: The reference generator (its ``reset()`` is called if it has one).
        duration: Simulated duration in [s].
        pushes: External pushes on the body.
        initial_state: Full initial state (9,), see :func:`twip.simulation.make_state`.
        control_period: Tick period in [s]; the controller's ``control_period`` if None.
        progress: Called after every tick with ``(time, duration)`` in [s].
        path: Path whose closest point fills ``x_ref, y_ref, path_error,
            path_heading`` (NaN without one).

    Returns:
        The log, truncated at the fall if the robot fell.

    Raises:
        ParameterError: If ``duration`` or ``control_period`` is not positive.
    """
    period = float(control_period if control_period is not None else controller.control_period)
    if not (math.isfinite(period) and period > 0.0):
        raise ParameterError("control_period", period, "a period > 0 s")
    if not (math.isfinite(duration) and duration > 0.0):
        raise ParameterError("duration", duration, "a duration > 0 s")
    ticks = max(1, round(duration / period))
    data = np.full((ticks, len(LOG_COLUMNS)), np.nan)
    status = np.full(ticks, "", dtype=object)
    R = plant.params.wheel_radius
    W = plant.params.wheel_distance
    pushes = tuple(pushes)
    c = COLUMN
    state_index = [(c[name], index) for name, index in _STATE_COLUMNS]

    controller.reset()
    reset_reference = getattr(reference, "reset", None)
    if callable(reset_reference):
        reset_reference()
    observation = plant.reset(initial_state, 0.0)
    fell, fall_time, reason = False, None, None
    rows = 0
    start = time.perf_counter()
    for k in range(ticks):
        row = data[k]
        state = observation.state
        t = observation.time
        row[c["t"]] = t
        for column, index in state_index:
            row[column] = state[index]
        row[c["v"]] = 0.5 * R * (state[State.DTHETA_R] + state[State.DTHETA_L])
        row[c["dpsi"]] = R / W * (state[State.DTHETA_R] - state[State.DTHETA_L])
        ground = observation.ground
        if ground is not None:
            row[c["f_r"]], row[c["f_l"]] = ground.tangential
            row[c["n_r"]], row[c["n_l"]] = ground.normal
        row[c["push_fx"] : c["push_fz"] + 1] = total_force(pushes, t)
        if path is not None:
            s_c, x_c, y_c, distance = path.closest_point(state[State.X], state[State.Y])
            row[c["x_ref"]], row[c["y_ref"]], row[c["path_error"]] = x_c, y_c, distance
            row[c["path_heading"]] = float(path.pose(s_c)[2])
        ref_row = reference.body_reference(np.array([t]), state)[0]
        row[c["v_ref"]] = ref_row[Body.DS]
        row[c["dpsi_ref"]] = ref_row[Body.DPSI]
        row[c["psi_ref"]] = ref_row[Body.PSI]
        rows = k + 1
        reason = fall_reason(state[State.PHI], None if ground is None else ground.normal)
        if reason is not None:
            fell, fall_time = True, t
            status[k] = "fallen"
            break
        tau = np.asarray(controller.control(observation, reference), dtype=np.float64)
        info = controller.info
        row[c["tau_r"]], row[c["tau_l"]] = tau
        row[c["phi_ref"]] = getattr(controller, "last_pitch_reference", math.nan)
        row[c["qp_success"]] = float(info.success)
        row[c["fallback"]] = float(info.fallback)
        row[c["build_time_us"]] = info.build_time_us
        row[c["solve_time_us"]] = info.solve_time_us
        status[k] = info.status
        observation = plant.step(tau, period, pushes)
        if progress is not None:
            progress(observation.time, duration)
    wall = time.perf_counter() - start
    return RunLog(
        data=data[:rows],
        qp_status=status[:rows].astype(str),
        control_period=period,
        duration=float(duration),
        controller=getattr(controller, "name", type(controller).__name__),
        fell=fell,
        fall_time=fall_time,
        fall_reason=reason,
        wall_time=wall,
    )
