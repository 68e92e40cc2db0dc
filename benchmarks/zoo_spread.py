"""Success under ±20 % parameter spread, plain against default design, on zoo robots.

Usage::

    python benchmarks/zoo_spread.py OUT.jsonl [--trials 100] [--robots paper,zoo-05,...]
                                    [--settings '{"feedback_lean_time_constant": 0.5}']

The robustness study's task and its ``params`` condition (``twip.robustness``: the
plant's body mass, inertias, CoM height, wheel radius, wheel mass and motor friction
each × U(0.8, 1.2), the controller on the nominal robot; trial ``i`` draws the same
factors and pushes for both designs: paired), on the built-in plant, for the plain
DMD-MPC (``dmd-mpc``) and the default station-keeping design (``dmd-mpc-offset-free``:
the disturbance observer and the lean of (19)), each robot with its derived tuning and
its pushes scaled as every scenario's (force by the weight, impulsive duration by
T/T_p, offsets by the track). ``--settings`` gives the default design DMD-MPC settings
(a JSON table, e.g. the duration split of (19), ``feedback_lean_time_constant`` in s,
applied as given to every robot, not scaled by its time scale: use it with ``--robots
paper`` or scale it yourself; written into each of its records: one OUT file per setting).
Appends one JSON line per trial to OUT.jsonl (a rerun skips what it holds) and prints
success rates with Wilson 95 % intervals and the paired wins and losses.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from twip.params import RobotParams
from twip.robustness import STUDY_TASK, run_trial, wilson_interval
from twip.scenarios import Scenario
from twip.tuning import IMPULSIVE_DURATION, default_tuning
from twip.zoo import generate_family

CONTROLLERS = ("dmd-mpc", "dmd-mpc-offset-free")
EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "robots"


def robot_params(name: str) -> RobotParams:
    """Return the robot by name: ``paper``, ``zoo-NN`` or an example robot's TOML stem."""
    if name == "paper":
        return RobotParams()
    if name.startswith("zoo-"):
        return generate_family(int(name[4:]) + 1)[-1].params
    from twip.config_io import read_toml

    return RobotParams.from_dict(read_toml(EXAMPLES / f"{name}.toml")["robot"])


def robot_task(params: RobotParams) -> Scenario:
    """Return the study's task on ``params``, its pushes scaled to the robot."""
    tuning = default_tuning(params)
    pushes = tuple(dataclasses.replace(
        spec, force=spec.force * tuning.push_force_scale,
        duration=spec.duration * (tuning.push_duration_scale
                                  if spec.duration <= IMPULSIVE_DURATION else 1.0),
        lateral_offset=spec.lateral_offset * tuning.push_lateral_scale)
        for spec in STUDY_TASK.pushes)
    return STUDY_TASK.replace(robot=params.to_dict(), pushes=pushes)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--robots", default="paper,zoo-18,zoo-05")
    parser.add_argument("--summary", action="store_true", help="only summarize OUT.jsonl")
    parser.add_argument("--settings", type=json.loads, default={},
                        help="DMD-MPC settings of the default design (a JSON table)")
    args = parser.parse_args(argv)
    robots = args.robots.split(",")
    if not args.summary:
        run_trials(args.out, robots, args.trials, args.settings)
    summarize(args.out, robots)
    return 0


def run_trials(out: Path, robots: list[str], trials: int,
               settings: dict | None = None) -> None:
    """Append the missing trials of ``robots`` to ``out``, trial index outermost.

    ``settings`` are the default design's DMD-MPC settings (the plain design's stay its own).
    """
    design = {CONTROLLERS[1]: dict(settings or {})}
    done = set()
    if out.exists():
        for line in out.read_text().splitlines():
            r = json.loads(line)
            done.add((r["robot"], r["controller"], r["trial"]))
    with out.open("a") as sink:
        for trial in range(trials):
            for robot in robots:
                task = robot_task(robot_params(robot))
                for controller in CONTROLLERS:
                    if (robot, controller, trial) in done:
                        continue
                    result = run_trial(controller, "params", trial, task=task,
                                       settings=design)
                    record = {"robot": robot, **dataclasses.asdict(result)}
                    if controller == CONTROLLERS[1] and settings:
                        record["settings"] = dict(settings)
                    sink.write(json.dumps(record) + "\n")
                    sink.flush()


def _impulsive(record: dict) -> bool:
    """No fall and every impulsive push recovered (the constant push's speed not judged).

    ``recovered`` holds one flag per impulsive push (`twip.robustness.judge`; the
    constant push is judged by its speed alone).
    """
    return (not record["fell"] and not record.get("error")
            and all(bool(r) for r in record["recovered"]))


def summarize(out: Path, robots: list[str]) -> None:
    """Print, per robot and design, the study's success and the impulsive-only one."""
    records = [json.loads(line) for line in out.read_text().splitlines()]
    for robot in robots:
        mine = [r for r in records if r["robot"] == robot]
        paired_trials = ({r["trial"] for r in mine if r["controller"] == CONTROLLERS[0]}
                         & {r["trial"] for r in mine if r["controller"] == CONTROLLERS[1]})
        for label, judge in (("study", lambda r: bool(r["success"])),
                             ("impulsive only", _impulsive)):
            outcome = {(r["controller"], r["trial"]): judge(r) for r in mine
                       if r["trial"] in paired_trials}
            for controller in CONTROLLERS:
                wins = [v for (c, _), v in outcome.items() if c == controller]
                low, high = wilson_interval(sum(wins), len(wins))
                print(f"{robot} {label} {controller}: {sum(wins)}/{len(wins)} = "
                      f"{sum(wins) / max(1, len(wins)):.0%} [{low:.0%}, {high:.0%}]")
            pairs = [(outcome[(CONTROLLERS[0], t)], outcome[(CONTROLLERS[1], t)])
                     for t in sorted(paired_trials)]
            print(f"{robot} {label} paired: default wins {sum(b and not a for a, b in pairs)}"
                  f", loses {sum(a and not b for a, b in pairs)} of {len(pairs)}")


if __name__ == "__main__":
    sys.exit(main())
