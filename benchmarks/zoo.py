"""The robot zoo: every generated and public robot through station keeping in MuJoCo.

Usage::

    python benchmarks/zoo.py [--count 24] [--seed 0] [--duration S] [--out DIR]
                             [--workers N] [--no-envelope] [--no-paper] [--only NAME ...]
                             [MODEL ...]

Each robot is imported with every default and runs the ``station-keeping`` scenario on
the MuJoCo plant of its own model file (see ``twip.zoo_bench``; the paper's robot,
``paper``, on twip's own MuJoCo model of it); the table says which stand, and each
robot's push envelope (plain and default design, and the robot's own balancer where
there is one: ``twip.zoo_envelope``). Public models come from installed
packages (``pip install "twip-mpc[zoo]"``); further URDF/MJCF files can be named on the
command line. Prints the table and writes
``zoo.json`` and ``zoo.md`` to ``--out`` (default ``runs/bench/zoo``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from twip.zoo import FAMILY_SIZE
from twip.zoo_bench import command_bench_zoo

#: The example robots of examples/robots/ and their import options (the MJCF has no
#: speed limit).
EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "robots"
EXAMPLE_MODELS = ((EXAMPLES / "balance-bot.xml", {"max_motor_speed": 80.0}),
                  (EXAMPLES / "wheeled-biped.urdf", {}))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="*", type=Path,
                        help="further URDF/MJCF files (FILE or FILE:max_motor_speed=80,...)")
    parser.add_argument("--count", type=int, default=FAMILY_SIZE, help="generated robots")
    parser.add_argument("--seed", type=int, default=0, help="seed of the generated family")
    parser.add_argument("--duration", type=float, default=None, help="simulated time [s]")
    parser.add_argument("--only", nargs="*", default=(), help="run only these robots")
    parser.add_argument("--out", type=Path, default=None, help="output directory")
    parser.add_argument("--workers", type=int, default=1, help="processes (robots in parallel)")
    parser.add_argument("--no-envelope", dest="envelope", action="store_false",
                        help="skip the push envelopes (station keeping only)")
    parser.add_argument("--no-paper", dest="paper", action="store_false",
                        help="leave out the paper's robot (on twip's own MuJoCo model)")
    args = parser.parse_args(argv)
    given = []
    for model in args.models:  # FILE or FILE:option=value,... (numbers)
        path, _, options = str(model).partition(":")
        pairs = (item.split("=", 1) for item in options.split(",") if item)
        given.append((Path(path), {key: float(value) for key, value in pairs}))
    args.models = [*(m for m in EXAMPLE_MODELS if m[0].is_file()), *given]
    return command_bench_zoo(args)


if __name__ == "__main__":
    sys.exit(main())
