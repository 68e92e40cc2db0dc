"""A cold numba cache is announced on stderr before compiling; a warm one is silent."""

from __future__ import annotations

import importlib.util
import sys

import pytest

from twip import _jit

KERNEL_SOURCE = '''
from twip._jit import jit


@jit
def add_one(x):
    return x + 1.0
'''


@pytest.mark.skipif(not _jit.ENABLED, reason="numba disabled (TWIP_NO_NUMBA)")
def test_cold_cache_is_announced_once_and_a_warm_one_is_silent(tmp_path, capsys,
                                                               monkeypatch) -> None:
    """A never-compiled kernel is announced by name; once compiled and cached, it is not."""
    path = tmp_path / "twip_cold_kernel.py"
    path.write_text(KERNEL_SOURCE)
    spec = importlib.util.spec_from_file_location("twip_cold_kernel", path)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "twip_cold_kernel", module)
    spec.loader.exec_module(module)
    monkeypatch.setattr(_jit, "_announced", set())
    assert _jit.announce_compilation(module.add_one)
    assert "twip: compiling add_one once" in capsys.readouterr().err
    assert not _jit.announce_compilation(module.add_one)  # once per process
    assert module.add_one(1.0) == 2.0  # compiles and writes the cache
    monkeypatch.setattr(_jit, "_announced", set())
    assert not _jit.announce_compilation(module.add_one)
    assert capsys.readouterr().err == ""
