"""Learning curve of PPO on ``twip/Balance-v0`` (the recipe of examples/ppo_balance.py).

Trains PPO for a fixed number of timesteps with fixed seeds, records every training
episode's return and length (SB3's ``Monitor``) and, every ``--eval-every`` steps, the
mean return and length of ``--eval-episodes`` deterministic evaluation episodes on fixed
seeds; prints them, writes them as JSON and plots them (PNG)::

    python benchmarks/ppo_learning_curve.py            # 40k steps, seeds 0, 1 and 2
    python benchmarks/ppo_learning_curve.py --steps 150000 --seeds 0
    python benchmarks/ppo_learning_curve.py --replot ppo_learning_curve.json

A benchmark, not a test: it takes minutes (about 5 min per 40k-step seed on a shared,
busy 2-core machine). Needs the ``rl`` extra and matplotlib.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))

import ppo_balance


def train_seed(seed: int, steps: int, eval_every: int, eval_episodes: int,
               features: bool = True) -> dict[str, Any]:
    """Train one seed; return its training episodes, evaluations and wall time."""
    from stable_baselines3.common.callbacks import BaseCallback

    model = ppo_balance.build_model(seed, features=features)
    episodes: list[tuple[int, float, int]] = []
    evaluations: list[dict[str, Any]] = []

    def run_evaluation(timesteps: int) -> None:
        results = ppo_balance.evaluate(model, eval_episodes, seed=10_000, features=features)
        evaluations.append({
            "timesteps": timesteps,
            "mean_return": sum(r["return"] for r in results) / len(results),
            "mean_steps": sum(r["steps"] for r in results) / len(results),
            "falls": sum(r["fell"] for r in results),
        })
        last = evaluations[-1]
        print(f"seed {seed} t={timesteps:7d}  eval return {last['mean_return']:6.1f}  "
              f"steps {last['mean_steps']:5.1f}  falls {last['falls']}/{eval_episodes}",
              flush=True)

    class Record(BaseCallback):
        """Keep each finished training episode; evaluate every ``eval_every`` steps."""

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "episode" in info:
                    episodes.append((self.num_timesteps, float(info["episode"]["r"]),
                                     int(info["episode"]["l"])))
            if self.num_timesteps % eval_every < ppo_balance.N_ENVS:
                run_evaluation(self.num_timesteps)
            return True

    start = time.perf_counter()
    run_evaluation(0)
    model.learn(total_timesteps=steps, callback=Record())
    wall = time.perf_counter() - start
    final = ppo_balance.evaluate(model, 20, seed=20_000, features=features)
    pushed = ppo_balance.evaluate(model, 20, seed=30_000, features=features, push_interval=2.0)
    return {"seed": seed, "features": features, "episodes": episodes, "evaluations": evaluations,
            "wall_s": wall, "final": final, "final_pushed": pushed}


def plot(runs: list[dict[str, Any]], path: Path) -> None:
    """Plot return and length vs timesteps: training episodes (dots), evaluations (lines)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_r, ax_l) = plt.subplots(2, 1, figsize=(7.5, 6.0), sharex=True)
    for k, run in enumerate(runs):
        color = f"C{k}"
        t, r, length = zip(*run["episodes"], strict=True) if run["episodes"] else ((), (), ())
        ax_r.plot(t, r, ".", ms=2, alpha=0.25, color=color)
        ax_l.plot(t, length, ".", ms=2, alpha=0.25, color=color)
        te = [e["timesteps"] for e in run["evaluations"]]
        ax_r.plot(te, [e["mean_return"] for e in run["evaluations"]], "-o", ms=3,
                  color=color, label=f"seed {run['seed']}: evaluation mean (lines), "
                  "training episodes (dots)")
        ax_l.plot(te, [e["mean_steps"] for e in run["evaluations"]], "-o", ms=3, color=color)
    limit = ppo_balance.EPISODE_STEPS
    ax_l.axhline(limit, color="0.4", ls="--", lw=1)
    ax_l.text(0, limit * 0.95, f"time limit {limit} steps (5 s)", va="top", fontsize=8)
    ax_r.set_ylabel("episode return")
    ax_l.set_ylabel("episode length [steps of 20 ms]")
    ax_l.set_xlabel("training timesteps")
    ax_r.legend(fontsize=7, loc="lower right")
    observed = "features" if runs[0].get("features", True) else "full state"
    ax_r.set_title(f"PPO on twip/Balance-v0 (50 Hz, no pushes, {observed} observed; "
                   "examples/ppo_balance.py)", fontsize=9)
    for ax in (ax_r, ax_l):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def summarize(name: str, results: list[dict[str, Any]]) -> str:
    """One line: how many episodes balanced to the limit, mean return."""
    upright = sum(not r["fell"] and r["steps"] == ppo_balance.EPISODE_STEPS for r in results)
    mean = sum(r["return"] for r in results) / len(results)
    return f"{name}: {upright}/{len(results)} reach the time limit, mean return {mean:.1f}"


def main(argv: list[str] | None = None) -> int:
    """Train each seed, print the curves and the final evaluations, write JSON and PNG."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=40_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--eval-every", type=int, default=4_000)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--json", type=Path, default=Path("ppo_learning_curve.json"))
    parser.add_argument("--png", type=Path,
                        default=Path(__file__).resolve().parents[1] / "docs" / "figures"
                        / "ppo-balance-learning-curve.png")
    parser.add_argument("--state", action="store_true",
                        help="observe the env's full state (9,) instead of the features")
    parser.add_argument("--replot", type=Path, default=None,
                        help="only plot the runs of this JSON file")
    args = parser.parse_args(argv)
    if args.replot is not None:
        plot(json.loads(args.replot.read_text()), args.png)
        print(f"wrote {args.png}")
        return 0
    print(f"machine: {platform.processor() or platform.machine()}, python "
          f"{platform.python_version()}", flush=True)
    runs = [train_seed(seed, args.steps, args.eval_every, args.eval_episodes, not args.state)
            for seed in args.seeds]
    for run in runs:
        print(f"seed {run['seed']}: {args.steps} steps in {run['wall_s']:.0f} s wall "
              f"({args.steps / run['wall_s']:.0f} steps/s with evaluations)")
        print("  " + summarize("final, 20 episodes, no pushes", run["final"]))
        print("  " + summarize("final, 20 episodes, pushes 60-120 N every 2 s",
                               run["final_pushed"]))
    args.json.write_text(json.dumps(runs, indent=1))
    plot(runs, args.png)
    print(f"wrote {args.json} and {args.png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
