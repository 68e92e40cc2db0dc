"""Tests of the wall clock, the loop statistics and the real-time loop."""

from __future__ import annotations

import time

import numpy as np
import pytest

from twip.closed_loop import Clock, ClosedLoop, SimulatedClock, run_closed_loop
from twip.controllers import build_controller
from twip.exceptions import ParameterError
from twip.metrics import compute_loop_metrics
from twip.params import RobotParams
from twip.realtime import (
    MISS_FRACTION,
    RealtimePriority,
    WallClock,
    deadline_misses,
    loop_statistics,
)
from twip.references import CommandReference
from twip.simulation import TWIPPlant, make_state

#: Stand still, on the paper's robot (the plants below use its L and R).
STILL = CommandReference.for_robot(RobotParams())


class FakeTime:
    """A fake monotonic clock: each reading advances it by ``tick``; sleep adds ``oversleep``."""

    def __init__(self, tick: float = 1e-6, oversleep: float = 0.0) -> None:
        self.now = 100.0
        self.tick = tick
        self.oversleep = oversleep
        self.sleeps: list[float] = []

    def timer(self) -> float:
        """Read the clock, advancing it by one tick."""
        self.now += self.tick
        return self.now

    def sleep(self, seconds: float) -> None:
        """Sleep: advance by the time asked for plus the oversleep."""
        self.sleeps.append(seconds)
        self.now += seconds + self.oversleep


def test_wall_clock_is_a_clock():
    """WallClock implements the closed loop's Clock protocol."""
    assert isinstance(WallClock(), Clock)


def test_wait_returns_at_the_deadline_not_before():
    """wait(t) returns no earlier than start + t, sleeping until `spin` before it then spinning."""
    fake = FakeTime()
    clock = WallClock(spin=1e-3, timer=fake.timer, sleep=fake.sleep)
    clock.start()
    origin = fake.now
    clock.wait(0.0)
    late = clock.wait(0.01)
    assert fake.now >= origin + 0.01
    assert 0.0 <= late < 1e-5  # spinning ends within a few fake readings of the deadline
    assert len(fake.sleeps) == 1 and fake.sleeps[0] == pytest.approx(0.009, abs=1e-5)


def test_oversleep_is_absorbed_by_the_spin():
    """A sleep that overshoots by less than `spin` still meets the deadline."""
    fake = FakeTime(oversleep=0.8e-3)
    clock = WallClock(spin=1e-3, timer=fake.timer, sleep=fake.sleep)
    clock.start()
    clock.wait(0.0)
    assert clock.wait(0.01) < 1e-5


def test_late_tick_reports_its_lateness_and_keeps_the_schedule():
    """A tick that starts late reports how late; the next deadline stays absolute."""
    fake = FakeTime()
    clock = WallClock(timer=fake.timer, sleep=fake.sleep)
    clock.start()
    origin = fake.now
    clock.wait(0.0)
    fake.now = origin + 0.0135  # the work of tick 0 overran by 3.5 ms
    late = clock.wait(0.01)
    assert late == pytest.approx(0.0035, abs=1e-5)
    clock.wait(0.02)
    assert fake.now == pytest.approx(origin + 0.02, abs=1e-5)  # not 0.0235
    assert len(clock.lateness) == 3


def test_first_wait_anchors_the_simulated_time():
    """A loop starting at t = 5 s waits T after its first tick, not 5 s."""
    fake = FakeTime()
    clock = WallClock(timer=fake.timer, sleep=fake.sleep)
    clock.start()
    origin = fake.now
    clock.wait(5.0)
    clock.wait(5.01)
    assert fake.now == pytest.approx(origin + 0.01, abs=1e-5)


def test_speed_scales_the_wall_time():
    """At speed 2 a simulated second lasts half a wall second."""
    fake = FakeTime()
    clock = WallClock(speed=2.0, timer=fake.timer, sleep=fake.sleep)
    clock.start()
    origin = fake.now
    clock.wait(0.0)
    clock.wait(1.0)
    assert fake.now == pytest.approx(origin + 0.5, abs=1e-5)


def test_wait_before_start_raises():
    """wait() before start() is a clear error."""
    with pytest.raises(RuntimeError, match=r"before WallClock\.start"):
        WallClock().wait(0.0)


@pytest.mark.parametrize("kwargs", [{"speed": 0.0}, {"speed": -1.0}, {"spin": -1e-3},
                                    {"speed": float("nan")}])
def test_bad_clock_arguments(kwargs):
    """Non-positive speeds and negative spins are rejected."""
    with pytest.raises(ParameterError, match=r"speed|spin"):
        WallClock(**kwargs)


