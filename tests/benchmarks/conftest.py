"""The benchmark helpers are imported as the scripts import them: ``cost_search`` from the
``benchmarks/`` folder, not ``benchmarks.cost_search`` (numba's cache of a module is keyed by
its file, and a module cached under one name does not load under another)."""

from __future__ import annotations

import sys
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"
if str(BENCHMARKS) not in sys.path:
    sys.path.insert(0, str(BENCHMARKS))
