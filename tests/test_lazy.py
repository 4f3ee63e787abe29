"""agpipe.lazy: a module stand-in that imports on first use and always reads the real module."""

from __future__ import annotations

import subprocess
import sys
import types

import pytest

from agpipe.lazy import _LazyModule, lazy_module


def test_imports_on_first_attribute_read_only() -> None:
    code = (
        "import sys\n"
        "from agpipe.lazy import lazy_module\n"
        "m = lazy_module('agpipe.planning.window')\n"
        "before = 'agpipe.planning.window' in sys.modules\n"
        "value = m.WINDOW_MIN_CELLS\n"
        "from agpipe.planning.window import WINDOW_MIN_CELLS\n"
        "print(before, 'agpipe.planning.window' in sys.modules, value == WINDOW_MIN_CELLS)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True", "True"]


def test_reads_the_real_module_each_time(monkeypatch: pytest.MonkeyPatch) -> None:
    real = types.ModuleType("agpipe_lazy_probe")
    real.value = 1  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "agpipe_lazy_probe", real)
    stand_in = lazy_module("agpipe_lazy_probe")
    assert stand_in is real  # already imported: the module itself

    stand_in = _LazyModule("agpipe_lazy_probe")  # as if created before the import
    assert stand_in.value == 1
    monkeypatch.setattr(real, "value", 2)  # as tests patch a kernel
    assert stand_in.value == 2
    with pytest.raises(AttributeError):
        _ = stand_in.missing


def test_unknown_module_raises_on_use_not_on_creation() -> None:
    stand_in = lazy_module("agpipe.no_such_module")
    with pytest.raises(ModuleNotFoundError):
        _ = stand_in.anything
