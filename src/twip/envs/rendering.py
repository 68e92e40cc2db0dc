"""Rendering of the environments: MuJoCo's renderer and viewer, or a matplotlib drawing.

``render_mode="rgb_array"`` returns an image (height, width, 3) of ``uint8``: MuJoCo's
offscreen renderer (camera ``"track"``) on the MuJoCo plant, a matplotlib side view of
the robot ([`RobotDrawing`][twip.envs.rendering.RobotDrawing]) on the built-in plant.
``render_mode="human"`` opens
MuJoCo's passive viewer or a matplotlib window. Both need a display; without one they
raise [`twip.live.DisplayError`][twip.live.DisplayError] with a one-line message.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from twip.model import State
from twip.params import RobotParams

if TYPE_CHECKING:
    from twip.envs.core import TwipEnv

FloatArray = NDArray[np.float64]

#: Half-width of the side view around the robot in [m].
VIEW_HALF_WIDTH: float = 1.0
#: Length in [m] of a 100 N push arrow in the side view.
ARROW_PER_100N: float = 0.4


class Renderer(Protocol):
    """What an environment renders through."""

    def render(self, env: TwipEnv) -> NDArray[np.uint8] | None:
        """Render the environment's current state."""
        ...

    def close(self) -> None:
        """Free the window or OpenGL context."""
        ...


class RobotDrawing:
    """A matplotlib side view of the robot: ground, wheel, body, push arrow and time.

    The horizontal axis is the distance rolled along the heading, R(θ_r + θ_l)/2 in
    [m]; the view follows the robot. Forward is to the right, so φ > 0 leans right.

    Args:
        params: Robot parameters (wheel radius R, axle-to-CoM distance L).
        width: Image width in pixels.
        height: Image height in pixels.
        figure: A matplotlib figure to draw in; None for an offscreen (Agg) one.
    """

    def __init__(self, params: RobotParams, width: int = 480, height: int = 360,
                 figure: Any = None) -> None:
        from matplotlib.figure import Figure
        from matplotlib.patches import Circle

        self.params = params
        dpi = 100.0
        if figure is None:
            from matplotlib.backends.backend_agg import FigureCanvasAgg

            figure = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
            FigureCanvasAgg(figure)
        self.figure = figure
        ax = figure.add_axes((0.0, 0.0, 1.0, 1.0))
        ax.set_aspect("equal")
        ax.set_axis_off()
        self.ax = ax
        R, L = params.wheel_radius, params.axle_to_com
        self.top = 2.0 * L
        span = self.top + R + 0.25
        ax.set_ylim(-0.15, span)
        half = 0.5 * span * width / height
        self.half_width = half
        ax.set_xlim(-half, half)
        (self.ground,) = ax.plot([], [], color="0.3", lw=2)
        (self.ticks,) = ax.plot([], [], color="0.5", lw=1)
        self.wheel = Circle((0.0, R), R, facecolor="0.85", edgecolor="0.2", lw=2)
        ax.add_patch(self.wheel)
        (self.spoke,) = ax.plot([], [], color="0.2", lw=2)
        (self.body,) = ax.plot([], [], color="tab:blue", lw=6, solid_capstyle="round")
        (self.com,) = ax.plot([], [], "o", color="tab:orange", ms=9)
        self.arrow = ax.annotate("", xy=(0, 0), xytext=(0, 0),
                                 arrowprops={"arrowstyle": "->", "color": "tab:red", "lw": 2.5})
        self.text = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", family="monospace")

    def update(self, state: FloatArray, time: float, push_force: FloatArray | None = None) -> None:
        """Draw ``state`` (9,) at ``time`` in [s] under ``push_force`` (3,) in [N]."""
        R = self.params.wheel_radius
        theta = 0.5 * (state[State.THETA_R] + state[State.THETA_L])
        phi = float(state[State.PHI])
        p = R * theta
        self.ax.set_xlim(p - self.half_width, p + self.half_width)
        left, right = p - self.half_width - 1.0, p + self.half_width + 1.0
        self.ground.set_data([left, right], [0.0, 0.0])
        marks = np.arange(math.floor(left / 0.25) * 0.25, right, 0.25)
        xs = np.repeat(marks, 3)
        ys = np.tile([0.0, -0.06, np.nan], len(marks))
        xs[2::3] = np.nan
        self.ticks.set_data(xs, ys)
        self.wheel.center = (p, R)
        self.spoke.set_data([p, p + R * math.sin(theta)], [R, R + R * math.cos(theta)])
        s, c = math.sin(phi), math.cos(phi)
        L = self.params.axle_to_com
        self.body.set_data([p, p + self.top * s], [R, R + self.top * c])
        self.com.set_data([p + L * s], [R + L * c])
        force = 0.0 if push_force is None else float(push_force[0])
        tip = (p + self.top * s, R + self.top * c)
        if force != 0.0:
            tail = (tip[0] - ARROW_PER_100N * force / 100.0, tip[1])
            self.arrow.xy, self.arrow.xyann = tip, tail
            self.arrow.set_visible(True)
        else:
            self.arrow.set_visible(False)
        self.text.set_text(f"t = {time:5.2f} s   φ = {phi:+.3f} rad")

    def image(self) -> NDArray[np.uint8]:
        """Return the current drawing as an RGB image (height, width, 3) of ``uint8``."""
        canvas = self.figure.canvas
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()


