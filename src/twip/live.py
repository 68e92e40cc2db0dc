"""A live view of a running closed loop: MuJoCo's viewer and a live matplotlib figure.

[`LiveView`][twip.live.LiveView] is a tick observer of
[`twip.closed_loop.ClosedLoop`][twip.closed_loop.ClosedLoop] (called
after each row of the log is written). It never slows the loop below its rate:

* the **figure** (pitch, speed and torques against their references and limits) is
  drawn in a separate process (``python -m twip.live``), fed through its stdin pipe
  with the new log rows a few times a second (``rate``, 4 Hz by default); the loop's
  side costs one non-blocking ``os.write`` per batch, and rows that do not fit in
  the pipe wait for the next batch rather than block the loop;
* MuJoCo's **passive viewer** (MuJoCo plant only) runs in the same process on a copy
  of the model, posed by the plant's ``qpos`` sent ``viewer_rate`` times a second. (In
  the loop's process, ``viewer.sync()`` waits for the viewer's lock, which its render
  thread holds while it draws: with software OpenGL on a loaded machine that made
  ticks late by tens of milliseconds.) The view process poses its ``mjData`` under the
  viewer's lock (`pose_viewer`), and a viewer opened in the loop's process draws its
  own copy of the plant's ``mjData`` (`PlantViewer`): the viewer never copies an
  ``mjData`` that a step or ``mj_forward`` is using.

Without a display (no ``$DISPLAY`` or ``$WAYLAND_DISPLAY`` on Linux),
[`require_display`][twip.live.require_display] raises [`DisplayError`][twip.live.DisplayError] with
a one-line message, which
``twip run --show`` prints before running without the view. The figure process uses
matplotlib's ``TkAgg`` backend (``MPLBACKEND`` is ignored there, since ``Agg`` draws
no window); [`LiveFigure`][twip.live.LiveFigure] is the drawing itself, usable with any backend.
"""

from __future__ import annotations

import math
import os
import queue as queue_module
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twip.exceptions import TwipError

FloatArray = NDArray[np.float64]

#: Log columns the figure shows, in the order of a sample row.
LIVE_COLUMNS: tuple[str, ...] = ("t", "phi", "phi_ref", "v", "v_ref", "tau_r", "tau_l")
#: Default redraw rate of the figure in [Hz] of wall time.
FIGURE_RATE: float = 4.0
#: Default rate of ``viewer.sync()`` in [Hz] of wall time.
VIEWER_RATE: float = 30.0
#: Screen position of the figure window (Tk geometry), to the right of the viewer.
FIGURE_GEOMETRY: str = "-0+0"


class DisplayError(TwipError, RuntimeError):
    """No display to open a window on (the message is one line: what, why and the fix)."""


