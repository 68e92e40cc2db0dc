"""Tests of what ``twip`` prints: the summary table, ``twip list``, the help, early refusals."""

from __future__ import annotations

import copy
import json
import re
import sys
from pathlib import Path

import pytest

from twip.cli import main, solver_names
from twip.cli import run as cli_run
from twip.cli.listing import LIST_WIDTH
from twip.cli.summary import format_duration_us, format_summary
from twip.mpc import MPCConfig
from twip.scenarios import SCENARIOS

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "robots"


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def last_error(err):
    assert "Traceback" not in err
    return err.strip().splitlines()[-1]


def table_rows(out):
    """Return the summary's row names (the indented lines after the header)."""
    lines = out.splitlines()
    start = next(i for i, line in enumerate(lines) if "s simulated" in line)
    rows = []
    for line in lines[start + 1:]:
        if not line.startswith("  "):
            break
        rows.append(re.split(r"\s{2,}", line.strip())[0])
    return lines[start], rows


@pytest.fixture
def no_simulation(monkeypatch):
    """Fail the test if a simulation starts (the checks must come before it)."""
    def refuse(*args, **kwargs):
        raise AssertionError("the simulation started before the check")
    monkeypatch.setattr(cli_run, "run_scenario", refuse)


@pytest.fixture(scope="module")
def lqr_summary(tmp_path_factory):
    """The summary.json of a short LQR station-keeping run (no push, no path, no QP)."""
    out = tmp_path_factory.mktemp("lqr") / "run"
    assert main(["run", "station-keeping", "--controller", "lqr", "--duration", "0.3",
                 "--out", str(out), "--no-plots", "--quiet"]) == 0
    return json.loads((out / "summary.json").read_text())


# --- the summary table ---------------------------------------------------------------------
def test_rows_that_do_not_apply_are_left_out(capsys, tmp_path):
    """No push, no path, no QP, no slip on the rolling model: none of their rows is printed."""
    code, out, err = run_cli(capsys, "run", "station-keeping", "--controller", "lqr",
                             "--duration", "0.3", "--out", tmp_path / "r", "--no-plots",
                             "--quiet")
    assert code == 0, err
    _, rows = table_rows(out)
    assert "— / —" not in out and " — " not in out
    for absent in ("recovery after each push", "outside step transients", "RMS / max path error",
                   "max wheel slip speed", "QP failures / fallback ticks"):
        assert absent not in rows, (absent, rows)
    for present in ("robot", "fell", "max |pitch|", "RMS velocity error", "RMS yaw error",
                    "max |torque|", "step time median / p99"):
        assert present in rows, (present, rows)


def test_pure_pursuit_shows_the_path_error_not_the_yaw_error(capsys, tmp_path):
    """Pure pursuit starts its yaw reference at the measured yaw: no yaw error row, a path one."""
    code, out, err = run_cli(capsys, "run", "path-following-feedback", "--duration", "1.5",
                             "--out", tmp_path / "r", "--no-plots", "--quiet")
    assert code == 0, err
    header, rows = table_rows(out)
    assert "RMS yaw error" not in rows and "RMS / max path error" in rows
    assert "outside step transients" in rows  # the speed steps up at 1 s
    assert "QP failures / fallback ticks" in rows
    assert f"with dmd-mpc (QP solver {MPCConfig().solver}) on the builtin plant" in header
    assert "e+" not in out and "e-" not in out


def test_rows_follow_the_run(lqr_summary):
    """A push, a slipping plant, a QP controller and a path each bring their row back."""
    summary = copy.deepcopy(lqr_summary)
    metrics = summary["metrics"]
    metrics.update(recovery_times=[0.52, None], max_slip_speed=0.12, rms_path_error=0.01,
                   max_path_error=0.03)
    summary["plant"] = "mujoco"
    settings = summary["metadata"]["config"]["scenario"]["controller_settings"]
    settings["lqr"]["solver"] = "osqp"  # as if it solved a QP
    text = format_summary(summary)
    assert "recovery after each push  0.52, — s" in re.sub(r" {3,}", "  ", text)
    assert "max wheel slip speed" in text and "0.12 m/s" in text
    assert "QP failures / fallback ticks" in text and "(QP solver osqp)" in text
    assert "0.01 m / 0.03 m" in text


def test_durations_are_printed_in_their_unit_not_as_exponents(lqr_summary):
    """Step times in µs read 31.2 µs, 12.2 ms, 1.5 s; the table has no e+04."""
    assert format_duration_us(31.2) == "31.2 µs"
    assert format_duration_us(999.0) == "999 µs"
    assert format_duration_us(12_200.0) == "12.2 ms"
    assert format_duration_us(1.5e6) == "1.5 s"
    assert format_duration_us(None) == "—"
    summary = copy.deepcopy(lqr_summary)
    summary["metrics"].update(step_time_median_us=31.2, step_time_p99_us=12_200.0,
                              max_motor_speed=1234.5)
    text = format_summary(summary)
    assert "31.2 µs / 12.2 ms" in text
    assert "1234 rad/s" in text  # no 1.23e+03
    assert not re.search(r"\de[+-]\d", text), text  # round-off errors print as 0 too


