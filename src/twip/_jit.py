"""Optional numba compilation of the controller's per-tick kernels.

The kernels are written in the subset of numpy that numba compiles, so that one source
runs compiled (the default: the per-tick update then costs microseconds) or as plain
numpy (``TWIP_NO_NUMBA=1``, or without numba), which the tests use as the reference.
Compiled code is cached on disk next to the sources, so only the first run compiles.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

import numpy as np

F = TypeVar("F", bound=Callable[..., Any])

#: Whether kernels are compiled in this process.
ENABLED: bool = not os.environ.get("TWIP_NO_NUMBA")


def _drop_stale_cache(package: Path) -> bool:
    """Delete numba's cached kernels of ``package`` if any of its sources changed since.

    numba checks only the source file of the kernel it loads, not the files of the
    kernels it inlined from other modules: change
    [`twip.mpc.horizon.fill_body_reference`][twip.mpc.horizon.fill_body_reference]
    and the cached [`twip.mpc.fused.tick_condensed`][twip.mpc.fused.tick_condensed] would keep
    running the old one.
    So the package's kernel modules (those with an ``@jit``) are hashed together, and a
    changed hash (an edit, an upgrade) clears every ``*.nbi``/``*.nbc`` under the
    package's ``__pycache__`` folders. Returns whether it cleared them; a read-only
    install is left alone.
    """
    import hashlib

    try:
        digest = hashlib.sha256()
        for source in sorted(package.rglob("*.py")):
            text = source.read_bytes()
            if b"@jit" not in text:  # kernels live only in modules that compile some
                continue
            digest.update(str(source.relative_to(package)).encode())
            digest.update(text)
        stamp = package / "__pycache__" / "numba-sources.sha256"
        if stamp.exists() and stamp.read_text() == digest.hexdigest():
            return False
        for cached in [*package.rglob("__pycache__/*.nbi"), *package.rglob("__pycache__/*.nbc")]:
            cached.unlink(missing_ok=True)
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(digest.hexdigest())
        return True
    except OSError:  # a read-only install: numba's own checks are all there is
        return False


if ENABLED:
    _drop_stale_cache(Path(__file__).resolve().parent)

#: Rough cost of compiling all kernels on a cold cache, in [s] (measured on a shared
#: 2-core machine: 35–60 s; a quiet core takes about half).
COMPILE_SECONDS: str = "30-60"
_announced: set[int] = set()


def jit(function: F) -> F:
    """Return ``function`` compiled by numba (cached), or unchanged when disabled."""
    if not ENABLED:
        return function
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is a dependency
        return function
    return cast(F, numba.njit(cache=True)(function))


def _is_cached(dispatcher: Any) -> bool:
    """Whether numba's on-disk cache holds a valid (current-source) entry for a kernel."""
    try:
        cache_file = dispatcher._cache._cache_file
        if not os.path.exists(cache_file._index_path):
            return False
        return bool(cache_file._load_index())  # {} when the source changed since
    except Exception:  # numba internals: when in doubt, say nothing
        return True


#: Whether this process has printed the full compilation notice already.
_explained: bool = False


def announce_compilation(*kernels: Any) -> bool:
    """Print one line to stderr before a cold-cache compilation; return whether it did.

    Called, with the top-level kernels it will run, when a controller or plant is
    built, so that the first run of a fresh install says what it waits for instead of
    staying silent (the kernels they call are compiled and cached with them). Each
    kernel is announced at most once per process, and nothing is printed once the
    cache is warm.

    Args:
        kernels: The kernels (as returned by `jit`) about to run.
    """
    if not ENABLED:
        return False
    cold = [k for k in kernels if id(k) not in _announced and hasattr(k, "py_func")
            and not _is_cached(k)]
    _announced.update(id(k) for k in kernels)
    if not cold:
        return False
    names = ", ".join(k.py_func.__name__ for k in cold)
    global _explained
    if _explained:  # the first line said why and how long; later ones only name the kernels
        print(f"twip: compiling {names} once too", file=sys.stderr, flush=True)
    else:
        print(f"twip: compiling {names} once with numba (about {COMPILE_SECONDS} s in all on "
              "a busy 2-core machine); later runs load them from the cache", file=sys.stderr,
              flush=True)
        _explained = True
    return True


def _matmul_loops(A, B):
    """Matrix product by plain loops: compiled, far cheaper than a BLAS call on tiny arrays."""
    n, k = A.shape
    m = B.shape[1]
    out = np.zeros((n, m))
    for i in range(n):
        for p in range(k):
            a = A[i, p]
            if a != 0.0:
                for j in range(m):
                    out[i, j] += a * B[p, j]
    return out


def _matvec_loops(A, x):
    """Matrix-vector product by plain loops (see `_matmul_loops`)."""
    n, k = A.shape
    out = np.zeros(n)
    for i in range(n):
        total = 0.0
        for p in range(k):
            total += A[i, p] * x[p]
        out[i] = total
    return out


#: Small dense products inside kernels: loops when compiled, numpy otherwise.
matmul: Callable[..., Any] = jit(_matmul_loops) if ENABLED else np.dot
matvec: Callable[..., Any] = jit(_matvec_loops) if ENABLED else np.dot


def _solve_loops(A, B):
    """Solve A X = B by Gaussian elimination with partial pivoting (A small and square).

    Returns a NaN-filled X when A is singular to working precision.
    """
    n = A.shape[0]
    m = B.shape[1]
    M = A.copy()
    X = B.copy()
    scale = 0.0
    for i in range(n):
        for j in range(n):
            scale = max(scale, abs(M[i, j]))
    for col in range(n):
        pivot = col
        for row in range(col + 1, n):
            if abs(M[row, col]) > abs(M[pivot, col]):
                pivot = row
        if abs(M[pivot, col]) <= 1e-14 * scale:
            X[:, :] = np.nan
            return X
        if pivot != col:
            for j in range(n):
                M[col, j], M[pivot, j] = M[pivot, j], M[col, j]
            for j in range(m):
                X[col, j], X[pivot, j] = X[pivot, j], X[col, j]
        for row in range(col + 1, n):
            factor = M[row, col] / M[col, col]
            if factor != 0.0:
                for j in range(col, n):
                    M[row, j] -= factor * M[col, j]
                for j in range(m):
                    X[row, j] -= factor * X[col, j]
    for col in range(n - 1, -1, -1):
        for j in range(m):
            total = X[col, j]
            for k in range(col + 1, n):
                total -= M[col, k] * X[k, j]
            X[col, j] = total / M[col, col]
    return X


def _solve_numpy(A, B):
    try:
        return np.linalg.solve(A, B)
    except np.linalg.LinAlgError:
        return np.full(B.shape, np.nan)


#: Small dense linear solves inside kernels (NaN result when singular).
solve: Callable[..., Any] = jit(_solve_loops) if ENABLED else _solve_numpy
