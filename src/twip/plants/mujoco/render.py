"""Rendering of the MuJoCo plant: `VideoRecorder`, `save_video`, the renderer.

The plant's [`MujocoPlant.record`][twip.plants.mujoco.plant.MujocoPlant.record] attaches a
[`VideoRecorder`][twip.plants.mujoco.render.VideoRecorder] that renders
frames offscreen at a chosen rate while the plant steps;
[`save_video`][twip.plants.mujoco.render.save_video] writes them
as MP4 (imageio with imageio-ffmpeg) or GIF (Pillow). Offscreen rendering needs an
OpenGL backend: without a display, the package [`twip.plants.mujoco`][twip.plants.mujoco] selects
EGL
(``MUJOCO_GL=egl``) unless ``MUJOCO_GL`` is already set. MuJoCo reads the variable when
it is first imported, so a program that imports ``mujoco`` itself before this package
must set it. On Debian, EGL needs ``libegl1 libegl-mesa0 libgl1-mesa-dri``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import NDArray

from twip.exceptions import ParameterError, TwipError
from twip.plants.mujoco.model import CAMERA_NAME, SIDE_CAMERA_NAME

if TYPE_CHECKING:
    from twip.plants.mujoco.plant import MujocoPlant


class RenderError(TwipError, RuntimeError):
    """Offscreen rendering is unavailable (no OpenGL backend) or failed."""


def _make_renderer(
    model: mujoco.MjModel, width: int, height: int, camera: str, shadows: bool
) -> mujoco.Renderer:
    """Return a ``mujoco.Renderer`` or raise `RenderError` naming the fix."""
    for name, value, limit in (("width", width, 1920), ("height", height, 1088)):
        if isinstance(value, bool) or not isinstance(value, int) or not 16 <= value <= limit:
            raise ParameterError(name, value, f"an image {name} of 16 to {limit} pixels")
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
        raise ParameterError(
            "camera", camera, f"a camera of the model: {CAMERA_NAME!r} or {SIDE_CAMERA_NAME!r}"
        )
    try:
        renderer = mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:  # MuJoCo raises FatalError, ImportError, RuntimeError, ...
        backend = os.environ.get("MUJOCO_GL", "unset, i.e. glfw")
        raise RenderError(
            f"offscreen rendering is unavailable with MUJOCO_GL={backend}: {exc}. Without a "
            "display, set MUJOCO_GL=egl before mujoco is first imported, with EGL installed "
            "(Debian: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri), or "
            "MUJOCO_GL=osmesa with libosmesa6"
        ) from exc
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
    return renderer


class VideoRecorder:
    """Offscreen frames of a `MujocoPlant`, taken at a fixed rate while it steps.

    A frame is taken when the recorder starts (and after each reset of the plant), then
    at the first substep boundary at or after each multiple of ``1/fps`` of simulated
    time; a step longer than the frame period yields one frame, not a burst.

    Args:
        plant: The plant to film; usually made with
            [`MujocoPlant.record`][twip.plants.mujoco.plant.MujocoPlant.record].
        fps: Frames per second of simulated time, in [Hz].
        width: Image width in pixels.
        height: Image height in pixels.
        camera: Name of an MJCF camera of the plant's model.
        shadows: Render shadows.

    Attributes:
        frames: The images taken, each (height, width, 3) of ``uint8``.
        times: Simulated time of each frame in [s].

    Raises:
        RenderError: If no OpenGL backend is available.
    """

    def __init__(
        self,
        plant: MujocoPlant,
        fps: float = 30.0,
        width: int = 640,
        height: int = 480,
        camera: str = CAMERA_NAME,
        shadows: bool = True,
    ) -> None:
        if isinstance(fps, bool) or not (
            isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0
        ):
            raise ParameterError("fps", fps, "a frame rate > 0 Hz")
        self.plant = plant
        self.fps = float(fps)
        self.camera = camera
        self.frames: list[NDArray[np.uint8]] = []
        self.times: list[float] = []
        self._renderer: mujoco.Renderer | None = _make_renderer(
            plant.model, width, height, camera, shadows
        )
        self._start = plant.time
        self._count = 0
        self.update(plant.time)

    def restart(self, time: float) -> None:
        """Start the frame clock again at ``time`` in [s] (after a reset), keeping the frames."""
        if self.times and self.times[-1] == time:
            # the plant was reset at the time of the last frame: show the new state instead
            self.frames.pop()
            self.times.pop()
        self._start = time
        self._count = 0
        self.update(time)

    def update(self, time: float) -> None:
        """Take a frame if the plant's ``time`` in [s] reached the next frame time."""
        if time + 1e-9 >= self._start + self._count / self.fps:
            self.capture(time)
            self._count = math.floor((time + 1e-9 - self._start) * self.fps) + 1

    def capture(self, time: float | None = None) -> NDArray[np.uint8]:
        """Render the plant now, store the frame (at ``time`` in [s]) and return it.

        Raises:
            RenderError: If the recorder was closed.
        """
        if self._renderer is None:
            raise RenderError("the recorder is closed: start a new one with plant.record()")
        self._renderer.update_scene(self.plant.data, camera=self.camera)
        frame = self._renderer.render().copy()
        self.frames.append(frame)
        self.times.append(self.plant.time if time is None else float(time))
        return frame

    def save(self, path: str | Path) -> Path:
        """Write the frames to ``path`` (``.mp4`` or ``.gif``); see `save_video`."""
        return save_video(path, self.frames, self.fps)

    def close(self) -> None:
        """Free the OpenGL context; the frames are kept and can still be saved."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def save_video(path: str | Path, frames: Sequence[NDArray[np.uint8]], fps: float) -> Path:
    """Write ``frames`` to ``path`` at ``fps`` in [Hz] and return the path.

    ``.mp4`` needs imageio and imageio-ffmpeg (H.264); ``.gif`` needs Pillow (its frame
    durations are rounded to 10 ms). Pillow comes with ``pip install "twip-mpc[mujoco]"``,
    the MP4 encoder with ``pip install "twip-mpc[video]"``.

    Raises:
        ParameterError: If there are no frames or the suffix is not .mp4 or .gif.
        ImportError: If the writer's package is missing (the message names the install).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise ParameterError("path", str(path), "a video file name ending in .mp4 or .gif")
    if not frames:
        raise ParameterError("frames", 0, "at least one frame (record while stepping)")
    if not (math.isfinite(fps) and fps > 0):
        raise ParameterError("fps", fps, "a frame rate > 0 Hz")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".mp4":
        try:
            import imageio.v2 as imageio
        except ImportError as exc:
            raise ImportError(
                'writing MP4 needs imageio and imageio-ffmpeg: pip install "twip-mpc[video]"'
            ) from exc
        try:
            writer = imageio.get_writer(
                path,
                fps=fps,
                codec="libx264",
                quality=8,
                macro_block_size=1,
                pixelformat="yuv420p",
            )
        except Exception as exc:  # imageio raises ValueError/RuntimeError without ffmpeg
            raise ImportError(
                f'writing MP4 needs imageio-ffmpeg ({exc}): pip install "twip-mpc[video]"'
            ) from exc
        with writer:
            for frame in frames:
                image = np.asarray(frame)
                # H.264 in yuv420p needs even sizes: drop a last odd row or column
                writer.append_data(image[: image.shape[0] // 2 * 2, : image.shape[1] // 2 * 2])
        return path
    try:
        from PIL import Image
    except ImportError as exc:
        raise ImportError('writing GIF needs Pillow: pip install "twip-mpc[mujoco]"') from exc
    images = [Image.fromarray(np.asarray(frame)) for frame in frames]
    images[0].save(
        path, save_all=True, append_images=images[1:], duration=round(1000.0 / fps), loop=0
    )
    return path
