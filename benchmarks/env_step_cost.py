"""Step cost of the Gymnasium environments: wall time per env.step, by plant and policy.

Run: python benchmarks/env_step_cost.py [--episodes N]. Prints a markdown table: the
median and p99 of the time of one ``env.step`` (plant only, random actions), of one
policy call (the DMD-MPC's observation -> action), and their sum per step, in [µs].
Timings depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import time

import gymnasium
import numpy as np

import twip.envs  # noqa: F401  (registers the environments)
from twip.envs import ControllerPolicy


def measure(env_id: str, plant: str, policy_name: str | None, episodes: int) -> dict:
    env = gymnasium.make(env_id, plant=plant)
    policy = ControllerPolicy(policy_name, env) if policy_name else None
    env.action_space.seed(0)
    step_times, policy_times = [], []
    for episode in range(episodes + 1):  # episode 0 warms up (numba compilation)
        observation, _ = env.reset(seed=episode)
        if policy is not None:
            policy.reset()
        done = False
        while not done:
            start = time.perf_counter()
            action = policy(observation) if policy is not None else env.action_space.sample()
            middle = time.perf_counter()
            observation, _, terminated, truncated, _ = env.step(action)
            end = time.perf_counter()
            done = terminated or truncated
            if episode > 0:
                policy_times.append(middle - start)
                step_times.append(end - middle)
    env.close()
    step = 1e6 * np.array(step_times)
    pol = 1e6 * np.array(policy_times)
    return {"env": env_id, "plant": plant, "policy": policy_name or "random",
            "steps": len(step), "step_median": np.median(step), "step_p99": np.percentile(step, 99),
            "policy_median": np.median(pol), "total_median": np.median(step + pol)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--plants", default="builtin,mujoco")
    args = parser.parse_args()
    rows = []
    for plant in args.plants.split(","):
        rows.append(measure("twip/Balance-v0", plant, "dmd-mpc", args.episodes))
    print("| env | plant | policy | steps | env.step median / p99 [µs] "
          "| policy median [µs] | step + policy median [µs] |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['env']} | {r['plant']} | {r['policy']} | {r['steps']} | "
              f"{r['step_median']:.0f} / {r['step_p99']:.0f} | {r['policy_median']:.0f} | "
              f"{r['total_median']:.0f} |")


if __name__ == "__main__":
    main()
