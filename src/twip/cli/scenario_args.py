"""The scenario a command runs: SCENARIO or ``--config``, the overrides, the checks before it."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, TextIO

from twip.exceptions import ConfigError
from twip.scenarios import SCENARIOS, Scenario, get_scenario

#: QP solvers ``--solver`` accepts when ``twip.solvers`` (SOLVERS) cannot be imported.
QP_SOLVERS: tuple[str, ...] = ("daqp", "osqp", "piqp", "clarabel", "quadprog")

#: Longest simulated duration ``twip run`` accepts in [s]: the log holds one row per
#: control tick in memory (about 0.3 kB a row: 360 000 rows, about 100 MB, at 100 Hz).
MAX_DURATION: float = 3600.0



def solver_names() -> tuple[str, ...]:
    """Return the solver names the MPC accepts: those of ``twip.solvers.SOLVERS``."""
    try:
        from twip.solvers import SOLVERS
    except ImportError:
        return QP_SOLVERS
    return tuple(SOLVERS) or QP_SOLVERS


def solver_families() -> tuple[str, ...]:
    """Return the prefixes of the solver families (``"qpsolvers"`` for ``qpsolvers:NAME``)."""
    try:
        from twip.solvers import SOLVER_FAMILIES
    except ImportError:
        return ()
    return tuple(SOLVER_FAMILIES)


def solver_choices() -> str:
    """Return the ``--solver`` choices as text: the names, then ``PREFIX:NAME`` per family."""
    return ", ".join([*solver_names(), *(f"{prefix}:NAME" for prefix in solver_families())])


def is_solver_name(name: str) -> bool:
    """Whether ``name`` is a registered solver or ``PREFIX:NAME`` of a family.

    The NAME of a family's solver is checked when the controller is built (before the run).
    """
    prefix, colon, rest = name.partition(":")
    return name in solver_names() or bool(colon and rest and prefix in solver_families())


def add_scenario_arguments(parser: argparse.ArgumentParser, out_help: str) -> None:
    """Add SCENARIO, ``--out DIR`` (helped by ``out_help``) and ``--config FILE`` to a parser."""
    parser.add_argument(
        "scenario", nargs="?", metavar="SCENARIO",
        help=f"scenario name ({', '.join(SCENARIOS)}); omit with --config",
    )
    parser.add_argument("--out", metavar="DIR", type=Path, help=out_help)
    parser.add_argument("--config", metavar="FILE", type=Path,
                        help="scenario TOML file, e.g. a previous run's config.toml")


def resolve_scenario(args: argparse.Namespace) -> Scenario:
    """Return the scenario named or loaded by ``args``, with the overrides applied.

    Raises:
        TwipError: On an unknown scenario, controller or solver, or a bad config file.
    """
    if args.config is not None and args.scenario is not None:
        raise ConfigError(
            f"give either SCENARIO ({args.scenario!r}) or --config ({str(args.config)!r}), not both"
        )
    if args.config is not None:
        scenario = Scenario.from_toml(args.config)
        note_inherited(args.config, sys.stderr)
    elif args.scenario is not None:
        scenario = get_scenario(args.scenario)
    else:
        raise ConfigError(
            f"give a SCENARIO ({', '.join(SCENARIOS)}) or --config FILE"
        )
    if args.solver is not None and not is_solver_name(args.solver):
        raise ConfigError(f"unknown solver {args.solver!r}; valid choices are: {solver_choices()}")
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration {args.duration}: expected a duration > 0 s")
    if args.seed is not None and args.seed < 0:
        raise ConfigError(f"--seed {args.seed}: expected an integer >= 0")
    return scenario.with_overrides(
        controller=args.controller, seed=args.seed, duration=args.duration, solver=args.solver,
        plant=getattr(args, "plant", None),
    )


def note_inherited(path: Path, err: TextIO) -> None:
    """Say which keys a partial scenario file takes from the built-in scenario it names."""
    from twip.config_io import read_toml
    from twip.scenarios import SCENARIO_TABLE, inherited_keys

    table = read_toml(path).get(SCENARIO_TABLE)
    keys = inherited_keys(table)
    if keys and isinstance(table, dict):
        err.write(f"twip: {path}: keys not in the file are those of the built-in scenario "
                  f"{table['name']!r}: {', '.join(keys)}\n")


def check_run_length(scenario: Scenario, control_period: float) -> None:
    """Refuse runs longer than MAX_DURATION or shorter than one control tick.

    Args:
        scenario: The scenario (its ``duration`` in [s]).
        control_period: The controller's period in [s].

    Raises:
        ConfigError: Naming the duration, the bound and the fix.
    """
    if scenario.duration > MAX_DURATION:
        raise ConfigError(
            f"duration {scenario.duration:g} s exceeds the longest run, {MAX_DURATION:g} s "
            f"(the log holds every tick in memory: {scenario.duration / control_period:.3g} "
            "rows); run shorter pieces"
        )
    if scenario.duration < control_period:
        raise ConfigError(
            f"duration {scenario.duration:g} s is shorter than one control tick "
            f"(control_period = {control_period:g} s): the run would have no tick; give "
            f"--duration >= {control_period:g} or a shorter control_period"
        )


def build_scenario_plant(scenario: Scenario) -> Any:
    """Return the scenario's plant; a missing optional package becomes a ConfigError."""
    try:
        return scenario.build_plant()
    except ImportError as exc:
        raise ConfigError(f"plant {scenario.plant!r} is unavailable: {exc}") from exc
