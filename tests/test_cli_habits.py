"""The command-line habits users of the field's tools expect, and the API's bad inputs.

Each test is one finding of the "package people can install, read and trust" issue.
"""

import json
import re
import subprocess
import sys
import warnings

import numpy as np
import pytest

import twip
from twip import cli
from twip.cli import main
from twip.exceptions import ParameterError, ShapeError, TwipError, TwipWarning
from twip.mpc import DMDMPC, MPCConfig
from twip.references import CommandReference
from twip.scenarios import SCENARIOS, Scenario
from twip.simulation import Observation, make_state


def run_cli(capsys, *argv):
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def last_error(err):
    assert "Traceback" not in err
    return err.strip().splitlines()[-1]


@pytest.fixture
def no_simulation(monkeypatch):
    """Fail the test if a simulation starts (the checks must come before it)."""
    def refuse(*args, **kwargs):
        raise AssertionError("the simulation started before the check")
    monkeypatch.setattr(cli, "run_scenario", refuse)


# --- help, version, pipes ------------------------------------------------------------------
def test_no_arguments_prints_the_help(capsys):
    code, out, err = run_cli(capsys)
    assert code == 0, err
    assert out.startswith("usage: twip")
    for command in ("list", "run", "compare-plants", "bench"):
        assert command in out


def test_version_names_the_version_and_the_distribution(capsys):
    code, out, _ = run_cli(capsys, "--version")
    assert code == 0
    assert twip.__version__ in out and twip.DISTRIBUTION in out
    assert twip.DISTRIBUTION != "twip"  # the name on the index belongs to another project


def test_broken_pipe_is_quiet():
    """`twip list | head`: the reader goes away first; no traceback, status 141."""
    process = subprocess.Popen([sys.executable, "-m", "twip", "list"], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE)
    process.stdout.close()  # before the child writes: its first write gets EPIPE
    err = process.stderr.read().decode()
    process.wait(timeout=120)
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    assert process.returncode == cli.EXIT_BROKEN_PIPE


# --- configuration files ---------------------------------------------------------------------
def test_config_folder_without_config_toml_is_refused(capsys, tmp_path, no_simulation):
    code, _, err = run_cli(capsys, "run", "--config", str(tmp_path))
    assert code == 2
    assert "is a folder without a config.toml" in last_error(err)


def test_config_run_folder_reads_its_config_toml(capsys, tmp_path):
    first = tmp_path / "a"
    assert run_cli(capsys, "run", "station-keeping", "--controller", "lqr", "--duration", "0.2",
                   "--out", str(first), "--no-plots", "--quiet")[0] == 0
    code, _, err = run_cli(capsys, "run", "--config", str(first), "--out", str(tmp_path / "b"),
                           "--no-plots", "--quiet")
    assert code == 0, err


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ('[scenario]\ndescription = ""\nduration = 1.0\n',
         r"\[scenario\]: missing key\(s\) name; required keys are: name, description, duration"),
        ('[scenario]\nname = "x"\ndescription = ""\nduration = 1.0\n'
         "[[scenario.pushes]]\ntimes = 0.2\nforce = 10.0\nduration = 0.1\n",
         r"pushes\.times = 0\.2 is invalid: expected a list of start times"),
        ('[scenario]\nname = "x"\ndescription = ""\nduration = 1.0\n'
         "[[scenario.pushes]]\ntimes = [0.2]\nduration = 0.1\n",
         r"\[\[scenario\.pushes\]\]: missing key\(s\) force"),
        ("[robot]\nbody_mass = 3.0\n", r'no \[scenario\] table.*name = "station-keeping"'),
    ],
)
def test_bad_scenario_files_name_the_field(capsys, tmp_path, no_simulation, content, message):
    path = tmp_path / "s.toml"
    path.write_text(content)
    code, _, err = run_cli(capsys, "run", "--config", str(path))
    assert code == 2
    assert re.search(message, last_error(err)), last_error(err)


