"""The ground-aware variant's MPC differs from the adaptive one only in the rows with sensors."""

from __future__ import annotations

import dataclasses

import pytest

from twip import robustness
from twip.ground_aware import GroundAwareController, find_wrapped
from twip.load_estimate import LoadEstimate
from twip.mpc.controller import DMDMPC

TASK = robustness.STUDY_TASK.replace(duration=0.05)


def _mpc(controller: str, condition: str) -> DMDMPC:
    setup = robustness.build_trial(controller, condition, 3, "builtin", task=TASK)
    mpc = find_wrapped(setup.controller, DMDMPC)
    assert mpc is not None
    return mpc


@pytest.mark.parametrize("condition", ["nominal", "noise", "delay"])
def test_without_sensors_the_ground_variant_is_the_adaptive_one(condition: str) -> None:
    ground, adaptive = _mpc("dmd-mpc-ground", condition), _mpc("dmd-mpc-adaptive", condition)
    assert dataclasses.asdict(ground.config) == dataclasses.asdict(adaptive.config)
    assert ground.config.pitch_reference_limit is None
    assert ground.config.friction_load == "plan"


def test_with_sensors_the_plan_knows_the_ground(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(robustness.GROUND_SETTINGS, "lean_limit", "friction")
    monkeypatch.setitem(robustness.GROUND_SETTINGS, "cone_in_plan", True)
    setup = robustness.build_trial("dmd-mpc-ground", "sensed-combined", 3, "builtin", task=TASK)
    assert isinstance(setup.controller, GroundAwareController)
    mpc = find_wrapped(setup.controller, DMDMPC)
    assert mpc.config.pitch_reference_limit == "friction"
    assert mpc.config.friction_load == "measured"
    monkeypatch.setitem(robustness.GROUND_SETTINGS, "lean_limit", None)
    assert _mpc("dmd-mpc-ground", "sensed-combined").config.pitch_reference_limit is None
    # the adaptive variant with the same sensors keeps the paper's cone and (19) unclipped
    adaptive = _mpc("dmd-mpc-adaptive", "sensed-combined")
    assert adaptive.config.pitch_reference_limit is None
    assert adaptive.config.friction_load == "plan"


def test_the_ground_horizon_reaches_only_the_rows_with_sensors(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """``GROUND_SETTINGS["horizon"]`` sets the sensed row's plan, and only that row's."""
    monkeypatch.setitem(robustness.GROUND_SETTINGS, "horizon", None)
    adaptive_horizon = _mpc("dmd-mpc-adaptive", "sensed-combined").config.horizon
    assert _mpc("dmd-mpc-ground", "sensed-combined").config.horizon == adaptive_horizon
    longer = adaptive_horizon + 5
    monkeypatch.setitem(robustness.GROUND_SETTINGS, "horizon", longer)
    assert _mpc("dmd-mpc-ground", "sensed-combined").config.horizon == longer
    assert _mpc("dmd-mpc-adaptive", "sensed-combined").config.horizon == adaptive_horizon
    for condition in ("nominal", "noise", "delay"):
        ground, adaptive = _mpc("dmd-mpc-ground", condition), _mpc("dmd-mpc-adaptive", condition)
        assert dataclasses.asdict(ground.config) == dataclasses.asdict(adaptive.config)
        assert ground.config.horizon == adaptive_horizon


def test_the_sensed_row_learns_the_load_from_the_robots_motion(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """``GROUND_SETTINGS["load_estimate"]``: a LoadEstimate on the nominal robot in the chain."""
    monkeypatch.setitem(robustness.GROUND_SETTINGS, "load_estimate", True)
    setup = robustness.build_trial("dmd-mpc-ground", "sensed-combined", 3, "builtin", task=TASK)
    ground = setup.controller
    assert isinstance(ground, GroundAwareController)
    estimate = ground.load_estimate
    assert isinstance(estimate, LoadEstimate)
    nominal = TASK.build_params()
    assert estimate.mass == pytest.approx(nominal.body_mass + 2.0 * nominal.wheel_mass)
    assert estimate.mass != pytest.approx(setup.plant_params.body_mass
                                          + 2.0 * setup.plant_params.wheel_mass)
    # the sensed row's compensator knows its latency and delay: the torque's lag
    condition = robustness.CONDITIONS["sensed-combined"]
    assert ground.command_lag == pytest.approx(condition.sensing.latency
                                               + condition.actuation_delay)
    monkeypatch.setitem(robustness.GROUND_SETTINGS, "load_estimate", False)
    setup = robustness.build_trial("dmd-mpc-ground", "sensed-combined", 3, "builtin", task=TASK)
    assert setup.controller.load_estimate is None


@pytest.mark.parametrize("split", ["equal", "lesser"])
def test_the_sensed_row_splits_the_cone_as_its_settings_say(
        monkeypatch: pytest.MonkeyPatch, split: str) -> None:
    """``GROUND_SETTINGS["cone_split"]`` reaches the sensed row's ground wrapper."""
    monkeypatch.setitem(robustness.GROUND_SETTINGS, "cone_split", split)
    setup = robustness.build_trial("dmd-mpc-ground", "sensed-combined", 3, "builtin", task=TASK)
    assert isinstance(setup.controller, GroundAwareController)
    assert setup.controller.cone_split == split
