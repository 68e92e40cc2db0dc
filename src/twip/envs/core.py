r"""The robot as Gymnasium environments: balance (push recovery) and command tracking.

Both environments step a twip plant ([`twip.simulation.TWIPPlant`][twip.simulation.TWIPPlant], or
[`twip.plants.mujoco.MujocoPlant`][twip.plants.mujoco.plant.MujocoPlant] with ``plant="mujoco"``)
over one control
period per action with the torques held (zero-order hold), exactly as
[`twip.closed_loop.run_closed_loop`][twip.closed_loop.run_closed_loop] does.

* **Action**: the normalised motor torques ``[a_r, a_l]``, a ``float32`` ``Box`` in
  [−1, 1]. The env applies the torques ``τ_j = τ_max · clip(a_j, −1, 1)`` in [N·m]
  on the body, with ``τ_max = RobotParams.max_torque``
  ([`TwipEnv.torque_scale`][twip.envs.core.TwipEnv]);
  ``info["torque"]`` holds the torques applied in [N·m],
  [`TwipEnv.torque`][twip.envs.core.TwipEnv.torque] and
  [`TwipEnv.action_from_torque`][twip.envs.core.TwipEnv.action_from_torque] convert.
* **Observation**: the plant's full state as ``float32`` in the order of
  [`twip.model.State`][twip.model.State], ``[x, y, ψ, φ, θ_r, θ_l, φ̇, θ̇_r, θ̇_l]`` (positions in
  [m], angles in [rad], rates in [rad/s]; φ > 0 leans forward, ψ counter-clockwise
  from above; ψ and the wheel angles are not wrapped); [`TrackingEnv`][twip.envs.core.TrackingEnv]
  appends
  the command ``[v_ref, ψ̇_ref]`` in [m/s] and [rad/s]. Bounds: the pitch in [−π, π],
  the commands within their maxima, the rest the finite ``float32`` range.
* **Termination**: the robot fell, by [`twip.closed_loop.fall_reason`][twip.closed_loop.fall_reason]
  ($|\phi| > 1.2$ rad, or a wheel's normal force < 0).
* **Truncation**: the episode reached ``duration`` seconds, or, made through
  ``gymnasium.make``, the spec's ``max_episode_steps``
  ([`MAX_EPISODE_STEPS`][twip.envs.core.MAX_EPISODE_STEPS],
  10 s at the default 10 ms period; Gymnasium's ``TimeLimit``), whichever comes
  first. For longer episodes pass both: ``gymnasium.make(id, duration=20.0,
  max_episode_steps=2000)``.
* **Seeding**: ``reset(seed=...)`` draws the initial pitch, the pushes (and, for
  tracking, the commands) from the environment's generator, so two resets with one
  seed give identical episodes.

Rewards, per step of period T (each term dimensionless):

$$
\begin{aligned}
r_\text{balance} &= 1 - (\phi / \phi_\text{fall})^2 - 0.1\,(v / 1\,\text{m/s})^2
    - 0.01\,\tfrac12 \textstyle\sum_j (\tau_j / \tau_\text{max})^2, \\
r_\text{tracking} &= \exp(-((v - v_\text{ref}) / 0.25\,\text{m/s})^2)
    + 0.5 \exp(-((\dot\psi - \dot\psi_\text{ref}) / 0.25\,\text{rad/s})^2)
    - 0.01\,\tfrac12 \textstyle\sum_j (\tau_j / \tau_\text{max})^2,
\end{aligned}
$$

with the applied torques $\tau_j$ in [N·m], $v = R(\dot\theta_r +
\dot\theta_l)/2$ and $\dot\psi = R(\dot\theta_r - \dot\theta_l)/W$ measured
after the step and $\phi_\text{fall} = 1.2$ rad.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from twip.closed_loop import FALL_PITCH, fall_reason
from twip.disturbances import Push, total_force
from twip.exceptions import ConfigError, ParameterError, ShapeError
from twip.model import STATE_SIZE, State
from twip.params import RobotParams
from twip.plants import PLANTS, build_plant
from twip.simulation import Observation, Plant, make_state

FloatArray = NDArray[np.float64]
Float32Array = NDArray[np.float32]

#: Plants an environment accepts (``plant=`` keyword).
ENV_PLANTS: tuple[str, ...] = ("builtin", "mujoco")
#: Plant settings used when none are given: the compiled Dormand–Prince integrator
#: for the built-in plant (same method as ``RK45``, about ten times faster).
DEFAULT_PLANT_SETTINGS: dict[str, dict[str, Any]] = {
    "builtin": {"method": "RK45-compiled"},
    "mujoco": {},
}

#: Steps of one episode on the registered specs: 10 s at the default 10 ms period.
MAX_EPISODE_STEPS: int = 1000
#: Default episode length in [s]: MAX_EPISODE_STEPS periods of 10 ms.
DEFAULT_DURATION: float = 10.0
#: The largest finite float32: the bound of the observed quantities without a limit.
FLOAT32_MAX: float = float(np.finfo(np.float32).max)


def load_robot(robot: RobotParams | str | Path | None) -> RobotParams:
    """Return robot parameters from a `RobotParams`, a ``robot.toml`` path or None.

    Raises:
        ConfigError: If ``robot`` is none of these, or the file cannot be read.
    """
    if robot is None:
        return RobotParams()
    if isinstance(robot, RobotParams):
        return robot
    if isinstance(robot, (str, Path)):
        return RobotParams.from_toml(robot)
    raise ConfigError(
        f"robot = {robot!r}: expected a RobotParams, the path of a robot.toml, or None"
    )


def state_space_bounds() -> tuple[FloatArray, FloatArray]:
    """Return the physical bounds (low, high) of the state (9,) as observed.

    Positions, yaw and wheel angles and the rates have no limit (bounded by the
    finite float32 range, [`FLOAT32_MAX`][twip.envs.core.FLOAT32_MAX]); the pitch is an angle in
    [−π, π]
    (the episode ends at 1.2 rad).
    """
    high = np.full(STATE_SIZE, FLOAT32_MAX)
    high[State.PHI] = math.pi
    return -high, high


class TwipEnv(gym.Env[Float32Array, Float32Array]):
    """Base of the twip environments: a plant stepped one control period per action.

    Args:
        plant: ``"builtin"`` (the full-order rolling model) or ``"mujoco"``.
        robot: Robot parameters, a ``robot.toml`` path, or None for the defaults.
        control_period: Period T of one step in [s].
        duration: Episode length in [s] (then ``truncated`` is True). Made by
            ``gymnasium.make``, the spec's ``max_episode_steps`` may end it first.
        initial_pitch: The initial pitch is drawn uniformly in ± this, in [rad].
        plant_settings: Keyword arguments of the plant (None:
            [`DEFAULT_PLANT_SETTINGS`][twip.envs.core.DEFAULT_PLANT_SETTINGS]).
        render_mode: None, ``"rgb_array"`` or ``"human"``.
        width: Width of rendered frames in pixels.
        height: Height of rendered frames in pixels.

    Attributes:
        params: The robot parameters.
        torque_scale: τ_max in [N·m]: the torque of action 1 (``params.max_torque``).
        plant: The plant ([`twip.simulation.Plant`][twip.simulation.Plant]).
        pushes: The pushes of the current episode.
        observation: The plant's last [`twip.simulation.Observation`][twip.simulation.Observation].

    Raises:
        ConfigError: If ``plant`` or ``robot`` is invalid, or MuJoCo is missing.
        ParameterError: If a period, duration or pitch is out of range.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 25}  # noqa: RUF012

    def __init__(
        self,
        *,
        plant: str = "builtin",
        robot: RobotParams | str | Path | None = None,
        control_period: float = 0.01,
        duration: float = DEFAULT_DURATION,
        initial_pitch: float = 0.1,
        plant_settings: dict[str, Any] | None = None,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 360,
    ) -> None:
        if plant not in ENV_PLANTS or plant not in PLANTS:
            raise ConfigError(f"plant = {plant!r}: expected one of {', '.join(ENV_PLANTS)}")
        for name, value in (("control_period", control_period), ("duration", duration)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ParameterError(name, value, "a time > 0 s")
        if not (isinstance(initial_pitch, (int, float)) and 0.0 <= initial_pitch < FALL_PITCH):
            raise ParameterError("initial_pitch", initial_pitch,
                                 f"a pitch range in [0, {FALL_PITCH}) rad")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ParameterError("render_mode", render_mode, "None, 'rgb_array' or 'human'")
        self.params = load_robot(robot)
        self.plant_name = plant
        settings = DEFAULT_PLANT_SETTINGS[plant] if plant_settings is None else plant_settings
        try:
            self.plant: Plant = build_plant(plant, self.params, settings)
        except ImportError as exc:
            raise ConfigError(f"plant {plant!r} is unavailable: {exc}") from exc
        self.control_period = float(control_period)
        self.duration = float(duration)
        self.max_steps = max(1, round(self.duration / self.control_period))
        self.initial_pitch = float(initial_pitch)
        self.render_mode = render_mode
        # one frame per step: a video of the episode plays in real time
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.control_period)}
        self.width, self.height = int(width), int(height)
        self.torque_scale = float(self.params.max_torque)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        low, high = self.observation_bounds()
        self.observation_space = spaces.Box(low.astype(np.float32), high.astype(np.float32),
                                            dtype=np.float32)
        self.pushes: tuple[Push, ...] = ()
        self.observation: Observation = self.plant.observe()
        self.steps = 0
        self._renderer: Any = None

    # --- task hooks -----------------------------------------------------------------------
    def observation_bounds(self) -> tuple[FloatArray, FloatArray]:
        """Return the (low, high) bounds of the observation."""
        return state_space_bounds()

    def sample_episode(self, rng: np.random.Generator) -> None:
        """Draw the episode's pushes (and commands) from ``rng``; sets `pushes`."""
        self.pushes = ()

    def command(self, time: float) -> tuple[float, float]:
        """Return the command ``(v_ref [m/s], ψ̇_ref [rad/s])`` at ``time`` in [s]."""
        del time
        return 0.0, 0.0

    def reward(self, observation: Observation, torque: FloatArray) -> float:
        """Return the reward of a step: ``torque`` [N·m] applied, ``observation`` reached."""
        raise NotImplementedError

    # --- measured quantities ------------------------------------------------------------------
    def forward_velocity(self, state: FloatArray) -> float:
        """Return the axle's forward velocity v = R(θ̇_r + θ̇_l)/2 in [m/s]."""
        return 0.5 * self.params.wheel_radius * (state[State.DTHETA_R] + state[State.DTHETA_L])

    def yaw_rate(self, state: FloatArray) -> float:
        """Return the yaw rate ψ̇ = R(θ̇_r − θ̇_l)/W in [rad/s]."""
        p = self.params
        return p.wheel_radius / p.wheel_distance * (state[State.DTHETA_R] - state[State.DTHETA_L])

    def torque(self, action: ArrayLike) -> FloatArray:
        """Return the torques ``[τ_r, τ_l]`` in [N·m] that ``action`` (2,) applies.

        ``τ_j = τ_max · clip(a_j, −1, 1)`` with τ_max = [`torque_scale`][twip.envs.core.TwipEnv].
        """
        return self.torque_scale * np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)

    def action_from_torque(self, torque: ArrayLike) -> Float32Array:
        """Return the action (2,) in [−1, 1] that applies ``torque`` in [N·m] (clipped)."""
        scaled = np.asarray(torque, dtype=np.float64) / self.torque_scale
        return np.clip(scaled, -1.0, 1.0).astype(np.float32)

    def effort(self, torque: FloatArray) -> float:
        """Return the normalized effort ½ Σ (τ_j/τ_max)² of ``torque`` in [N·m], in [0, 1]."""
        tau = np.clip(np.asarray(torque, dtype=np.float64), -self.torque_scale,
                      self.torque_scale)
        return float(0.5 * np.sum((tau / self.torque_scale) ** 2))

    def _observe(self) -> Float32Array:
        return np.asarray(self.observation.state, dtype=np.float32)

    def _info(self) -> dict[str, Any]:
        obs = self.observation
        state = obs.state
        v_ref, dpsi_ref = self.command(obs.time)
        return {
            "time": obs.time,
            "forward_velocity": self.forward_velocity(state),
            "yaw_rate": self.yaw_rate(state),
            "command": (v_ref, dpsi_ref),
            "push_force": total_force(self.pushes, obs.time),
            "fall_reason": fall_reason(
                float(state[State.PHI]), None if obs.ground is None else obs.ground.normal
            ),
        }

    # --- Gymnasium API ------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Float32Array, dict[str, Any]]:
        """Start an episode: draw the initial pitch and the pushes, reset the plant.

        Args:
            seed: Seed of the episode's generator (None keeps the current one).
            options: ``{"state": (9,) array}`` starts from that state instead of a
                random pitch.
        """
        super().reset(seed=seed)
        rng = self.np_random
        if options is not None and "state" in options:
            state = np.asarray(options["state"], dtype=np.float64)
            rng.uniform()  # keep the draws that follow the same as with a random pitch
        else:
            state = make_state(float(rng.uniform(-self.initial_pitch, self.initial_pitch)))
        self.sample_episode(rng)
        self._clear_plant()
        self.observation = self.plant.reset(state, 0.0)
        self.steps = 0
        if self.render_mode == "human":
            self.render()
        info = self._info()
        info["torque"] = np.zeros(2)
        return self._observe(), info

    def step(
        self, action: ArrayLike
    ) -> tuple[Float32Array, float, bool, bool, dict[str, Any]]:
        """Apply the normalised torques ``action`` (2,) in [−1, 1] for one control period.

        The torques applied, ``τ_max · clip(action, −1, 1)`` in [N·m], are
        ``info["torque"]``.
        """
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (2,):
            raise ShapeError(f"action of shape {action.shape}: expected the normalised "
                             "torques [a_r, a_l] in [-1, 1], shape (2,)")
        torque = self.torque(action)
        self.observation = self.plant.step(torque, self.control_period, self.pushes)
        self.steps += 1
        info = self._info()
        info["torque"] = torque
        terminated = info["fall_reason"] is not None
        truncated = not terminated and self.steps >= self.max_steps
        reward = self.reward(self.observation, torque)
        if self.render_mode == "human":
            self.render()
        return self._observe(), reward, terminated, truncated, info

    def _clear_plant(self) -> None:
        """Make a MuJoCo plant forget the previous episode (solver warm start)."""
        data = getattr(self.plant, "data", None)
        if data is not None:
            import mujoco

            mujoco.mj_resetData(self.plant.model, data)  # type: ignore[attr-defined]

    def render(self) -> NDArray[np.uint8] | None:
        """Render the current state: an RGB image (``"rgb_array"``) or a window (``"human"``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode to make()")
            return None
        from twip.envs import rendering

        if self._renderer is None:
            self._renderer = rendering.build_renderer(self)
        return self._renderer.render(self)

    def close(self) -> None:
        """Free the renderer (OpenGL context, window)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class BalanceEnv(TwipEnv):
    r"""Balance in place and recover from pushes: ``twip/Balance-v0``.

    Each episode draws its initial pitch uniformly in ``±initial_pitch`` and a push
    every ``push_interval`` seconds from ``push_interval`` on: a horizontal force of
    magnitude uniform in ``push_force`` [N], forward or backward with probability
    1/2, for ``push_duration`` seconds at the top of the body (0, y, 2L), offset
    sideways uniformly within ``±lateral_offset`` [m] (as the paper's Fig. 2 pushes).
    The command is zero; the reward is $r_\text{balance}$ of [`twip.envs.core`][twip.envs.core].

    Args:
        push_interval: Time between pushes in [s]; 0 for no pushes.
        push_force: (min, max) push magnitude in [N].
        push_duration: Duration of each push in [s].
        lateral_offset: Half-width of the sideways offset of the push point in [m].
        **kwargs: Those of [`TwipEnv`][twip.envs.core.TwipEnv].
    """

    def __init__(
        self,
        *,
        push_interval: float = 2.0,
        push_force: tuple[float, float] = (60.0, 120.0),
        push_duration: float = 0.1,
        lateral_offset: float = 0.03,
        **kwargs: Any,
    ) -> None:
        low, high = (float(f) for f in push_force)
        if not (0.0 <= low <= high):
            raise ParameterError("push_force", push_force, "(min, max) with 0 <= min <= max N")
        if not push_interval >= 0.0:
            raise ParameterError("push_interval", push_interval, "an interval >= 0 s")
        self.push_interval = float(push_interval)
        self.push_force = (low, high)
        self.push_duration = float(push_duration)
        self.lateral_offset = float(lateral_offset)
        super().__init__(**kwargs)

    def sample_episode(self, rng: np.random.Generator) -> None:
        """Draw the pushes of the episode."""
        pushes = []
        if self.push_interval > 0.0:
            height = 2.0 * self.params.axle_to_com
            start = self.push_interval
            while start < self.duration:
                sign = 1.0 if rng.random() < 0.5 else -1.0
                magnitude = float(rng.uniform(*self.push_force))
                offset = float(rng.uniform(-self.lateral_offset, self.lateral_offset))
                pushes.append(Push(force=(sign * magnitude, 0.0, 0.0),
                                   point=(0.0, offset, height), start=start,
                                   duration=self.push_duration))
                start += self.push_interval
        self.pushes = tuple(pushes)

    def reward(self, observation: Observation, torque: FloatArray) -> float:
        r"""Return $r_\text{balance}$: upright, still and frugal (``torque`` in [N·m])."""
        state = observation.state
        phi = float(state[State.PHI]) / FALL_PITCH
        v = self.forward_velocity(state)
        return float(1.0 - phi**2 - 0.1 * v**2 - 0.01 * self.effort(torque))


