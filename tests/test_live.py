"""Tests of the live view: the drawing, the feed, the observer, and the windows under Xvfb."""

from __future__ import annotations

import importlib.util
import io
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from twip.closed_loop import ClosedLoop
from twip.controllers import build_controller
from twip.live import (
    LIVE_COLUMNS,
    MAX_BATCH_ROWS,
    DisplayError,
    LiveFigure,
    LiveView,
    display_available,
    encode_batch,
    read_batch,
    require_display,
)
from twip.params import RobotParams
from twip.references import CommandReference
from twip.simulation import TWIPPlant, make_state

#: Stand still, on the paper's robot (the plants below use its L and R).
STILL = CommandReference.for_robot(RobotParams())

HAS_XVFB = shutil.which("xvfb-run") is not None
HAS_MUJOCO = importlib.util.find_spec("mujoco") is not None


def _rows(n: int) -> np.ndarray:
    t = 0.01 * np.arange(n)
    return np.column_stack([t, 0.1 * np.cos(t), 0 * t, 0.3 * np.sin(t), 0.3 + 0 * t,
                            5 * np.sin(3 * t), -5 * np.sin(3 * t)])


def test_figure_lines_show_the_samples():
    """After update, each line holds its column against time; limits are drawn at ±τ_max."""
    live = LiveFigure(max_torque=12.0, duration=2.0)
    rows = _rows(150)
    live.extend(rows[:100])
    live.extend(rows[100:])
    live.update()
    for name, line in live.lines.items():
        x, y = line.get_data()
        np.testing.assert_array_equal(x, rows[:, 0])
        np.testing.assert_array_equal(y, rows[:, LIVE_COLUMNS.index(name)])
    limits = sorted(line.get_ydata()[0] for line in live.axes[2].get_lines()
                    if line.get_linestyle() == ":")
    assert limits == [-12.0, 12.0]
    low, high = live.axes[0].get_ylim()
    assert low < rows[:, 1].min() and high > rows[:, 1].max()
    live.figure.canvas.draw()  # draws headless with Agg


def test_batches_round_trip():
    """A message of sample rows reads back exactly; the end of the stream gives None."""
    rows = _rows(MAX_BATCH_ROWS)
    message = encode_batch(rows)
    assert len(message) <= 4096  # one atomic pipe write
    stream = io.BytesIO(message + encode_batch(rows[:3]))
    np.testing.assert_array_equal(read_batch(stream), rows)
    np.testing.assert_array_equal(read_batch(stream), rows[:3])
    assert read_batch(stream) is None


def test_no_display_is_a_one_line_error(monkeypatch):
    """Without $DISPLAY the view refuses with one line naming the fix."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if sys.platform.startswith("linux"):
        assert not display_available()
        with pytest.raises(DisplayError, match="xvfb-run") as info:
            require_display("--show")
        assert "\n" not in str(info.value)
    monkeypatch.setenv("DISPLAY", ":0")
    assert display_available()


def test_observer_receives_every_log_row(monkeypatch):
    """As a tick observer, the view gets each row of the log (t, φ, v, τ ...) in order."""
    monkeypatch.setenv("DISPLAY", ":0")  # nothing opens: no figure, no MuJoCo plant
    params = TWIPPlant().params
    view = LiveView(params.max_torque, 0.2, figure=False, viewer=False).start()
    loop = ClosedLoop(TWIPPlant(params, method="RK45-compiled"), build_controller("lqr", params),
                      STILL, observers=(view,))
    loop.reset(make_state(0.05))
    log = loop.run(0.2)
    sent = np.array(view._pending)
    assert sent.shape == (len(log), len(LIVE_COLUMNS))
    for i, name in enumerate(LIVE_COLUMNS):
        np.testing.assert_array_equal(sent[:, i], log[name])
    view.close()


LIVE_SCRIPT = """
import math, sys
from twip.live import LiveView
view = LiveView(12.0, 2.0, snapshot=sys.argv[1], title="xvfb test", rate=20.0).start()
for k in range(200):
    t = 0.01 * k
    view.push([t, 0.1 * math.cos(3 * t), 0.0, 0.2 * math.sin(t), 0.2, 3.0, -3.0])
