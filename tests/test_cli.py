"""Tests of the twip command line."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from twip.cli import main
from twip.closed_loop import RunLog


def run_cli(capsys, *argv):
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_list_prints_one_line_per_scenario(capsys):
    """The list command prints the five scenarios, one entry each (descriptions wrapped)."""
    code, out, _ = run_cli(capsys, "list")
    assert code == 0
    lines = [line for line in out.strip().splitlines() if not line.startswith(" ")]
    assert [line.split()[0] for line in lines] == [
        "station-keeping", "velocity-tracking", "path-following", "path-following-feedback",
        "incline",
    ]


def test_run_writes_outputs(capsys, tmp_path):
    """The run command writes log.csv, summary.json, config.toml and prints the summary table."""
    out_dir = tmp_path / "run"
    code, out, err = run_cli(capsys, "run", "station-keeping", "--controller", "lqr",
                             "--duration", "2.5", "--out", str(out_dir), "--no-plots")
    assert code == 0, err
    assert {p.name for p in out_dir.iterdir()} == {"log.csv", "log.schema.json", "summary.json",
                                                "config.toml"}
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["scenario"] == "station-keeping"
    assert summary["metrics"]["fell"] is False
    assert len(summary["metrics"]["recovery_times"]) == 1  # one push before 2.5 s
    assert summary["metadata"]["seed"] == 0
    assert summary["metadata"]["config"]["scenario"]["controller"] == "lqr"
    assert "max |pitch|" in out and "outputs in" in out
    assert len(RunLog.read_csv(out_dir / "log.csv")) == 250


def test_config_reproduces_the_run(capsys, tmp_path):
    """Running with --config DIR/config.toml repeats a run exactly."""
    first, second = tmp_path / "a", tmp_path / "b"
    assert run_cli(capsys, "run", "station-keeping", "--controller", "lqr", "--seed", "4",
                   "--duration", "2.2", "--out", str(first), "--no-plots")[0] == 0
    code, _, err = run_cli(capsys, "run", "--config", str(first / "config.toml"),
                           "--out", str(second), "--no-plots")
    assert code == 0, err
    a, b = RunLog.read_csv(first / "log.csv"), RunLog.read_csv(second / "log.csv")
    for name in ("phi", "x", "tau_r", "push_fx"):
        np.testing.assert_array_equal(a[name], b[name])
    assert json.loads((second / "summary.json").read_text())["metadata"]["seed"] == 4


def test_run_with_plots_and_animation(capsys, tmp_path):
    """Figures and the GIF are written headless."""
    pytest.importorskip("matplotlib")
    out_dir = tmp_path / "run"
    code, _, err = run_cli(capsys, "run", "path-following", "--controller", "lqr",
                           "--duration", "1.5", "--out", str(out_dir), "--animate")
    assert code == 0, err
    for name in ("time_series.png", "path.png", "animation.gif"):
        assert (out_dir / name).stat().st_size > 1000, name


def test_default_output_directory(capsys, tmp_path, monkeypatch):
    """Without --out the outputs go to runs/<scenario>-<timestamp>/."""
    monkeypatch.chdir(tmp_path)
    code, _, _ = run_cli(capsys, "run", "velocity-tracking", "--controller", "lqr",
                         "--duration", "0.3", "--no-plots")
    assert code == 0
    (directory,) = (tmp_path / "runs").iterdir()
    assert directory.name.startswith("velocity-tracking-")
    assert (directory / "summary.json").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "dance"], "unknown scenario 'dance'; valid choices are: station-keeping"),
        (["run", "station-keeping", "--controller", "pid"],
         "unknown controller .pid.; valid choices are: .*dmd-mpc.*lqr"),
        (["run", "station-keeping", "--solver", "gurobi"],
         "unknown solver 'gurobi'; valid choices are: .*osqp"),
        (["run", "station-keeping", "--controller", "lqr", "--solver", "osqp"],
         "lqr controller solves no QP"),
        (["run"], "give a SCENARIO"),
        (["run", "station-keeping", "--duration", "-1"], "duration"),
        (["run", "--config", "missing.toml"], "does not exist"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_errors_exit_2_with_one_line(capsys, tmp_path, monkeypatch, argv, message):
    """Each bad argument prints the usage line and one error line, exit status 2."""
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(capsys, *argv)
    assert code == 2
    lines = err.strip().splitlines()
    assert lines[0].startswith("usage: twip")
    assert "Traceback" not in err
    assert re.search(message, lines[-1]), lines[-1]
    assert lines[-1].startswith("twip")


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("[scenario\n", "not valid TOML"),
        ("[robot]\nbody_mass = 3.0\n", "no \\[scenario\\] table"),
        ('[scenario]\nname = "x"\ndescription = ""\nduration = 1.0\nspeed = 1\n', "unknown key"),
        ('[scenario]\nname = "x"\ndescription = ""\nduration = 1.0\n[robot]\nmass = 1.0\n',
         "unknown key"),
    ],
)
def test_bad_config_file_exits_2(capsys, tmp_path, content, message):
    """A bad config file gives exit status 2 and says what is wrong."""
    path = tmp_path / "config.toml"
    path.write_text(content)
    code, _, err = run_cli(capsys, "run", "--config", str(path), "--controller", "lqr")
    assert code == 2
    assert "Traceback" not in err
    assert re.search(message, err.strip().splitlines()[-1])


def test_scenario_and_config_together_is_an_error(capsys, tmp_path):
    """Giving both SCENARIO and --config is refused."""
    path = tmp_path / "config.toml"
    path.write_text('[scenario]\nname = "x"\ndescription = ""\nduration = 1.0\n')
    code, _, err = run_cli(capsys, "run", "station-keeping", "--config", str(path))
    assert code == 2
    assert "not both" in err


def test_python_m_twip():
    """The module entry point (python -m twip) runs the same command line."""
    result = subprocess.run([sys.executable, "-m", "twip", "list"], capture_output=True,
                            text=True, check=False, timeout=60)
    assert result.returncode == 0
    assert "station-keeping" in result.stdout


# --- plants, video and compare-plants ------------------------------------------------------------
def test_builtin_run_logs_zero_slip(capsys, tmp_path):
    """On the built-in plant the log has zero slip columns and the summary names the plant.

    The table leaves the slip out: the rolling model cannot slip.
    """
    out_dir = tmp_path / "run"
    code, out, err = run_cli(capsys, "run", "station-keeping", "--controller", "lqr",
                             "--duration", "0.3", "--out", str(out_dir), "--no-plots")
    assert code == 0, err
    header = (out_dir / "log.csv").read_text().splitlines()[0].split(",")
    assert {"slip_r", "slip_l"} <= set(header)
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["plant"] == summary["metadata"]["plant"] == "builtin"
    assert summary["metrics"]["max_slip_speed"] == 0.0
    assert "on the builtin plant" in out and "max wheel slip speed" not in out


def test_mujoco_run_with_video_and_config_reproduces_it(capsys, tmp_path):
    """--plant mujoco runs on MuJoCo, --video writes a GIF, and config.toml repeats the run."""
    mujoco_plant = pytest.importorskip("twip.plants.mujoco", reason="needs MuJoCo")
    try:
        mujoco_plant.MujocoPlant().render(width=32, height=32)
    except mujoco_plant.RenderError as exc:
        pytest.skip(f"no offscreen rendering: {exc}")
    first, second = tmp_path / "a", tmp_path / "b"
    video = tmp_path / "video.gif"
    code, out, err = run_cli(capsys, "run", "station-keeping", "--plant", "mujoco",
                             "--duration", "0.4", "--out", str(first), "--no-plots",
                             "--video", str(video), "--video-fps", "10", "--video-size", "64x48")
    assert code == 0, err
    assert video.stat().st_size > 500
    assert "video: " in out and "(5 frames at 10 fps)" in out
    summary = json.loads((first / "summary.json").read_text())
    assert summary["plant"] == summary["metadata"]["plant"] == "mujoco"
    assert summary["metadata"]["config"]["scenario"]["plant"] == "mujoco"
    assert 'plant = "mujoco"' in (first / "config.toml").read_text()
    code, out, err = run_cli(capsys, "run", "--config", str(first / "config.toml"),
                             "--out", str(second), "--no-plots")
    assert code == 0, err
    assert "on the mujoco plant" in out
    a, b = RunLog.read_csv(first / "log.csv"), RunLog.read_csv(second / "log.csv")
    np.testing.assert_array_equal(a["phi"], b["phi"])


def test_compare_plants_command(capsys, tmp_path):
    """compare-plants prints the largest differences and writes the JSON (and no figure)."""
    pytest.importorskip("twip.plants.mujoco", reason="needs MuJoCo")
    out_dir = tmp_path / "cmp"
    code, out, err = run_cli(capsys, "compare-plants", "velocity-tracking", "--duration", "1.2",
                             "--out", str(out_dir), "--no-plots", "--quiet")
    assert code == 0, err
    assert "mujoco minus builtin" in out and "pitch φ" in out
    report = json.loads((out_dir / "comparison.json").read_text())
    assert report["differences"]["v"]["max_abs"] < 1e-3  # no push: the plants agree
    assert not (out_dir / "comparison.png").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "station-keeping", "--plant", "gazebo"],
         "unknown plant 'gazebo'; valid choices are: builtin, mujoco, pybullet"),
        (["run", "station-keeping", "--plant", "mujoco", "--video", "out.avi"],
         "expected a file name ending in .mp4 or .gif"),
        (["run", "station-keeping", "--plant", "mujoco", "--video", "out.gif",
          "--video-size", "big"], "expected WIDTHxHEIGHT"),
        (["run", "station-keeping", "--plant", "mujoco", "--video", "out.gif",
          "--video-fps", "0"], "--video-fps 0.0: expected a frame rate"),
        (["compare-plants", "dance"], "unknown scenario 'dance'"),
        (["compare-plants", "station-keeping", "--controller", "pid"], "unknown controller"),
        (["compare-plants", "station-keeping", "--duration", "0"], "duration"),
    ],
)
def test_plant_and_video_errors_exit_2(capsys, tmp_path, monkeypatch, argv, message):
    """Bad --plant, --video and compare-plants arguments exit 2 with one error line."""
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(capsys, *argv)
    assert code == 2
    lines = err.strip().splitlines()
    assert lines[0].startswith("usage: twip")
    assert "Traceback" not in err
    assert message in lines[-1], lines[-1]
    assert not list(tmp_path.iterdir())  # failed before writing anything


def test_run_that_ends_in_an_error_still_writes_its_outputs(capsys, tmp_path, monkeypatch):
    """A controller that raises mid-run ends it, yet log, summary and config are written; exit 1."""
    from twip import controllers
    from twip.controllers.lqr import LQRController

    class Exploding(LQRController):
        name = "exploding"

        def control(self, observation, reference):
            if observation.time >= 0.5 - 1e-9:
                raise RuntimeError("solver crashed")
            return super().control(observation, reference)

    monkeypatch.setitem(controllers.CONTROLLERS, "exploding",
                        lambda params, settings: Exploding(params))
    out_dir = tmp_path / "run"
    code, _, err = run_cli(capsys, "run", "station-keeping", "--controller", "exploding",
                           "--duration", "2", "--out", str(out_dir), "--no-plots")
    assert code == 1
    assert "solver crashed" in err
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["metrics"]["error"] == "RuntimeError: solver crashed"
    assert summary["metrics"]["simulated_time"] == pytest.approx(0.51)
    assert (out_dir / "log.csv").exists() and (out_dir / "config.toml").exists()