class TrackingEnv(TwipEnv):
    r"""Track forward-velocity and yaw-rate commands: ``twip/Tracking-v0``.

    The commands are piecewise constant: every ``command_interval`` seconds a new
    forward velocity is drawn uniformly in ``±max_velocity`` [m/s] and a yaw rate in
    ``±max_yaw_rate`` [rad/s] (the first segment is zero). The observation is the
    state followed by ``[v_ref, ψ̇_ref]``; the reward is $r_\text{tracking}$
    of [`twip.envs.core`][twip.envs.core]. No pushes.

    Args:
        command_interval: Duration of each command segment in [s].
        max_velocity: Largest commanded forward speed in [m/s].
        max_yaw_rate: Largest commanded yaw rate in [rad/s].
        **kwargs: Those of [`TwipEnv`][twip.envs.core.TwipEnv].
    """

    def __init__(
        self,
        *,
        command_interval: float = 2.0,
        max_velocity: float = 0.8,
        max_yaw_rate: float = 0.5,
        **kwargs: Any,
    ) -> None:
        for name, value in (("command_interval", command_interval),
                            ("max_velocity", max_velocity), ("max_yaw_rate", max_yaw_rate)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ParameterError(name, value, "a positive number")
        self.command_interval = float(command_interval)
        self.max_velocity = float(max_velocity)
        self.max_yaw_rate = float(max_yaw_rate)
        self.commands = np.zeros((1, 2))
        super().__init__(**kwargs)

    def observation_bounds(self) -> tuple[FloatArray, FloatArray]:
        """State bounds followed by the command bounds ``[v_ref, ψ̇_ref]``."""
        low, high = state_space_bounds()
        command = np.array([self.max_velocity, self.max_yaw_rate])
        return np.concatenate([low, -command]), np.concatenate([high, command])

    def sample_episode(self, rng: np.random.Generator) -> None:
        """Draw the command segments of the episode."""
        segments = math.ceil(self.duration / self.command_interval) + 1
        commands = np.column_stack([
            rng.uniform(-self.max_velocity, self.max_velocity, segments),
            rng.uniform(-self.max_yaw_rate, self.max_yaw_rate, segments),
        ])
        commands[0] = 0.0
        self.commands = commands
        self.pushes = ()

    def command(self, time: float) -> tuple[float, float]:
        """Return ``(v_ref, ψ̇_ref)`` at ``time`` in [s] (piecewise constant)."""
        index = min(math.floor(time / self.command_interval + 1e-9), len(self.commands) - 1)
        return float(self.commands[index, 0]), float(self.commands[index, 1])

    def _observe(self) -> Float32Array:
        v_ref, dpsi_ref = self.command(self.observation.time)
        return np.concatenate([self.observation.state, [v_ref, dpsi_ref]]).astype(np.float32)

    def reward(self, observation: Observation, torque: FloatArray) -> float:
        r"""Return $r_\text{tracking}$: close to the command, frugal (``torque`` in [N·m])."""
        state = observation.state
        # the command the step was taken under (the one at its start)
        v_ref, dpsi_ref = self.command(observation.time - self.control_period)
        speed_error = (self.forward_velocity(state) - v_ref) / 0.25
        yaw_error = (self.yaw_rate(state) - dpsi_ref) / 0.25
        return float(math.exp(-speed_error**2) + 0.5 * math.exp(-yaw_error**2)
                     - 0.01 * self.effort(torque))


__all__ = [
    "DEFAULT_DURATION",
    "DEFAULT_PLANT_SETTINGS",
    "ENV_PLANTS",
    "FLOAT32_MAX",
    "MAX_EPISODE_STEPS",
    "BalanceEnv",
    "TrackingEnv",
    "TwipEnv",
    "load_robot",
]
