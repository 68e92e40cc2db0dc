"""Optional numba compilation of the controller's per-tick kernels.

The kernels are written in the subset of numpy that numba compiles, so that one source
runs compiled (the default: the per-tick update then costs microseconds) or as plain
numpy (``TWIP_NO_NUMBA=1``, or without numba), which the tests use as the reference.
Compiled code is cached on disk next to the sources, so only the first run compiles.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

#: Whether kernels are compiled in this process.
ENABLED: bool = not os.environ.get("TWIP_NO_NUMBA")


def jit(function: F) -> F:
    """Return ``function`` compiled by numba (cached), or unchanged when disabled."""
    if not ENABLED:
        return function
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is a dependency
        return function
    return numba.njit(cache=True)(function)  # type: ignore[no-any-return]