def test_partial_scenario_file_inherits_the_named_builtin(tmp_path):
    """Name = a built-in scenario: the keys left out are the built-in's, not empty."""
    path = tmp_path / "s.toml"
    path.write_text('[scenario]\nname = "station-keeping"\nduration = 3.0\n'
                    "[scenario.robot]\nbody_mass = 3.0\n")
    scenario = Scenario.from_toml(path)
    builtin = SCENARIOS["station-keeping"]
    assert scenario.duration == 3.0
    assert scenario.pushes == builtin.pushes and scenario.pushes
    assert scenario.initial_pitch == builtin.initial_pitch
    assert scenario.reference == builtin.reference
    assert scenario.robot == {**builtin.robot, "body_mass": 3.0}
    path.write_text('[scenario]\nname = "station-keeping"\npushes = []\n')
    assert Scenario.from_toml(path).pushes == ()  # an array replaces the built-in's whole


def test_partial_scenario_file_says_what_it_inherits(capsys, tmp_path, no_simulation):
    path = tmp_path / "s.toml"
    path.write_text('[scenario]\nname = "station-keeping"\nduration = 1e6\n')
    code, _, err = run_cli(capsys, "run", "--config", str(path))
    assert code == 2
    assert "keys not in the file are those of the built-in scenario 'station-keeping'" in err
    assert "pushes" in err


# --- run lengths -----------------------------------------------------------------------------
def test_huge_duration_is_refused_before_allocating(capsys, no_simulation):
    code, _, err = run_cli(capsys, "run", "station-keeping", "--duration", "1e6")
    assert code == 2
    assert f"exceeds the longest run, {cli.MAX_DURATION:g} s" in last_error(err)


def test_duration_shorter_than_a_tick_is_refused(capsys, no_simulation):
    code, _, err = run_cli(capsys, "run", "station-keeping", "--duration", "0.004")
    assert code == 2
    assert "shorter than one control tick (control_period = 0.01 s)" in last_error(err)


def test_control_period_longer_than_the_run_is_refused(capsys, tmp_path, no_simulation):
    path = tmp_path / "s.toml"
    path.write_text('[scenario]\nname = "station-keeping"\nduration = 0.2\n'
                    '[scenario.controller_settings.dmd-mpc]\n'
                    "control_period = 0.5\nsampling_period = 0.5\n")
    code, _, err = run_cli(capsys, "run", "--config", str(path))
    assert code == 2
    assert "shorter than one control tick (control_period = 0.5 s)" in last_error(err)


def test_long_horizon_warns(capsys, tmp_path, no_simulation):
    with pytest.warns(TwipWarning, match="horizon = 150"):
        MPCConfig(horizon=150)  # above N = 200 it is refused (test_bad_input.py)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        MPCConfig(horizon=100)  # the limit itself: no warning
    path = tmp_path / "s.toml"
    path.write_text('[scenario]\nname = "station-keeping"\nduration = 1e6\n'
                    '[scenario.controller_settings.dmd-mpc]\nhorizon = 101\n')
    code, _, err = run_cli(capsys, "run", "--config", str(path))
    assert code == 2
    assert "twip: warning: horizon = 101" in err


# --- exit status and outputs -----------------------------------------------------------------
def test_fall_exit_status(capsys, tmp_path):
    """A fall exits 0 by default and EXIT_FELL with --fail-on-fall; a recovery exits 0."""
    path = tmp_path / "fall.toml"
    path.write_text('[scenario]\nname = "station-keeping"\nduration = 1.5\n'
                    "initial_pitch = 1.0\npushes = []\ncontroller = \"lqr\"\n")
    code, _, err = run_cli(capsys, "run", "--config", str(path), "--out", str(tmp_path / "a"),
                           "--no-plots", "--quiet")
    assert code == 0, err
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["metrics"]["fell"]
    code, _, err = run_cli(capsys, "run", "--config", str(path), "--out", str(tmp_path / "b"),
                           "--no-plots", "--quiet", "--fail-on-fall")
    assert code == cli.EXIT_FELL
    assert "the robot fell" in err
    code, _, err = run_cli(capsys, "run", "station-keeping", "--controller", "lqr", "--duration",
                           "0.3", "--out", str(tmp_path / "c"), "--no-plots", "--quiet",
                           "--fail-on-fall")
    assert code == 0, err


