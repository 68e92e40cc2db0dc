"""Tests of the plant comparison (twip.compare): differences, runs on both plants, outputs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from twip import ConfigError
from twip.closed_loop import COLUMN, LOG_COLUMNS, RunLog
from twip.compare import (
    COMPARED_COLUMNS,
    PLANT_PAIR,
    compare_plants,
    compute_differences,
    format_differences,
    write_comparison,
)
from twip.scenarios import Scenario, get_scenario


def synthetic_log(rows: int = 100, period: float = 0.01) -> RunLog:
    data = np.zeros((rows, len(LOG_COLUMNS)))
    data[:, COLUMN["t"]] = period * np.arange(rows)
    return RunLog(data=data, qp_status=np.array(["solved"] * rows), control_period=period,
                  duration=rows * period)


def test_differences_find_the_largest_and_its_time():
    """The largest |Δ| of each column is found with its time; RMS over the common ticks."""
    first, second = synthetic_log(), synthetic_log(80)
    second["phi"][30] = -0.2
    second["v"][:] = 0.1
    first["tau_r"][5] = np.nan  # a NaN tick is left out
    differences = compute_differences(first, second)
    assert set(differences) == set(COMPARED_COLUMNS)
    assert differences["phi"].max_abs == pytest.approx(0.2)
    assert differences["phi"].time == pytest.approx(0.30)
    assert differences["v"].rms == pytest.approx(0.1)
    assert differences["psi"].max_abs == 0.0
    assert differences["tau_r"].max_abs == 0.0
    assert differences["phi"].unit == "rad"


def test_differences_need_the_same_period():
    """Logs of different control periods are refused."""
    with pytest.raises(ConfigError, match="control periods"):
        compute_differences(synthetic_log(), synthetic_log(period=0.02))


@pytest.fixture(scope="module")
def comparison():
    pytest.importorskip("twip.plants.mujoco", reason="needs MuJoCo: pip install 'twip-mpc[mujoco]'")
    # the plants under one controller: without the observer's lift-off rule, which answers
    # the hop that only MuJoCo's contact makes in the first push (with it the pitch
    # differs by 0.107 rad at 2.29 s, the controller's answer to that hop; without, 0.046)
    scenario = get_scenario("station-keeping").with_overrides(
        duration=2.3).replace(tuning={"observer_lift_off_ticks": 0})
    return compare_plants(scenario)


def test_both_plants_run_the_same_controller(comparison):
    """The scenario runs on both plants with the same controller; the differences are small."""
    assert comparison.plants == PLANT_PAIR
    builtin, mujoco = (comparison.runs[name] for name in PLANT_PAIR)
    assert builtin.scenario.plant == "builtin" and mujoco.scenario.plant == "mujoco"
    assert builtin.log.controller == mujoco.log.controller == "dmd-mpc"
    assert builtin.pushes == mujoco.pushes  # the same seeded push
    assert comparison.common_time == pytest.approx(2.3)
    # balancing from the release: the plants agree to a micro-radian
    before = builtin.log["t"] < 2.0
    rows = int(np.sum(before))
    assert np.max(np.abs(builtin.log["phi"][:rows] - mujoco.log["phi"][:rows])) < 1e-4
    # the 120 N push: MuJoCo's wheels slip (the rolling plant cannot), so they part, by a
    # few hundredths of a radian
    assert np.max(mujoco.log.slip) > 0.1 and np.max(builtin.log.slip) == 0.0
    assert comparison.differences["phi"].max_abs < 0.1
    assert comparison.differences["v"].max_abs < 0.6
    assert comparison.differences["psi"].max_abs < 0.1


def test_comparison_outputs(comparison, tmp_path):
    """The JSON, both logs, the config and the overlay PNG are written."""
    pytest.importorskip("matplotlib")
    written = write_comparison(comparison, tmp_path)
    names = {path.name for path in written}
    assert names == {"comparison.json", "log-builtin.csv", "log-mujoco.csv", "config.toml",
                     "comparison.png"}
    assert (tmp_path / "comparison.png").stat().st_size > 10_000
    report = json.loads((tmp_path / "comparison.json").read_text())
    assert report["plants"] == ["builtin", "mujoco"]
    assert report["differences"]["phi"]["max_abs"] == pytest.approx(
        comparison.differences["phi"].max_abs)
    assert report["metrics"]["mujoco"]["max_slip_speed"] > 0.0
    assert report["metadata"]["plant"] == "builtin vs mujoco"
    assert Scenario.from_toml(tmp_path / "config.toml").duration == 2.3
    text = format_differences(comparison)
    assert "pitch φ" in text and "mujoco minus builtin" in text


def test_compare_refuses_bad_plants():
    """An unknown plant name or a number of plants other than two raises ConfigError."""
    scenario = get_scenario("station-keeping").with_overrides(duration=0.1)
    with pytest.raises(ConfigError, match="unknown plant 'gazebo'; valid choices are: builtin"):
        compare_plants(scenario, plants=("builtin", "gazebo"))
    with pytest.raises(ConfigError, match="exactly two plants"):
        compare_plants(scenario, plants=("builtin",))
