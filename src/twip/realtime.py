r"""A wall clock for the closed loop: run the controller at its real rate.

[`WallClock`][twip.realtime.WallClock] implements the
[`twip.closed_loop.Clock`][twip.closed_loop.Clock] protocol. The loop
calls [`WallClock.start`][twip.realtime.WallClock.start] once before the first tick and
[`WallClock.wait`][twip.realtime.WallClock.wait]
with each tick's simulated time $t_k = k\,T$; the clock blocks until the wall
time $w_0 + t_k / \text{speed}$ ($w_0$ the wall time of ``start``) and
returns the tick's lateness

$$
\ell_k = \max(0,\; w_k - (w_0 + t_k / \text{speed})) \quad [\text{s}],
$$

where $w_k$ is the wall time at which ``wait`` returns. Deadlines are absolute
($w_0 + t_k$), not relative to the previous tick, so that a late tick does not
shift all later ones and the run's wall time stays $t_\text{end}$ however the
lateness is spread.

The rate limiter sleeps precisely: ``time.sleep`` until ``spin`` (1 ms by default)
before the deadline, since the operating system wakes a sleeping thread up to a
scheduler tick late, then spins on ``time.perf_counter`` for the rest. A tick
*misses its deadline* when its lateness exceeds [`MISS_FRACTION`][twip.realtime.MISS_FRACTION] of
the control
period (see [`deadline_misses`][twip.realtime.deadline_misses]): the previous tick's computation
    overran, or the
process was not scheduled in time. On a loaded machine the second dominates: run the
loop inside [`RealtimePriority`][twip.realtime.RealtimePriority] (Linux ``SCHED_FIFO``), as ``twip
run
--realtime`` does.

Why not a rate-limiting library: ``limits``, ``ratelimit`` and ``aiolimiter`` cap how
many calls fall in a window (a quota: ``limits`` answers "may I?" and never sleeps,
``ratelimit`` raises or sleeps out the rest of a window, ``aiolimiter`` is a leaky
bucket for asyncio). A control loop needs the opposite: each tick at its own absolute
deadline, no burst to catch up and no drift, sub-millisecond precision (sleep, then
spin), the lateness of every tick measured, and an injectable timer and sleep for
tests. None of them offers these, so this clock stays.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twip.exceptions import ParameterError

#: A tick misses its deadline when its lateness exceeds this fraction of the control
#: period (10 %: 1 ms at the paper's 100 Hz).
MISS_FRACTION: float = 0.1
#: Default time before a deadline at which [`WallClock`][twip.realtime.WallClock] stops sleeping and
#: spins,
#: in [s].
SPIN_TIME: float = 1e-3


class WallClock:
    """The closed loop's clock on the wall: block until each tick is due.

    Args:
        speed: Simulated seconds per wall second (1 real time, 0.5 half speed).
        spin: Time before each deadline at which to stop sleeping and spin, in [s].
        timer: Monotonic wall clock in [s] (``time.perf_counter``; a fake in tests).
        sleep: Sleep function taking [s] (``time.sleep``; a fake in tests).

    Attributes:
        lateness: Lateness of every tick waited for so far, in [s].

    Raises:
        ParameterError: If ``speed`` is not positive or ``spin`` is negative.

    Examples:
        >>> from twip.realtime import WallClock
        >>> clock = WallClock()
        >>> clock.start()
        >>> late = clock.wait(0.01)  # returns 10 ms after start(), late by ~µs
    """

    def __init__(
        self,
        *,
        speed: float = 1.0,
        spin: float = SPIN_TIME,
        timer: Callable[[], float] = _time.perf_counter,
        sleep: Callable[[float], None] = _time.sleep,
    ) -> None:
        if isinstance(speed, bool) or not (
            isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0
        ):
            raise ParameterError("speed", speed, "simulated seconds per wall second > 0")
        if isinstance(spin, bool) or not (
            isinstance(spin, (int, float)) and math.isfinite(spin) and spin >= 0
        ):
            raise ParameterError("spin", spin, "a spin time >= 0 s (1e-3 recommended)")
        self.speed = float(speed)
        self.spin = float(spin)
        self._timer = timer
        self._sleep = sleep
        self._origin: float | None = None
        self._offset = 0.0
        self.lateness: list[float] = []

    def start(self) -> None:
        """Start the clock: simulated time 0 is now (the first ``wait`` sets the offset)."""
        self._origin = self._timer()
        self._offset = math.nan
        self.lateness = []

    def deadline(self, time: float) -> float:
        """Return the wall time (``timer`` units, [s]) at which simulated ``time`` is due."""
        if self._origin is None:
            raise RuntimeError("WallClock.wait called before WallClock.start")
        return self._origin + (time - self._offset) / self.speed

    def wait(self, time: float) -> float:
        """Block until simulated ``time`` in [s] is due; return the lateness in [s].

        The first call fixes the simulated time that [`start`][twip.realtime.WallClock.start] stands
        for (a loop
        reset at t = 5 s runs from 5 s), so it never waits.
        """
        if self._origin is None:
            raise RuntimeError("WallClock.wait called before WallClock.start")
        if math.isnan(self._offset):
            self._offset = float(time)
        deadline = self.deadline(time)
        remaining = deadline - self._timer()
        if remaining > self.spin:
            self._sleep(remaining - self.spin)
        now = self._timer()
        while now < deadline:
            now = self._timer()
        late = max(0.0, now - deadline)
        self.lateness.append(late)
        return late


def deadline_misses(lateness: ArrayLike, control_period: float) -> int:
    """Return how many ticks missed their deadline.

    Args:
        lateness: Lateness of each tick in [s] (NaN entries are ignored).
        control_period: Control period T in [s].

    A tick misses when its lateness exceeds ``MISS_FRACTION * control_period``.
    """
    late = np.asarray(lateness, dtype=np.float64)
    late = late[np.isfinite(late)]
    return int(np.sum(late > MISS_FRACTION * control_period))


def loop_statistics(
    lateness: ArrayLike, control_period: float, wall_time: float
) -> dict[str, float | int | None]:
    """Return the loop statistics of a run: rate, jitter and deadline misses.

    Args:
        lateness: Lateness of each tick in [s] (NaN entries are ignored).
        control_period: Control period T in [s].
        wall_time: Wall time of the loop in [s].

    Returns:
        ``loop_rate_hz`` (ticks per wall second), ``lateness_median_us`` and
        ``lateness_p99_us`` (the jitter of the tick start times, in [µs]),
        ``lateness_max_us`` [µs] and ``deadline_misses`` (see
        [`deadline_misses`][twip.realtime.deadline_misses]).
    """
    late: NDArray[np.float64] = np.asarray(lateness, dtype=np.float64)
    late = late[np.isfinite(late)]
    if late.size == 0:
        return {
            "loop_rate_hz": None,
            "lateness_median_us": None,
            "lateness_p99_us": None,
            "lateness_max_us": None,
            "deadline_misses": 0,
        }
    return {
        "loop_rate_hz": float(late.size / wall_time) if wall_time > 0 else None,
        "lateness_median_us": float(np.median(late) * 1e6),
        "lateness_p99_us": float(np.percentile(late, 99) * 1e6),
        "lateness_max_us": float(np.max(late) * 1e6),
        "deadline_misses": deadline_misses(late, control_period),
    }


#: Default real-time priority of [`RealtimePriority`][twip.realtime.RealtimePriority] (SCHED_FIFO,
#: 1..99).
FIFO_PRIORITY: int = 10


class RealtimePriority:
    """Run a block with the process on the real-time scheduler, then restore it.

    On a loaded machine a sleeping loop wakes up milliseconds late because the other
    processes hold the CPUs; under Linux's ``SCHED_FIFO`` policy it runs as soon as it
    wakes. This needs the right to (root, or ``CAP_SYS_NICE``, or an ``rtprio`` limit
    in ``/etc/security/limits.conf``); without it the block runs at the normal
    priority and [`policy`][twip.realtime.RealtimePriority] says so. Linux's real-time throttling
    (``/proc/sys/kernel/sched_rt_runtime_us``) keeps a runaway loop from freezing the
    machine. Elsewhere than Linux this does nothing.

    Args:
        priority: ``SCHED_FIFO`` priority, 1 (lowest) to 99.

    Attributes:
        policy: ``"SCHED_FIFO priority N"``, or why the priority was not raised.
    """

    def __init__(self, priority: int = FIFO_PRIORITY) -> None:
        if isinstance(priority, bool) or not isinstance(priority, int) or not 1 <= priority <= 99:
            raise ParameterError("priority", priority, "an integer SCHED_FIFO priority in 1..99")
        self.priority = priority
        self.policy = "normal (not entered)"
        self._saved: tuple[int, object] | None = None

    def __enter__(self) -> RealtimePriority:
        import os

        setter = getattr(os, "sched_setscheduler", None)
        if setter is None:
            self.policy = "normal (no SCHED_FIFO on this platform)"
            return self
        try:
            saved = (os.sched_getscheduler(0), os.sched_getparam(0))
            setter(0, os.SCHED_FIFO, os.sched_param(self.priority))
        except PermissionError:
            self.policy = ("normal (SCHED_FIFO not permitted: run as root, or grant "
                           "CAP_SYS_NICE or an rtprio limit)")
            return self
        self._saved = saved
        self.policy = f"SCHED_FIFO priority {self.priority}"
        return self

    def __exit__(self, *exc: object) -> None:
        import os

        if self._saved is not None:
            policy, param = self._saved
            os.sched_setscheduler(0, policy, param)  # type: ignore[arg-type]
            self._saved = None