def test_robot_row_names_the_robot(capsys, tmp_path, lqr_summary):
    """The paper's robot by name; a --robot file by its file name; each with its mass."""
    assert "the paper's (20 kg)" in format_summary(lqr_summary)
    robot = EXAMPLES / "wheeled-biped.toml"
    code, out, err = run_cli(capsys, "run", "station-keeping", "--controller", "lqr",
                             "--robot", robot, "--duration", "0.2", "--out", tmp_path / "r",
                             "--no-plots", "--quiet")
    assert code == 0, err
    line = next(line for line in out.splitlines() if line.strip().startswith("robot "))
    assert robot.name in line and " kg)" in line
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["robot_file"] == str(robot)


# --- twip list and the help ------------------------------------------------------------------
def test_list_wraps_descriptions_without_cutting_them(capsys):
    """Every word of every description is printed; no line is longer than LIST_WIDTH."""
    code, out, _ = run_cli(capsys, "list")
    assert code == 0
    assert "…" not in out
    assert all(len(line) <= LIST_WIDTH for line in out.splitlines())
    assert " ".join(out.split()).count(" s ") >= len(SCENARIOS)
    flat = " ".join(out.split())
    for name, scenario in SCENARIOS.items():
        assert f"{name} {scenario.duration:.0f} s {' '.join(scenario.description.split())}" \
            in flat


@pytest.mark.parametrize("command", ["run", "compare-plants"])
def test_solver_help_names_the_solvers(capsys, command):
    """`--solver` lists the solvers it accepts."""
    assert main([command, "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    help_text = text[text.index("--solver NAME"):]
    assert f"QP solver of the MPC: {', '.join(solver_names())}" in help_text
    assert "qpsolvers:NAME" in help_text


def test_solver_of_a_family_is_accepted(capsys, tmp_path):
    """`--solver qpsolvers:NAME` reaches the MPC; an unknown name is refused with the choices."""
    pytest.importorskip("qpsolvers")
    code, out, err = run_cli(capsys, "run", "station-keeping", "--solver", "qpsolvers:osqp",
                             "--duration", "0.05", "--no-plots", "--quiet", "--out",
                             tmp_path / "r")
    assert code == 0, err
    assert "(QP solver qpsolvers:osqp)" in out
    code, _, err = run_cli(capsys, "run", "station-keeping", "--solver", "gurobi-ish",
                           "--out", tmp_path / "s")
    assert code == 2
    assert "unknown solver 'gurobi-ish'" in last_error(err) and "qpsolvers:NAME" in err


# --- a missing extra is reported before the work --------------------------------------------
def test_push_envelope_without_matplotlib_stops_before_the_sweep(capsys, tmp_path, monkeypatch):
    """No matplotlib: one line naming the extra, exit 2, and no sweep run first."""
    from twip import envelope

    def refuse(*args, **kwargs):
        raise AssertionError("the sweep started before the check")

    monkeypatch.setattr(envelope, "push_envelope", refuse)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    code, _, err = run_cli(capsys, "bench", "push-envelope", "--out", tmp_path / "b")
    assert code == 2
    message = last_error(err)
    assert "matplotlib" in message and 'pip install "twip-mpc[plots]"' in message


@pytest.mark.parametrize("plant", ["builtin", "mujoco"])
def test_missing_mp4_encoder_is_reported_before_the_run(capsys, tmp_path, monkeypatch,
                                                        no_simulation, plant):
    """--video x.mp4 without imageio-ffmpeg: exit 2 naming the extra, before the simulation."""
    if plant == "mujoco":
        pytest.importorskip("twip.plants.mujoco", reason="needs MuJoCo")
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    code, _, err = run_cli(capsys, "run", "station-keeping", "--plant", plant, "--video",
                           tmp_path / "v.mp4", "--out", tmp_path / "r", "--quiet")
    assert code == 2
    message = last_error(err)
    assert "imageio-ffmpeg" in message and 'pip install "twip-mpc[video]"' in message
    assert ".gif" in message  # the way out without the encoder
    assert not (tmp_path / "r").exists() or not any((tmp_path / "r").iterdir())


def test_predictions_without_matplotlib_are_skipped_with_a_line(capsys, tmp_path, monkeypatch):
    """--predictions without matplotlib: the run's outputs are written, one line says why not."""
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    code, _, err = run_cli(capsys, "run", "station-keeping", "--duration", "0.3",
                             "--predictions", "--no-plots", "--quiet", "--out", tmp_path / "r")
    assert code == 0, err
    assert "Traceback" not in err
    assert "twip: predictions skipped" in err and "twip-mpc[plots]" in err
    assert (tmp_path / "r" / "summary.json").exists()
    assert not (tmp_path / "r" / "predictions.png").exists()


def test_predictions_are_drawn(capsys, tmp_path):
    """--predictions writes predictions.png and names it."""
    pytest.importorskip("matplotlib")
    code, out, err = run_cli(capsys, "run", "station-keeping", "--duration", "0.5",
                             "--predictions", "--no-plots", "--quiet", "--out", tmp_path / "r")
    assert code == 0, err
    assert (tmp_path / "r" / "predictions.png").stat().st_size > 0
    assert f"predictions: {tmp_path / 'r' / 'predictions.png'}" in out
