"""Measured electrical power of a battery stream: the one place it is computed.

Ingest (:func:`agpipe.logs.conventions.normalise_current`) holds the one sign policy: it makes
``current_a`` positive while discharging (from the profile, or from the sign most samples
have). Everything that needs the power of a log (ingest's ``power_w`` column, calibration,
``agpipe compare``) takes it from :func:`battery_power_w`, so no reader applies a second,
different sign rule.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agpipe.types import FloatArray

__all__ = ["battery_power_w", "table_power_w"]


def battery_power_w(voltage_v: Any, current_a: Any) -> FloatArray:
    """Power drawn from the battery in watts, positive while discharging: ``V * I`` with the
    ingest-normalised current; NaN where either is missing (not measured)."""
    v = np.asarray(voltage_v, dtype=np.float64)
    i = np.asarray(current_a, dtype=np.float64)
    return np.asarray(v * i, dtype=np.float64)


def table_power_w(table: Any) -> FloatArray:
    """:func:`battery_power_w` of a battery table (a pandas DataFrame as ingest writes it) from
    its ``voltage_v`` and ``current_a`` columns; a table with only ``power_w`` (which ingest
    computed with :func:`battery_power_w`) gives that column; otherwise NaN."""
    columns = set(table.columns)
    if {"voltage_v", "current_a"} <= columns:
        return battery_power_w(table["voltage_v"], table["current_a"])
    if "power_w" in columns:
        return np.asarray(table["power_w"], dtype=np.float64)
    return np.full(len(table), np.nan)
