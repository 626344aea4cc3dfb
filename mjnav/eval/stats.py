"""Statistics of evaluations: intervals, path metrics, and the cells every mjnav table prints.

Outcome rates come with 95 % Wilson score intervals, means with normal-approximation intervals. The
cell formatters (:func:`rate_cell`, :func:`mean_cell`) are shared by the evaluation table, the paper's
tables and the transfer study, so a rate reads the same everywhere; :func:`json_number` is what the
JSON summaries write (finite, rounded, ``None`` for NaN).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

Z95 = 1.959963984540054  # two-sided 95 % normal quantile


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion; ``(nan, nan)`` when ``n == 0``.

    Unlike the normal (Wald) interval it stays inside ``[0, 1]`` and does not collapse to a point at
    rates of 0 or 100 %, which are common here (the paper reports several 100.00 % rows). At 0 and
    100 % the closed bound is exactly 0 or 1 (the formula gives it only up to rounding, e.g. 1e-17).
    """
    if n <= 0:
        return float("nan"), float("nan")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if successes <= 0 else max(0.0, centre - half)
    hi = 1.0 if successes >= n else min(1.0, centre + half)
    return lo, hi


def mean_ci(values: np.ndarray, z: float = Z95) -> tuple[float, float, float]:
    """``(mean, low, high)`` of finite ``values`` with a normal-approximation interval (NaN if empty)."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return float("nan"), float("nan"), float("nan")
    m = float(v.mean())
    if len(v) < 2:
        return m, float("nan"), float("nan")
    half = z * float(v.std(ddof=1)) / math.sqrt(len(v))
    return m, m - half, m + half


def spl(success: np.ndarray, travelled: np.ndarray, shortest: np.ndarray) -> np.ndarray:
    """Per-episode SPL terms ``S * l / max(p, l)``; NaN where the shortest path ``l`` is unknown."""
    s = np.asarray(success, np.float64)
    p = np.asarray(travelled, np.float64)
    lo = np.asarray(shortest, np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = s * lo / np.maximum(p, lo)
    # A zero-length reference (start inside the goal tolerance) is a free success.
    out = np.where(lo <= 0, s, out)
    return np.where(np.isfinite(lo), out, np.nan)


def path_ratio(travelled: np.ndarray, shortest: np.ndarray) -> np.ndarray:
    """Per-episode ``driven / shortest``; NaN where the shortest path is unknown or zero."""
    p = np.asarray(travelled, np.float64)
    lo = np.asarray(shortest, np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(np.isfinite(lo) & (lo > 0), p / lo, np.nan)


def json_number(x: float, digits: int = 6, lo: float | None = None, hi: float | None = None):
    """``x`` for a JSON file: ``None`` if not finite (JSON has no NaN), else clamped to ``[lo, hi]``
    (where given) and rounded to ``digits`` decimals (float noise such as 1e-17 becomes 0)."""
    x = float(x)
    if not math.isfinite(x):
        return None
    if lo is not None:
        x = max(lo, x)
    if hi is not None:
        x = min(hi, x)
    return round(x, digits) + 0.0  # + 0.0 turns -0.0 into 0.0


def rounded(obj: Any, digits: int | None = None, significant: int | None = None) -> Any:
    """``obj`` (nested dicts, lists, tuples, numbers) with every float rounded for a file people read.

    ``digits`` rounds to that many decimals (coordinates to mm: 3; rates: 4), ``significant`` to
    that many significant digits (timings that span microseconds to minutes); one of them. Float
    noise such as ``19.999999999999996`` or ``9.399999618530273`` (a float32 widened) reads as the
    number it is; NaN and infinities become ``None`` (JSON has neither); ints and bools stay.
    """
    if (digits is None) == (significant is None):
        raise ValueError("give one of digits and significant")
    if isinstance(obj, dict):
        return {k: rounded(v, digits, significant) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [rounded(v, digits, significant) for v in obj]
    if isinstance(obj, bool | int | str) or obj is None:
        return obj
    if isinstance(obj, float | np.floating):
        x = float(obj)
        if not math.isfinite(x):
            return None
        if digits is not None:
            return round(x, digits) + 0.0
        return float(f"{x:.{significant}g}") + 0.0
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def rate_cell(rate: float, ci: tuple[float, float]) -> str:
    """A rate with its interval, as every mjnav table prints it: ``97.50 % [93.1, 99.2]``."""
    if not math.isfinite(rate):
        return "n/a"
    return f"{100 * rate:.2f} % [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def mean_cell(m: tuple[float, float, float], digits: int = 2) -> str:
    """A ``(mean, low, high)`` as ``mean ± half-width`` (the mean alone without an interval)."""
    mean, lo, hi = m
    if not math.isfinite(mean):
        return "n/a"
    if not math.isfinite(lo):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {(hi - lo) / 2:.{digits}f}"


__all__ = [
    "Z95",
    "json_number",
    "mean_cell",
    "mean_ci",
    "path_ratio",
    "rate_cell",
    "rounded",
    "spl",
    "wilson_interval",
]
