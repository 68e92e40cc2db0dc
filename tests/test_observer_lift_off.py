"""The disturbance observer's lift-off rule: held while a wheel is up, zeroed after two ticks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twip.compensation import LIFT_OFF_TICKS, DisturbanceObserver
from twip.exceptions import ParameterError
from twip.mpc import DMDMPC
from twip.params import RobotParams
from twip.references import CommandReference
from twip.simulation import Observation, make_state

PARAMS = RobotParams()
STILL = CommandReference.for_robot(PARAMS)
UP, DOWN, UNKNOWN = np.array([1.0, 0.0]), np.array([1.0, 1.0]), np.array([np.nan, np.nan])


def observer(**options) -> DisturbanceObserver:
    watched = DisturbanceObserver(DMDMPC(PARAMS), PARAMS, **options)
    watched.force, watched.torque = 7.0, -1.5  # an estimate a push has left
    return watched


def tick(watched: DisturbanceObserver, k: int, contact: np.ndarray) -> None:
    """One control tick at rest, 10 ms apart, with the given contact flags."""
    watched.control(Observation(time=0.01 * k, state=make_state(0.0), contact=contact), STILL)


def test_one_lifted_tick_holds_two_zero_and_landing_releases() -> None:
    """The estimate is held on the first flagged tick, zeroed on the second; down: released."""
    assert LIFT_OFF_TICKS == 2
    watched = observer()
    tick(watched, 0, UP)
    assert watched.frozen and watched.lifted_ticks == 1
    assert (watched.force, watched.torque) == (7.0, -1.5)  # held, not updated
    tick(watched, 1, UP)
    assert watched.frozen and (watched.force, watched.torque) == (0.0, 0.0)
    assert watched.lift_off_resets == 1
    tick(watched, 2, UP)  # still up: held at zero, counted once
    assert (watched.force, watched.torque) == (0.0, 0.0) and watched.lift_off_resets == 1
    tick(watched, 3, DOWN)
    assert not watched.frozen and watched.lifted_ticks == 0


def test_a_chattering_flag_only_holds() -> None:
    """Off, on, off, on: never two flagged ticks in a row, so the estimate is never zeroed."""
    watched = observer()
    for k, contact in enumerate((UP, DOWN, UP, DOWN)):
        tick(watched, k, contact)
    assert watched.lift_off_resets == 0 and watched.force != 0.0


@pytest.mark.parametrize("contact", [UNKNOWN, None])
def test_without_flags_nothing_happens(contact) -> None:
    watched = observer()
    for k in range(3):
        tick(watched, k, contact)
    assert not watched.frozen and watched.lift_off_resets == 0
    assert watched.force != 7.0  # it updated


def test_zero_ticks_is_the_observer_before() -> None:
    """lift_off_ticks = 0: the flags are ignored, the estimate updates as without them."""
    ruled, plain = observer(lift_off_ticks=0), observer(lift_off_ticks=0)
    for k in range(4):
        tick(ruled, k, UP)
        tick(plain, k, None)
    assert not ruled.frozen and ruled.lift_off_resets == 0
    assert (ruled.force, ruled.torque) == (plain.force, plain.torque)


def test_a_freeze_set_by_someone_else_is_left_alone() -> None:
    """The rule releases only the hold it set (a slip detector's freeze stays)."""
    watched = observer()
    watched.frozen = True
    tick(watched, 0, DOWN)
    assert watched.frozen
    watched.frozen = False
    tick(watched, 1, UP)
    tick(watched, 2, DOWN)
    assert not watched.frozen


def test_a_freeze_set_in_the_air_survives_the_landing() -> None:
    """A slip detector's hold set while a wheel is up is still there when it lands."""
    watched = observer()
    tick(watched, 0, UP)
    watched.frozen = True  # e.g. the ground-aware controller's slide, set before control
    tick(watched, 1, DOWN)
    assert watched.frozen
    watched.frozen = False
    assert not watched.frozen


def test_the_kalman_estimate_is_zeroed_too() -> None:
    """With inertia_correction the filter's own estimate is reset, so landing starts at 0."""
    watched = observer(inertia_correction=True)
    watched._estimate[:2] = (7.0, -1.5)  # the filter's unclipped state behind force, torque
    tick(watched, 0, UP)
    tick(watched, 1, UP)
    assert (watched.force, watched.torque) == (0.0, 0.0)
    assert np.all(watched._estimate[:2] == 0.0)
    tick(watched, 2, DOWN)
    tick(watched, 3, DOWN)  # updates from zero, at rest: stays small
    assert abs(watched.force) < 1.0


def test_reset_forgets_the_lift_off() -> None:
    watched = observer()
    tick(watched, 0, UP)
    watched.reset()
    assert not watched.frozen and watched.lifted_ticks == 0 and watched.lift_off_resets == 0


@pytest.mark.parametrize("bad", [-1, 1.5, True, math.nan, "2"])
def test_the_ticks_are_validated(bad) -> None:
    with pytest.raises(ParameterError, match="lift_off_ticks"):
        DisturbanceObserver(DMDMPC(PARAMS), PARAMS, lift_off_ticks=bad)


def test_wheel_contact_reads_the_flags_or_says_unknown() -> None:
    from twip.simulation import wheel_contact

    assert wheel_contact(Observation(time=0.0, state=make_state(0.0), contact=UP)) == (True, False)
    assert wheel_contact(Observation(time=0.0, state=make_state(0.0), contact=DOWN)) == (True, True)
    assert wheel_contact(Observation(time=0.0, state=make_state(0.0), contact=UNKNOWN)) is None
    assert wheel_contact(Observation(time=0.0, state=make_state(0.0),
                                     contact=np.array([np.nan, 1.0]))) is None
    assert wheel_contact(object()) is None
