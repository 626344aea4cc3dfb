"""Exact 2D collision tests for disc robots, independent of the lidar and of the dynamics model.

A robot collides with the world when its disc overlaps or touches an obstacle (distance from its centre
to the obstacle's surface <= radius + margin) and with another robot when the centres are at most
2 * radius + margin apart. Touching counts as a collision.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def box_distance(points: jax.Array, boxes: jax.Array) -> jax.Array:
    """Signed distance from points ``[..., 2]`` to each rectangle ``[nb, 5]``: ``[..., nb]``."""
    px = points[..., 0:1] - boxes[:, 0]
    py = points[..., 1:2] - boxes[:, 1]
    c, s = jnp.cos(boxes[:, 4]), jnp.sin(boxes[:, 4])
    lx, ly = c * px + s * py, -s * px + c * py
    qx, qy = jnp.abs(lx) - boxes[:, 2], jnp.abs(ly) - boxes[:, 3]
    outside = jnp.sqrt(jnp.maximum(qx, 0.0) ** 2 + jnp.maximum(qy, 0.0) ** 2)
    return outside + jnp.minimum(jnp.maximum(qx, qy), 0.0)


def circle_distance(points: jax.Array, circles: jax.Array) -> jax.Array:
    """Signed distance from points ``[..., 2]`` to each circle ``[nc, 3]``: ``[..., nc]``."""
    dx = points[..., 0:1] - circles[:, 0]
    dy = points[..., 1:2] - circles[:, 1]
    return jnp.sqrt(dx * dx + dy * dy) - circles[:, 2]


def obstacle_clearance(points: jax.Array, boxes: jax.Array, circles: jax.Array) -> jax.Array:
    """Distance from each point to the nearest obstacle surface (``inf`` in an empty world)."""
    best = jnp.full(points.shape[:-1], jnp.inf, points.dtype)
    if boxes.shape[0]:
        best = jnp.minimum(best, box_distance(points, boxes).min(-1))
    if circles.shape[0]:
        best = jnp.minimum(best, circle_distance(points, circles).min(-1))
    return best


def world_collisions(
    centers: jax.Array, boxes: jax.Array, circles: jax.Array, radius: float, margin: float = 0.0
) -> jax.Array:
    """``[A]`` bool: the robot disc touches or overlaps a static obstacle."""
    return obstacle_clearance(centers, boxes, circles) <= radius + margin


def robot_collisions(
    centers: jax.Array, radius: float, margin: float = 0.0, active: jax.Array | None = None
) -> jax.Array:
    """``[A]`` bool: the robot disc touches or overlaps another (active) robot's disc."""
    diff = centers[:, None, :] - centers[None, :, :]
    dist2 = (diff**2).sum(-1)
    n = centers.shape[0]
    mask = ~jnp.eye(n, dtype=bool)
    if active is not None:
        mask &= active[None, :] & active[:, None]
    return ((dist2 <= (2 * radius + margin) ** 2) & mask).any(-1)
