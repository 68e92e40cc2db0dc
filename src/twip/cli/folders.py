"""Output folders: a new one per run, or a checked ``--out``, claimed before the simulation."""

from __future__ import annotations

import os
import time
from pathlib import Path

from twip.exceptions import ConfigError
from twip.scenarios import Scenario


def default_out_dir(scenario: Scenario, prefix: str = "") -> Path:
    """Create and return the default output folder ``runs/<prefix><scenario>-<timestamp>/``."""
    return unique_run_dir(Path("runs"), f"{prefix}{scenario.name}")


def unique_run_dir(parent: Path, name: str, stamp: str | None = None) -> Path:
    """Create and return a new folder ``parent/name-<timestamp>[-n]``.

    Creating the folder claims it (``mkdir`` fails if it exists), so two runs started
    in the same second, even by two processes, get two folders: ``-2``, ``-3``, ... are
    appended as needed.

    Args:
        parent: Folder to create it in (created if missing).
        name: Stem, e.g. the scenario's name.
        stamp: Time stamp; default the local time as ``YYYYmmdd-HHMMSS``.

    Raises:
        ConfigError: If ``parent`` cannot be created or written.
    """
    stamp = stamp if stamp is not None else time.strftime("%Y%m%d-%H%M%S")
    check_writable_parent(parent)
    for n in range(1, 10_000):
        folder = parent / (f"{name}-{stamp}" if n == 1 else f"{name}-{stamp}-{n}")
        try:
            folder.mkdir(parents=True)
        except FileExistsError:
            continue
        except OSError as exc:
            raise ConfigError(f"cannot create the output folder {str(folder)!r}: {exc}") from exc
        return folder
    raise ConfigError(f"no free folder name {name}-{stamp}-n in {str(parent)!r}")


def check_writable_parent(path: Path) -> None:
    """Raise ConfigError unless ``path`` is, or can be made, a writable folder."""
    for ancestor in (path, *path.parents):
        if ancestor.exists():
            if not ancestor.is_dir():
                raise ConfigError(
                    f"cannot write under {str(path)!r}: {str(ancestor)!r} is a file, not a folder"
                )
            if not os.access(ancestor, os.W_OK | os.X_OK):
                raise ConfigError(
                    f"cannot write under {str(path)!r}: {str(ancestor)!r} is not writable; "
                    "choose another --out"
                )
            return


def prepare_out_dir(path: Path, *, overwrite: bool = False) -> Path:
    """Check and create the ``--out`` folder BEFORE the simulation; return it.

    Refused: a path that is an existing file, a path under a file, a place that is not
    writable, and an existing non-empty folder (another run's outputs) unless
    ``overwrite``.

    Raises:
        ConfigError: Saying which of these it is and what to do.
    """
    if path.exists() and not path.is_dir():
        raise ConfigError(f"--out {str(path)!r} is an existing file; expected a folder")
    if path.is_dir() and any(path.iterdir()) and not overwrite:
        raise ConfigError(
            f"--out {str(path)!r} is a folder that is not empty (another run's outputs?); "
            "choose a new folder, or add --overwrite"
        )
    check_writable_parent(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {str(path)!r} cannot be created: {exc}") from exc
    if not os.access(path, os.W_OK | os.X_OK):
        raise ConfigError(f"--out {str(path)!r} is not writable; choose another --out")
    return path
