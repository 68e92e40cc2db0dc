"""``twip tune ROBOT``: search a robot's few free weights and write them into its ``[tuning]``.

The search is [`twip.tune_search`][twip.tune_search] (the weights, the objective, the
Sobol points), each evaluation one task on Dask (a LocalCluster on 127.0.0.1, or
``--scheduler``), its result one line of the journal ``ROBOT-tune/journal.jsonl``
([`twip.tune_journal`][twip.tune_journal]): the same command run again continues where
it stopped, never repeating a finished evaluation, and refuses a journal of another
search (``--restart`` starts a new one, keeping the old). The chosen values go into the
robot file's ``[tuning]`` table, the rest of the file kept line for line
([`twip.tuning_toml`][twip.tuning_toml]; the file as it was before the first tune is
kept as ``ROBOT-tune/before-tune.toml``), or into a new file with ``--out``; the
folder ``ROBOT-tune/`` beside it holds the journal, ``tune.json``, ``tune.md`` and the
figures.

Exit status: 0 when values were written; 1 when no evaluation passed station keeping
(nothing is written); 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path
from typing import Any, TextIO

from twip.exceptions import ConfigError

#: Exit status when no evaluation passed station keeping.
EXIT_NO_PASS: int = 1


def add_tune_parser(commands: Any) -> argparse.ArgumentParser:
    """Add ``twip tune`` and return its parser."""
    from twip.plants import PLANTS
    from twip.tune_search import WEIGHTS

    tune = commands.add_parser(
        "tune",
        help="search a robot's free weights for the largest push envelope with station "
             "keeping passing, and write them into its [tuning] table",
        description="Search the free weights of ROBOT (multipliers on the tuning derived from "
                    "its scales) on its own station keeping and push envelope, one Dask task "
                    "per evaluation, resumable; write the best into ROBOT's [tuning] table "
                    "and the study's figures into ROBOT-tune/.",
    )
    tune.add_argument("robot", metavar="ROBOT", type=Path,
                      help="robot.toml with a [robot] table (e.g. written by twip import-robot)")
    tune.add_argument("--model", metavar="FILE", type=Path,
                      help="simulate this URDF or MJCF model itself (implies --plant mujoco)")
    tune.add_argument("--plant", metavar="NAME",
                      help=f"plant ({', '.join(sorted(PLANTS))}; default builtin, mujoco with "
                           "--model)")
    tune.add_argument("--budget", metavar="N", type=int, default=24,
                      help="evaluations, the derived default included (default 24); a larger "
                           "budget continues a finished search")
    tune.add_argument("--weights", metavar="LIST",
                      help=f"free weights, NAME or NAME=LOW:HIGH, comma-separated (default all: "
                           f"{', '.join(WEIGHTS)})")
    tune.add_argument("--seed", metavar="N", type=int, default=0,
                      help="seed of the search's Sobol points (default 0)")
    tune.add_argument("--station-seeds", metavar="LIST", default="0",
                      help="seeds of the station-keeping runs, comma-separated; all must pass "
                           "(default 0)")
    tune.add_argument("--duration", metavar="S", type=float,
                      help="simulated time of each station-keeping run in s (default the "
                           "scenario's 20 s)")
    tune.add_argument("--envelope-steps", metavar="N", type=int, default=7,
                      help="bisection steps of the push envelope per direction (default 7: "
                           "3.75 N over 0..480 N)")
    tune.add_argument("--workers", metavar="N", type=int, default=2,
                      help="Dask workers of the LocalCluster (default 2; 0: run in this "
                           "process without Dask)")
    tune.add_argument("--scheduler", metavar="ADDRESS",
                      help="use the Dask scheduler at ADDRESS instead of a LocalCluster")
    tune.add_argument("--out", metavar="FILE", type=Path,
                      help="write the tuned robot into FILE (ROBOT is left unchanged); default: "
                           "update ROBOT's [tuning] table in place")
    tune.add_argument("--restart", action="store_true",
                      help="if the journal is of another search, start a new one (the old is "
                           "kept) instead of refusing")
    tune.add_argument("--no-plots", action="store_true", help="write no figures")
    tune.add_argument("--quiet", action="store_true", help="no progress bar")
    return tune


def _check_robot(path: Path) -> None:
    from twip.config_io import read_toml
    from twip.params import ROBOT_TABLE

    if not path.exists():
        raise ConfigError(f"robot file {str(path)!r} does not exist; expected a robot.toml "
                          "(twip import-robot MODEL --out robot.toml writes one)")
    if ROBOT_TABLE not in read_toml(path):
        raise ConfigError(f"robot file {str(path)!r} has no [{ROBOT_TABLE}] table; expected a "
                          "robot.toml with the robot's parameters (twip import-robot writes one)")


def _plant(args: argparse.Namespace) -> str:
    from twip.plants import PLANTS

    plant = args.plant or ("mujoco" if args.model is not None else "builtin")
    if plant not in PLANTS:
        raise ConfigError(f"--plant {plant!r}: unknown plant; valid choices are: "
                          f"{', '.join(sorted(PLANTS))}")
    if args.model is not None and plant != "mujoco":
        raise ConfigError(f"--model {str(args.model)!r} is simulated by MuJoCo, but --plant is "
                          f"{plant!r}: drop --plant or give --plant mujoco")
    if args.model is not None and not args.model.is_file():
        raise ConfigError(f"--model {str(args.model)!r} does not exist")
    return plant


def _seeds(text: str) -> tuple[int, ...]:
    try:
        seeds = tuple(int(s) for s in text.split(","))
    except ValueError:
        raise ConfigError(f"--station-seeds {text!r}: expected integers >= 0, comma-separated, "
                          "e.g. 0,1,2") from None
    if any(s < 0 for s in seeds):
        raise ConfigError(f"--station-seeds {text!r}: expected integers >= 0")
    return seeds


def _scenario(args: argparse.Namespace, plant: str, out: TextIO) -> Any:
    from twip.cli.robot_options import apply_robot_options
    from twip.scenarios import get_scenario

    options = argparse.Namespace(robot=args.robot, no_push_scaling=False,
                                 model=args.model.resolve() if args.model else None)
    return apply_robot_options(options, get_scenario("station-keeping").replace(plant=plant),
                               out)


def _client(args: argparse.Namespace) -> Any:
    if args.workers < 0:
        raise ConfigError(f"--workers {args.workers}: expected an integer >= 0")
    if args.workers == 0 and args.scheduler is None:
        return None
    from twip.robustness import start_client

    return start_client(args.scheduler, max(args.workers, 1))


def _close(client: Any, own_cluster: bool) -> None:
    if client is None:
        return
    cluster = getattr(client, "cluster", None) if own_cluster else None
    client.close()
    if cluster is not None:
        cluster.close()


def _comments(result: Any, weights: Any) -> dict[str, str]:
    chosen = result.chosen
    notes: dict[str, list[str]] = {}
    for w in weights:
        notes.setdefault(w.field, []).append(f"{w.name} {chosen['multipliers'][w.name]:.3g} x "
                                             "derived")
    return {k: "twip tune: " + ", ".join(v) for k, v in notes.items()}


def _figures(result: Any, weights: Any, folder: Path, title: str) -> list[Path]:
    from twip.plots_tune import plot_envelope_vs_weights, plot_station_map

    names = [(w.name, w.low, w.high) for w in weights]
    paths = [folder / "envelope_vs_weights.png", folder / "station_map.png"]
    plot_envelope_vs_weights(result.records, names, result.chosen,
                             f"{title}: push envelope against each weight", paths[0])
    plot_station_map(result.records, names, result.chosen,
                     f"{title}: station keeping, pass (o) / fail (x)", paths[1])
    return paths


def _report(result: Any, out: TextIO) -> None:
    default, chosen = result.default, result.chosen
    for label, r in (("default", default), ("chosen", chosen)):
        if r is None:
            continue
        e = r["envelope"]
        out.write(f"{label} (#{r['index']}): envelope forward {e['forward']:.1f} N, backward "
                  f"{e['backward']:.1f} N (paper-equivalent, resolution {e['resolution']:.2f} "
                  f"N); station keeping {'passes' if r['passes'] else 'fails'}\n")


def command_tune(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    """Run ``twip tune``: the search, the figures, the tuned robot file."""
    from twip.tune_search import SearchSettings, markdown_summary, parse_weights, run_search
    from twip.tuning_toml import write_tuning_values

    _check_robot(args.robot)
    plant = _plant(args)
    weights = parse_weights(args.weights)
    settings = SearchSettings(station_seeds=_seeds(args.station_seeds),
                              station_duration=args.duration,
                              envelope_steps=args.envelope_steps)
    target = args.out if args.out is not None else args.robot
    if args.out is not None:
        from twip.robot_import.conventions import check_output_path

        check_output_path(args.out)
    folder = target.with_name(f"{target.stem}-tune")
    if not args.no_plots:
        from twip.plots import check_matplotlib

        check_matplotlib()
    scenario = _scenario(args, plant, out)
    client = _client(args)
    bar: Any = None

    def begin(done: int, total: int) -> None:
        nonlocal bar
        from tqdm.auto import tqdm

        out.write(f"tune: {total} evaluations ({done} already in the journal "
                  f"{folder / 'journal.jsonl'}), plant {plant}\n")
        out.flush()
        bar = tqdm(total=total, initial=done, desc="twip tune", unit="eval", file=err,
                   disable=True if args.quiet else None)

    try:
        result = run_search(scenario, weights, folder / "journal.jsonl", budget=args.budget,
                            seed=args.seed, settings=settings, client=client,
                            restart=args.restart, begin=begin,
                            progress=lambda record: bar.update() if bar is not None else None,
                            notice=lambda line: print(f"twip: {line}", file=err))
    finally:
        if bar is not None:
            bar.close()
        _close(client, own_cluster=args.scheduler is None)
    table = markdown_summary(result, weights)
    (folder / "tune.md").write_text(table + "\n")
    (folder / "tune.json").write_text(json.dumps(
        {"robot": str(args.robot), "plant": plant, "weights": [w.name for w in weights],
         "budget": args.budget, "seed": args.seed, "new_evaluations": result.new,
         "default": result.default, "chosen": result.chosen, "values": result.values},
        indent=2) + "\n")
    if not args.no_plots:
        _figures(result, weights, folder, f"{args.robot.stem} ({plant})")
    out.write(table + "\n")
    _report(result, out)
    if result.chosen is None:
        err.write(f"twip: no evaluation passed station keeping; {target} is not changed "
                  f"(results in {folder})\n")
        return EXIT_NO_PASS
    backup = folder / "before-tune.toml"
    if args.out is None and not backup.exists():
        shutil.copy2(args.robot, backup)
    write_tuning_values(args.robot, result.values, target,
                        comments=_comments(result, weights))
    out.write(f"wrote [tuning] {', '.join(sorted(result.values))} into {target}"
              + (f" (the file before: {backup})" if args.out is None else "")
              + f"; results in {folder}\n")
    return 0


__all__ = ["EXIT_NO_PASS", "add_tune_parser", "command_tune"]
