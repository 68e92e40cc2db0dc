"""Rows of a run's log in fixed chunks, in memory or streamed to a file.

The closed loop writes one row per tick. A [`LogStore`][twip.log_store.LogStore] keeps
them in chunks of a fixed number of rows: a full chunk is never copied again (memory
grows by one chunk at a time, not by doubling), and with a ``spool`` file each full
chunk is written to disk and dropped, so that a run of any length holds one chunk in
memory. The file is raw little-endian float64, row after row (``columns`` per row, the
order of the loop's `LOG_COLUMNS`); [`LogStore.array`][twip.log_store.LogStore.array]
maps it back read-only.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from twip.exceptions import ParameterError

FloatArray = NDArray[np.float64]

#: Rows per chunk: 4096 ticks (41 s at 100 Hz; 1.6 MB for 49 columns).
LOG_CHUNK_ROWS: int = 4096


class LogStore:
    """A growing table of float64 rows, held in fixed chunks (optionally spooled to disk).

    Args:
        columns: Numbers per row.
        chunk_rows: Rows per chunk.
        spool: File that the full chunks are written to (created or truncated); None
            keeps every chunk in memory.

    Raises:
        ParameterError: If ``columns`` or ``chunk_rows`` is not positive.
    """

    def __init__(self, columns: int, chunk_rows: int = LOG_CHUNK_ROWS,
                 spool: str | Path | None = None) -> None:
        for name, value in (("columns", columns), ("chunk_rows", chunk_rows)):
            if not (isinstance(value, int | np.integer) and value > 0):
                raise ParameterError(f"log.{name}", value, "an integer > 0")
        self.columns = int(columns)
        self.chunk_rows = int(chunk_rows)
        self.spool = None if spool is None else Path(spool)
        self.rows = 0
        self._chunks: list[FloatArray] = []  # in memory: all chunks, or the last one spooled
        self._spooled_rows = 0  # rows in the file
        # the chunk that next_row hands rows from, its next row and its end
        self._current: FloatArray = np.empty((0, self.columns))
        self._next_index = self._chunk_end = 0
        if self.spool is not None:
            self.spool.write_bytes(b"")

    @property
    def capacity(self) -> int:
        """Rows allocated in memory (at most ``chunk_rows`` beyond `rows` in memory)."""
        return len(self._chunks) * self.chunk_rows

    @property
    def in_memory_rows(self) -> int:
        """Rows held in memory (the rest are in the spool file)."""
        return self.rows - self._spooled_rows

    def next_row(self) -> FloatArray:
        """Return the next row (NaN-filled, a view to write into) and count it."""
        index = self._next_index
        if index < self._chunk_end:  # within the last chunk: the loop's common case
            self._next_index = index + 1
            self.rows += 1
            return self._current[index]
        offset = self.rows - self._spooled_rows
        if offset == self.capacity:
            if self.spool is not None and self._chunks:  # to disk; reuse the chunk
                self._write(self._chunks[0], self._spooled_rows)
                self._spooled_rows += self.chunk_rows
                self._chunks[0].fill(np.nan)
                offset = 0
            else:
                self._chunks.append(np.full((self.chunk_rows, self.columns), np.nan))
        chunk, index = divmod(offset, self.chunk_rows)
        self.rows += 1
        self._current = self._chunks[chunk]
        self._next_index, self._chunk_end = index + 1, self.chunk_rows
        return self._current[index]

    def blocks(self, start: int, stop: int) -> Iterator[tuple[int, FloatArray]]:
        """Yield ``(first row, view)`` of rows ``[start, stop)``, one writable view per chunk.

        Raises:
            IndexError: If the range is not within the rows held in memory.
        """
        if not self._spooled_rows <= start <= stop <= self.rows:
            raise IndexError(f"log rows [{start}, {stop}) are not all in memory: rows "
                             f"[{self._spooled_rows}, {self.rows}) are")
        k = start
        while k < stop:
            chunk, index = divmod(k - self._spooled_rows, self.chunk_rows)
            count = min(stop - k, self.chunk_rows - index)
            yield k, self._chunks[chunk][index : index + count]
            k += count

    def _write(self, rows: FloatArray, start: int) -> None:
        assert self.spool is not None
        with self.spool.open("r+b") as handle:
            handle.seek(start * self.columns * 8)
            handle.write(np.ascontiguousarray(rows, dtype="<f8").tobytes())

    def __len__(self) -> int:
        return self.rows

    def row(self, k: int) -> FloatArray:
        """Return row ``k`` (a view if in memory, else read from the spool file)."""
        if k < 0:
            k += self.rows
        if not 0 <= k < self.rows:
            raise IndexError(f"log row {k} out of range: {self.rows} rows")
        if k >= self._spooled_rows:
            chunk, index = divmod(k - self._spooled_rows, self.chunk_rows)
            return self._chunks[chunk][index]
        assert self.spool is not None
        with self.spool.open("rb") as handle:
            handle.seek(k * self.columns * 8)
            return np.frombuffer(handle.read(self.columns * 8), dtype="<f8").copy()

    def __getitem__(self, key: int | tuple[int, int]) -> FloatArray | float:
        """``store[k]``: row k; ``store[k, j]``: its column j."""
        if isinstance(key, tuple):
            k, j = key
            return float(self.row(k)[j])
        return self.row(key)

    def array(self) -> FloatArray:
        """Return all rows as one (rows, columns) array.

        In memory: a new array (the chunks concatenated). Spooled: the rows in memory
        are written to the file and the file is mapped read-only (pages load when read).
        """
        if self.spool is None:
            if not self._chunks:
                return np.full((0, self.columns), np.nan)
            return np.concatenate(self._chunks)[: self.rows]
        if self.rows > self._spooled_rows:
            self._write(self._chunks[0][: self.rows - self._spooled_rows], self._spooled_rows)
        if self.rows == 0:
            return np.full((0, self.columns), np.nan)
        return np.memmap(self.spool, dtype="<f8", mode="r", shape=(self.rows, self.columns))