def test_wait_with_the_real_timer_is_never_early():
    """With time.perf_counter and time.sleep, each wait returns at or after its own deadline.

    The assertion compares the clock's last reading with the deadline it computed from
    the same timer, so it holds however late the machine schedules the test.
    """
    readings: list[float] = []

    def timer() -> float:
        readings.append(time.perf_counter())
        return readings[-1]

    clock = WallClock(timer=timer)
    clock.start()
    clock.wait(0.0)
    for k in range(1, 4):
        deadline = clock.deadline(0.005 * k)
        late = clock.wait(0.005 * k)
        assert readings[-1] >= deadline
        assert late == readings[-1] - deadline


def test_deadline_misses_counts_ticks_beyond_the_fraction():
    """Misses are the ticks later than MISS_FRACTION of the period; NaN is ignored."""
    period = 0.01
    limit = MISS_FRACTION * period
    lateness = [0.0, 0.5 * limit, 1.01 * limit, 3 * limit, np.nan]
    assert deadline_misses(lateness, period) == 2


def test_loop_statistics():
    """Rate is ticks per wall second; median and p99 are those of the lateness in µs."""
    lateness = np.linspace(0.0, 1e-3, 101)
    stats = loop_statistics(lateness, 0.01, 1.01)
    assert stats["loop_rate_hz"] == pytest.approx(100.0)
    assert stats["lateness_median_us"] == pytest.approx(500.0)
    assert stats["lateness_p99_us"] == pytest.approx(990.0)
    assert stats["lateness_max_us"] == pytest.approx(1000.0)
    assert stats["deadline_misses"] == 0
    assert loop_statistics([], 0.01, 1.0)["loop_rate_hz"] is None


def test_realtime_loop_keeps_pace_and_logs_lateness():
    """run_closed_loop with a WallClock waits for every tick's deadline and logs the lateness.

    The wall clock is a fake (each reading advances it by 1 µs, each sleep by the time
    asked for): the loop's schedule is checked, not the machine's.
    """
    params = TWIPPlant().params
    controller = build_controller("lqr", params)
    fake = FakeTime()
    clock = WallClock(timer=fake.timer, sleep=fake.sleep)
    origin = fake.now
    log = run_closed_loop(TWIPPlant(params, method="RK45-compiled"), controller,
                          STILL, 0.2, initial_state=make_state(0.05),
                          clock=clock)
    period = controller.control_period
    assert len(log) == 20
    # the last tick (t = 0.19 s) is waited for, and nothing after it
    assert fake.now >= origin + 0.2 - period
    assert fake.now < origin + 0.2
    assert len(fake.sleeps) == 19  # every tick after the first sleeps until `spin` before it
    lateness = log["lateness_us"]
    assert np.all(np.isfinite(lateness)) and np.all(lateness >= 0.0)
    np.testing.assert_allclose(lateness, 1e6 * np.array(clock.lateness), rtol=0, atol=1e-9)
    metrics = compute_loop_metrics(log)
    assert metrics["lateness_max_us"] == pytest.approx(float(np.max(lateness)))
    assert metrics["deadline_misses"] == deadline_misses(1e-6 * lateness, log.control_period)


def test_realtime_loop_reports_a_late_tick():
    """A tick whose work overran by 5 ms is logged 5 ms late and counted as a missed deadline."""
    params = TWIPPlant().params
    controller = build_controller("lqr", params)
    fake = FakeTime()
    clock = WallClock(timer=fake.timer, sleep=fake.sleep)

    class Overrun:
        def __call__(self, loop, k):
            if k == 5:
                fake.now += 0.015  # tick 5's work takes 15 ms of a 10 ms period

    log = run_closed_loop(TWIPPlant(params, method="RK45-compiled"), controller,
                          STILL, 0.2, initial_state=make_state(0.05),
                          clock=clock, observers=(Overrun(),))
    lateness = log["lateness_us"]
    late = np.flatnonzero(lateness > 1e3)
    assert late.tolist() == [6]
    assert lateness[6] == pytest.approx(5e3, abs=50.0)
    assert compute_loop_metrics(log)["deadline_misses"] == 1


def test_simulated_clock_gives_zero_lateness():
    """Without a wall clock every lateness is 0, so no deadline is missed."""
    params = TWIPPlant().params
    loop = ClosedLoop(TWIPPlant(params, method="RK45-compiled"), build_controller("lqr", params),
                      STILL, clock=SimulatedClock())
    loop.reset(make_state(0.05))
    log = loop.run(0.1)
    assert np.all(log["lateness_us"] == 0.0)
    assert compute_loop_metrics(log)["deadline_misses"] == 0


def test_realtime_priority_restores_the_policy():
    """RealtimePriority leaves the scheduling policy as it found it."""
    import os

    if not hasattr(os, "sched_getscheduler"):
        pytest.skip("no sched_getscheduler on this platform")
    before = os.sched_getscheduler(0)
    with RealtimePriority() as rt:
        assert rt.policy.startswith(("SCHED_FIFO", "normal"))
    assert os.sched_getscheduler(0) == before
    with pytest.raises(ParameterError, match="priority"):
        RealtimePriority(0)
