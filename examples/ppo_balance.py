"""PPO (Stable-Baselines3) learns to balance the robot on ``twip/Balance-v0``.

Run it (needs the ``rl`` extra: ``pip install 'twip-mpc[rl]'``)::

    python examples/ppo_balance.py                 # 50k steps, then 10 evaluation episodes
    python examples/ppo_balance.py --steps 300 --eval-episodes 1   # a smoke run

The recipe, chosen so that PPO learns on two CPU cores within minutes:

* **The task**: ``twip/Balance-v0`` on the built-in plant at a 50 Hz control rate
  (``control_period=0.02`` s), 5 s episodes (``duration=5.0``,
  ``max_episode_steps=250``), the initial pitch uniform in ±0.1 rad, no pushes
  (``push_interval=0``). The reward and the ending are the env's own: about 1 per step
  while upright, the episode ends when the robot falls (|φ| > 1.2 rad) and is truncated
  at the time limit.
* **The observation** (:class:`BalanceFeatures`): the pitch φ, its rate φ̇, the forward
  velocity v and the yaw rate ψ̇, divided by fixed scales (0.2 rad, 1 rad/s, 1 m/s,
  1 rad/s) so that each is of order 1. The positions, the yaw and the wheel angles of
  the full state grow without limit as the robot rolls; balancing does not need them.
* **The action**: the env's own, the torques normalised to [−1, 1] (1 is
  ``RobotParams.max_torque``, 12 N·m on the default robot); the policy's initial
  standard deviation is e^−1 ≈ 0.37 so that its first episodes do not saturate.
* **PPO**: 4 environments, 256 steps each per update, minibatches of 64, 10 epochs,
  γ = 0.99, λ = 0.95, a 64-64 tanh MLP, seeds fixed (``--seed``).

"Balances" means: every deterministic evaluation episode reaches the time limit
(250 steps, 5 s) without falling.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

import twip.envs  # noqa: F401  (registers the environments)
from twip.envs import run_episode
from twip.model import State

#: The env's keywords for the training task (see the module docstring).
ENV_KWARGS: dict[str, Any] = {"control_period": 0.02, "duration": 5.0,
                              "push_interval": 0.0, "initial_pitch": 0.1}
#: Steps of one episode: 5 s at 50 Hz.
EPISODE_STEPS: int = 250
#: Scales of the features [φ, φ̇, v, ψ̇] in [rad, rad/s, m/s, rad/s].
FEATURE_SCALES: tuple[float, float, float, float] = (0.2, 1.0, 1.0, 1.0)
#: PPO's settings.
PPO_KWARGS: dict[str, Any] = {
    "n_steps": 256, "batch_size": 64, "n_epochs": 10, "gamma": 0.99, "gae_lambda": 0.95,
    "learning_rate": 3e-4, "clip_range": 0.2, "ent_coef": 0.0,
    "policy_kwargs": {"log_std_init": -1.0, "net_arch": [64, 64]},
}
#: Number of environments stepped side by side (in one process).
N_ENVS: int = 4


class BalanceFeatures(gymnasium.ObservationWrapper):
    """Observe ``[φ, φ̇, v, ψ̇]`` divided by :data:`FEATURE_SCALES` (float32, (4,))."""

    def __init__(self, env: gymnasium.Env) -> None:
        super().__init__(env)
        bound = np.float32(np.finfo(np.float32).max)
        self.observation_space = gymnasium.spaces.Box(-bound, bound, shape=(4,),
                                                      dtype=np.float32)
        self._scales = np.asarray(FEATURE_SCALES)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        """Return the scaled features of a full observation (9,)."""
        base: Any = self.env.unwrapped
        state = np.asarray(observation, dtype=np.float64)
        features = np.array([state[State.PHI], state[State.DPHI],
                             base.forward_velocity(state), base.yaw_rate(state)])
        return (features / self._scales).astype(np.float32)


def make_env(features: bool = True, **overrides: Any) -> gymnasium.Env:
    """Return the training task (:data:`ENV_KWARGS`, 250 steps).

    Args:
        features: Observe :class:`BalanceFeatures` (True) or the env's full state (9,).
        **overrides: Keywords of ``gymnasium.make`` that replace :data:`ENV_KWARGS`.
    """
    kwargs = {**ENV_KWARGS, **overrides}
    steps = kwargs.pop("max_episode_steps", EPISODE_STEPS)
    env = gymnasium.make("twip/Balance-v0", max_episode_steps=steps, **kwargs)
    return BalanceFeatures(env) if features else env


def build_model(seed: int, monitor_dir: Path | None = None, features: bool = True) -> Any:
    """Return a PPO model on :data:`N_ENVS` monitored training envs, seeded by ``seed``."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)
    vec_env = make_vec_env(make_env, n_envs=N_ENVS, seed=seed,
                           env_kwargs={"features": features},
                           monitor_dir=None if monitor_dir is None else str(monitor_dir))
    return PPO("MlpPolicy", vec_env, seed=seed, verbose=0, device="cpu", **PPO_KWARGS)


def evaluate(model: Any, episodes: int, seed: int, features: bool = True,
             **overrides: Any) -> list[dict[str, Any]]:
    """Run ``episodes`` deterministic episodes of ``model`` (seeds ``seed``, ``seed + 1``, ...).

    Returns each episode's ``{"return", "steps", "fell", "time"}`` (time in [s]).
    """
    env = make_env(features, **overrides)

    def policy(observation: np.ndarray) -> np.ndarray:
        return model.predict(observation, deterministic=True)[0]

    results = []
    for k in range(episodes):
        result = run_episode(env, policy, seed=seed + k)
        results.append({"return": result["return"], "steps": result["steps"],
                        "fell": result["terminated"], "time": result["time"]})
    env.close()
    return results


def main(argv: list[str] | None = None) -> int:
    """Train PPO, evaluate it, print one line per evaluation episode and a summary."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=50_000, help="training timesteps")
    parser.add_argument("--seed", type=int, default=0, help="seed of PPO and the envs")
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--save", type=Path, default=None, help="save the model (.zip)")
    parser.add_argument("--state", action="store_true",
                        help="observe the env's full state (9,) instead of the features")
    args = parser.parse_args(argv)
    features = not args.state
    model = build_model(args.seed, features=features)
    model.learn(total_timesteps=args.steps)
    if args.save is not None:
        model.save(args.save)
    results = evaluate(model, args.eval_episodes, seed=1000 + args.seed, features=features)
    for k, result in enumerate(results):
        print(f"episode {k}: return {result['return']:6.1f}  steps {result['steps']:3d}  "
              f"fell {result['fell']}")
    upright = sum(not r["fell"] and r["steps"] == EPISODE_STEPS for r in results)
    print(f"{upright}/{len(results)} episodes balanced for {EPISODE_STEPS} steps "
          f"({EPISODE_STEPS * ENV_KWARGS['control_period']:.0f} s) after {args.steps} steps")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
