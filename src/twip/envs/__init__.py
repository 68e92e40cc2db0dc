"""The robot as Gymnasium environments, registered on import.

```python
import gymnasium, twip.envs
env = gymnasium.make("twip/Balance-v0", plant="builtin")   # or plant="mujoco"
```

Registered ids (see [`twip.envs.core`][twip.envs.core] for spaces, rewards and endings):

* ``twip/Balance-v0``: balance in place and recover from random pushes (10 s).
* ``twip/Tracking-v0``: track random forward-velocity and yaw-rate commands (10 s).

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

from twip.envs.core import BalanceEnv, TrackingEnv, TwipEnv
from twip.envs.policy import ControllerPolicy, run_episode

#: The registered environment ids and their entry points.
ENV_IDS: dict[str, str] = {
    "twip/Balance-v0": "twip.envs.core:BalanceEnv",
    "twip/Tracking-v0": "twip.envs.core:TrackingEnv",
}


def register_envs() -> None:
    """Register [`ENV_IDS`][twip.envs.ENV_IDS] with Gymnasium (once; later calls do nothing)."""
    for env_id, entry_point in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point,
                               disable_env_checker=False)


register_envs()

__all__ = [
    "ENV_IDS",
    "BalanceEnv",
    "ControllerPolicy",
    "TrackingEnv",
    "TwipEnv",
    "register_envs",
    "run_episode",
]