def display_available() -> bool:
    """Return whether a window can be opened: a display on Linux, always elsewhere."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def require_display(what: str) -> None:
    """Raise [`DisplayError`][twip.live.DisplayError] naming ``what`` if no display is available."""
    if not display_available():
        raise DisplayError(
            f"{what} needs a display, but $DISPLAY is unset: run on a desktop, over ssh -X, "
            "or under xvfb-run (Debian: apt-get install xvfb)"
        )


def open_viewer(plant: Any) -> PlantViewer:
    """Open MuJoCo's passive viewer on a [`MujocoPlant`][twip.plants.mujoco.plant.MujocoPlant].

    The camera tracks the robot's body. The viewer draws its own copy of the plant's
    ``mjData``, which ``sync()`` refreshes from the plant between two of its steps (see
    [`PlantViewer`][twip.live.PlantViewer]); ``twip run --show`` runs the viewer in the
    figure process instead (see [`LiveView`][twip.live.LiveView]).

    Raises:
        DisplayError: If there is no display or the viewer cannot open a window.
    """
    import mujoco

    data = mujoco.MjData(plant.model)
    copy_pose(plant.model, plant.data, data)
    return PlantViewer(plant, data, launch_viewer(plant.model, data))


def copy_pose(model: Any, source: Any, target: Any) -> None:
    """Copy the state (time, ``qpos``, ``qvel``) of ``source`` to ``target``; forward it.

    Both are ``mjData`` of ``model``. Only the state is copied, never the whole
    ``mjData`` (its stack), so ``source`` may belong to a plant that is between steps.
    """
    import mujoco

    target.time = source.time
    target.qpos[:] = source.qpos
    target.qvel[:] = source.qvel
    mujoco.mj_forward(model, target)


def pose_viewer(viewer: Any, model: Any, data: Any, qpos: FloatArray | None = None,
                source: Any = None) -> None:
    """Pose the viewer's ``data`` (from ``qpos`` or the ``mjData`` ``source``), then sync.

    The viewer's render thread reads ``data``: every change to it, and the ``mj_forward``
    that uses ``data``'s stack, is made while holding ``viewer.lock()``, so that the
    viewer never copies ``data`` while its stack is in use (MuJoCo's "mj_copyDataVisual:
    attempting to copy mjData while stack is in use"). ``viewer.sync()`` takes the lock
    itself, so it is called after the lock is released.
    """
    import mujoco

    with viewer.lock():
        if source is not None:
            copy_pose(model, source, data)
        else:
            data.qpos[:] = qpos
            mujoco.mj_forward(model, data)
    viewer.sync()


class PlantViewer:
    """MuJoCo's passive viewer on a copy of a plant's ``mjData``, refreshed between steps.

    The viewer's render thread reads the ``mjData`` it was opened on at any time; the
    plant's own ``mjData`` is in use (its stack) throughout ``mj_step``. So the viewer
    draws a separate ``mjData``, and `sync` (called by the loop between two plant
    steps, in the loop's thread) copies the plant's state into it under the viewer's
    lock. The plant's ``mjData`` is never touched by the viewer.

    Args:
        plant: The MuJoCo plant (``model`` and ``data``).
        data: The viewer's own ``mjData`` of ``plant.model``.
        viewer: The passive viewer opened on ``plant.model`` and ``data``.
    """

    def __init__(self, plant: Any, data: Any, viewer: Any) -> None:
        self.plant = plant
        self.data = data
        self.viewer = viewer

    def sync(self) -> None:
        """Show the plant's current state (call between two steps of the plant)."""
        pose_viewer(self.viewer, self.plant.model, self.data, source=self.plant.data)

    def is_running(self) -> bool:
        """Return whether the viewer's window is still open."""
        return bool(self.viewer.is_running())

    def lock(self) -> Any:
        """Return the viewer's lock (a context manager)."""
        return self.viewer.lock()

    def close(self) -> None:
        """Close the viewer's window."""
        self.viewer.close()


def launch_viewer(model: Any, data: Any) -> Any:
    """Open MuJoCo's passive viewer on ``model`` and ``data``, tracking the robot's body.

    Raises:
        DisplayError: If there is no display or the viewer cannot open a window.
    """
    require_display("MuJoCo's viewer")
    try:
        import mujoco
        import mujoco.viewer

        viewer = mujoco.viewer.launch_passive(model, data, show_left_ui=False,
                                              show_right_ui=False)
    except Exception as exc:  # GLFW errors come as several types
        raise DisplayError(f"MuJoCo's viewer cannot open a window: {exc}") from exc
    from twip.plants.mujoco import BODY_NAME

    with viewer.lock():
        viewer.cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        viewer.cam.trackbodyid = max(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY,
                                                       BODY_NAME), 0)
        viewer.cam.distance = 3.0
        viewer.cam.elevation = -15.0
        viewer.cam.azimuth = 120.0
    return viewer


class LiveFigure:
    """Pitch, speed and torques of a run against their references and limits.

    Three panels over simulated time: pitch φ and its reference (19) in [rad]; forward
    speed v and its reference in [m/s]; the torques τ_r, τ_l in [N·m] with the limits
    ±τ_max dashed.

    Args:
        max_torque: Torque limit τ_max in [N·m].
        duration: Simulated duration in [s] (the time axis spans it).
        figure: A matplotlib figure to draw in; None for an offscreen (Agg) one.
        title: Figure title.
    """

    def __init__(self, max_torque: float, duration: float, figure: Any = None,
                 title: str = "") -> None:
        if figure is None:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            figure = Figure(figsize=(6.4, 6.0), dpi=100)
            FigureCanvasAgg(figure)
        self.figure = figure
        axes = figure.subplots(3, 1, sharex=True)
        self.axes = axes
        self.data = np.zeros((0, len(LIVE_COLUMNS)))
        self.lines: dict[str, Any] = {}
        specs = (
            (0, "phi", "φ", "tab:blue", "-"), (0, "phi_ref", "φ ref (19)", "k", "--"),
            (1, "v", "v", "tab:blue", "-"), (1, "v_ref", "v ref", "k", "--"),
            (2, "tau_r", "τ_r", "tab:red", "-"), (2, "tau_l", "τ_l", "tab:green", "-"),
        )
        for row, name, label, color, style in specs:
            (self.lines[name],) = axes[row].plot([], [], style, color=color, label=label, lw=1.2)
        for sign in (1.0, -1.0):
            axes[2].axhline(sign * max_torque, color="0.4", ls=":", lw=1.0)
        axes[2].set_ylim(-1.15 * max_torque, 1.15 * max_torque)
        axes[0].set_ylabel("pitch [rad]")
        axes[1].set_ylabel("speed [m/s]")
        axes[2].set_ylabel("torque [N·m]")
        axes[2].set_xlabel("time [s]")
        axes[2].set_xlim(0.0, duration)
        for ax in axes:
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize=8)
        if title:
            figure.suptitle(title, fontsize=10)
        figure.tight_layout()

    def extend(self, rows: FloatArray) -> None:
        """Append sample rows (n, len(LIVE_COLUMNS)), columns as `LIVE_COLUMNS`."""
        rows = np.asarray(rows, dtype=np.float64).reshape(-1, len(LIVE_COLUMNS))
        self.data = np.concatenate([self.data, rows])

    def update(self) -> None:
        """Set the lines to the samples so far and rescale the pitch and speed axes."""
        t = self.data[:, 0]
        for name, line in self.lines.items():
            line.set_data(t, self.data[:, LIVE_COLUMNS.index(name)])
        for ax, names in ((self.axes[0], ("phi", "phi_ref")), (self.axes[1], ("v", "v_ref"))):
            values = self.data[:, [LIVE_COLUMNS.index(n) for n in names]]
            values = values[np.isfinite(values)]
            if values.size:
                low, high = float(values.min()), float(values.max())
                margin = max(0.1 * (high - low), 0.02)
                ax.set_ylim(low - margin, high + margin)


