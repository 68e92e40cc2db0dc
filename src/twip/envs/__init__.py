"""The robot as Gymnasium environments, registered on import.

```python
import gymnasium, twip.envs
env = gymnasium.make("twip/Balance-v0", plant="builtin")   # or plant="mujoco"
```

Registered ids (see [`twip.envs.core`][twip.envs.core] for spaces, rewards and endings):

* ``twip/Balance-v0``: balance in place and recover from random pushes (10 s).
* ``twip/Tracking-v0``: track random forward-velocity and yaw-rate commands (10 s).

Both follow the ecosystem's conventions: ``float32`` spaces, actions normalised to
[−1, 1] (action 1 is ``RobotParams.max_torque`` in [N·m]; ``info["torque"]`` holds
the torques applied), ``max_episode_steps`` = 1000 on the spec (10 s at 10 ms), and
Gymnasium's and Stable-Baselines3's env checkers pass without a warning.

Every keyword of [`twip.envs.core.TwipEnv`][twip.envs.core.TwipEnv] (``plant``, ``robot``,
``control_period``, ``duration``, ``render_mode``, ...) passes through
``gymnasium.make``. [`ControllerPolicy`][twip.envs.policy.ControllerPolicy] lets the DMD-MPC and the
baselines drive
an environment. Needs the ``gym`` extra: ``pip install 'twip-mpc[gym]'``.
"""

from __future__ import annotations

try:
    import gymnasium
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise ImportError(
        "twip.envs needs Gymnasium: pip install 'twip-mpc[gym]' (or pip install gymnasium)"
    ) from exc

from twip.envs.core import MAX_EPISODE_STEPS, BalanceEnv, TrackingEnv, TwipEnv
from twip.envs.policy import ControllerPolicy, run_episode

#: The registered environment ids and their entry points.
ENV_IDS: dict[str, str] = {
    "twip/Balance-v0": "twip.envs.core:BalanceEnv",
    "twip/Tracking-v0": "twip.envs.core:TrackingEnv",
}


def register_envs() -> None:
    """Register [`ENV_IDS`][twip.envs.ENV_IDS] with Gymnasium (once; later calls do nothing).

    Each spec has ``max_episode_steps`` =
    [`twip.envs.core.MAX_EPISODE_STEPS`][twip.envs.core.MAX_EPISODE_STEPS].
    """
    for env_id, entry_point in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point,
                               max_episode_steps=MAX_EPISODE_STEPS,
                               disable_env_checker=False)


register_envs()

__all__ = [
    "ENV_IDS",
    "MAX_EPISODE_STEPS",
    "BalanceEnv",
    "ControllerPolicy",
    "TrackingEnv",
    "TwipEnv",
    "register_envs",
    "run_episode",
]