view.close()
print("returncode", view.returncode, "dropped", view.dropped)
"""


def _xvfb_run(script: str, *args: str, timeout: float = 240.0,
              cwd: str | os.PathLike | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env.pop("MPLBACKEND", None)
    return subprocess.run(["xvfb-run", "-a", sys.executable, "-c", textwrap.dedent(script), *args],
                          capture_output=True, text=True, timeout=timeout, env=env, cwd=cwd)


@pytest.mark.skipif(not HAS_XVFB, reason="xvfb-run missing (Debian: apt-get install xvfb)")
def test_live_figure_window_under_xvfb(tmp_path):
    """Under Xvfb the figure process opens a Tk window, draws the samples and saves them."""
    from PIL import Image

    snapshot = tmp_path / "live.png"
    result = _xvfb_run(LIVE_SCRIPT, str(snapshot))
    assert "returncode 0 dropped 0" in result.stdout, result.stderr
    image = np.asarray(Image.open(snapshot).convert("RGB"))
    blue = (image[..., 2] > 150) & (image[..., 0] < 80)  # the tab:blue lines
    assert blue.sum() > 100


VIEWER_SCRIPT = """
import os
from twip.live import LiveView, open_viewer
from twip.plants.mujoco import MujocoPlant
plant = MujocoPlant()
viewer = open_viewer(plant)  # in this process, as render_mode="human" does
for _ in range(20):
    plant.step([0.0, 0.0], 0.01)
    viewer.sync()
