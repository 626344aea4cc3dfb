"""Signed distances to the two obstacle primitives, and plain number formatting for messages.

Shared by the world schema (``World.clearance``) and the occupancy grids, which rasterise one
primitive at a time: both must use the same formulas so that a grid cell is occupied exactly when
the world's clearance at its centre says so.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def box_clearance(
    points: np.ndarray, cx: float, cy: float, hx: float, hy: float, yaw: float
) -> np.ndarray:
    """Signed distance from ``points [n, 2]`` to an oriented box (negative inside), shape ``[n]``.

    The box has centre ``(cx, cy)``, half sizes ``(hx, hy)`` and yaw ``yaw`` (rad).
    """
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = points[:, 0] - cx, points[:, 1] - cy
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    qx, qy = np.abs(lx) - hx, np.abs(ly) - hy
    outside = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0))
    inside = np.minimum(np.maximum(qx, qy), 0)
    return outside + inside


def circle_clearance(points: np.ndarray, cx: float, cy: float, r: float) -> np.ndarray:
    """Signed distance from ``points [n, 2]`` to a disc of radius ``r`` (negative inside)."""
    return np.hypot(points[:, 0] - cx, points[:, 1] - cy) - r


def box_extent(cx: float, cy: float, hx: float, hy: float, yaw: float) -> tuple[float, ...]:
    """Axis-aligned bounds ``(x0, y0, x1, y1)`` of an oriented box."""
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    ex, ey = c * hx + s * hy, s * hx + c * hy
    return (cx - ex, cy - ey, cx + ex, cy + ey)


def plain(value: Any) -> str:
    """``value`` as a user reads it in an error message: ``1.0``, not ``np.float64(1.0)``.

    Numbers (Python or NumPy) print as their shortest round-tripping decimal; lists, tuples and
    arrays print as ``[a, b]``; mappings as ``{key: value}``; anything else as its ``repr``.
    """
    if isinstance(value, bool | np.bool_):
        return str(bool(value))
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        return repr(float(value))
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, list | tuple):
        return "[" + ", ".join(plain(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{plain(k)}: {plain(v)}" for k, v in value.items()) + "}"
    return repr(value)


def plain_point(p: Any) -> str:
    """A position in a message, ``(x, y)`` with up to 6 significant digits: ``(5, 1.25)``."""
    return "(" + ", ".join(f"{float(v):g}" for v in p) + ")"
