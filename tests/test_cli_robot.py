"""Tests of twip import-robot and twip run --robot/--model (bring your own robot)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from twip.cli import main
from twip.closed_loop import RunLog
from twip.params import RobotParams

pytest.importorskip("twip.plants.mujoco", reason="needs MuJoCo: pip install 'twip-mpc[mujoco]'")

from twip.robot_import import import_robot, read_conventions

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "robots"
BOT = EXAMPLES / "balance-bot.xml"


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_import_robot_writes_a_complete_robot_table(capsys, tmp_path):
    """import-robot prints every value with its source and writes [robot] + [robot_model]."""
    target = tmp_path / "bot.toml"
    code, out, err = run_cli(
        capsys, "import-robot", BOT, "--max-motor-speed", "80", "--out", target
    )
    assert code == 0, err
    params = RobotParams.from_toml(target)
    assert params == import_robot(BOT, max_motor_speed=80.0).params
    for name in params.to_dict():
        assert re.search(rf"^  {name} +=.*<- ", out, re.M), name
    assert read_conventions(target).axis_sign == (-1.0, 1.0)


def test_shipped_example_tomls_are_what_the_import_derives():
    """examples/robots/*.toml hold exactly what import-robot derives from their models."""
    for model, options in ((BOT, {"max_motor_speed": 80.0}), (EXAMPLES / "wheeled-biped.urdf", {})):
        shipped = RobotParams.from_toml(model.with_suffix(".toml"))
        assert shipped == import_robot(model, **options).params


def test_import_refusal_exits_2_naming_the_option(capsys, tmp_path):
    """An MJCF has no speed limit: the error names --max-motor-speed, exit status 2."""
    code, _, err = run_cli(capsys, "import-robot", BOT, "--out", tmp_path / "x.toml")
    assert code == 2
    assert "--max-motor-speed" in err.strip().splitlines()[-1]


def test_model_needs_the_mujoco_plant(capsys, tmp_path):
    """--model on the built-in plant is an error that names --plant mujoco."""
    code, _, err = run_cli(capsys, "run", "station-keeping", "--model", BOT, "--out", tmp_path)
    assert code == 2 and "--plant mujoco" in err


def test_run_own_model_records_scale_and_contact_and_repeats(capsys, tmp_path):
    """Run --robot --plant mujoco --model: push scale and contact in summary.json.

    The written config.toml repeats the run exactly on the same model file.
    """
    robot = tmp_path / "bot.toml"
    run_cli(capsys, "import-robot", BOT, "--max-motor-speed", "80", "--out", robot)
    first = tmp_path / "first"
    code, out, err = run_cli(
        capsys,
        "run",
        "station-keeping",
        "--robot",
        robot,
        "--plant",
        "mujoco",
        "--model",
        BOT,
        "--duration",
        "2.5",
        "--no-plots",
        "--quiet",
        "--out",
        first,
    )
    assert code == 0, err
    assert "pushes scaled by 0.05" in out and "sampling_period = 0.04 s" in out
    summary = json.loads((first / "summary.json").read_text())
    assert summary["push_scale"] == pytest.approx(1.0 / 20.0)
    assert summary["contact"]["events"] >= 0 and summary["robot_model"] == str(BOT)
    log = RunLog.read_csv(first / "log.csv")
    assert np.all(log["contact_r"][: len(log) - 1] == 1.0)
    second = tmp_path / "second"
    code, _, err = run_cli(
        capsys, "run", "--config", first / "config.toml", "--no-plots", "--quiet", "--out", second
    )
    assert code == 0, err
    again = RunLog.read_csv(second / "log.csv")
    assert np.array_equal(log["phi"], again["phi"])
    assert "DEFAULT ROBOT" not in err
