"""The closed loop's compiled tick on the built-in plant against its Python path.

The compiled path (`TWIPPlant.step_logged`, the log numbers written by
`twip.logged_step.logged_step`, the command reference's columns filled at the end)
must give the Python path's log to the last bit; the log's CSV and the summary's
package versions must be what the slower code wrote.
"""

from __future__ import annotations

import csv
import importlib.metadata
import math

import numpy as np
import pytest

from twip import Push, RobotParams, TWIPPlant, make_state
from twip.closed_loop import (
    COLUMN,
    LOG_COLUMNS,
    ClosedLoop,
    PerfectSensing,
    RunLog,
)
from twip.controllers import LQRController
from twip.disturbances import PushSchedule
from twip.log_store import LogStore
from twip.metrics import RECORDED_PACKAGES, package_versions
from twip.references import CommandReference, Profile

#: The columns that hold wall-clock timings (they differ between any two runs).
TIMING = [COLUMN[name] for name in ("build_time_us", "solve_time_us", "lateness_us")]

REFERENCE = CommandReference.for_robot(
    RobotParams(), forward_velocity=Profile((0.0, 0.5, 1.0), (0.0, 0.3, 0.3)),
    yaw_rate=Profile((0.0, 0.8), (0.0, 0.4)))
PUSHES = (Push(force=(60.0, 0.0, 0.0), point=(0.0, 0.02, 1.0), start=0.5, duration=0.1),
          Push(force=(-20.0, 5.0, 0.0), point=(0.0, 0.0, 0.6), start=0.55, duration=0.3))


class PythonSensing(PerfectSensing):
    """Perfect sensing by another type: the loop then takes its Python path."""


def _run(plant: TWIPPlant, *, python: bool, duration: float = 1.5, pitch: float = 0.05,
         pushes: tuple[Push, ...] = PUSHES) -> tuple[RunLog, ClosedLoop]:
    loop = ClosedLoop(plant, LQRController(), REFERENCE, pushes=pushes,
                      sensing=PythonSensing() if python else None)
    loop.reset(make_state(pitch))
    assert loop._compiled is not python
    return loop.run(duration), loop


def _assert_same_log(a: RunLog, b: RunLog) -> None:
    assert a.data.shape == b.data.shape
    keep = [j for j in range(len(LOG_COLUMNS)) if j not in TIMING]
    for j in keep:
        assert np.array_equal(a.data[:, j], b.data[:, j], equal_nan=True), LOG_COLUMNS[j]
    assert list(a.qp_status) == list(b.qp_status)
    assert (a.fell, a.fall_time, a.fall_reason, a.error) == (
        b.fell, b.fall_time, b.fall_reason, b.error)


def test_compiled_tick_logs_the_python_paths_numbers_bit_for_bit():
    """Overlapping pushes, a moving command reference: every column equal, NaNs included."""
    compiled, _ = _run(TWIPPlant(), python=False)
    python, _ = _run(TWIPPlant(), python=True)
    _assert_same_log(compiled, python)
    assert np.all(np.isfinite(compiled["v_ref"])) and np.any(compiled["v_ref"] != 0.0)
    assert np.any(compiled["push_fx"] == 40.0)  # both pushes at once, summed


def test_compiled_tick_stops_at_the_same_fall():
    """A push the LQR cannot hold: the same fall row, time and reason on both paths."""
    shove = (Push(force=(400.0, 0.0, 0.0), point=(0.0, 0.0, 1.0), start=0.2, duration=0.3),)
    compiled, _ = _run(TWIPPlant(), python=False, duration=3.0, pushes=shove)
    python, _ = _run(TWIPPlant(), python=True, duration=3.0, pushes=shove)
    assert compiled.fell and compiled.qp_status[-1] == "fallen"
    assert np.all(np.isnan(compiled.data[-1, COLUMN["v_ref"] : COLUMN["psi_ref"] + 1]))
    _assert_same_log(compiled, python)


def test_a_plant_subclass_that_overrides_step_takes_the_python_path():
    """The compiled tick would bypass an overridden step: the loop does not take it then."""

    class Counting(TWIPPlant):
        calls = 0

        def step(self, tau, duration, pushes=()):
            Counting.calls += 1
            return super().step(tau, duration, pushes)

    loop = ClosedLoop(Counting(), LQRController(), REFERENCE)
    loop.reset(make_state(0.05))
    assert not loop._compiled
    loop.run(0.1)
    assert Counting.calls == 10


