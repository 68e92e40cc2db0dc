"""``twip run --video``: the checked options, the frames' overlay, the written file."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from twip.cli.outputs import record_video
from twip.exceptions import ConfigError
from twip.scenarios import Scenario, ScenarioRun

#: Default frame rate of ``--video`` in [frames/s] of simulated time.
VIDEO_FPS: float = 25.0

#: Default frame size of ``--video``: width, height in pixels.
VIDEO_SIZE: tuple[int, int] = (480, 360)

#: Video file suffixes ``--video`` writes.
VIDEO_SUFFIXES: tuple[str, ...] = (".mp4", ".gif")



def resolve_video(args: argparse.Namespace, scenario: Scenario) -> tuple[Path, float, int, int]:
    """Return the ``--video`` path, frame rate in [Hz], width and height in pixels.

    On the MuJoCo plant the video is rendered offscreen by MuJoCo; on any other plant it
    is the side and top view of [`save_animation`][twip.plots.save_animation], drawn from
    the log after the run (its size is matplotlib's, ``--video-size`` is ignored).

    Raises:
        ConfigError: If the suffix is not .mp4 or .gif, the frame rate is not positive,
            the size is not ``WxH``, or a package that writes the video is missing
            (`check_video_packages`).
    """
    path = args.video
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise ConfigError(
            f"--video {str(path)!r}: expected a file name ending in {' or '.join(VIDEO_SUFFIXES)}"
        )
    fps = args.video_fps
    if not (isinstance(fps, float) and 0.0 < fps <= 1000.0):
        raise ConfigError(f"--video-fps {fps}: expected a frame rate in (0, 1000] Hz")
    try:
        width, height = (int(part) for part in args.video_size.lower().split("x"))
    except ValueError:
        raise ConfigError(
            f"--video-size {args.video_size!r}: expected WIDTHxHEIGHT in pixels, e.g. 480x360"
        ) from None
    if not (16 <= width <= 1920 and 16 <= height <= 1088):
        raise ConfigError(
            f"--video-size {args.video_size!r}: expected 16..1920 x 16..1088 pixels"
        )
    check_video_packages(path, scenario.plant)
    return path, float(fps), width, height


#: What writes a video: (module, package, extra) by (suffix, renderer).
VIDEO_PACKAGES: dict[tuple[str, str], tuple[tuple[str, str, str], ...]] = {
    (".mp4", "mujoco"): (("imageio", "imageio", "video"),
                         ("imageio_ffmpeg", "the MP4 encoder imageio-ffmpeg", "video")),
    (".gif", "mujoco"): (("PIL", "Pillow", "mujoco"),),
    (".mp4", "matplotlib"): (("matplotlib", "matplotlib", "plots"),
                             ("imageio_ffmpeg", "the MP4 encoder imageio-ffmpeg", "video")),
    (".gif", "matplotlib"): (("matplotlib", "matplotlib", "plots"), ("PIL", "Pillow", "plots")),
}


def check_video_packages(path: Path, plant: str) -> None:
    """Refuse ``--video PATH`` before the run when a package that writes it is missing.

    On the MuJoCo plant the frames are MuJoCo's (written by imageio or Pillow); on any
    other plant they are drawn by matplotlib. An MP4 needs the encoder imageio-ffmpeg
    (and its ffmpeg binary) either way.

    Args:
        path: The ``--video`` file (.mp4 or .gif).
        plant: The plant's name.

    Raises:
        ConfigError: Naming the missing package and the ``pip install`` that adds it.
    """
    import importlib

    renderer = "mujoco" if plant == "mujoco" else "matplotlib"
    for module, package, extra in VIDEO_PACKAGES[(path.suffix.lower(), renderer)]:
        try:
            imported = importlib.import_module(module)
            if module == "imageio_ffmpeg":
                imported.get_ffmpeg_exe()  # the binary: RuntimeError if it is missing
        except (ImportError, RuntimeError) as exc:
            alternative = ", or write a .gif" if path.suffix.lower() == ".mp4" else ""
            raise ConfigError(
                f"--video {str(path)!r} needs {package}, which is missing ({exc}): "
                f'pip install "twip-mpc[{extra}]"{alternative}'
            ) from None


def overlay_frames(recorder: Any, run: ScenarioRun) -> None:
    """Stamp each MuJoCo frame with its time and the push acting then (in place).

    Uses Pillow (``twip-mpc[mujoco]``); without it the frames stay as rendered.
    """
    try:
        from PIL import Image, ImageDraw
    except ImportError:
        return
    for k, (frame, time_) in enumerate(zip(recorder.frames, recorder.times, strict=False)):
        image = Image.fromarray(np.asarray(frame))
        draw = ImageDraw.Draw(image)
        text = f"t = {time_:5.2f} s"
        active = [p for p in run.pushes if p.start <= time_ < p.end]
        for push in active:
            text += f"   push {push.force[0]:+.0f} N"
        draw.rectangle((0, 0, 8 + 7 * len(text), 16), fill=(0, 0, 0))
        draw.text((4, 2), text, fill=(255, 80, 80) if active else (255, 255, 255))
        if active:  # an arrow in the push's direction, bottom left
            sign = 1 if active[0].force[0] >= 0 else -1
            y0, x0 = image.height - 14, 40
            draw.line((x0 - sign * 30, y0, x0, y0), fill=(220, 40, 40), width=4)
            draw.polygon([(x0 + sign * 8, y0), (x0, y0 - 7), (x0, y0 + 7)], fill=(220, 40, 40))
        recorder.frames[k] = np.asarray(image)


def write_video(video: tuple[Path, float, int, int], recorder: Any, run: ScenarioRun,
                out_dir: Path, out: TextIO, err: TextIO) -> bool:
    """Write the ``--video`` file after the run; return False if it could not be written.

    With a MuJoCo ``recorder`` the rendered frames are stamped and saved; without one the
    side and top view of [`save_animation`][twip.plots.save_animation] is drawn from the
    log. Either way the video is added to the run's summary.json.

    Args:
        video: The ``--video`` path, frame rate in [Hz], width and height in pixels
            (`resolve_video`).
        recorder: The MuJoCo plant's recorder, or None.
        run: The finished run.
        out_dir: The run's output folder.
        out: Where the written file is named.
        err: Where a missing package is reported.
    """
    if recorder is not None:
        try:
            overlay_frames(recorder, run)
            written = recorder.save(video[0])
        except ImportError as exc:
            err.write(f"twip: video not written: {exc}\n")
            return False
        out.write(f"video: {written} ({len(recorder.frames)} frames at {recorder.fps:g} fps)\n")
        record_video(out_dir, written, len(recorder.frames), recorder.fps, "mujoco",
                     (video[2], video[3]))
        return True
    try:
        from twip.plots import save_animation

        written = save_animation(run.log, video[0], run.params, run.path,
                                 pushes=run.pushes, fps=video[1], max_frames=1_000_000)
    except ImportError as exc:
        err.write(f"twip: video not written: {exc}\n")
        return False
    out.write(f"video: {written} (side and top view at up to {video[1]:g} fps)\n")
    record_video(out_dir, written, None, video[1], "matplotlib", None)
    return True
