"""numba's cache is dropped when any source of the package changes (numba checks only one)."""

from __future__ import annotations

from pathlib import Path

from twip._jit import _drop_stale_cache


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
