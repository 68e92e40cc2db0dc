"""Tests of the log's fixed-chunk storage, in memory and streamed to a file."""

from __future__ import annotations

import numpy as np
import pytest

from twip.closed_loop import COLUMN, LOG_COLUMNS, ClosedLoop, run_closed_loop
from twip.controllers import build_controller
from twip.exceptions import ParameterError
from twip.log_store import LogStore
from twip.references import CommandReference
from twip.simulation import TWIPPlant, make_state


def _fill(store, rows):
    written = []
    for k in range(rows):
        row = store.next_row()
        row[:] = k + np.arange(store.columns) / 10
        written.append(row)
    return written


@pytest.mark.parametrize("rows", [0, 1, 7, 8, 9, 100, 1000])
def test_memory_grows_by_whole_chunks_and_never_copies_a_row(rows):
    """Capacity is the rows rounded up to a chunk (not doubled); a row keeps its memory."""
    store = LogStore(3, chunk_rows=8)
    written = _fill(store, rows)
    assert len(store) == rows == store.in_memory_rows
    assert store.capacity == -(-rows // 8) * 8
    assert store.capacity - rows < 8
    for k, row in enumerate(written):
        assert np.shares_memory(row, store.row(k))  # never moved by a later growth
    expected = np.arange(rows)[:, None] + np.arange(3) / 10
    np.testing.assert_array_equal(store.array(), expected)
    if rows:
        assert store[rows - 1, 2] == pytest.approx(rows - 1 + 0.2)


@pytest.mark.parametrize("rows", [0, 5, 8, 9, 64, 333])
def test_a_spooled_store_holds_one_chunk_in_memory(tmp_path, rows):
    """Streamed to a file: at most one chunk in memory; the file maps back to every row."""
    spool = tmp_path / "log.f64"
    store = LogStore(4, chunk_rows=8, spool=spool)
    for k in range(rows):
        store.next_row()[:] = k
        assert store.in_memory_rows <= 8 and store.capacity == 8
    data = store.array()
    assert data.shape == (rows, 4)
    np.testing.assert_array_equal(data, np.repeat(np.arange(rows, dtype=float)[:, None], 4, 1))
    assert spool.stat().st_size == rows * 4 * 8
    if rows > 8:
        np.testing.assert_array_equal(store.row(1), [1.0] * 4)  # read back from the file


def test_bad_sizes_are_refused():
    """A store needs at least one column and one row per chunk."""
    with pytest.raises(ParameterError, match="chunk_rows"):
        LogStore(3, chunk_rows=0)
    with pytest.raises(ParameterError, match="columns"):
        LogStore(0)


def test_a_loop_logging_to_a_file_logs_what_it_logs_in_memory(tmp_path):
    """The same run streamed to a file gives the same log; the loop keeps one chunk."""
    params = TWIPPlant().params
    kwargs = dict(initial_state=make_state(0.08, dphi=-0.1))

    def run(**extra):
        return run_closed_loop(TWIPPlant(params, method="RK45-compiled"),
                               build_controller("lqr", params),
                               CommandReference.for_robot(params), 0.5, **kwargs, **extra)

    in_memory = run()
    spooled = run(log_file=tmp_path / "run.f64")
    assert spooled.data.shape == in_memory.data.shape == (50, len(LOG_COLUMNS))
    timed = [COLUMN[name] for name in ("build_time_us", "solve_time_us", "lateness_us")]
    same = np.setdiff1d(np.arange(len(LOG_COLUMNS)), timed)  # all but the measured times
    np.testing.assert_array_equal(spooled.data[:, same], in_memory.data[:, same])
    np.testing.assert_array_equal(spooled.qp_status, in_memory.qp_status)
    loop = ClosedLoop(TWIPPlant(params, method="RK45-compiled"),
                      build_controller("lqr", params), CommandReference.for_robot(params),
                      log_file=tmp_path / "loop.f64")
    loop.reset(make_state(0.05))
    loop._store.chunk_rows = 16  # small chunks, to see the bound within a short run
    loop.run(1.0)
    assert loop.data.in_memory_rows <= 16 and len(loop.data) == 100
