"""Exceptions raised by twip.

Every error the package raises on purpose is a [`TwipError`][twip.exceptions.TwipError]. The
subclasses
also derive from the builtin exception that fits, so ``except ValueError`` keeps
working for callers who do not know about twip.
"""

from __future__ import annotations


class TwipError(Exception):
    """Base class of every error raised by twip."""


class ParameterError(TwipError, ValueError):
    """A physical parameter or configuration value is invalid.

    Attributes:
        field: Name of the offending field.
        value: The value that was given.
        expected: What the field accepts, in words.
    """

    def __init__(self, field: str, value: object, expected: str) -> None:
        self.field = field
        self.value = value
        self.expected = expected
        super().__init__(f"{field} = {value!r} is invalid: expected {expected}")

    def __reduce__(self) -> tuple[type, tuple[str, object, str]]:
        # picklable with its three arguments (a Dask worker sends it to the client)
        return (type(self), (self.field, self.value, self.expected))


class ConfigError(TwipError, ValueError):
    """A configuration file or mapping cannot be read or has unknown keys."""


class ShapeError(TwipError, ValueError):
    """An array argument has the wrong shape or holds NaN/inf."""


class SolverError(TwipError, RuntimeError):
    """A QP solver failed, or is not installed (the message names the extra)."""


class ScenarioError(TwipError, ValueError):
    """An unknown scenario, or a scenario definition that cannot be used."""


class TwipWarning(UserWarning):
    """A setting that works but is probably not what was meant (e.g. a very long horizon)."""


class RobotImportError(TwipError, ValueError):
    """A robot model file cannot be imported: an element is missing or unsupported.

    The message names the missing element and the option of
    [`twip.robot_import.import_robot`][twip.robot_import.import_robot] (and of ``twip
    import-robot``) that supplies it.
    """