def sample_row(log: Mapping[str, Any] | Any, k: int) -> list[float]:
    """Return row ``k`` of a run log as a sample of `LIVE_COLUMNS` (NaN if absent)."""
    out = []
    for name in LIVE_COLUMNS:
        try:
            out.append(float(log[name][k]))
        except (KeyError, IndexError):
            out.append(math.nan)
    return out


#: Most sample rows in one message to the figure process: a message of at most
#: ``PIPE_BUF`` (4096) bytes is written to the pipe whole or not at all.
MAX_BATCH_ROWS: int = (4096 - 8) // (8 * len(LIVE_COLUMNS))


#: Most rows kept while the figure process cannot take them (10 min at 100 Hz).
MAX_PENDING_ROWS: int = 60_000


def encode_batch(rows: FloatArray) -> bytes:
    """Return a message of sample rows: the row count (8 bytes) then the float64 rows."""
    rows = np.ascontiguousarray(rows, dtype="<f8").reshape(-1, len(LIVE_COLUMNS))
    return np.int64(len(rows)).astype("<i8").tobytes() + rows.tobytes()


def encode_pose(qpos: FloatArray) -> bytes:
    """Return a message of the MuJoCo plant's ``qpos``: minus its length, then the values."""
    qpos = np.ascontiguousarray(qpos, dtype="<f8").ravel()
    return np.int64(-len(qpos)).astype("<i8").tobytes() + qpos.tobytes()


def read_batch(stream: Any) -> FloatArray | None:
    """Read one message from ``stream``; None at its end.

    Returns sample rows (n, len(LIVE_COLUMNS)) for [`encode_batch`][twip.live.encode_batch], a 1-D
    ``qpos`` for [`encode_pose`][twip.live.encode_pose].
    """
    head = stream.read(8)
    if len(head) < 8:
        return None
    count = int(np.frombuffer(head, dtype="<i8")[0])
    size = -8 * count if count < 0 else 8 * len(LIVE_COLUMNS) * count
    body = stream.read(size)
    if len(body) < size:
        return None
    values = np.frombuffer(body, dtype="<f8")
    return values if count < 0 else values.reshape(count, len(LIVE_COLUMNS))


