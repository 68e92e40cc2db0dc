"""Tests of the robot zoo (twip.zoo) and its benchmark (twip.zoo_bench)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from twip.exceptions import ParameterError
from twip.zoo import (
    BODY_MASS_RANGE,
    COM_HEIGHT_RANGE,
    FAMILY_SIZE,
    PUBLIC_MODELS,
    WHEEL_RADIUS_RANGE,
    generate_family,
)

mujoco = pytest.importorskip("mujoco", reason="needs MuJoCo: pip install 'twip-mpc[mujoco]'")

from twip.robot_import import import_robot  # noqa: E402
from twip.zoo_bench import ZooResult, format_zoo_table, run_zoo_robot  # noqa: E402


def test_the_family_round_trips_through_its_mjcf(tmp_path: Path) -> None:
    """Every generated MJCF imports back to the parameters it was generated from (1e-9)."""
    family = generate_family()
    assert len(family) == FAMILY_SIZE >= 20
    for robot in family:
        imported = import_robot(robot.write(tmp_path), max_motor_speed=robot.max_motor_speed)
        got, want = imported.params.to_dict(), robot.params.to_dict()
        for name, value in want.items():
            assert got[name] == pytest.approx(value, rel=1e-9, abs=1e-12), (robot.name, name)
        assert imported.wheel_centre_distance == pytest.approx(robot.params.wheel_distance)
        assert not imported.axle.corrected


def test_the_family_spans_the_ranges_and_follows_the_motor_law() -> None:
    """Sizes within the stated ranges, covering them; τ_max and ω_max by the motor law."""
    family = generate_family(60, seed=3)
    masses = [r.params.body_mass for r in family]
    heights = [r.params.axle_to_com for r in family]
    radii = [r.params.wheel_radius for r in family]
    for values, (low, high) in ((masses, BODY_MASS_RANGE), (heights, COM_HEIGHT_RANGE),
                                (radii, WHEEL_RADIUS_RANGE)):
        assert low <= min(values) and max(values) <= high
        # log-uniform: both ends of the range are reached within a factor of 2
        assert min(values) < 2.0 * low and max(values) > 0.5 * high
    for robot in family:
        p = robot.params
        hold = 2.0 * p.max_torque / (p.body_mass * p.gravity * p.axle_to_com)
        froude = p.max_motor_speed * p.wheel_radius / math.sqrt(p.gravity * p.axle_to_com)
        assert 0.25 <= hold <= 0.6 and 1.2 <= froude <= 2.5
        assert p.rolling_resistance_coefficient == 0.0
        assert p.wheel_distance > 2.0 * robot.wheel_width


def test_the_family_is_seeded() -> None:
    """The same seed gives the same robots, another seed others; bad counts are refused."""
    assert generate_family(5, 1) == generate_family(5, 1)
    assert generate_family(5, 1) != generate_family(5, 2)
    with pytest.raises(ParameterError, match="count"):
        generate_family(0)
    with pytest.raises(ParameterError, match="seed"):
        generate_family(3, -1)


def test_a_zoo_robot_runs_station_keeping(tmp_path: Path) -> None:
    """The bench's slice: a generated robot released at 0.1 rad balances on its own model."""
    robot = generate_family(1)[0]
    result = run_zoo_robot(robot.name, robot.write(tmp_path),
                           {"max_motor_speed": robot.max_motor_speed}, duration=1.5)
    assert result.error == ""
    assert result.balances and not result.fell and result.stands
    assert result.total_mass == pytest.approx(robot.params.total_mass)
    missing = run_zoo_robot("missing", tmp_path / "none.xml", {}, duration=1.0)
    assert "does not exist" in missing.error and not missing.stands
    table = format_zoo_table([result, missing, ZooResult("empty")])
    assert f"| {robot.name} |" in table and "1 of 3 stand" in table


def test_the_public_models_import_with_their_contact_track() -> None:
    """Each installed public model imports; its track is its tyres', beside the CoMs'."""
    paths = [(m, m.path()) for m in PUBLIC_MODELS]
    installed = [(m, p) for m, p in paths if p is not None]
    if not installed:
        pytest.skip("no public model package installed: pip install 'twip-mpc[zoo]'")
    for model, path in installed:
        imported = import_robot(path, **dict(model.options))
        assert imported.params.wheel_distance > 0.0
        assert "contact patches" in imported.sources["wheel_distance"]
        assert imported.wheel_centre_distance > 0.0
