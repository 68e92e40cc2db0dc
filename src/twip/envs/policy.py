"""Drive an environment with a twip controller: a policy from observation to action.

[`ControllerPolicy`][twip.envs.policy.ControllerPolicy] wraps any
[`twip.control.Controller`][twip.control.Controller] (the DMD-MPC,
the LQR, the whole-body MPC: the names of
[`twip.controllers.build_controller`][twip.controllers.build_controller])
as a function ``policy(observation) -> action``, so that a learned policy and the
paper's controller run on the same environment::

    import gymnasium, twip.envs
    from twip.envs import ControllerPolicy
    env = gymnasium.make("twip/Balance-v0")
    policy = ControllerPolicy("dmd-mpc", env)
    observation, info = env.reset(seed=0)
    policy.reset()
    while True:
        observation, reward, terminated, truncated, info = env.step(policy(observation))
        if terminated or truncated:
            break

The policy returns the controller's torques as the env's normalised action,
``τ / RobotParams.max_torque`` in [−1, 1]. It keeps its own tick count (call
`ControllerPolicy.reset` after each ``env.reset``) and builds the controller's body
reference from the observed command: the position and yaw references are the integrals
of the commands over the ticks so far, as
[`twip.references.CommandReference`][twip.references.CommandReference]
integrates a scenario's profile.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike, NDArray

from twip.control import Controller
from twip.controllers import build_controller
from twip.exceptions import ConfigError, ShapeError
from twip.model import STATE_SIZE
from twip.references import Body, RelativePositions
from twip.simulation import Observation

FloatArray = NDArray[np.float64]


class _HeldCommand:
    """A body reference from commands held constant over the horizon, integrated so far."""

    def __init__(self, com_height: float) -> None:
        self.com_height = com_height
        self.reset()

    def reset(self) -> None:
        self.time = 0.0
        self.position = 0.0
        self.yaw = 0.0
        self.velocity = 0.0
        self.yaw_rate = 0.0

    def advance(self, velocity: float, yaw_rate: float, period: float) -> None:
        """Integrate the previous command over one tick, then hold the new one."""
        self.position += self.velocity * period
        self.yaw += self.yaw_rate * period
        self.time += period
        self.velocity, self.yaw_rate = velocity, yaw_rate

    def body_reference(self, times: FloatArray, state: FloatArray) -> FloatArray:
        del state
        elapsed = np.asarray(times, dtype=np.float64) - self.time
        out = np.zeros((len(elapsed), len(Body)))
        out[:, Body.S] = self.position + self.velocity * elapsed
        out[:, Body.Z] = self.com_height
        out[:, Body.PSI] = self.yaw + self.yaw_rate * elapsed
        out[:, Body.DS] = self.velocity
        out[:, Body.DPSI] = self.yaw_rate
        return out


class ControllerPolicy:
    """A twip controller as a policy ``observation -> action`` on a twip environment.

    Args:
        controller: A controller, or a name of
            [`twip.controllers.CONTROLLERS`][twip.controllers.CONTROLLERS]
            (``"dmd-mpc"``, ``"lqr"``, ``"wholebody-mpc"``) built for the env's robot.
        env: The environment (wrapped or not) the policy acts on.
        settings: Controller settings when ``controller`` is a name.

    Raises:
        ConfigError: If the controller's period differs from the env's control period,
            or the env is not a twip environment.
    """

    def __init__(self, controller: Controller | str, env: gym.Env, *,
                 settings: dict[str, Any] | None = None) -> None:
        base = env.unwrapped
        params = getattr(base, "params", None)
        period = getattr(base, "control_period", None)
        if params is None or period is None or not hasattr(base, "action_from_torque"):
            raise ConfigError(f"{base!r} is not a twip environment (no params/control_period)")
        if isinstance(controller, str):
            controller = build_controller(controller, params, settings)
        if abs(controller.control_period - period) > 1e-12:
            raise ConfigError(
                f"controller period {controller.control_period} s differs from the env's "
                f"control period {period} s: set the controller's control_period or the "
                "env's control_period to match"
            )
        self.controller = controller
        self._env = base
        self.control_period = float(period)
        shape = base.observation_space.shape or (0,)
        self.has_command = shape[0] == STATE_SIZE + 2
        self.reference = _HeldCommand(params.axle_to_com)
        # the controllers see positions relative to the measurement, as before the
        # relative/absolute choice moved from the MPC into the reference generators
        self._relative = RelativePositions(self.reference, params.wheel_radius,
                                           params.axle_to_com)
        self._ticks = 0

    @property
    def name(self) -> str:
        """The controller's name."""
        return self.controller.name

    def reset(self) -> None:
        """Start a new episode: reset the controller and the integrated commands."""
        self.controller.reset()
        self.reference.reset()
        self._ticks = 0

    def __call__(self, observation: ArrayLike) -> NDArray[np.float32]:
        """Return the action for ``observation``: the controller's torques, normalised.

        The torques ``[τ_r, τ_l]`` in [N·m] divided by ``max_torque`` and clipped to
        [−1, 1] (the env's action space).
        """
        obs = np.asarray(observation, dtype=np.float64)
        if obs.shape[0] < STATE_SIZE:
            raise ShapeError(f"observation of shape {obs.shape}: expected the state (9,) first")
        velocity, yaw_rate = (float(obs[STATE_SIZE]), float(obs[STATE_SIZE + 1])) \
            if self.has_command else (0.0, 0.0)
        if self._ticks == 0:
            self.reference.velocity, self.reference.yaw_rate = velocity, yaw_rate
        else:
            self.reference.advance(velocity, yaw_rate, self.control_period)
        now = self._ticks * self.control_period
        self._ticks += 1
        measured = Observation(time=now, state=obs[:STATE_SIZE].copy())
        torque = self.controller.control(measured, self._relative)
        return self._env.action_from_torque(torque)


def run_episode(
    env: gym.Env, policy: Callable[[FloatArray], ArrayLike], *, seed: int | None = None
) -> dict[str, Any]:
    """Run one episode of ``policy`` on ``env``; return its return, length and ending.

    A [`ControllerPolicy`][twip.envs.policy.ControllerPolicy] is reset after the env. Returns
    ``{"return", "steps",
    "terminated", "truncated", "time"}`` (time in [s] of simulated time).
    """
    observation, info = env.reset(seed=seed)
    reset = getattr(policy, "reset", None)
    if callable(reset):
        reset()
    total, steps = 0.0, 0
    terminated = truncated = False
    while not (terminated or truncated):
        action = np.asarray(policy(observation), dtype=np.float64)
        observation, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        steps += 1
    return {"return": total, "steps": steps, "terminated": bool(terminated),
            "truncated": bool(truncated), "time": float(info["time"])}