def figure_main(argv: Sequence[str] | None = None) -> int:
    """Body of the view process: draw what arrives on stdin until it closes.

    ``python -m twip.live MAX_TORQUE DURATION [--title T] [--rate HZ] [--snapshot PNG]
    [--mjcf FILE [--viewer-rate HZ]] [--no-figure]``: the live figure (unless
    ``--no-figure``) and, with ``--mjcf``, MuJoCo's passive viewer on a copy of the
    model, posed by the ``qpos`` messages. Writes ``ready`` on stdout once the windows
    are up.
    """
    import argparse
    import threading

    parser = argparse.ArgumentParser(prog="python -m twip.live")
    parser.add_argument("max_torque", type=float)
    parser.add_argument("duration", type=float)
    parser.add_argument("--title", default="")
    parser.add_argument("--rate", type=float, default=FIGURE_RATE)
    parser.add_argument("--snapshot", default=None)
    parser.add_argument("--mjcf", default=None)
    parser.add_argument("--viewer-rate", type=float, default=VIEWER_RATE)
    parser.add_argument("--no-figure", action="store_true")
    args = parser.parse_args(argv)
    viewer: Any = None
    model: Any = None
    data: Any = None
    if args.mjcf:
        import mujoco

        model = mujoco.MjModel.from_xml_path(args.mjcf)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        viewer = launch_viewer(model, data)
    plt: Any = None
    figure: Any = None
    live: LiveFigure | None = None
    if not args.no_figure:
        import matplotlib

        matplotlib.use("TkAgg")
        import matplotlib.pyplot as plt

        figure = plt.figure(figsize=(6.4, 6.0), dpi=100)
        live = LiveFigure(args.max_torque, args.duration, figure=figure, title=args.title)
        try:
            figure.canvas.manager.window.wm_geometry(FIGURE_GEOMETRY)
        except AttributeError:  # not Tk
            pass
        plt.show(block=False)
        plt.pause(1e-3)
    sys.stdout.write("ready\n")  # the windows are up: the parent may start its loop
    sys.stdout.flush()
    messages: queue_module.SimpleQueue[FloatArray | None] = queue_module.SimpleQueue()

    def reader() -> None:
        stream = sys.stdin.buffer
        while (message := read_batch(stream)) is not None:
            messages.put(message)
        messages.put(None)

    threading.Thread(target=reader, daemon=True).start()
    period = 1.0 / (args.viewer_rate if viewer is not None else args.rate)
    redraw = 1.0 / args.rate
    next_draw = time.monotonic()
    running, changed = True, False
    while running:
        if plt is not None:
            plt.pause(period)
            if not plt.fignum_exists(figure.number):  # the user closed the window
                break
        else:
            time.sleep(period)
        pose = None
        while not messages.empty():
            message = messages.get()
            if message is None:
                running = False
                break
            if message.ndim == 1:
                pose = message
            elif live is not None:
                live.extend(message)
                changed = True
        if viewer is not None and pose is not None and viewer.is_running():
            pose_viewer(viewer, model, data, pose)
        if live is not None and changed and time.monotonic() >= next_draw:
            live.update()
            figure.canvas.draw_idle()
            changed = False
            next_draw = time.monotonic() + redraw
    if live is not None:
        if args.snapshot:
            live.update()
            figure.savefig(args.snapshot)
        plt.close(figure)
    if viewer is not None:
        # closing MuJoCo's passive viewer and tearing the interpreter down after it can
        # crash in GLFW (seen under Xvfb); the process is done: leave without teardown
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    return 0


