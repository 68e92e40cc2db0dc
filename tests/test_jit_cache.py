"""numba's cache: per user, keyed by the versions and the kernel sources; dropped when stale."""

from __future__ import annotations

from pathlib import Path

import pytest

from twip._jit import (
    WARM_STAMP,
    _drop_stale_cache,
    _is_cli_run,
    _is_warm,
    cache_key,
    user_cache_root,
)


def _package(root: Path) -> Path:
    package = root / "pkg"
    (package / "sub" / "__pycache__").mkdir(parents=True)
    (package / "__pycache__").mkdir()
    (package / "a.py").write_text("@jit\ndef x(): pass\n")
    (package / "sub" / "b.py").write_text("@jit\ndef y(): pass\n")
    (package / "plain.py").write_text("z = 0\n")
    return package


def _cached(package: Path) -> list[Path]:
    files = [package / "__pycache__" / "a.kernel-1.py311.nbi",
             package / "sub" / "__pycache__" / "b.kernel-2.py311.1.nbc"]
    for f in files:
        f.write_bytes(b"cache")
    return files


def test_a_changed_source_anywhere_drops_every_cached_kernel(tmp_path: Path) -> None:
    """Unchanged sources keep the cache; an edit in another module than the kernel's drops it."""
    package = _package(tmp_path)
    assert _drop_stale_cache(package)  # no stamp yet: cleared, stamp written
    files = _cached(package)
    assert not _drop_stale_cache(package)
    assert all(f.exists() for f in files)
    (package / "plain.py").write_text("z = 1\n")  # no kernel in it: the cache stays
    assert not _drop_stale_cache(package)
    (package / "sub" / "b.py").write_text("@jit\ndef y(): return 1\n")  # an inlined kernel
    assert _drop_stale_cache(package)
    assert not any(f.exists() for f in files)
    assert (package / "a.py").exists()  # only numba's files go
    assert not _drop_stale_cache(package)


def test_a_read_only_install_is_left_alone(tmp_path: Path) -> None:
    """When the stamp cannot be read or written nothing is deleted and False is returned."""
    package = _package(tmp_path)
    files = _cached(package)
    (package / "__pycache__" / "numba-sources.sha256").mkdir()  # unwritable as a file
    assert not _drop_stale_cache(package)
    assert all(f.exists() for f in files)  # numba's own checks remain


def test_the_cache_folder_is_keyed_by_the_versions_and_the_sources(tmp_path: Path) -> None:
    """The key names twip's, numba's, numpy's and Python's versions, and changes with a kernel."""
    import sys

    import numba
    import numpy as np

    package = _package(tmp_path)
    (package / "__init__.py").write_text('__version__ = "9.8.7"\n')
    key = cache_key(package)
    python = f"py{sys.version_info.major}.{sys.version_info.minor}"
    assert key.startswith(f"twip-9.8.7-numba-{numba.__version__}-numpy-{np.__version__}-{python}-")
    (package / "plain.py").write_text("z = 1\n")  # no kernel: the same key
    assert cache_key(package) == key
    (package / "a.py").write_text("@jit\ndef x(): return 2\n")
    assert cache_key(package) != key


def test_the_per_user_cache_root_follows_the_environment(monkeypatch, tmp_path: Path) -> None:
    """TWIP_CACHE_DIR wins, then XDG_CACHE_HOME/twip, then ~/.cache/twip."""
    monkeypatch.setenv("TWIP_CACHE_DIR", str(tmp_path / "mine"))
    assert user_cache_root() == tmp_path / "mine"
    monkeypatch.delenv("TWIP_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert user_cache_root() == tmp_path / "xdg" / "twip"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert user_cache_root() == Path.home() / ".cache" / "twip"


def test_twips_kernels_are_cached_in_the_per_user_folder() -> None:
    """A twip kernel's cache lives in this process's keyed folder, under its module's path."""
    from twip import _jit
    from twip.model import state_rate

    if not _jit.ENABLED or _jit.CACHE_FOLDER is None:
        pytest.skip("numba disabled, or NUMBA_CACHE_DIR set: numba's own folder is used")
    assert Path(state_rate._cache._cache_path) == _jit.CACHE_FOLDER


@pytest.mark.parametrize(("argv", "expected"), [
    (["/usr/bin/twip", "run", "station-keeping"], True),
    # what sys.orig_argv holds when the console script runs by its shebang
    (["/venv/bin/python", "/venv/bin/twip", "run", "station-keeping"], True),
    (["/venv/bin/python", "/venv/bin/twip", "bench", "step-time"], False),
    (["/venv/bin/python", "-c", "import twip"], False),
    (["python", "-m", "twip", "run", "x"], True),
    (["python", "-X", "dev", "-m", "twip", "run"], True),
    (["/usr/bin/twip", "bench"], False),
    (["python", "-m", "twip", "bench", "step"], False),
    (["python", "-m", "pytest", "tests"], False),
    (["python", "-c", "import twip"], False),
])
def test_only_a_twip_run_command_may_start_uncompiled(argv: list[str], expected: bool) -> None:
    """The cold-cache fallback is for `twip run` only: not the library, the tests or a bench."""
    assert _is_cli_run(argv) is expected


def test_a_folder_is_warm_by_its_stamp_or_the_default_runs_kernels(tmp_path: Path) -> None:
    """Empty: cold; the plant's kernel alone: cold; with the MPC tick too, or the stamp: warm."""
    assert not _is_warm(tmp_path)
    (tmp_path / "logged_step.logged_step-801.py311.nbi").write_bytes(b"")
    assert not _is_warm(tmp_path)
    (tmp_path / "mpc").mkdir()
    (tmp_path / "mpc" / "fused.tick_condensed-101.py311.nbi").write_bytes(b"")
    assert _is_warm(tmp_path)
    other = tmp_path / "other"
    other.mkdir()
    (other / WARM_STAMP).write_text("compiled\n")
    assert _is_warm(other)