print("running", viewer.is_running())
viewer.close()
view = LiveView(12.0, 1.0, plant=plant, figure=False, viewer_rate=1e9).start()
mjcf = view._mjcf
for k in range(50):  # the view process poses its copy of the model
    plant.step([0.0, 0.0], 0.01)
    view.push([0.01 * k, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
view.close()
print("view", view.ready, view.returncode, os.path.exists(mjcf))
"""


@pytest.mark.skipif(not (HAS_XVFB and HAS_MUJOCO), reason="needs xvfb-run and MuJoCo")
def test_mujoco_viewer_under_xvfb(tmp_path):
    """Under Xvfb MuJoCo's passive viewer opens in-process and in the view process.

    Neither logs a MuJoCo error (MuJoCo writes them to MUJOCO_LOG.TXT in the working
    directory, e.g. "mj_copyDataVisual: attempting to copy mjData while stack is in use").
    """
    result = _xvfb_run(VIEWER_SCRIPT, cwd=tmp_path)
    assert "running True" in result.stdout, result.stderr
    assert "view True 0 False" in result.stdout, result.stderr  # ready, exit 0, file removed
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists(), (tmp_path / "MUJOCO_LOG.TXT").read_text()
    assert "stack is in use" not in result.stderr


class FakeViewer:
    """A passive viewer's interface that records whether its lock is held at each call."""

    def __init__(self) -> None:
        self.locked = False
        self.events: list[tuple[str, bool]] = []

    def lock(self):
        """Return a context manager that holds the lock."""
        import contextlib

        @contextlib.contextmanager
        def held():
            self.locked = True
            try:
                yield
            finally:
                self.locked = False

        return held()

    def sync(self) -> None:
        """Record a sync."""
        self.events.append(("sync", self.locked))

    def is_running(self) -> bool:
        """The window is open."""
        return True

    def close(self) -> None:
        """Record the close."""
        self.events.append(("close", self.locked))


@pytest.mark.skipif(not HAS_MUJOCO, reason="needs MuJoCo")
def test_viewer_data_is_posed_under_the_viewer_lock(monkeypatch):
    """The view process changes and forwards the viewer's mjData only while holding its lock.

    The viewer's render thread copies that mjData; a copy during ``mj_forward`` (its stack
    in use) is MuJoCo's "attempting to copy mjData while stack is in use". ``sync`` takes
    the lock itself, so it must come after the lock is released.
    """
    import mujoco

    from twip.live import pose_viewer
    from twip.plants.mujoco import MujocoPlant

    plant = MujocoPlant()
    viewer = FakeViewer()
    forward = mujoco.mj_forward

    def recording_forward(model, data):
        viewer.events.append(("mj_forward", viewer.locked))
        forward(model, data)

    monkeypatch.setattr(mujoco, "mj_forward", recording_forward)
    data = mujoco.MjData(plant.model)
    pose = plant.data.qpos.copy()
    pose[2] += 0.05
    pose_viewer(viewer, plant.model, data, pose)
    assert viewer.events == [("mj_forward", True), ("sync", False)]
    np.testing.assert_array_equal(data.qpos, pose)


@pytest.mark.skipif(not HAS_MUJOCO, reason="needs MuJoCo")
def test_in_process_viewer_draws_a_copy_refreshed_between_steps(monkeypatch):
    """open_viewer gives the viewer its own mjData; sync copies the plant's state into it.

    The plant's mjData, whose stack ``mj_step`` uses, is never the one the viewer reads.
    """
    import mujoco

    import twip.live as live
    from twip.plants.mujoco import MujocoPlant

    opened = {}

    def fake_launch(model, data):
        opened["data"] = data
        return FakeViewer()

    monkeypatch.setattr(live, "launch_viewer", fake_launch)
    plant = MujocoPlant()
    plant.reset(make_state(0.1))
    viewer = live.open_viewer(plant)
    assert opened["data"] is viewer.data and viewer.data is not plant.data
    for _ in range(3):
        plant.step([0.5, -0.5], 0.01)
    assert not np.array_equal(viewer.data.qpos, plant.data.qpos)  # untouched by the steps
    viewer.sync()
    assert viewer.data.time == plant.data.time
    np.testing.assert_array_equal(viewer.data.qpos, plant.data.qpos)
    np.testing.assert_array_equal(viewer.data.qvel, plant.data.qvel)
    reference = mujoco.MjData(plant.model)
    reference.qpos[:] = plant.data.qpos
    mujoco.mj_forward(plant.model, reference)
    np.testing.assert_allclose(viewer.data.xpos, reference.xpos, rtol=0, atol=1e-12)
    assert viewer.viewer.events == [("sync", False)]
    viewer.close()


def test_cli_show_without_display_runs_on(monkeypatch, tmp_path, capsys):
    """Twip run --show without a display prints one line and still runs the scenario."""
    from twip.cli import main

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    code = main(["run", "station-keeping", "--controller", "lqr", "--duration", "0.1",
                 "--show", "--no-plots", "--quiet", "--out", str(tmp_path)])
    captured = capsys.readouterr()
    assert code == 0
    lines = [line for line in captured.err.splitlines() if "--show" in line]
    assert len(lines) == 1 and "running without the live view" in lines[0]
    assert (tmp_path / "log.csv").exists()


def test_cli_realtime_shows_loop_statistics(tmp_path, capsys):
    """Twip run --realtime prints the loop rate, lateness and missed deadlines."""
    import json

    from twip.cli import main

    code = main(["run", "station-keeping", "--controller", "lqr", "--duration", "0.3",
                 "--realtime", "--no-plots", "--quiet", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0
    assert "loop rate" in out and "missed deadlines" in out
    metrics = json.loads((tmp_path / "summary.json").read_text())["metrics"]
    assert np.isfinite(metrics["lateness_max_us"]) and metrics["lateness_max_us"] >= 0.0
    assert isinstance(metrics["deadline_misses"], int)


def test_rows_wait_while_the_pipe_is_full(monkeypatch):
    """Rows that do not fit in the pipe stay pending and arrive later, in order, none lost."""
    import threading

    monkeypatch.setenv("DISPLAY", ":0")
    view = LiveView(12.0, 60.0, figure=False, viewer=False, rate=1e9).start()
    read_end, write_end = os.pipe()
    view.feed = os.fdopen(write_end, "wb")
    os.set_blocking(write_end, False)
    rows = _rows(6000)  # about 340 kB: several pipe buffers
    for row in rows:
        view.push(row)
    assert view._pending and view.dropped == 0  # the pipe filled up, nobody reads yet
    received = []

    def reader():
        with os.fdopen(read_end, "rb") as stream:
            while (batch := read_batch(stream)) is not None:
                received.append(batch)

    thread = threading.Thread(target=reader)
    thread.start()
    while view._pending:
        view._send()
    view.feed.close()
    view.feed = None
    thread.join(10.0)
    np.testing.assert_array_equal(np.concatenate(received), rows)


HUMAN_SCRIPT = """
import gymnasium, numpy as np, twip.envs
import matplotlib
env = gymnasium.make("twip/Balance-v0", render_mode="human", duration=0.05)
env.reset(seed=0)
done = False
while not done:
    _, _, terminated, truncated, _ = env.step(np.zeros(2))
    done = terminated or truncated
renderer = env.unwrapped._renderer
print("backend", matplotlib.get_backend(), "human", renderer.human)
env.close()
"""


@pytest.mark.skipif(not HAS_XVFB, reason="xvfb-run missing (Debian: apt-get install xvfb)")
def test_env_human_render_under_xvfb():
    """Under Xvfb render_mode='human' draws the built-in plant in a window each step."""
    pytest.importorskip("gymnasium")
    result = _xvfb_run(HUMAN_SCRIPT)
    assert "human True" in result.stdout, result.stderr
    assert "agg" != result.stdout.split("backend ")[-1].split()[0].lower()
