"""Writing values into a robot.toml's ``[tuning]`` table, every other line kept as it was.

[`read_tuning_overrides`][twip.tuning.read_tuning_overrides] reads the table;
[`write_tuning_values`][twip.tuning_toml.write_tuning_values] changes it in the text
itself (no TOML library rewrites the file, so comments, order and layout stay): a key
already in the table has its value replaced (a value over several lines, an array,
included), a new key is added at the end of the table, and a file without the table
gets one at its end. The new text is checked before anything is written (read back,
it must equal the old document with the new values in ``[tuning]``) and replaces the
target atomically (a temporary file renamed over it), so the file is never lost or
left half-written.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from twip.config_io import read_toml
from twip.exceptions import ConfigError
from twip.tuning import TUNING_TABLE, check_tuning_keys

_HEADER = re.compile(r"^\s*\[\s*([A-Za-z0-9_.\-\"' ]+?)\s*\]\s*(#.*)?$")
_ARRAY_OF_TABLES = re.compile(r"^\s*\[\[")


def format_value(value: Any) -> str:
    """Return ``value`` (a number, an integer, or a list of numbers) as TOML.

    A number is finite, or +inf (TOML's ``inf``: ``feedback_lean_limit``'s "no bound").
    """
    if isinstance(value, bool):
        raise ConfigError(f"tuning value {value!r}: expected a number")
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if value == math.inf:
            return "inf"
        if not math.isfinite(value):
            raise ConfigError(f"tuning value {value!r}: expected a finite number or inf")
        return repr(value)
    if isinstance(value, Sequence) and not isinstance(value, str):
        return "[" + ", ".join(format_value(float(v)) for v in value) + "]"
    raise ConfigError(f"tuning value {value!r}: expected a number or a list of numbers")


def _table_span(lines: list[str]) -> tuple[int, int] | None:
    """(header line, end) of the ``[tuning]`` table in ``lines``, or None."""
    start = None
    for i, line in enumerate(lines):
        header = _HEADER.match(line)
        is_header = header is not None or _ARRAY_OF_TABLES.match(line) is not None
        if start is not None and is_header:
            return start, i
        if header is not None and header.group(1).strip() == TUNING_TABLE:
            start = i
    return None if start is None else (start, len(lines))


def _value_end(lines: list[str], i: int) -> int:
    """Index after the last line of the value that starts on line ``i`` (an array's ``]``)."""
    depth = 0
    for k in range(i, len(lines)):
        code = lines[k].split("#", 1)[0]
        if k == i:
            code = code.split("=", 1)[1]
        depth += code.count("[") - code.count("]")
        if depth <= 0:
            return k + 1
    return len(lines)


def updated_text(text: str, values: Mapping[str, Any],
                 comments: Mapping[str, str] | None = None) -> str:
    """Return ``text`` with ``values`` written into its ``[tuning]`` table.

    Args:
        text: The robot.toml's text.
        values: Tuning values by [`Tuning`][twip.tuning.Tuning] field name (SI).
        comments: A comment per key, written after its value.

    Raises:
        ConfigError: If the file holds its tuning in another form than a ``[tuning]``
            table (an inline table or dotted keys).
    """
    comments = comments or {}
    lines = text.splitlines()
    span = _table_span(lines)

    def line_of(key: str) -> str:
        note = f"  # {comments[key]}" if key in comments else ""
        return f"{key} = {format_value(values[key])}{note}"

    if span is None:
        document = read_toml_text(text)
        if TUNING_TABLE in document:
            raise ConfigError(f"the file's tuning is not a [{TUNING_TABLE}] table (an inline "
                              f"table or dotted keys): write it as a [{TUNING_TABLE}] table, "
                              "or pass --out NEW.toml")
        while lines and not lines[-1].strip():
            lines.pop()
        block = ([""] if lines else []) + [f"[{TUNING_TABLE}]", *map(line_of, values)]
        return "\n".join(lines + block) + "\n"
    start, end = span
    table = lines[start + 1:end]
    missing = list(values)
    i = 0
    while i < len(table):
        match = re.match(r"^\s*([A-Za-z0-9_\-]+)\s*=", table[i])
        if match and match.group(1) in values:
            key = match.group(1)
            stop = _value_end(table, i)
            table[i:stop] = [line_of(key)]
            if key in missing:
                missing.remove(key)
        i += 1
    last = len(table)
    while last > 0 and not table[last - 1].strip():
        last -= 1
    table[last:last] = [line_of(k) for k in missing]
    return "\n".join(lines[:start + 1] + table + lines[end:]) + "\n"


def read_toml_text(text: str) -> dict[str, Any]:
    """Return the document of a TOML text (as [`read_toml`][twip.config_io.read_toml])."""
    import tomllib

    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}") from exc


def write_tuning_values(source: str | Path, values: Mapping[str, Any],
                        destination: str | Path | None = None, *,
                        comments: Mapping[str, str] | None = None) -> Path:
    """Write ``values`` into the ``[tuning]`` table of ``source`` (at ``destination``).

    Args:
        source: The robot.toml to start from.
        values: Tuning values by field name (SI, as [`Tuning`][twip.tuning.Tuning]).
        destination: Where to write (default: ``source`` itself, replaced atomically).
        comments: A comment per key.

    Returns:
        The written path.

    Raises:
        ConfigError: On an unknown key, a file that cannot be read or written, or a new
            text that would not read back to the old document with the new values.
    """
    check_tuning_keys(values)
    source = Path(source)
    target = Path(destination) if destination is not None else source
    try:
        text = source.read_text()
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read: {exc.strerror}") from exc
    new = updated_text(text, values, comments)
    expected = read_toml(source)
    table = dict(expected.get(TUNING_TABLE, {}))
    table.update({k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in values.items()})
    expected[TUNING_TABLE] = table
    if read_toml_text(new) != expected:
        raise ConfigError(f"{source}: the [{TUNING_TABLE}] table could not be updated in place "
                          "without changing the rest of the file; pass --out NEW.toml")
    try:
        handle, temporary = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.",
                                             suffix=".tmp")
        with os.fdopen(handle, "w") as stream:
            stream.write(new)
        if target.exists():
            os.chmod(temporary, target.stat().st_mode & 0o777)
        os.replace(temporary, target)
    except OSError as exc:
        raise ConfigError(f"{target}: cannot write: {exc.strerror}") from exc
    return target


__all__ = ["format_value", "read_toml_text", "updated_text", "write_tuning_values"]