class DrawingRenderer:
    """The built-in plant's renderer: a `RobotDrawing`, offscreen or in a window."""

    def __init__(self, env: TwipEnv) -> None:
        self.human = env.render_mode == "human"
        figure = None
        if self.human:
            from twip.live import require_display

            require_display("render_mode='human'")
            import matplotlib.pyplot as plt

            figure = plt.figure(figsize=(env.width / 100.0, env.height / 100.0), dpi=100)
            plt.show(block=False)
        self.drawing = RobotDrawing(env.params, env.width, env.height, figure=figure)

    def render(self, env: TwipEnv) -> NDArray[np.uint8] | None:
        """Draw the environment's state; return the image (``rgb_array``) or None."""
        from twip.disturbances import total_force

        obs = env.observation
        self.drawing.update(obs.state, obs.time, total_force(env.pushes, obs.time))
        if self.human:
            import matplotlib.pyplot as plt

            self.drawing.figure.canvas.draw_idle()
            plt.pause(1e-3)
            return None
        return self.drawing.image()

    def close(self) -> None:
        """Close the window (if any)."""
        if self.human:
            import matplotlib.pyplot as plt

            plt.close(self.drawing.figure)


class MujocoRenderer:
    """The MuJoCo plant's renderer: offscreen (camera ``"track"``) or the passive viewer."""

    def __init__(self, env: TwipEnv) -> None:
        from twip.plants.mujoco import CAMERA_NAME
        from twip.plants.mujoco.render import _make_renderer

        plant: Any = env.plant
        self.camera = CAMERA_NAME
        self.human = env.render_mode == "human"
        self.viewer: Any = None
        self.renderer: Any = None
        if self.human:
            from twip.live import open_viewer

            self.viewer = open_viewer(plant)
        else:
            self.renderer = _make_renderer(plant.model, env.width, env.height, CAMERA_NAME, True)

    def render(self, env: TwipEnv) -> NDArray[np.uint8] | None:
        """Render the MuJoCo scene; return the image (``rgb_array``) or None."""
        plant: Any = env.plant
        if self.human:
            if self.viewer.is_running():
                self.viewer.sync()
            return None
        self.renderer.update_scene(plant.data, camera=self.camera)
        return np.asarray(self.renderer.render()).copy()

    def close(self) -> None:
        """Free the OpenGL context or close the viewer."""
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None
        if self.viewer is not None:
            self.viewer.close()
            self.viewer = None


def build_renderer(env: TwipEnv) -> Renderer:
    """Return the renderer for the environment's plant and render mode."""
    if env.plant_name == "mujoco":
        return MujocoRenderer(env)
    return DrawingRenderer(env)