def test_reference_columns_are_there_between_ticks():
    """Ticked by hand, the deferred reference columns are filled when the data is read."""
    loop = ClosedLoop(TWIPPlant(), LQRController(), REFERENCE)
    loop.reset(make_state(0.05))
    for _ in range(80):
        loop.tick()
    times = np.array([loop.data[k, COLUMN["t"]] for k in range(80)])
    expected = REFERENCE.body_reference(times, make_state())
    v_ref = np.array([loop.data[k, COLUMN["v_ref"]] for k in range(80)])
    np.testing.assert_array_equal(v_ref, expected[:, 4])
    loop.tick()
    assert math.isfinite(loop.data[80, COLUMN["dpsi_ref"]])


def test_step_logged_is_step():
    """The plant's logged step gives `step`'s observation and writes its numbers."""
    a, b = TWIPPlant(), TWIPPlant()
    state = make_state(0.1, dtheta=(1.0, -0.5))
    a.reset(state)
    b.reset(state)
    from twip.closed_loop import _LOGGED_LAYOUT

    pushes = PushSchedule(PUSHES)
    row, next_row = np.full(len(LOG_COLUMNS), np.nan), np.full(len(LOG_COLUMNS), np.nan)
    for k in range(70):
        tau = np.array([3.0 * math.sin(k), 20.0 * math.cos(k)])  # saturates at 12 N·m
        one = a.step(tau, 0.01, pushes)
        two, flags = b.step_logged(tau, 0.01, pushes, _LOGGED_LAYOUT, row, next_row, 1.2)
        assert one.time == two.time
        for name in ("state", "applied_torque", "contact", "slip"):
            np.testing.assert_array_equal(getattr(one, name), getattr(two, name), err_msg=name)
        np.testing.assert_array_equal(one.ground.normal, two.ground.normal)
        np.testing.assert_array_equal(one.ground.tangential, two.ground.tangential)
        assert one.ground.lateral == two.ground.lateral
        np.testing.assert_array_equal(row[COLUMN["applied_tau_r"] : COLUMN["applied_tau_l"] + 1],
                                      one.applied_torque)
        np.testing.assert_array_equal(next_row[COLUMN["x"] : COLUMN["dtheta_l"] + 1], one.state)
        assert next_row[COLUMN["t"]] == one.time
        assert next_row[COLUMN["meas_phi"]] == one.state[3]
        assert flags & 1  # finite


def test_step_logged_refuses_bad_torques_as_step_does():
    """A non-finite torque: the plant's own ShapeError."""
    from twip.closed_loop import _LOGGED_LAYOUT
    from twip.exceptions import ShapeError

    plant = TWIPPlant()
    row = np.full(len(LOG_COLUMNS), np.nan)
    with pytest.raises(ShapeError, match="finite"):
        plant.step_logged(np.array([np.nan, 0.0]), 0.01, (), _LOGGED_LAYOUT, row, row, 1.2)


def test_log_store_blocks_cover_a_range_across_chunks():
    """blocks() yields writable views, one per chunk, that cover exactly the range."""
    store = LogStore(3, chunk_rows=4)
    for k in range(10):
        store.next_row()[:] = k
    seen = []
    for first, block in store.blocks(2, 9):
        seen.extend(range(first, first + len(block)))
        np.testing.assert_array_equal(block[:, 0], np.arange(first, first + len(block)))
        block[:, 1] = -1.0
    assert seen == list(range(2, 9))
    assert store[8, 1] == -1.0 and store[9, 1] == 9.0 and store[1, 1] == 1.0
    with pytest.raises(IndexError, match="not all in memory"):
        list(store.blocks(5, 11))


def test_csv_is_what_csv_writer_writes(tmp_path):
    """The one-format-per-row writer: the file csv.writer with ``:.10g`` numbers wrote."""
    data = np.array([[0.1, -0.0, np.nan, np.inf, 1e-300, 123456789.123]] * 2
                    + [[1.0] * 6])
    data = np.pad(data, ((0, 0), (0, len(LOG_COLUMNS) - 6)), constant_values=2.5)
    status = np.array(["solved", "a, b", 'say "x"'], dtype=str)
    log = RunLog(data=data, qp_status=status, control_period=0.01, duration=0.03)
    log.write_csv(tmp_path / "log.csv")
    with (tmp_path / "old.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(log.columns)
        for row, text in zip(data.tolist(), status.tolist(), strict=True):
            writer.writerow([*(f"{v:.10g}" for v in row), text])
    assert (tmp_path / "log.csv").read_bytes() == (tmp_path / "old.csv").read_bytes()
    again = RunLog.read_csv(tmp_path / "log.csv")
    assert list(again.qp_status) == list(status)


def test_package_versions_read_from_the_header_are_the_metadata_versions():
    """The header's Version line gives what importlib.metadata.version gives."""
    versions = package_versions()
    assert versions  # numpy at least
    for name in RECORDED_PACKAGES:
        try:
            expected = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            assert name not in versions
            continue
        assert versions[name] == expected
