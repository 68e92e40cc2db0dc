r"""The closed loop: plant → sensing → controller → (delay) → plant, one log row per tick.

Each tick $k$ of a [`ClosedLoop`][twip.closed_loop.ClosedLoop], at simulated time $t_k = k\,T$:

1. observe the plant: the *true* observation (state, ground forces, contact, slip);
2. stop if the robot has fallen, judged on the true state ($|\phi| > 1.2$ rad or
   a normal force < 0 on a plant that cannot lift a wheel);
3. hand the true observation to the [`Sensing`][twip.closed_loop.Sensing] (by default
   [`PerfectSensing`][twip.closed_loop.PerfectSensing], which passes it through): its answer is what
   the
   controller sees; a non-finite answer is rejected and the last good one held;
4. wait for the tick's deadline on the [`Clock`][twip.closed_loop.Clock] (by default
   [`SimulatedClock`][twip.closed_loop.SimulatedClock], which never waits; a wall clock makes the
   loop real time);
5. ask the controller for the torques, given the measured observation and the
   reference;
6. step the plant over one control period under the pushes. With an
   ``actuation_delay`` d the new torque reaches the plant d seconds after it was
   commanded: the plant applies the previous torque over $[t_k, t_k + d)$ and the
   new one from then on, by separate plant steps (exact, not rounded to ticks).

Row k of the [`RunLog`][twip.closed_loop.RunLog] holds the true observation at $t_k$, the measured
one, the reference at $t_k$, the torques commanded at $t_k$, the ground
forces reported with the observation (those at the end of the previous step), the push
force active at $t_k$, the controller's report and the tick's lateness. Every
column's unit is in [`COLUMN_UNITS`][twip.closed_loop.COLUMN_UNITS]. A run that ends badly (an
exception from the
controller or the plant, or an interrupt) keeps its rows: [`RunLog.error`][twip.closed_loop.RunLog]
says what
happened. The summary statistics are in [`twip.metrics`][twip.metrics].

On the built-in plant with nothing between it and the controller that needs Python
per tick (its compiled integrator, perfect sensing, the simulated clock, no actuation
delay, no tick observers) step 6 and the observation's and measurement's columns of
the next row are one compiled call
([`TWIPPlant.step_logged`][twip.simulation.TWIPPlant.step_logged]). On every plant the
columns of a [`CommandReference`][twip.references.CommandReference] (time only) are
filled in one vectorised call per chunk when the log is read (unless the log is spooled
to a file): the same numbers to the last bit (tested), without the per-tick Python.
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twip.control import Controller
from twip.disturbances import Push, PushSchedule, total_force
from twip.exceptions import ConfigError, ParameterError
from twip.log_store import LogStore
from twip.logged_step import FLAG_FINITE, FLAG_MAYBE_FALLEN, LoggedColumns
from twip.model import State
from twip.paths import ArcPath
from twip.references import Body, CommandReference, ReferenceGenerator
from twip.simulation import Observation, Plant, TWIPPlant

FloatArray = NDArray[np.float64]

#: Pitch beyond which the robot counts as fallen, in [rad].
FALL_PITCH: float = 1.2

#: The numeric columns of the log: (name, unit, meaning). Angles in [rad] and rates in
#: [rad/s] follow [`twip.model.State`][twip.model.State]; "true" columns are the plant's state,
#: ``meas_*`` columns what the controller was given.
LOG_SCHEMA: tuple[tuple[str, str, str], ...] = (
    ("t", "s", "time of the tick"),
    ("x", "m", "true axle-midpoint position, ground frame x"),
    ("y", "m", "true axle-midpoint position, ground frame y"),
    ("psi", "rad", "true yaw, counter-clockwise seen from above"),
    ("phi", "rad", "true pitch of the axle-to-CoM line, + leans forward"),
    ("theta_r", "rad", "true right wheel angle from the vertical, + rolls forward"),
    ("theta_l", "rad", "true left wheel angle from the vertical, + rolls forward"),
    ("dphi", "rad/s", "true pitch rate"),
    ("dtheta_r", "rad/s", "true right wheel rate"),
    ("dtheta_l", "rad/s", "true left wheel rate"),
    ("v", "m/s", "true forward speed of the axle midpoint, R (dtheta_r + dtheta_l) / 2"),
    ("dpsi", "rad/s", "true yaw rate, R (dtheta_r - dtheta_l) / W"),
    ("meas_x", "m", "measured x, as given to the controller"),
    ("meas_y", "m", "measured y"),
    ("meas_psi", "rad", "measured yaw"),
    ("meas_phi", "rad", "measured pitch"),
    ("meas_dphi", "rad/s", "measured pitch rate"),
    ("meas_v", "m/s", "measured forward speed (from the measured wheel rates)"),
    ("meas_dpsi", "rad/s", "measured yaw rate (from the measured wheel rates)"),
    ("measurement_rejected", "1/0", "the sensing gave non-finite values; the last good held"),
    ("v_ref", "m/s", "forward-velocity reference"),
    ("dpsi_ref", "rad/s", "yaw-rate reference"),
    ("psi_ref", "rad", "yaw reference"),
    ("phi_ref", "rad", "pitch reference of the controller (eq. (19) for the DMD-MPC)"),
    ("x_ref", "m", "closest point of the path, x (NaN without a path)"),
    ("y_ref", "m", "closest point of the path, y"),
    ("path_error", "m", "distance to the path"),
    ("path_heading", "rad", "heading of the path at its closest point"),
    ("tau_r", "N·m", "commanded right motor torque on the body"),
    ("tau_l", "N·m", "commanded left motor torque on the body"),
    ("applied_tau_r", "N·m", "right motor torque the plant reports it applied over the tick "
     "(Observation.applied_torque: after its saturation; with a delay, the tick's last part)"),
    ("applied_tau_l", "N·m", "left motor torque the plant applied over the tick"),
    ("f_r", "N", "tangential ground force on the right wheel, heading frame, + forward"),
    ("f_l", "N", "tangential ground force on the left wheel"),
    ("n_r", "N", "normal ground force on the right wheel, + pushes up"),
    ("n_l", "N", "normal ground force on the left wheel"),
    ("contact_r", "1/0", "right wheel touches the ground (NaN: unknown)"),
    ("contact_l", "1/0", "left wheel touches the ground"),
    ("slip_r", "m/s", "slip speed of the right wheel's contact point (0 when rolling)"),
    ("slip_l", "m/s", "slip speed of the left wheel's contact point"),
    ("push_fx", "N", "push force at t, heading frame forward"),
    ("push_fy", "N", "push force at t, heading frame left"),
    ("push_fz", "N", "push force at t, up"),
    ("qp_success", "1/0", "the controller's optimization succeeded"),
    ("fallback", "1/0", "the torques came from the controller's fallback policy"),
    ("build_time_us", "µs", "time to build or update the controller's problem"),
    ("solve_time_us", "µs", "time in the controller's solver"),
    ("lateness_us", "µs", "how late the tick started on the loop's clock (0 in simulated time)"),
)
#: Numeric columns of the log, in order.
LOG_COLUMNS: tuple[str, ...] = tuple(name for name, _, _ in LOG_SCHEMA)
#: Unit of each numeric column ("1/0" for flags).
COLUMN_UNITS: dict[str, str] = {name: unit for name, unit, _ in LOG_SCHEMA}
#: Column index of each numeric column.
COLUMN: dict[str, int] = {name: i for i, name in enumerate(LOG_COLUMNS)}
#: Name of the text column holding the controller's status (``StepInfo.status``).
STATUS_COLUMN: str = "qp_status"
#: Columns of the wheels' slip speeds ``[right, left]`` in [m/s].
SLIP_COLUMNS: tuple[str, str] = ("slip_r", "slip_l")
#: Most ticks a loop keeps in its log (10⁷ ticks: 28 h at 100 Hz, about 4 GB).
MAX_TICKS: int = 10_000_000

# where the loop writes: the first column of each contiguous group (see LOG_SCHEMA)
_T, _X, _V, _DPSI = COLUMN["t"], COLUMN["x"], COLUMN["v"], COLUMN["dpsi"]
_MEAS = COLUMN["meas_x"]  # meas_x, meas_y, meas_psi, meas_phi, meas_dphi, meas_v, ...
_MEASURED_STATE = np.array([State.X, State.Y, State.PSI, State.PHI, State.DPHI])
_REF = COLUMN["v_ref"]  # v_ref, dpsi_ref, psi_ref, phi_ref
_PATH = COLUMN["x_ref"]  # x_ref, y_ref, path_error, path_heading
_TAU = COLUMN["tau_r"]
_APPLIED = COLUMN["applied_tau_r"]
_F = COLUMN["f_r"]  # f_r, f_l, n_r, n_l
_CONTACT = COLUMN["contact_r"]
_SLIP = COLUMN["slip_r"]
_PUSH = COLUMN["push_fx"]
_QP = COLUMN["qp_success"]  # qp_success, fallback, build_time_us, solve_time_us
_LATENESS = COLUMN["lateness_us"]
_CONTIGUOUS: tuple[tuple[str, ...], ...] = (
    ("x", "y", "psi", "phi", "theta_r", "theta_l", "dphi", "dtheta_r", "dtheta_l"),
    ("meas_x", "meas_y", "meas_psi", "meas_phi", "meas_dphi", "meas_v", "meas_dpsi",
     "measurement_rejected"),
    ("v_ref", "dpsi_ref", "psi_ref", "phi_ref"),
    ("x_ref", "y_ref", "path_error", "path_heading"),
    ("tau_r", "tau_l", "applied_tau_r", "applied_tau_l", "f_r", "f_l", "n_r", "n_l",
     "contact_r", "contact_l", "slip_r", "slip_l", "push_fx", "push_fy", "push_fz",
     "qp_success", "fallback", "build_time_us", "solve_time_us"),
)
for _group in _CONTIGUOUS:  # the loop's slice writes rely on this layout
    if [COLUMN[name] for name in _group] != list(range(COLUMN[_group[0]],
                                                       COLUMN[_group[0]] + len(_group))):
        raise ImportError(f"LOG_SCHEMA must keep {_group} contiguous")
# the columns the built-in plant's compiled step writes (twip.logged_step.LoggedColumns order)
_LOGGED_LAYOUT = np.zeros(len(LoggedColumns), dtype=np.int64)
for _entry, _column in ((LoggedColumns.TIME, _T), (LoggedColumns.STATE, _X),
                        (LoggedColumns.SPEED, _V), (LoggedColumns.YAW_RATE, _DPSI),
                        (LoggedColumns.GROUND, _F), (LoggedColumns.CONTACT, _CONTACT),
                        (LoggedColumns.SLIP, _SLIP), (LoggedColumns.PUSH, _PUSH),
                        (LoggedColumns.MEASURED, _MEAS), (LoggedColumns.APPLIED, _APPLIED)):
    _LOGGED_LAYOUT[_entry] = _column


@dataclass
class RunLog:
    """Record of a closed-loop run: one row per control tick.

    Attributes:
        data: (rows, len(LOG_COLUMNS)) numeric columns, see
            [`LOG_SCHEMA`][twip.closed_loop.LOG_SCHEMA].
        qp_status: (rows,) controller status of each tick (``StepInfo.status``).
        control_period: Control period T in [s].
        duration: Requested duration in [s].
        controller: Name of the controller.
        fell: Whether the robot fell (the run then stopped early).
        fall_time: Time of the fall in [s], or None.
        fall_reason: Why the robot counted as fallen, or None.
        wall_time: Wall-clock time of the loop in [s].
        error: Why the run ended early other than by a fall (an exception from the
            controller or the plant, an interrupt), or None.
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
    error: str | None = None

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
    def slip(self) -> FloatArray:
        """(rows, 2) slip speeds ``[right, left]`` in [m/s]."""
        return self.data[:, [COLUMN["slip_r"], COLUMN["slip_l"]]]

    @property
    def simulated_time(self) -> float:
        """Simulated time covered by the log in [s] (ticks × period)."""
        return len(self) * self.control_period

    @property
    def ended_early(self) -> bool:
        """Whether the run stopped before its duration (a fall or an error)."""
        return self.fell or self.error is not None

    def to_pandas(self) -> Any:
        """Return the log as a ``pandas.DataFrame`` (needs pandas), one column per column.

        The units are in ``frame.attrs["units"]``.

        Raises:
            ImportError: If pandas is not installed (the message names the install).
        """
        try:
            import pandas as pd
        except ImportError as exc:
            raise ImportError(
                'RunLog.to_pandas needs pandas: pip install "twip-mpc[frames]"') from exc
        frame = pd.DataFrame(self.data, columns=list(LOG_COLUMNS))
        frame[STATUS_COLUMN] = self.qp_status
        frame.attrs["units"] = dict(COLUMN_UNITS)
        return frame

    def write_csv(self, path: str | Path) -> Path:
        """Write the log as CSV (a header row of names, then one row per tick).

        The units and meaning of every column go to a sidecar JSON file beside it
        (``log.csv`` → ``log.schema.json``). Returns the sidecar's path.
        """
        path = Path(path)
        with path.open("w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(self.columns)
            # one %-format per row (the numbers never need quoting), the text as csv quotes it
            numbers = ",".join(["%.10g"] * self.data.shape[1]) + ","
            quoted: dict[str, str] = {}
            lines: list[str] = []
            for row, status in zip(self.data.tolist(), self.qp_status.tolist(), strict=True):
                text = quoted.get(status)
                if text is None:
                    text = quoted[status] = _csv_field(status)
                lines.append(numbers % tuple(row) + text)
            handle.write("".join(lines))
        schema = schema_path(path)
        schema.write_text(json.dumps(log_schema(), indent=2) + "\n")
        return schema

    @classmethod
    def read_csv(cls, path: str | Path, control_period: float | None = None) -> RunLog:
        """Read a log written by `write_csv` (run metadata is not in the file).

        Columns missing from an older log read as NaN.

        Raises:
            ConfigError: If the file is missing, empty, or lacks the time column.
        """
        path = Path(path)
        try:
            with path.open(newline="") as handle:
                rows = list(csv.reader(handle))
        except FileNotFoundError as exc:
            raise ConfigError(f"log file {str(path)!r} does not exist") from exc
        if not rows or "t" not in rows[0]:
            raise ConfigError(f"log file {str(path)!r} has no header with a 't' column")
        header, body = rows[0], rows[1:]
        data = np.full((len(body), len(LOG_COLUMNS)), np.nan)
        for j, name in enumerate(LOG_COLUMNS):
            if name in header:
                index = header.index(name)
                data[:, j] = [float(r[index]) for r in body]
        if STATUS_COLUMN in header:
            index = header.index(STATUS_COLUMN)
            status = np.array([r[index] for r in body], dtype=str)
        else:
            status = np.full(len(body), "", dtype=str)
        t = data[:, COLUMN["t"]]
        period = control_period if control_period else (float(t[1] - t[0]) if len(t) > 1 else 0.01)
        return cls(data=data, qp_status=status, control_period=period, duration=len(t) * period)


def _csv_field(text: str) -> str:
    """Return ``text`` as the last field of a line, as `csv.writer` writes it (line end too)."""
    buffer = io.StringIO()
    csv.writer(buffer).writerow(["", text])
    return buffer.getvalue()[1:]


def schema_path(csv_path: str | Path) -> Path:
    """Return the path of the JSON sidecar that documents a log CSV's columns."""
    path = Path(csv_path)
    return path.with_name(path.stem + ".schema.json")


def log_schema() -> dict[str, Any]:
    """Return the description of the log's columns: name, unit and meaning of each."""
    columns = [{"name": name, "unit": unit, "description": text} for name, unit, text in LOG_SCHEMA]
    columns.append({"name": STATUS_COLUMN, "unit": "text",
                    "description": "the controller's status of the tick"})
    return {"format": "twip run log", "columns": columns}


def fall_reason(phi: float, normal: ArrayLike | None) -> str | None:
    """Return why the robot counts as fallen, or None if it stands.

    Args:
        phi: Pitch in [rad].
        normal: Normal forces ``[n_r, n_l]`` in [N], or None if unknown.
    """
    if not math.isfinite(phi) or abs(phi) > FALL_PITCH:
        return f"|phi| = {abs(phi):.3g} rad > {FALL_PITCH} rad"
    if normal is not None:
        # the array's own reduction (as np.min, NaN included), without numpy's dispatch
        lowest = float(normal.min() if isinstance(normal, np.ndarray) else np.min(normal))
        if lowest < 0.0:
            return f"normal force {lowest:.3g} N < 0 (a wheel lifts off)"
    return None


# --- the seams of the loop -------------------------------------------------------------------


@runtime_checkable
class Sensing(Protocol):
    """What the controller sees: a map from the plant's true observation to its view.

    Sensor models, latency and state estimators implement this. The answer is an
    [`Observation`][twip.simulation.Observation] in the package's conventions (the state
    ordered as [`twip.model.State`][twip.model.State], SI units).
    """

    def reset(self, observation: Observation) -> None:
        """Start again from the plant's observation at its reset."""
        ...

    def measure(self, observation: Observation) -> Observation:
        """Return the controller's view of the true ``observation``."""
        ...


class PerfectSensing:
    """The controller sees the plant's true observation (the default)."""

    def reset(self, observation: Observation) -> None:
        """Nothing to forget."""
        del observation

    def measure(self, observation: Observation) -> Observation:
        """Return ``observation`` itself."""
        return observation


class SensingChain:
    """Sensings in a row: each sees the view of the one before it, the first the plant's.

    The controller sees the last one's view. For example contact-aware sensing and then sensor noise
    (``SensingChain(ContactAwareSensing(params), noise)``). Every stage is reset with the
    plant's observation.

    Args:
        *stages: The sensings, in the order they act (one or more).

    Raises:
        ConfigError: If no stage is given, or a stage lacks ``reset`` or ``measure``.
    """

    def __init__(self, *stages: Sensing) -> None:
        if not stages:
            raise ConfigError("SensingChain needs one sensing or more, got none")
        for stage in stages:
            if not isinstance(stage, Sensing):
                raise ConfigError(f"a SensingChain stage must have reset(observation) and "
                                  f"measure(observation) (a Sensing), got {stage!r}")
        self.stages = tuple(stages)

    def reset(self, observation: Observation) -> None:
        """Reset every stage with the plant's ``observation``."""
        for stage in self.stages:
            stage.reset(observation)

    def measure(self, observation: Observation) -> Observation:
        """Return the last stage's view of the plant's ``observation``."""
        for stage in self.stages:
            observation = stage.measure(observation)
        return observation


@runtime_checkable
class Actuation(Protocol):
    """A stage between the controller and the plant (e.g. a motor driver's rule)."""

    def reset(self, observation: Observation) -> None:
        """Start a run at the plant's first ``observation``."""
        ...

    def command(self, tau: FloatArray, observation: Observation) -> FloatArray:
        """Return the torques [N·m] to apply for ``tau``, from the plant's own ``observation``."""
        ...


@runtime_checkable
class Clock(Protocol):
    """When the loop's ticks happen: simulated time only, or against a wall clock."""

    def start(self) -> None:
        """Start the clock; called once, just before the first tick."""
        ...

    def wait(self, time: float) -> float:
        """Block until simulated ``time`` in [s] is due; return the lateness in [s]."""
        ...


class SimulatedClock:
    """Simulated time only: the loop runs as fast as it can (the default)."""

    def start(self) -> None:
        """Nothing to start."""

    def wait(self, time: float) -> float:
        """Return at once, never late."""
        del time
        return 0.0


#: A callback run after row k of the loop's log is written: ``observer(loop, k)``.
TickObserver = Callable[["ClosedLoop", int], None]


class ClosedLoop:
    """A plant, a controller and a reference run together one tick at a time.

    Args:
        plant: The plant.
        controller: The controller; called once per tick.
        reference: The reference generator (its ``reset()`` is called if it has one).
        pushes: External pushes on the body.
        control_period: Tick period T in [s]; the controller's ``control_period`` if None.
        sensing: Between the plant and the controller
            ([`PerfectSensing`][twip.closed_loop.PerfectSensing] if None).
        actuation: Between the controller and the plant (None: the torques pass), e.g.
            [`AirborneWheelDrive`][twip.airborne_drive.AirborneWheelDrive]; the log's
            ``tau_*`` are the controller's torques, ``applied_tau_*`` the plant's.
        actuation_delay: Time from a torque command to its effect on the plant, in [s].
        clock: When ticks happen ([`SimulatedClock`][twip.closed_loop.SimulatedClock] if None).
        observers: Callbacks run after each tick's log row is written.
        path: Path whose closest point fills ``x_ref, y_ref, path_error, path_heading``.
        log_file: File the log's numeric rows stream to (raw float64, see
            [`LogStore`][twip.log_store.LogStore]): memory then stays at one chunk of
            rows however long the run, and the final `RunLog.data` maps the file
            read-only. None (the default): the rows stay in memory, in fixed chunks.

    Raises:
        ParameterError: If the period is not positive or the delay is negative.
    """

    def __init__(
        self,
        plant: Plant,
        controller: Controller,
        reference: ReferenceGenerator,
        *,
        pushes: Sequence[Push] = (),
        control_period: float | None = None,
        sensing: Sensing | None = None,
        actuation: Actuation | None = None,
        actuation_delay: float = 0.0,
        clock: Clock | None = None,
        observers: Sequence[TickObserver] = (),
        path: ArcPath | None = None,
        log_file: str | Path | None = None,
    ) -> None:
        period = float(control_period if control_period is not None
                       else controller.control_period)
        if not (math.isfinite(period) and period > 0.0):
            raise ParameterError("control_period", period, "a period > 0 s")
        delay = float(actuation_delay)
        if not (math.isfinite(delay) and delay >= 0.0):
            raise ParameterError("actuation_delay", actuation_delay, "a delay >= 0 s")
        self.plant = plant
        self.controller = controller
        self.reference = reference
        self.pushes = PushSchedule(pushes)
        self.control_period = period
        self.sensing: Sensing = sensing if sensing is not None else PerfectSensing()
        self.actuation = actuation
        self.actuation_delay = delay
        self.clock: Clock = clock if clock is not None else SimulatedClock()
        self.observers = tuple(observers)
        self.path = path
        self._R = plant.params.wheel_radius
        self._W = plant.params.wheel_distance
        self.log_file = log_file
        self._store = LogStore(len(LOG_COLUMNS))
        self._status: list[str] = []
        self.rows = 0
        self.ended = False
        self.fell = False
        self.fall_time: float | None = None
        self.fall_reason: str | None = None
        self.error: str | None = None
        self.wall_time = 0.0
        self._observation: Observation | None = None
        self._measured: Observation | None = None
        self._commands: list[tuple[float, FloatArray]] = []
        self._started = False
        self._start = 0.0
        self._tick_status = ""
        self._compiled = False
        self._flags: int | None = None
        self._pending = np.full(len(LOG_COLUMNS), np.nan)
        self._defer_reference = False
        self._reference_rows = 0
        self._references_filled = 0

    # --- the run ----------------------------------------------------------------------------
    def reset(self, initial_state: ArrayLike) -> Observation:
        """Reset the controller, the reference, the plant (to ``initial_state`` at 0), the log."""
        self.controller.reset()
        reset_reference = getattr(self.reference, "reset", None)
        if callable(reset_reference):
            reset_reference()
        observation = self.plant.reset(initial_state, 0.0)
        self.sensing.reset(observation)
        if self.actuation is not None:
            self.actuation.reset(observation)
        self._observation = observation
        self._measured = None
        self._commands = [(-math.inf, np.zeros(2))]
        self._store = LogStore(len(LOG_COLUMNS), spool=self.log_file)
        self._status = []
        self.rows = 0
        self.ended = False
        self.fell, self.fall_time, self.fall_reason = False, None, None
        self.error = None
        self.wall_time = 0.0
        self._started = False
        # the compiled path: nothing between the plant and the controller needs Python
        # (a subclass that overrides the plant's step or observe takes the Python path)
        plant_type = type(self.plant)
        self._compiled = (isinstance(self.plant, TWIPPlant) and self.plant.method == "RK45-compiled"
                          and plant_type.step is TWIPPlant.step
                          and plant_type.observe is TWIPPlant.observe
                          and type(self.sensing) is PerfectSensing
                          and type(self.clock) is SimulatedClock and not self.observers
                          and self.actuation is None and self.actuation_delay == 0.0)
        self._flags = None
        self._pending = np.full(len(LOG_COLUMNS), np.nan)
        self._pending[_LATENESS] = 0.0  # a simulated clock: never waits, never late
        # a command reference's logged columns depend on time only: they are filled when
        # the log is read (not with a spool file, whose rows must be complete when written)
        self._defer_reference = (type(self.reference) is CommandReference
                                 and self.log_file is None)
        # then a tick with a finite state and no possible fall only copies the next row
        self._steady = self._compiled and self._defer_reference and self.path is None
        self._reference_rows = 0
        self._references_filled = 0
        return observation

    def _row(self) -> FloatArray:
        """Return the next empty row of the log (a new fixed-size chunk when one is full)."""
        if self.rows >= MAX_TICKS:
            raise ParameterError("duration", self.rows * self.control_period,
                                 f"at most {MAX_TICKS} ticks per run")
        return self._store.next_row()

    def tick(self) -> bool:
        """Run one control tick and write its log row; return False once the run has ended.

        Raises:
            TwipError: If the loop was not reset first.
        """
        if self._observation is None:
            raise ConfigError("ClosedLoop.tick() before reset(initial_state)")
        if self.ended:
            return False
        wall = time.perf_counter()
        if not self._started:
            self.clock.start()
            self._started = True
            self._start = wall
        observation = self._observation
        t = observation.time
        k = self.rows
        row = self._row()
        self.rows += 1
        self._tick_status = ""
        try:
            if self._flags == FLAG_FINITE and self._steady:  # the compiled path's common tick
                row[:] = self._pending  # its lateness column is 0 there already
                self._reference_rows += 1
                self._measured = measured = observation
            else:
                observed = self._observe(row)
                if observed is None:
                    return False
                measured = observed
            return self._control(row, k, measured, t)
        except (Exception, KeyboardInterrupt) as exc:
            self.error = ("interrupted" if isinstance(exc, KeyboardInterrupt)
                          else f"{type(exc).__name__}: {exc}")
            self._tick_status = self._tick_status or "error"
            self.ended = True
            if not isinstance(exc, KeyboardInterrupt):
                warnings.warn(f"closed loop ended at t = {t:.3f} s by {self.error}",
                              RuntimeWarning, stacklevel=2)
            return False
        finally:
            self._status.append(self._tick_status)
            self.wall_time += time.perf_counter() - wall

    def _observe(self, row: FloatArray) -> Observation | None:
        """Write the observation's, the sensing's and the reference's columns of ``row``.

        Returns the controller's view of the observation, or None if the robot fell.
        On the compiled path the true and measured columns are already in
        ``self._pending`` (written by the last plant step) and the reference's are
        filled at the end (`_fill_references`).
        """
        observation = self._observation
        assert observation is not None
        flags = self._flags
        state = observation.state
        t = observation.time
        if flags is None:  # the Python path, or the compiled path's first row
            row[_T] = t
            row[_X : _X + 9] = state  # x .. dtheta_l are the State order
            R, W = self._R, self._W
            dth_r, dth_l = float(state[State.DTHETA_R]), float(state[State.DTHETA_L])
            row[_V] = 0.5 * R * (dth_r + dth_l)
            row[_DPSI] = R / W * (dth_r - dth_l)
            ground = observation.ground
            if ground is not None:
                row[_F : _F + 2] = ground.tangential
                row[_F + 2 : _F + 4] = ground.normal
            row[_CONTACT : _CONTACT + 2] = observation.contact
            row[_SLIP : _SLIP + 2] = observation.slip
            row[_PUSH : _PUSH + 3] = total_force(self.pushes, t)
            flags = FLAG_MAYBE_FALLEN  # judged below
        else:
            row[:] = self._pending
        if self.path is not None:
            s_c, x_c, y_c, distance = self.path.closest_point(state[State.X], state[State.Y])
            row[_PATH : _PATH + 3] = (x_c, y_c, distance)
            row[_PATH + 3] = float(self.path.pose(s_c)[2])
        if flags & FLAG_MAYBE_FALLEN:
            phi = float(state[State.PHI])
            ground = observation.ground
            # a non-finite pitch is a failed reading, not a fall: the measurement is
            # rejected and bridged below, like a non-finite value of any other channel
            reason = fall_reason(phi if math.isfinite(phi) else 0.0,
                                 None if ground is None else ground.normal)
            if reason is not None:
                self.fell, self.fall_time, self.fall_reason = True, t, reason
                self._tick_status = "fallen"
                row[_MEAS : _MEAS + 8] = math.nan  # not measured: the run stops here
                self.ended = True
                return None
        if self._flags is not None and flags & FLAG_FINITE:  # perfect sensing, columns written
            measured = self._measured = observation
        else:
            measured = self._measure(observation, row)
        if self._defer_reference:
            self._reference_rows += 1
        else:
            ref_row = self.reference.body_reference(np.array([t]), measured.state)[0]
            row[_REF] = ref_row[Body.DS]
            row[_REF + 1] = ref_row[Body.DPSI]
            row[_REF + 2] = ref_row[Body.PSI]
        if self._compiled:
            row[_LATENESS] = 0.0  # a simulated clock: never waits, never late
        else:
            row[_LATENESS] = 1e6 * self.clock.wait(t)
        return measured

    def _control(self, row: FloatArray, k: int, measured: Observation, t: float) -> bool:
        """Ask the controller for the torques, write them and its report, step the plant."""
        controller = self.controller
        tau = np.asarray(controller.control(measured, self.reference), dtype=np.float64)
        info = controller.info
        row[_TAU : _TAU + 2] = tau
        row[_REF + 3] = getattr(controller, "last_pitch_reference", math.nan)
        row[_QP] = info.success
        row[_QP + 1] = info.fallback
        row[_QP + 2] = info.build_time_us
        row[_QP + 3] = info.solve_time_us
        self._tick_status = info.status
        for observer in self.observers:
            observer(self, k)
        if self._compiled:  # one compiled call: the step and the next row's columns
            self._observation, self._flags = self.plant.step_logged(  # type: ignore[attr-defined]
                tau, self.control_period, self.pushes, _LOGGED_LAYOUT, row, self._pending,
                FALL_PITCH)
            return True
        if self.actuation is not None and self._observation is not None:
            tau = np.asarray(self.actuation.command(tau, self._observation), dtype=np.float64)
        self._observation = self._actuate(tau, t)
        row[_APPLIED : _APPLIED + 2] = self._observation.applied_torque
        return True

    def _fill_references(self) -> None:
        """Write the deferred reference columns (``v_ref``, ``dpsi_ref``, ``psi_ref``).

        On the compiled path with a [`CommandReference`][twip.references.CommandReference]
        they depend on time only: one vectorised call per chunk of rows replaces a call
        per tick (the same kernel at the same times: the same numbers).
        """
        start, stop = self._references_filled, self._reference_rows
        if stop <= start:
            return
        for first, block in self._store.blocks(start, stop):
            del first
            reference = self.reference.body_reference(block[:, _T].copy(),
                                                      block[0, _X : _X + 9].copy())
            block[:, _REF] = reference[:, Body.DS]
            block[:, _REF + 1] = reference[:, Body.DPSI]
            block[:, _REF + 2] = reference[:, Body.PSI]
        self._references_filled = stop

    def _measure(self, observation: Observation, row: FloatArray) -> Observation:
        """Return the controller's view of ``observation``; hold the last good one if not finite."""
        measured = self.sensing.measure(observation)
        state = measured.state
        total = float(state.sum() if isinstance(state, np.ndarray) else np.sum(state))
        rejected = not math.isfinite(total)  # NaN or inf anywhere
        if rejected:
            if self._measured is None:
                raise ConfigError("the sensing gave a non-finite first measurement: "
                                  f"{measured.state!r}")
            held = self._measured
            measured = Observation(time=observation.time, state=held.state, ground=held.ground,
                                   slip=held.slip, applied_torque=held.applied_torque,
                                   contact=held.contact)
        else:
            self._measured = measured
        m = measured.state
        row[_MEAS : _MEAS + 5] = m[_MEASURED_STATE]
        R, W = self._R, self._W
        dth_r, dth_l = float(m[State.DTHETA_R]), float(m[State.DTHETA_L])
        row[_MEAS + 5] = 0.5 * R * (dth_r + dth_l)
        row[_MEAS + 6] = R / W * (dth_r - dth_l)
        row[_MEAS + 7] = rejected
        return measured

    def _actuate(self, tau: FloatArray, t: float) -> Observation:
        """Step the plant over one period, the torque taking effect ``actuation_delay`` later."""
        period = self.control_period
        if self.actuation_delay == 0.0:
            return self.plant.step(tau, period, self.pushes)
        # commands as (time they take effect, torque); the plant holds each until the next
        self._commands.append((t + self.actuation_delay, tau.copy()))
        end = t + period
        tol = 1e-12 * max(1.0, abs(end))
        while len(self._commands) > 1 and self._commands[1][0] <= t + tol:
            self._commands.pop(0)
        observation = None
        now = t
        while now < end - tol:
            active = self._commands[0][1]
            change = self._commands[1][0] if len(self._commands) > 1 else math.inf
            until = end if change >= end - tol else change
            observation = self.plant.step(active, until - now, self.pushes)
            now = until
            if until == change:
                self._commands.pop(0)
        assert observation is not None
        return observation

    def run(self, duration: float, progress: Callable[[float, float], None] | None = None
            ) -> RunLog:
        """Tick until ``duration`` in [s] of simulated time (or the run ends) and return the log.

        The loop must have been [`reset`][twip.closed_loop.ClosedLoop.reset].

        Raises:
            ParameterError: If ``duration`` is not positive or needs more than
                [`MAX_TICKS`][twip.closed_loop.MAX_TICKS] ticks.
        """
        if not (math.isfinite(duration) and duration > 0.0):
            raise ParameterError("duration", duration, "a duration > 0 s")
        ticks = max(1, round(duration / self.control_period))
        if ticks > MAX_TICKS:
            raise ParameterError(
                "duration", duration,
                f"at most {MAX_TICKS * self.control_period:g} s ({MAX_TICKS} ticks of "
                f"{self.control_period:g} s)",
            )
        self.duration = float(duration)
        for _ in range(ticks):
            if not self.tick():
                break
            if progress is not None and self._observation is not None:
                progress(self._observation.time, duration)
        return self.log

    @property
    def log(self) -> RunLog:
        """The log of the ticks so far."""
        self._fill_references()
        return RunLog(
            data=self._store.array(),
            qp_status=np.array(self._status[: self.rows], dtype=str),
            control_period=self.control_period,
            duration=float(getattr(self, "duration", self.rows * self.control_period)),
            controller=getattr(self.controller, "name", type(self.controller).__name__),
            fell=self.fell,
            fall_time=self.fall_time,
            fall_reason=self.fall_reason,
            wall_time=self.wall_time,
            error=self.error,
        )

    @property
    def data(self) -> LogStore:
        """The log rows written so far, in fixed chunks (see `twip.log_store.LogStore`).

        ``data[k]`` is row k (a view while in memory), ``data[k, j]`` its column j,
        ``data.array()`` all of them as one (rows, len(LOG_COLUMNS)) array.
        """
        self._fill_references()
        return self._store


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
    sensing: Sensing | None = None,
    actuation: Actuation | None = None,
    actuation_delay: float = 0.0,
    clock: Clock | None = None,
    observers: Sequence[TickObserver] = (),
    log_file: str | Path | None = None,
) -> RunLog:
    """Run the closed loop for ``duration`` seconds and return its log.

    Arguments as in [`ClosedLoop`][twip.closed_loop.ClosedLoop]; ``initial_state`` is the full
    initial state (9,)
    (see [`twip.simulation.make_state`][twip.simulation.make_state]), ``progress`` is called after
    every tick
    with ``(time, duration)`` in [s].

    Returns:
        The log, cut at the fall or the error if the run ended early
        ([`RunLog.fell`][twip.closed_loop.RunLog], [`RunLog.error`][twip.closed_loop.RunLog]).

    Raises:
        ParameterError: If ``duration`` or ``control_period`` is not positive.
    """
    loop = ClosedLoop(plant, controller, reference, pushes=pushes,
                      control_period=control_period, sensing=sensing, actuation=actuation,
                      actuation_delay=actuation_delay, clock=clock, observers=observers,
                      path=path, log_file=log_file)
    if not (math.isfinite(duration) and duration > 0.0):
        raise ParameterError("duration", duration, "a duration > 0 s")
    loop.reset(initial_state)
    return loop.run(duration, progress)