class LiveView:
    """A tick observer that shows the run live: MuJoCo's viewer and/or a live figure.

    Args:
        max_torque: Torque limit τ_max in [N·m] (the figure's limit lines).
        duration: Simulated duration in [s].
        plant: The plant; a MuJoCo plant gets the passive viewer (when ``viewer``).
        figure: Show the live matplotlib figure.
        viewer: Open MuJoCo's viewer on a MuJoCo plant.
        rate: Figure updates per wall second, in [Hz].
        viewer_rate: Viewer syncs per wall second, in [Hz].
        title: Figure title.
        snapshot: Save the figure to this path when the view closes (None: no file).
        ready_timeout: Longest wait in [s] in [`start`][twip.live.LiveView.start] for the figure's
            window to
            open, so that the run starts with the view up (the loop starts anyway then).

    Call [`start`][twip.live.LiveView.start] before the run and [`close`][twip.live.LiveView.close]
    after it (or use ``with``).

    Raises:
        DisplayError: From [`start`][twip.live.LiveView.start], if there is no display.
    """

    def __init__(self, max_torque: float, duration: float, *, plant: Any = None,
                 figure: bool = True, viewer: bool = True, rate: float = FIGURE_RATE,
                 viewer_rate: float = VIEWER_RATE, title: str = "",
                 snapshot: str | Path | None = None, ready_timeout: float = 60.0) -> None:
        self.max_torque = float(max_torque)
        self.duration = float(duration)
        self.plant = plant
        self.show_figure = figure
        self.show_viewer = viewer and all(hasattr(plant, n) for n in ("model", "data", "xml"))
        self.period = 1.0 / rate
        self.viewer_period = 1.0 / viewer_rate
        self.title = title
        self.snapshot = None if snapshot is None else str(snapshot)
        self.process: Any = None
        self.feed: Any = None
        self._pending: list[list[float]] = []
        self._next_send = 0.0
        self._next_sync = 0.0
        self.dropped = 0
        self.returncode: int | None = None
        self.ready_timeout = float(ready_timeout)
        self._mjcf: str | None = None
        self.ready = False

    def start(self) -> LiveView:
        """Open the windows; wait until the figure's window is up (see ``ready_timeout``)."""
        require_display("--show")
        if self.show_figure or self.show_viewer:
            command = [sys.executable, "-m", "twip.live", repr(self.max_torque),
                       repr(self.duration), "--title", self.title,
                       "--rate", repr(1.0 / self.period)]
            if self.snapshot:
                command += ["--snapshot", self.snapshot]
            if not self.show_figure:
                command.append("--no-figure")
            if self.show_viewer:
                import tempfile

                handle, name = tempfile.mkstemp(prefix="twip-live-", suffix=".xml")
                with os.fdopen(handle, "w") as stream:
                    stream.write(self.plant.xml)
                self._mjcf = name
                command += ["--mjcf", name, "--viewer-rate", repr(1.0 / self.viewer_period)]
            self.process = subprocess.Popen(command, stdin=subprocess.PIPE,
                                            stdout=subprocess.PIPE)
            self.feed = self.process.stdin
            os.set_blocking(self.feed.fileno(), False)
            self._wait_ready()
        now = time.perf_counter()
        self._next_send = now
        self._next_sync = now
        return self

    def _wait_ready(self) -> None:
        """Wait (up to [`ready_timeout`][twip.live.LiveView]) until the figure's window is up."""
        import select

        stdout = self.process.stdout
        ready, _, _ = select.select([stdout], [], [], self.ready_timeout)
        self.ready = bool(ready) and stdout.readline().strip() == b"ready"

    def push(self, sample: Sequence[float]) -> None:
        """Add one sample (see `LIVE_COLUMNS`); send the batch when it is due."""
        self._pending.append(list(sample))
        now = time.perf_counter()
        if self.feed is not None and now >= self._next_send:
            self._send()
            self._next_send = now + self.period
        if self.show_viewer and self.feed is not None and now >= self._next_sync:
            self._next_sync = now + self.viewer_period
            try:  # a pose that does not fit is stale by the next one: drop it
                os.write(self.feed.fileno(), encode_pose(self.plant.data.qpos))
            except (BlockingIOError, BrokenPipeError, ValueError, OSError):
                pass

    def _send(self) -> None:
        """Write the pending rows to the figure's pipe without blocking.

        Rows that do not fit (the figure process is still starting, or busy) stay
        pending for the next batch, up to [`MAX_PENDING_ROWS`][twip.live.MAX_PENDING_ROWS] (then the
        oldest are
        dropped and counted in [`dropped`][twip.live.LiveView]); a closed pipe drops them.
        """
        rows = self._pending
        sent = 0
        while sent < len(rows):
            chunk = rows[sent : sent + MAX_BATCH_ROWS]
            try:
                os.write(self.feed.fileno(), encode_batch(np.array(chunk)))
            except BlockingIOError:
                break
            except (BrokenPipeError, ValueError, OSError):
                self.dropped += len(rows) - sent
                sent = len(rows)
                break
            sent += len(chunk)
        self._pending = rows[sent:]
        excess = len(self._pending) - MAX_PENDING_ROWS
        if excess > 0:
            del self._pending[:excess]
            self.dropped += excess

    def __call__(self, loop: Any, k: int) -> None:
        """Tick observer: show row ``k`` of the loop's log (read in place, not copied)."""
        data = getattr(loop, "data", None)
        if data is None:
            self.push(sample_row(loop.log, k))
            return
        from twip.closed_loop import COLUMN

        row = data[k]
        self.push([float(row[COLUMN[name]]) for name in LIVE_COLUMNS])

    def close(self, timeout: float = 30.0) -> None:
        """Send the last samples, let the figure finish (and save the snapshot), close all."""
        if self.feed is not None:
            os.set_blocking(self.feed.fileno(), True)
            self._send()
            try:
                self.feed.close()  # end of the data: the figure saves its snapshot and exits
            except OSError:
                pass
            self.feed = None
        if self.process is not None:
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.process.terminate()
                self.process.wait(1.0)
            self.returncode = self.process.returncode
            if self.process.stdout is not None:
                self.process.stdout.close()
            self.process = None
        if self._mjcf is not None:
            os.unlink(self._mjcf)
            self._mjcf = None

    def __enter__(self) -> LiveView:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


if __name__ == "__main__":
    sys.exit(figure_main())
