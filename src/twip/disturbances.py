"""External pushes on the robot body."""

from __future__ import annotations

import bisect
import math
import numbers
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from twip.exceptions import ParameterError

#: Largest push force accepted, in [N]: 1 MN, about 5000 times the paper's robot's weight
#: (the scenarios push with 25-150 N). A force of 1e308 N overflows the integrator.
MAX_PUSH_FORCE: float = 1.0e6
#: Farthest push application point from the axle midpoint accepted, in [m] (100 times the
#: paper's body height 2L = 1 m).
MAX_PUSH_LEVER: float = 100.0


def check_push_force(name: str, value: object) -> float:
    """Return a push force magnitude in [N] as a float, or raise ParameterError.

    Args:
        name: The field's name in the message (e.g. ``"pushes.force"``).
        value: A finite real number in [0, [`MAX_PUSH_FORCE`][twip.disturbances.MAX_PUSH_FORCE]].

    Raises:
        ParameterError: Naming ``name``, the value and the accepted range.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not (
            0.0 <= float(value) <= MAX_PUSH_FORCE):  # NaN fails the comparison too
        raise ParameterError(name, value, f"a force magnitude in [0, {MAX_PUSH_FORCE:g}] N")
    return float(value)


@dataclass(frozen=True)
class Push:
    """A constant force applied to a point of the body over a time window.

    A short impulse-like push (120 N for 0.1 s) and a long constant one (25 N for 4 s)
    are the same object.

    Attributes:
        force: ``(forward, left, up)`` force in [N] in the heading frame (it turns with
            the robot's yaw, not with its pitch); its magnitude at most
            [`MAX_PUSH_FORCE`][twip.disturbances.MAX_PUSH_FORCE] (1 MN).
        point: Application point in [m] in body coordinates relative to the axle
            midpoint: ``(forward, left, along the body's long axis)``, at most
            [`MAX_PUSH_LEVER`][twip.disturbances.MAX_PUSH_LEVER] (100 m) from it. The top
            of a body of axle-to-CoM distance L is ``(0, 0, 2L)``.
        start: Start time in [s].
        duration: Duration in [s], > 0.
    """

    force: tuple[float, float, float]
    point: tuple[float, float, float]
    start: float
    duration: float

    def __post_init__(self) -> None:
        for name in ("force", "point"):
            value = getattr(self, name)
            try:
                vector = tuple(float(v) for v in value)
            except (TypeError, ValueError):
                raise ParameterError(f"Push.{name}", value, "a sequence of 3 numbers") from None
            if len(vector) != 3 or not all(math.isfinite(v) for v in vector):
                raise ParameterError(f"Push.{name}", value, "3 finite numbers")
            object.__setattr__(self, name, vector)
        if math.hypot(*self.force) > MAX_PUSH_FORCE:
            raise ParameterError("Push.force", self.force,
                                 f"a force of magnitude at most {MAX_PUSH_FORCE:g} N")
        if math.hypot(*self.point) > MAX_PUSH_LEVER:
            raise ParameterError("Push.point", self.point,
                                 f"a point at most {MAX_PUSH_LEVER:g} m from the axle midpoint")
        for name in ("start", "duration"):
            value = getattr(self, name)
            if (isinstance(value, bool) or not isinstance(value, numbers.Real)
                    or not math.isfinite(value)):
                raise ParameterError(f"Push.{name}", value, "a finite number of seconds")
            object.__setattr__(self, name, float(value))
        if self.duration <= 0.0:
            raise ParameterError("Push.duration", self.duration, "a duration > 0 s")

    @property
    def end(self) -> float:
        """End time in [s] (the push acts on ``[start, end)``)."""
        return self.start + self.duration

    def is_active(self, t: float) -> bool:
        """Return whether the push acts at time ``t`` in [s]."""
        return self.start <= t < self.end

    def as_row(self) -> NDArray[np.float64]:
        """Return ``[force, point]`` as a (6,) array, the row format of the model."""
        return np.array(self.force + self.point)


class PushSchedule(tuple[Push, ...]):
    """A fixed set of pushes with their timing precomputed, for the per-tick queries.

    It is a tuple of [`Push`][twip.disturbances.Push] (so it is a ``Sequence[Push]`` wherever one is
    expected); [`push_rows`][twip.disturbances.push_rows],
    [`breakpoints`][twip.disturbances.breakpoints] and
    [`total_force`][twip.disturbances.total_force] answer from
    its tables without looping over the pushes. The loop hands one to the plant.
    """

    _starts: NDArray[np.float64]
    _ends: NDArray[np.float64]
    _rows: NDArray[np.float64]
    _edges: NDArray[np.float64]
    _edge_list: list[float]
    _interval_rows: list[NDArray[np.float64]]
    _interval_force: list[NDArray[np.float64]]

    def __new__(cls, pushes: Iterable[Push] = ()) -> PushSchedule:
        """Build the schedule of ``pushes``."""
        self = super().__new__(cls, tuple(pushes))
        self._starts = np.array([p.start for p in self], dtype=np.float64)
        self._ends = np.array([p.end for p in self], dtype=np.float64)
        self._rows = (np.array([p.as_row() for p in self]) if len(self)
                      else np.empty((0, 6)))
        edges = sorted({*self._starts.tolist(), *self._ends.tolist()})
        self._edges = np.array(edges, dtype=np.float64)
        self._edge_list = [float(e) for e in self._edges]  # bisect: no numpy call per query
        # rows and total force on each interval [edges[i], edges[i+1]) (index 0: before all)
        self._interval_rows = [np.empty((0, 6))]
        self._interval_force = [np.zeros(3)]
        for t in edges:
            active = (self._starts <= t) & (t < self._ends)
            rows = self._rows[active]
            self._interval_rows.append(rows)
            self._interval_force.append(rows[:, :3].sum(axis=0) if len(rows) else np.zeros(3))
        return self

    def _interval(self, t: float) -> int:
        return bisect.bisect_right(self._edge_list, t)

    def rows_at(self, t: float) -> NDArray[np.float64]:
        """Return the (k, 6) rows of the pushes active at ``t`` in [s] (do not modify)."""
        return self._interval_rows[self._interval(t)]

    def force_at(self, t: float) -> NDArray[np.float64]:
        """Return the summed force (3,) in [N] at ``t`` in [s] (a copy)."""
        return self._interval_force[self._interval(t)].copy()

    def edges_within(self, t0: float, t1: float) -> list[float]:
        """Return the push edges strictly inside (t0, t1), with the tolerance of breakpoints."""
        tol = 1e-12 * max(1.0, abs(t1))
        lo = bisect.bisect_right(self._edge_list, t0 + tol)
        hi = bisect.bisect_left(self._edge_list, t1 - tol)
        return self._edge_list[lo:hi]


def push_rows(pushes: Iterable[Push], t: float) -> NDArray[np.float64]:
    """Return the (k, 6) ``[force, point]`` rows of the pushes active at ``t`` in [s]."""
    if isinstance(pushes, PushSchedule):
        return pushes.rows_at(t)
    rows = [p.as_row() for p in pushes if p.is_active(t)]
    return np.array(rows) if rows else np.empty((0, 6))


def breakpoints(pushes: Sequence[Push], t0: float, t1: float) -> list[float]:
    """Return the sorted times in ``[t0, t1]`` where the push force may jump.

    Always holds ``t0`` and ``t1``; integrating between consecutive breakpoints keeps
    every push's start and end on an integration boundary.
    """
    if isinstance(pushes, PushSchedule):
        return [t0, *pushes.edges_within(t0, t1), t1]
    tol = 1e-12 * max(1.0, abs(t1))
    inner = {
        edge
        for p in pushes
        for edge in (p.start, p.end)
        if t0 + tol < edge < t1 - tol
    }
    return [t0, *sorted(inner), t1]


def total_force(pushes: Iterable[Push], t: float) -> NDArray[np.float64]:
    """Return the summed force (3,) in [N] of the pushes active at ``t`` in [s]."""
    if isinstance(pushes, PushSchedule):
        return pushes.force_at(t)
    out = np.zeros(3)
    for p in pushes:
        if p.is_active(t):
            out += p.force
    return out