def test_runs_started_in_the_same_second_get_their_own_folders(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(cli.time, "strftime", lambda fmt: "20260101-000000")
    for _ in range(2):
        assert run_cli(capsys, "run", "station-keeping", "--controller", "lqr", "--duration",
                       "0.1", "--no-plots", "--quiet")[0] == 0
    folders = sorted(p.name for p in (tmp_path / "runs").iterdir())
    assert folders == ["station-keeping-20260101-000000", "station-keeping-20260101-000000-2"]
    for folder in folders:
        assert (tmp_path / "runs" / folder / "summary.json").exists()


def test_bench_outputs_are_kept_per_run(capsys, tmp_path, monkeypatch):
    from twip import bench

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(cli.time, "strftime", lambda fmt: "20260101-000000")
    calls = []

    def fake(out):
        calls.append(out)
        (out / "realtime.json").write_text("{}")

    monkeypatch.setattr(bench, "main_realtime", fake)
    for _ in range(2):
        assert run_cli(capsys, "bench", "realtime")[0] == 0
    assert [p.name for p in calls] == ["realtime-20260101-000000", "realtime-20260101-000000-2"]
    assert all(p.resolve().parent == tmp_path / "runs" / "bench" for p in calls)


@pytest.mark.parametrize("case", ["under-a-file", "a-file", "non-empty", "unwritable"])
def test_bad_out_is_refused_before_the_simulation(capsys, tmp_path, monkeypatch, no_simulation,
                                                  case):
    afile = tmp_path / "afile"
    afile.write_text("x")
    full = tmp_path / "full"
    full.mkdir()
    (full / "log.csv").write_text("x")
    readonly = tmp_path / "readonly"
    readonly.mkdir()
    out, message = {
        "under-a-file": (afile / "run", "is a file, not a folder"),
        "a-file": (afile, "is an existing file"),
        "non-empty": (full, "is a folder that is not empty.*--overwrite"),
        "unwritable": (readonly / "run", "is not writable"),
    }[case]
    if case == "unwritable":  # as root, chmod does not stop writes: ask os.access
        real_access = cli.os.access
        monkeypatch.setattr(
            cli.os, "access",
            lambda p, mode: False if str(p) == str(readonly) else real_access(p, mode))
    code, _, err = run_cli(capsys, "run", "station-keeping", "--out", str(out))
    assert code == 2
    assert re.search(message, last_error(err)), last_error(err)


def test_overwrite_allows_an_existing_folder(capsys, tmp_path):
    out = tmp_path / "run"
    args = ("run", "station-keeping", "--controller", "lqr", "--duration", "0.1", "--out",
            str(out), "--no-plots", "--quiet")
    assert run_cli(capsys, *args)[0] == 0
    assert run_cli(capsys, *args)[0] == 2
    assert run_cli(capsys, *args, "--overwrite")[0] == 0


# --- benches ---------------------------------------------------------------------------------
def test_bench_help_says_what_each_measures_and_how_long(capsys):
    assert main(["bench", "--help"]) == 0
    out = capsys.readouterr().out
    blocks = re.split(r"\n  (?=\S)", out[out.index("benchmarks:"):])[1:]
    assert [block.split()[0] for block in blocks] == list(cli.BENCHMARKS)
    assert set(cli.BENCH_HELP) >= {"step-time", "push-envelope", "realtime"}
    for block in blocks:  # what it measures, then how long it takes
        if block.split()[0] in cli.BENCH_HELP:
            assert re.search(r"About [\d ]+(s|min)", " ".join(block.split())), block
    assert "--plant" in out


def test_bench_plant_applies_to_push_envelope_only(capsys):
    code, _, err = run_cli(capsys, "bench", "realtime", "--plant", "mujoco")
    assert code == 2
    assert "applies to push-envelope only" in last_error(err)


def test_push_envelope_runs_on_mujoco():
    pytest.importorskip("twip.plants.mujoco", reason="needs MuJoCo")
    from twip.envelope import DEFAULT_CASES, push_envelope

    report = push_envelope(DEFAULT_CASES[:1], magnitudes=[40.0], directions=["forward"],
                           workers=1, plant="mujoco")
    assert report["plant"] == "mujoco"
    assert len(report["trials"]) == 1


def test_bench_report_claims_blas_pinning_and_cvxpy_only_when_true(monkeypatch):
    from twip import bench

    monkeypatch.setitem(sys.modules, "threadpoolctl", None)  # import fails
    monkeypatch.setitem(sys.modules, "cvxpy", None)
    machine = bench.machine_description()
    assert machine["blas_pinned"] is False and machine["cvxpy"] is False
    assert "cvxpy" not in machine["versions"]
    assert "BLAS not pinned" in bench.blas_note(machine)
    assert all(entry[0] != "dmd-mpc-cvxpy" for entry in bench.baseline_controllers())


# --- API inputs ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def controllers():
    from twip.controllers import build_controller

    return [build_controller(name, twip.RobotParams())
            for name in ("dmd-mpc", "lqr", "wholebody-mpc")]


def _observation(time=0.0):
    return Observation(time=time, state=make_state(0.05))


def test_reference_none_is_a_twip_error(controllers):
    for controller in controllers:
        with pytest.raises(ParameterError, match="reference = None is invalid"):
            controller.control(_observation(), None)


@pytest.mark.parametrize("time", [float("nan"), float("inf"), "0.0"])
def test_bad_time_is_a_twip_error(controllers, time):
    reference = CommandReference.for_robot(twip.RobotParams())
    for controller in controllers:
        with pytest.raises(ParameterError, match=r"observation\.time"):
            controller.control(_observation(time), reference)


def test_string_yaw_and_complex_q_are_refused():
    controller = DMDMPC()
    x_ref = np.zeros((controller.config.horizon, 8))
    with pytest.raises(ShapeError, match="yaw = 'north' is not a real number"):
        controller.step(np.zeros(3), np.zeros(3), x_ref, yaw="north")
    with pytest.raises(ShapeError, match="is complex"):
        controller.step(np.array([0.1 + 1e-3j, 0.0, 0.0]), np.zeros(3), x_ref)
    assert isinstance(ShapeError("x"), TwipError)


def test_numpy_integer_horizon_is_accepted():
    config = MPCConfig(horizon=np.int64(6))
    assert config.horizon == 6 and type(config.horizon) is int
    with pytest.raises(ParameterError, match="horizon"):
        MPCConfig(horizon=6.0)


# --- figures, animation, video ---------------------------------------------------------------
def test_twip_plot_redraws_a_saved_run(capsys, tmp_path):
    pytest.importorskip("matplotlib")
    run_dir = tmp_path / "run"
    assert run_cli(capsys, "run", "station-keeping", "--controller", "lqr", "--duration", "2.3",
                   "--out", str(run_dir), "--no-plots", "--quiet")[0] == 0
    assert not list(run_dir.glob("*.png"))
    code, out, err = run_cli(capsys, "plot", str(run_dir))
    assert code == 0, err
    for name in ("time_series.png", "limits.png", "solver.png", "position.png"):
        assert (run_dir / name).stat().st_size > 5000, name
        assert f"wrote {run_dir / name}" in out
    code, _, err = run_cli(capsys, "plot", str(tmp_path))
    assert code == 2
    assert "has no log.csv" in last_error(err)


def test_builtin_video_is_the_animation_and_is_recorded(capsys, tmp_path):
    pytest.importorskip("matplotlib")
    video = tmp_path / "sk.gif"
    out_dir = tmp_path / "run"
    code, _, err = run_cli(capsys, "run", "station-keeping", "--controller", "lqr",
                           "--duration", "2.2", "--out", str(out_dir), "--no-plots",
                           "--quiet", "--video", str(video), "--video-fps", "10")
    assert code == 0, err
    from PIL import Image

    with Image.open(video) as image:
        assert image.n_frames == 22  # 2.2 s at 10 fps: smooth, not subsampled to a cap
        assert image.info["duration"] == 100
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["video"]["path"] == str(video)
    assert summary["video"]["renderer"] == "matplotlib"


def test_mujoco_video_has_an_overlay_and_is_recorded(capsys, tmp_path):
    mujoco_plant = pytest.importorskip("twip.plants.mujoco", reason="needs MuJoCo")
    pytest.importorskip("PIL")
    try:
        mujoco_plant.MujocoPlant().render(width=32, height=32)
    except mujoco_plant.RenderError as exc:
        pytest.skip(f"no offscreen rendering: {exc}")
    out_dir = tmp_path / "run"
    code, _, err = run_cli(capsys, "run", "station-keeping", "--plant", "mujoco", "--duration",
                           "0.3", "--out", str(out_dir), "--no-plots", "--quiet", "--video",
                           str(tmp_path / "v.gif"), "--video-fps", "10",
                           "--video-size", "160x120")
    assert code == 0, err
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["video"]["frames"] == 4 and summary["video"]["renderer"] == "mujoco"
    assert summary["video"]["overlay"] == "time stamp and pushes"
    from PIL import Image

    with Image.open(tmp_path / "v.gif") as image:
        band = np.asarray(image.convert("RGB"))[:16, :80].astype(int)
    assert band[:, :3].max() < 10 and band.max() > 230  # a black band, a white time stamp


def test_summary_prints_limits_and_flags_friction_above_mu(capsys, tmp_path):
    code, out, err = run_cli(capsys, "run", "station-keeping", "--duration", "2.3", "--out",
                             str(tmp_path / "run"), "--no-plots", "--quiet")
    assert code == 0, err
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["limits"] == {"max_torque": 12.0, "max_motor_speed": 35.0,
                                 "friction_coefficient": 0.8}
    assert re.search(r"max \|torque\| +[\d.]+ N·m \(of limit 12 N·m\)", out)
    assert re.search(r"max motor speed +[\d.]+ rad/s \(of limit 35 rad/s\)", out)
    ratio = summary["metrics"]["max_friction_ratio"]
    line = next(line for line in out.splitlines() if "max friction ratio" in line)
    assert "of μ_s 0.8" in line
    assert ("EXCEEDED" in line) == (ratio > 0.8)


def test_limits_figure_draws_each_bound(tmp_path):
    pytest.importorskip("matplotlib")
    from twip import plots
    from twip.scenarios import get_scenario, run_scenario

    run = run_scenario(get_scenario("station-keeping").replace(duration=2.3, controller="lqr"))
    params = run.params
    fig = plots.plot_limits(run.log, params, run.pushes)
    lines = [{round(y, 9) for line in ax.get_lines() if len(set(line.get_ydata())) == 1
              for y in line.get_ydata()} for ax in fig.axes]
    assert {params.max_torque, -params.max_torque} <= lines[0]
    assert {params.max_motor_speed, -params.max_motor_speed} <= lines[1]
    assert params.friction_coefficient in lines[2]
    assert 0.0 in lines[3]


def test_plots_do_not_import_the_comparison():
    """The import circle is broken: twip.plots never imports twip.compare."""
    code = ("import sys, twip.plots; "
            "sys.exit(1 if 'twip.compare' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code], check=False, timeout=120).returncode == 0
    import ast
    import inspect

    from twip import plots

    tree = ast.parse(inspect.getsource(plots))
    imported = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    assert "twip.compare" not in imported


def test_predictions_are_snapshots_of_the_plan(tmp_path):
    """One snapshot per due time, each the controller's own (N, 8) plan of that tick."""
    from twip.predictions import PredictionRecorder, snapshot_times
    from twip.scenarios import get_scenario, run_scenario

    scenario = get_scenario("station-keeping").replace(duration=2.3)
    times = snapshot_times(scenario.duration, scenario.build_pushes())
    assert times == [0.0, 2.0, 2.2]
    recorder = PredictionRecorder(scenario.build_controller(), times)
    run = run_scenario(scenario, controller=recorder)
    assert [round(p.time, 6) for p in recorder.predictions] == times
    horizon = recorder.config.horizon
    for prediction in recorder.predictions:
        assert prediction.body_states.shape == (horizon, 8)
        row = round(prediction.time / run.log.control_period)
        # the plan starts at the measurement of its tick (k = 1 is the measurement)
        assert prediction.body_states[0, 3] == pytest.approx(run.log["phi"][row], abs=1e-9)
    lqr = PredictionRecorder(scenario.replace(controller="lqr").build_controller(), times)
    run_scenario(scenario.replace(controller="lqr"), controller=lqr)
    assert lqr.predictions == []


def test_builtin_video_as_mp4(capsys, tmp_path):
    pytest.importorskip("matplotlib")
    pytest.importorskip("imageio_ffmpeg", reason='MP4 needs pip install "twip-mpc[video]"')
    import imageio.v2 as imageio

    video = tmp_path / "sk.mp4"
    code, _, err = run_cli(capsys, "run", "station-keeping", "--controller", "lqr",
                           "--duration", "0.6", "--out", str(tmp_path / "run"), "--no-plots",
                           "--quiet", "--video", str(video), "--video-fps", "25")
    assert code == 0, err
    reader = imageio.get_reader(video)
    assert reader.get_meta_data()["fps"] == 25.0
    assert reader.count_frames() == 15  # 0.6 s at 25 fps
