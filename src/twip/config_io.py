"""Reading and writing frozen parameter dataclasses as mappings and TOML.

Every configuration record of the package (robot parameters, controller settings,
scenarios) is a frozen dataclass of plain numbers, strings, booleans and tuples.
This module turns such a record into a TOML table and back, and turns unknown or
mistyped keys into a [`ConfigError`][twip.exceptions.ConfigError] that lists the valid keys.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar, TypeVar

from twip.exceptions import ConfigError, ParameterError

T = TypeVar("T")
R = TypeVar("R", bound="ConfigRecord")


def record_to_dict(record: Any) -> dict[str, Any]:
    """Return the fields of a dataclass record as a TOML-friendly dict.

    Tuples become lists and nested dataclasses become nested dicts; ``None`` values
    are left out (TOML has no null).
    """
    out: dict[str, Any] = {}
    for field in dataclasses.fields(record):
        value = getattr(record, field.name)
        if value is None:
            continue
        out[field.name] = _to_plain(value)
    return out


def _to_plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return record_to_dict(value)
    if isinstance(value, (tuple, list)):
        return [_to_plain(v) for v in value]
    if isinstance(value, float) and math.isinf(value):
        return value  # TOML supports inf
    return value


def record_from_dict(cls: type[T], mapping: Mapping[str, Any], *, where: str = "") -> T:
    """Build the dataclass ``cls`` from ``mapping``, rejecting unknown keys.

    Lists are converted to tuples where the field's default is a tuple. Validation of
    values is left to the dataclass itself (its ``__post_init__``).

    Args:
        cls: A dataclass type.
        mapping: Keys are field names.
        where: Name of the table, for error messages (e.g. ``"[robot]"``).

    Raises:
        ConfigError: If a key is not a field of ``cls``.
        ParameterError: If a value is or holds NaN (`check_no_nan`).
    """
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"{where or cls.__name__}: expected a table of keys, got {mapping!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(mapping) - set(fields))
    if unknown:
        raise ConfigError(
            f"{where or cls.__name__}: unknown key(s) {', '.join(unknown)}; "
            f"valid keys are: {', '.join(fields)}"
        )
    missing = [name for name, f in fields.items() if name not in mapping
               and f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ConfigError(
            f"{where or cls.__name__}: missing key(s) {', '.join(missing)}; required keys are: "
            + ", ".join(name for name, f in fields.items() if f.default is dataclasses.MISSING
                        and f.default_factory is dataclasses.MISSING)
        )
    check_no_nan(mapping, where.strip("[]") or cls.__name__)
    kwargs: dict[str, Any] = {}
    for key, value in mapping.items():
        if isinstance(value, list):
            value = tuple(tuple(v) if isinstance(v, list) else v for v in value)
        kwargs[key] = value
    try:
        return cls(**kwargs)
    except TypeError as exc:  # e.g. a required field missing
        raise ConfigError(f"{where or cls.__name__}: {exc}") from exc


def check_no_nan(value: Any, where: str) -> None:
    """Raise ParameterError if ``value`` is NaN or holds one, at any depth of tables and arrays.

    No setting of the package takes NaN (an unset value is a key left out), so a NaN in a
    configuration is a mistake; the message names its dotted key and index.

    Args:
        value: A number, string, table (mapping) or array (list or tuple).
        where: The dotted name of ``value`` in the message, e.g.
            ``"scenario.reference.forward_velocity"``.

    Raises:
        ParameterError: Naming e.g. ``scenario.reference.forward_velocity.values[0]``.
    """
    if isinstance(value, float):
        if math.isnan(value):
            raise ParameterError(where, value, "a number (NaN is never a valid setting)")
    elif isinstance(value, Mapping):
        for key, item in value.items():
            check_no_nan(item, f"{where}.{key}" if where else str(key))
    elif isinstance(value, (list, tuple)):
        for index, item in enumerate(value):
            check_no_nan(item, f"{where}[{index}]")


def check_tables(mapping: Any, where: str, what: str) -> dict[str, dict[str, Any]]:
    """Return a table of tables (settings per name) as dicts, or raise ConfigError.

    Args:
        mapping: E.g. a scenario's ``plant_settings``: ``{"mujoco": {"timestep": 0.001}}``.
        where: Its name in the message, e.g. ``"scenario.plant_settings"``.
        what: What each inner table holds, e.g. ``"the plant's settings"``.

    Raises:
        ConfigError: If ``mapping`` or one of its values is not a table; the message
            names the key, the value and the table to write instead.
    """
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"{where} = {mapping!r}: expected a table of {what} per name, "
                          f"e.g. [{where}.NAME]")
    out: dict[str, dict[str, Any]] = {}
    for key, value in mapping.items():
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}.{key} = {value!r}: expected a table of {what}, "
                              f"e.g. [{where}.{key}] with one key = value per setting")
        out[str(key)] = dict(value)
    return out


#: The file ``read_toml`` reads when given a folder (a run's output folder).
RUN_CONFIG_FILE: str = "config.toml"


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning I/O and syntax errors into `ConfigError`.

    A folder holding ``config.toml`` (a run's output folder) reads that file.

    Raises:
        ConfigError: If the file cannot be read or is not valid TOML.
        ParameterError: If a value is NaN (the message names its dotted key).
    """
    path = Path(path)
    if path.is_dir():
        if not (path / RUN_CONFIG_FILE).is_file():
            raise ConfigError(
                f"config file {str(path)!r} is a folder without a {RUN_CONFIG_FILE}; expected "
                f"a TOML file or a run's folder (which holds {RUN_CONFIG_FILE})"
            )
        path = path / RUN_CONFIG_FILE
    try:
        with path.open("rb") as handle:
            document = tomllib.load(handle)
    except FileNotFoundError as exc:
        raise ConfigError(f"config file {str(path)!r} does not exist") from exc
    except (PermissionError, IsADirectoryError, UnicodeDecodeError) as exc:
        raise ConfigError(f"config file {str(path)!r} cannot be read: {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {str(path)!r} is not valid TOML: {exc}") from exc
    check_no_nan(document, "")
    return document


def write_toml(path: str | Path, document: Mapping[str, Any]) -> None:
    """Write a mapping of tables to a TOML file."""
    import tomli_w

    Path(path).write_text(tomli_w.dumps(dict(document)))


class ConfigRecord:
    """Mixin of the frozen settings dataclasses: copy with changes, and dict/TOML tables.

    Subclasses set [`TABLE`][twip.config_io.ConfigRecord], the name of their table in a
    configuration file (used
    in error messages).
    """

    TABLE: ClassVar[str] = ""

    def replace(self: R, **changes: Any) -> R:
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]

    def to_dict(self) -> dict[str, Any]:
        """Return the fields as a TOML-friendly dict (``None`` left out)."""
        return record_to_dict(self)

    @classmethod
    def from_dict(cls: type[R], mapping: Mapping[str, Any]) -> R:
        """Build the record from a mapping; missing keys take the defaults.

        Raises:
            ConfigError: On an unknown key.
            ParameterError: On an invalid value.
        """
        return record_from_dict(cls, mapping, where=f"[{cls.TABLE}]" if cls.TABLE else "")
