"""Check a built wheel: every file of src/twip that git tracks is in it, and nothing else.

Usage: ``python .ci/check_wheel.py dist/twip_mpc-X.Y.Z-py3-none-any.whl``. Exits 1 and
names the files missing from the wheel (a data file needs a pattern in pyproject.toml's
``[tool.setuptools.package-data]``) or present in it without being tracked.
"""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str]) -> int:
    """Compare the wheel's ``twip/`` files with git's ``src/twip/`` files."""
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    tracked = subprocess.run(["git", "ls-files", "src/twip"], cwd=ROOT, check=True,
                             capture_output=True, text=True).stdout.split()
    expected = {name.removeprefix("src/") for name in tracked}
    with zipfile.ZipFile(argv[0]) as wheel:
        shipped = {name for name in wheel.namelist()
                   if name.startswith("twip/") and not name.endswith("/")}
    missing, extra = sorted(expected - shipped), sorted(shipped - expected)
    for name in missing:
        print(f"missing from the wheel: {name}", file=sys.stderr)
    for name in extra:
        print(f"in the wheel but not tracked by git: {name}", file=sys.stderr)
    if missing or extra:
        return 1
    print(f"wheel {Path(argv[0]).name}: all {len(expected)} files of src/twip")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
