"""The journal of ``twip tune``: every finished evaluation, one JSON line, so a rerun continues.

The first line is the header: the format's name and version and the *search space*
([`search_space`][twip.tune_search.search_space]: the robot, the fixed tuning, the plant and
its model file's SHA-256, the weights and their bounds, the seed, how an evaluation
runs). Each further line is one evaluation's record
([`evaluate`][twip.tune_search.evaluate]), appended and flushed as it finishes; a
line cut off by an interrupted run is skipped (and the next record starts on a line of
its own). Opening a journal whose header holds another search space is refused, naming
what differs; with ``restart`` the old journal is renamed aside (its name printed) and
a new one started.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from twip.exceptions import ConfigError

#: The header's ``journal`` value.
JOURNAL_FORMAT: str = "twip-tune-journal"
#: The header's ``version``.
JOURNAL_VERSION: int = 1


def file_digest(path: str | Path) -> str | None:
    """Return the SHA-256 of a file's bytes in hex, or None if it cannot be read."""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def _plain(value: Any) -> Any:
    """``value`` as JSON gives it back (tuples as lists), for comparing search spaces."""
    return json.loads(json.dumps(value, sort_keys=True))


def _lines(path: Path) -> list[dict[str, Any]]:
    out = []
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            item = json.loads(line)
        except json.JSONDecodeError:  # cut off by an interrupted run
            continue
        if isinstance(item, dict):
            out.append(item)
    return out


class Journal:
    """A search's journal file (use [`open`][twip.tune_journal.Journal.open]).

    Args:
        path: The JSON-lines file.
        space: The search space of its header.
    """

    def __init__(self, path: Path, space: Mapping[str, Any]) -> None:
        self.path = path
        self.space = _plain(dict(space))

    @classmethod
    def open(cls, path: str | Path, space: Mapping[str, Any], *, restart: bool = False,
             notice: Callable[[str], None] | None = None) -> Journal:
        """Open (or create) the journal of the search ``space`` at ``path``.

        Raises:
            ConfigError: If ``path`` holds a journal of another search space (the message
                names the differing keys) and ``restart`` is False, or a file that is not
                a journal.
        """
        path = Path(path)
        journal = cls(path, space)
        lines = _lines(path) if path.is_file() else []
        if path.exists() and not path.is_file():
            raise ConfigError(f"journal {str(path)!r} is not a file")
        if lines:
            header = lines[0]
            if header.get("journal") != JOURNAL_FORMAT:
                raise ConfigError(f"{path}: not a twip tune journal (its first line has no "
                                  f'"journal": "{JOURNAL_FORMAT}"); move it away')
            old = header.get("space", {})
            if header.get("version") == JOURNAL_VERSION and old == journal.space:
                return journal
            keys = sorted(k for k in set(old) | set(journal.space)
                          if old.get(k) != journal.space.get(k)) or ["version"]
            if not restart:
                raise ConfigError(
                    f"{path} is the journal of another search (it differs in: "
                    f"{', '.join(keys)}); rerun with the options it was made with to continue "
                    "it, or add --restart to start a new journal (the old one is kept)")
            aside = path.with_name(f"{path.stem}.{time.strftime('%Y%m%d-%H%M%S')}{path.suffix}")
            path.rename(aside)
            if notice is not None:
                notice(f"the search changed ({', '.join(keys)}): a new journal {path} is started; "
                       f"the old one is kept as {aside}")
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w") as handle:
            handle.write(json.dumps({"journal": JOURNAL_FORMAT, "version": JOURNAL_VERSION,
                                     "space": journal.space}) + "\n")
        return journal

    def records(self) -> dict[int, dict[str, Any]]:
        """Return the finished evaluations by index (the first record of an index wins)."""
        out: dict[int, dict[str, Any]] = {}
        for item in _lines(self.path)[1:]:
            if "index" in item:
                out.setdefault(int(item["index"]), item)
        return out

    def append(self, record: Mapping[str, Any]) -> None:
        """Append ``record`` as one line and flush it to the file."""
        text = self.path.read_bytes() if self.path.exists() else b""
        with self.path.open("a") as handle:
            if text and not text.endswith(b"\n"):  # a line cut off by an interrupted run
                handle.write("\n")
            handle.write(json.dumps(dict(record)) + "\n")
            handle.flush()


__all__ = ["JOURNAL_FORMAT", "JOURNAL_VERSION", "Journal", "file_digest"]
