"""Fused 2D lidar ray caster in JAX: the fast path of the environment's lidar.

All rays of a scan lie in the horizontal lidar plane, where every shape of an mjnav scene has an exact 2D
cross-section: boxes are oriented rectangles, pillars and robots (vertical capsules) are discs. The caster
keeps one running minimum of the hit distance per beam and loops over primitives with ``lax.scan``; each
scan step is one elementwise pass over ``[agents, beams]``. (Broadcasting all primitives at once builds a
``[agents, beams, primitives]`` tensor that both costs memory traffic and, measured, made XLA compile for
minutes.) ``unroll`` fuses several primitives per loop iteration so the running minimum is read and written
less often.

The output follows MuJoCo's C rangefinder exactly, so the two can be compared on the exported model:
the distance to the nearest surface along the beam, ``cutoff`` where that is farther than ``cutoff``,
and ``-1`` where the beam hits nothing. The robot's own hull is excluded, as MuJoCo excludes the body
that carries the rangefinder site.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

# Smallest |direction component| used in the slab test; keeps 1/d finite without changing any hit.
_EPS = 1e-12


def _ray_box(ox, oy, dx, dy, box):
    """Distance along unit rays (o, d) to an oriented rectangle ``box = (cx, cy, hx, hy, yaw)``.

    Returns ``inf`` where the ray misses or the box lies behind the origin.
    """
    cx, cy, hx, hy, yaw = box[0], box[1], box[2], box[3], box[4]
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    # Ray in the box frame.
    px, py = ox - cx, oy - cy
    lx, ly = c * px + s * py, -s * px + c * py
    ldx, ldy = c * dx + s * dy, -s * dx + c * dy
    ix = jnp.where(ldx >= 0, 1.0, -1.0) / jnp.maximum(jnp.abs(ldx), _EPS)
    iy = jnp.where(ldy >= 0, 1.0, -1.0) / jnp.maximum(jnp.abs(ldy), _EPS)
    t1x, t2x = (-hx - lx) * ix, (hx - lx) * ix
    t1y, t2y = (-hy - ly) * iy, (hy - ly) * iy
    tmin = jnp.maximum(jnp.minimum(t1x, t2x), jnp.minimum(t1y, t2y))
    tmax = jnp.minimum(jnp.maximum(t1x, t2x), jnp.maximum(t1y, t2y))
    hit = (tmax >= tmin) & (tmin >= 0)
    return jnp.where(hit, tmin, jnp.inf)


def _ray_disc(ox, oy, dx, dy, cx, cy, r):
    """Distance along unit rays to a disc; ``inf`` on a miss or a disc behind the origin.

    The discriminant is computed from the perpendicular offset of the closest approach, which avoids the
    cancellation of ``b^2 - (|oc|^2 - r^2)`` in float32 at long range.
    """
    px, py = ox - cx, oy - cy
    b = px * dx + py * dy
    qx, qy = px - b * dx, py - b * dy
    h2 = r * r - (qx * qx + qy * qy)
    t = -b - jnp.sqrt(jnp.maximum(h2, 0.0))
    return jnp.where((h2 >= 0) & (t >= 0), t, jnp.inf)


def cast(
    poses: jax.Array,
    beam_angles: jax.Array,
    boxes: jax.Array,
    circles: jax.Array,
    robot_radius: float,
    cutoff: float,
    *,
    unroll: int = 4,
    centers: jax.Array | None = None,
) -> jax.Array:
    """Cast every robot's scan.

    Args:
      poses: ``[A, 3]`` lidar poses (x, y, yaw) in the world frame, one robot each; or ``[A, B, 3]``,
        one pose per beam (a scan swept while the robot moves).
      beam_angles: ``[B]`` beam directions in the robot frame (rad).
      boxes: ``[nb, 5]`` static rectangles (cx, cy, hx, hy, yaw).
      circles: ``[nc, 3]`` static discs (cx, cy, r).
      robot_radius: radius of the other robots' discs (each robot's own disc is excluded).
      cutoff: the rangefinder cutoff (maximum range).
      unroll: primitives fused per loop iteration.

    Returns:
      ``[A, B]`` ranges with MuJoCo rangefinder semantics (``-1`` for no hit, clamped at ``cutoff``).
    """
    if poses.ndim == 3:  # one pose per beam
        ang = poses[..., 2] + beam_angles[None, :]
        ox, oy = poses[..., 0], poses[..., 1]
        centers = poses[:, -1, :2] if centers is None else centers
    else:
        ang = poses[:, 2:3] + beam_angles[None, :]
        ox = jnp.broadcast_to(poses[:, 0:1], ang.shape)
        oy = jnp.broadcast_to(poses[:, 1:2], ang.shape)
        centers = poses[:, :2] if centers is None else centers
    dx, dy = jnp.cos(ang), jnp.sin(ang)
    best = jnp.full(dx.shape, jnp.inf, dx.dtype)

    if boxes.shape[0]:

        def box_step(acc, box):
            return jnp.minimum(acc, _ray_box(ox, oy, dx, dy, box)), None

        best, _ = jax.lax.scan(box_step, best, boxes.astype(dx.dtype), unroll=unroll)
    if circles.shape[0]:

        def circle_step(acc, c):
            return jnp.minimum(acc, _ray_disc(ox, oy, dx, dy, c[0], c[1], c[2])), None

        best, _ = jax.lax.scan(circle_step, best, circles.astype(dx.dtype), unroll=unroll)
    num_agents = centers.shape[0]
    if num_agents > 1:
        own = jnp.arange(num_agents)[:, None]

        def robot_step(acc, j):
            d = _ray_disc(ox, oy, dx, dy, centers[j, 0], centers[j, 1], robot_radius)
            return jnp.minimum(acc, jnp.where(own == j, jnp.inf, d)), None

        best, _ = jax.lax.scan(robot_step, best, jnp.arange(num_agents), unroll=unroll)
    return jnp.where(jnp.isinf(best), -1.0, jnp.minimum(best, cutoff))


def cast_numpy(
    poses: np.ndarray,
    beam_angles: np.ndarray,
    boxes: np.ndarray,
    circles: np.ndarray,
    robot_radius: float,
    cutoff: float,
) -> np.ndarray:
    """The same scan evaluated eagerly (float32, CPU); a convenience for scripts and tests."""
    return np.asarray(
        cast(
            jnp.asarray(poses, jnp.float32),
            jnp.asarray(beam_angles, jnp.float32),
            jnp.asarray(boxes, jnp.float32),
            jnp.asarray(circles, jnp.float32),
            robot_radius,
            cutoff,
        )
    )
