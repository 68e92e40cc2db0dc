"""Optional numba compilation of the per-tick kernels (controller and plants).

The kernels are written in the subset of numpy that numba compiles, so that one source
runs compiled (the default: the per-tick update then costs microseconds) or as plain
numpy (``TWIP_NO_NUMBA=1``, or without numba), which the tests use as the reference.

Each kernel is compiled on its first call (so a run compiles only what it uses) and
cached on disk in a per-user folder keyed by the versions it was compiled for:
``~/.cache/twip/numba/twip-<version>-numba-<version>-numpy-<version>-py<X.Y>-<sources>``
(``$XDG_CACHE_HOME/twip`` or ``$TWIP_CACHE_DIR`` in place of ``~/.cache/twip``;
``<sources>`` is a hash of the package's kernel modules, so that an edit or an upgrade
compiles afresh and two installs never share stale code). The cache survives
reinstalls of the same versions and is shared by every environment of the user. With
``NUMBA_CACHE_DIR`` set, numba's own folder is used instead (and the caches next to
the sources when neither is writable).
"""

from __future__ import annotations

import hashlib
import os
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar, cast

import numpy as np

F = TypeVar("F", bound=Callable[..., Any])

#: Whether kernels are compiled in this process.
ENABLED: bool = not os.environ.get("TWIP_NO_NUMBA")
#: Rough cost of compiling the kernels of a run on a cold cache, in [s] of one core
#: (measured: 46 s of CPU for station keeping with the DMD-MPC; wall time is longer on
#: a busy machine).
COMPILE_SECONDS: str = "45-60"


def _kernel_sources_digest(package: Path) -> str:
    """Return the SHA-256 of the package's kernel modules (those with an ``@jit``), in hex.

    numba checks only the source file of the kernel it loads, not the files of the
    kernels it inlined from other modules: change ``twip.mpc.horizon.fill_body_reference``
    and a cached ``twip.mpc.fused.tick_condensed`` would keep running the old one. So
    the cache is keyed (or dropped) by this digest of all of them together.
    """
    digest = hashlib.sha256()
    for source in sorted(package.rglob("*.py")):
        text = source.read_bytes()
        if b"@jit" not in text:  # kernels live only in modules that compile some
            continue
        digest.update(str(source.relative_to(package)).encode())
        digest.update(text)
    return digest.hexdigest()


def _drop_stale_cache(package: Path) -> bool:
    """Delete numba's cached kernels of ``package`` if any of its sources changed since.

    For caches next to the sources (when the per-user cache is not in use): a changed
    `_kernel_sources_digest` (an edit, an upgrade) clears every ``*.nbi``/``*.nbc``
    under the package's ``__pycache__`` folders. Returns whether it cleared them; a
    read-only install is left alone.
    """
    try:
        digest = _kernel_sources_digest(package)
        stamp = package / "__pycache__" / "numba-sources.sha256"
        if stamp.exists() and stamp.read_text() == digest:
            return False
        for cached in [*package.rglob("__pycache__/*.nbi"), *package.rglob("__pycache__/*.nbc")]:
            cached.unlink(missing_ok=True)
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(digest)
        return True
    except OSError:  # a read-only install: numba's own checks are all there is
        return False


def user_cache_root() -> Path:
    """Return the per-user folder of twip's caches.

    ``$TWIP_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/twip``, else ``~/.cache/twip``.
    """
    explicit = os.environ.get("TWIP_CACHE_DIR")
    if explicit:
        return Path(explicit).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "twip"


def cache_key(package: Path) -> str:
    """Return the name of the cache folder of ``package``'s kernels: the versions and sources.

    ``twip-<version>-numba-<version>-numpy-<version>-py<X.Y>-<first 12 hex digits of
    the kernel sources' digest>``.
    """
    import numba

    match = re.search(r'^__version__ = "([^"]+)"', (package / "__init__.py").read_text(),
                      re.MULTILINE)
    version = match.group(1) if match else "unknown"
    python = f"{sys.version_info.major}.{sys.version_info.minor}"
    return (f"twip-{version}-numba-{numba.__version__}-numpy-{np.__version__}-py{python}-"
            f"{_kernel_sources_digest(package)[:12]}")


#: Days a cache folder (of other versions or sources) is kept after its last use.
CACHE_KEEP_DAYS: float = 30.0


def _prune_caches(root: Path, keep: Path) -> None:
    """Delete the folders under ``root`` but ``keep`` not used for `CACHE_KEEP_DAYS`."""
    import shutil
    import time

    limit = time.time() - CACHE_KEEP_DAYS * 86400.0
    for folder in root.iterdir():
        if folder != keep and folder.is_dir() and folder.stat().st_mtime < limit:
            shutil.rmtree(folder, ignore_errors=True)


