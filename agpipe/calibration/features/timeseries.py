"""Small time-series helpers for irregular, gappy sensor streams (pure numpy).

A stream is split into *pieces* wherever two consecutive samples are more than ``max_gap_s``
apart (a dropout or a clock jump); nothing is interpolated or averaged across a piece boundary.
"""

from __future__ import annotations

import numpy as np

from agpipe.calibration.records import IntArray
from agpipe.types import FloatArray

__all__ = [
    "describe_gaps",
    "interp_in_pieces",
    "piece_ids",
    "sample_intervals",
    "window_mean",
]


def piece_ids(t_s: FloatArray, max_gap_s: float) -> IntArray:
    """Piece number of each sample: it grows by one after every gap longer than ``max_gap_s``."""
    if t_s.size == 0:
        return np.zeros(0, np.int64)
    breaks = np.concatenate([[0], (np.diff(t_s) > max_gap_s).astype(np.int64)])
    return np.cumsum(breaks).astype(np.int64)


def describe_gaps(name: str, t_s: FloatArray, max_gap_s: float) -> str | None:
    """One sentence on the gaps of a stream longer than ``max_gap_s`` (``None``: no gap)."""
    if t_s.size < 2:
        return None
    dt = np.diff(t_s)
    big = np.flatnonzero(dt > max_gap_s)
    if big.size == 0:
        return None
    worst = int(big[np.argmax(dt[big])])
    return (
        f"{name}: {big.size} gap(s) or clock jump(s) longer than {max_gap_s:g} s (largest "
        f"{dt[worst]:.1f} s at t = {t_s[worst]:.1f} s); nothing is interpolated across them"
    )


def interp_in_pieces(
    t_s: FloatArray, values: FloatArray, at_s: FloatArray, max_gap_s: float
) -> FloatArray:
    """Linear interpolation of ``values`` (sampled at sorted ``t_s``) at ``at_s``; NaN outside the
    stream, inside a gap longer than ``max_gap_s``, or where a neighbouring value is NaN."""
    out = np.full(at_s.shape, np.nan)
    if t_s.size == 0:
        return out
    if t_s.size == 1:
        out[np.abs(at_s - t_s[0]) <= 1e-9] = values[0]
        return out
    hi = np.clip(np.searchsorted(t_s, at_s, side="left"), 1, t_s.size - 1)
    lo = hi - 1
    inside = (at_s >= t_s[0]) & (at_s <= t_s[-1]) & ((t_s[hi] - t_s[lo]) <= max_gap_s)
    span = t_s[hi] - t_s[lo]
    frac = np.divide(at_s - t_s[lo], span, out=np.zeros_like(at_s), where=span > 0.0)
    val = values[lo] + frac * (values[hi] - values[lo])
    out[inside] = val[inside]
    return out


def window_mean(
    t_s: FloatArray,
    values: FloatArray,
    centre_s: FloatArray,
    half_width_s: FloatArray | float,
    pieces: IntArray,
) -> FloatArray:
    """Mean of the finite ``values`` with times in ``[centre - half, centre + half]`` and in the
    same piece as the sample nearest the centre; NaN where the window holds no finite value."""
    if t_s.size == 0:
        return np.full(centre_s.shape, np.nan)
    half = np.broadcast_to(np.asarray(half_width_s, np.float64), centre_s.shape)
    finite = np.isfinite(values)
    csum = np.concatenate([[0.0], np.cumsum(np.where(finite, values, 0.0))])
    ccount = np.concatenate([[0], np.cumsum(finite.astype(np.int64))])
    nearest = np.clip(np.searchsorted(t_s, centre_s), 0, t_s.size - 1)
    prev = np.clip(nearest - 1, 0, t_s.size - 1)
    closer_prev = np.abs(t_s[prev] - centre_s) < np.abs(t_s[nearest] - centre_s)
    nearest = np.where(closer_prev, prev, nearest)
    piece = pieces[nearest]
    piece_lo = np.searchsorted(pieces, piece, side="left")
    piece_hi = np.searchsorted(pieces, piece, side="right")
    lo = np.maximum(np.searchsorted(t_s, centre_s - half, side="left"), piece_lo)
    hi = np.minimum(np.searchsorted(t_s, centre_s + half, side="right"), piece_hi)
    hi = np.maximum(hi, lo)
    count = ccount[hi] - ccount[lo]
    total = csum[hi] - csum[lo]
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def sample_intervals(t_s: FloatArray, max_gap_s: float) -> FloatArray:
    """Time each sample stands for: the interval since the previous sample (the first sample gets
    the median interval), capped at ``max_gap_s`` so a gap is not counted as measured time."""
    if t_s.size == 0:
        return np.zeros(0)
    if t_s.size == 1:
        return np.zeros(1)
    dt = np.diff(t_s)
    first = float(np.median(dt))
    return np.asarray(np.minimum(np.concatenate([[first], dt]), max_gap_s), np.float64)