def _install_user_cache(package: Path) -> Path | None:
    """Make numba cache ``package``'s kernels in the per-user folder; return it, or None.

    None (numba's own locators then apply) when ``NUMBA_CACHE_DIR`` is set or the folder
    cannot be written. Must run before the first ``@jit``: numba picks a kernel's cache
    folder when the kernel is decorated.
    """
    try:
        from numba.core import caching, config
    except ImportError:  # pragma: no cover - numba is a dependency
        return None
    if getattr(config, "CACHE_DIR", ""):
        return None
    try:
        root = user_cache_root() / "numba"
        folder = root / cache_key(package)
        new = not folder.exists()
        folder.mkdir(parents=True, exist_ok=True)
        os.utime(folder)  # its last use, for the pruning
        if new:
            _prune_caches(root, folder)
    except OSError:
        return None

    class TwipCacheLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
        """numba's cache locator for twip's kernels: ``folder``, then the module's path."""

        def __init__(self, py_func: Any, py_file: str) -> None:
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            relative = Path(py_file).resolve().relative_to(package)
            self._cache_path = str(folder.joinpath(*relative.parent.parts))

        def get_cache_path(self) -> str:
            return self._cache_path

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> Any:
            try:
                Path(py_file).resolve().relative_to(package)
            except ValueError:  # not one of twip's kernels
                return None
            return super().from_function(py_func, py_file)

    caching.CacheImpl._locator_classes.insert(0, TwipCacheLocator)
    return folder


#: Name of the file that marks a cache folder as warm (the first run's kernels are in it).
WARM_STAMP: str = "warm"
#: numba's index files of the top-level kernels of a default run (the built-in plant's
#: step, the DMD-MPC tick), relative to the cache folder: a folder holding them all is
#: warm too (filled by the library or the tests rather than by `twip._warmup.warm_cache`).
DEFAULT_RUN_KERNELS: tuple[str, ...] = ("logged_step.logged_step-*.nbi",
                                        "mpc/fused.tick_condensed-*.nbi")


def _is_warm(folder: Path) -> bool:
    """Whether ``folder`` holds the first run's kernels: the stamp, or their index files."""
    return (folder / WARM_STAMP).exists() or all(
        any(folder.glob(pattern)) for pattern in DEFAULT_RUN_KERNELS)


def _is_cli_run(argv: Sequence[str]) -> bool:
    """Whether ``argv`` (the interpreter's, ``sys.orig_argv``) is ``twip run ...``.

    The console script ``twip run`` (as typed, or as its shebang runs it:
    ``[python, /path/bin/twip, run, ...]``) or ``python -m twip run``; a library import,
    the tests and the other commands (``twip bench`` times the compiled kernels) are not.
    """
    args = list(argv)
    # the console script: ``twip run`` as the shell saw it, or as the interpreter saw it
    # (``sys.orig_argv`` of a script run by its shebang: [python, /path/bin/twip, run])
    for i in (0, 1):
        if len(args) > i + 1 and Path(args[i]).name in ("twip", "twip.exe", "twip-script.py"):
            return args[i + 1] == "run"
    for i in range(len(args) - 2):
        if args[i] == "-m" and args[i + 1] == "twip":
            return args[i + 2] == "run"
    return False


def _compile_in_background(folder: Path) -> bool:
    """Start `twip._warmup.warm_cache` in a detached low-priority process; say if it started.

    At most one at a time (a lock file in ``folder``; its output goes to
    ``folder / "compile.log"``).
    """
    import subprocess

    lock = folder / "compiling"
    try:
        with lock.open("x") as handle:  # fails if another worker holds it
            handle.write(f"{os.getpid()}\n")
    except FileExistsError:
        import time

        if time.time() - lock.stat().st_mtime < 3600.0:  # a worker is (likely) at it
            return False
        lock.unlink(missing_ok=True)  # a dead worker's: take over
        return _compile_in_background(folder)
    except OSError:
        return False
    code = ("import os, pathlib\n"
            "try:\n    os.nice(10)\nexcept OSError:\n    pass\n"
            "try:\n    import twip._warmup as w\n    w.warm_cache()\n"
            f"finally:\n    pathlib.Path({str(lock)!r}).unlink(missing_ok=True)\n")
    environment = {k: v for k, v in os.environ.items() if k != "TWIP_NO_NUMBA"}
    try:
        with (folder / "compile.log").open("w") as log:
            subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.DEVNULL, stdout=log,
                             stderr=log, start_new_session=True, env=environment)
    except OSError:
        lock.unlink(missing_ok=True)
        return False
    return True


def _start_cold(folder: Path | None) -> bool:
    """On a first ``twip run`` (cold cache): compile in the background, run uncompiled.

    Returns whether this process runs the kernels as plain numpy. Compiling everything
    a run needs takes longer than the run itself on plain numpy (measured: 46 s of CPU
    against 6 s, see docs/performance.md), so the first run does not wait for it; the
    worker fills the cache for the next runs. ``TWIP_COMPILE_FIRST=1`` compiles in the
    foreground instead (the runs' timings are then the compiled ones from the start).
    """
    if (folder is None or os.environ.get("TWIP_COMPILE_FIRST")
            or not _is_cli_run(getattr(sys, "orig_argv", sys.argv)) or _is_warm(folder)):
        return False
    started = _compile_in_background(folder)
    print("twip: first run: the compiled kernels are not cached yet, so this run uses plain "
          "numpy (slower, the same results to rounding) while "
          + ("they compile in the background" if started else "another process compiles them")
          + f" for the next runs (about {COMPILE_SECONDS} s; {folder})", file=sys.stderr,
          flush=True)
    return True


#: The per-user folder this process caches twip's kernels in (None: numba's own choice).
CACHE_FOLDER: Path | None = None
if ENABLED:
    _package = Path(__file__).resolve().parent
    CACHE_FOLDER = _install_user_cache(_package)
    if CACHE_FOLDER is None:
        _drop_stale_cache(_package)
    elif _start_cold(CACHE_FOLDER):
        ENABLED = False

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
