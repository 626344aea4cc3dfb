"""The per-agent-episode metrics robotics papers compare: clearance, near misses, jerk, irregularity, TTC.

Accumulated inside the compiled rollout (:mod:`mjnav.eval.rollout`), one value per agent-episode, from
what every control step ends with (``info["end_xy"]``: the pose before a finished robot restarts) and
the command the policy gave. With ``dt`` the control step and ``r`` the robot radius (formulas and
sources in ``docs/metrics.md``):

- ``min_clearance_world_m``: min over the episode's steps of (distance from the robot centre to the
  nearest obstacle surface) - r; 0 or less is a contact (a world collision).
- ``min_clearance_robot_m``: min over steps and other active robots of ``|p_i - p_j| - 2 r``
  (``inf`` alone in the world).
- ``near_miss_steps``: steps whose clearance to a wall or a robot is below :data:`NEAR_MISS_M`.
- ``jerk_lin``, ``jerk_ang``: mean over the episode's k-th commands, k >= 2, of
  ``|c_k - 2 c_{k-1} + c_{k-2}| / dt^2`` (m/s^3, rad/s^3) of the commanded (v, omega); NaN for an
  episode of fewer than three commands.
- ``irregularity_rad_per_m``: sum of ``|wrap(yaw_k - yaw_{k-1})|`` over the episode's steps divided
  by its driven path length (NaN when it drove less than 1 cm). The step that ends an episode is not
  counted: the robot restarts before its heading can be read.
- ``min_ttc_s``: min over steps and other active robots of the time until the two discs touch if
  both kept this step's velocity (displacement / dt): the smallest ``t >= 0`` with
  ``|p + u t| = 2 r`` for relative position ``p`` and velocity ``u``; 0 in contact, ``inf`` never.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjnav.sim.collision import obstacle_clearance

# A step is a near miss when a robot's disc comes closer than this to an obstacle or another robot's
# disc (m). 0.1 m is about the Kobuki's stopping distance at full speed under its 2 m/s^2 limit.
NEAR_MISS_M = 0.1

# Per-episode values, in the order of tables and JSON.
NAV_COLUMNS: tuple[str, ...] = (
    "min_clearance_world_m",
    "min_clearance_robot_m",
    "near_miss_steps",
    "jerk_lin",
    "jerk_ang",
    "irregularity_rad_per_m",
    "min_ttc_s",
)


def init_acc(shape: tuple[int, ...]) -> dict[str, jax.Array]:
    """The accumulators of episodes that have just begun (``shape``: [W, A] or [A])."""
    # Strong float32 (jnp.full of a Python float would be weakly typed): the rollout's carry
    # must keep one type across chunks, or the second chunk retraces and compiles again.
    z = jnp.zeros(shape, jnp.float32)
    inf = jnp.full(shape, jnp.inf, jnp.float32)
    return {
        "wall": inf,
        "robot": inf,
        "near": z,
        "jerk_lin": z,
        "jerk_ang": z,
        "jerk_n": z,
        "turn": z,
        "ttc": inf,
        "cmd1": jnp.zeros(shape + (2,)),  # the previous command
        "cmd2": jnp.zeros(shape + (2,)),  # the one before
        "ncmd": z,  # commands given in this episode
    }


def robot_clearance(xy: jax.Array, active: jax.Array, radius: float) -> jax.Array:
    """``[A]``: min over the other active robots of centre distance - 2 r (``inf`` without any)."""
    d = jnp.linalg.norm(xy[:, None] - xy[None], axis=-1) - 2 * radius
    mask = active[:, None] & active[None] & ~jnp.eye(xy.shape[0], dtype=bool)
    return jnp.where(mask, d, jnp.inf).min(-1)


def time_to_collision(xy: jax.Array, vel: jax.Array, active: jax.Array, radius: float) -> jax.Array:
    """``[A]``: min over the other active robots of the constant-velocity time to contact (s)."""
    p = xy[None] - xy[:, None]  # [i, j]: j relative to i
    u = vel[None] - vel[:, None]
    R2 = (2 * radius) ** 2
    a = (u * u).sum(-1)
    b = 2 * (p * u).sum(-1)
    c = (p * p).sum(-1) - R2
    disc = b * b - 4 * a * c
    approaching = (b < 0) & (disc >= 0) & (a > 0)
    t = (-b - jnp.sqrt(jnp.maximum(disc, 0.0))) / (2 * jnp.maximum(a, 1e-12))
    t = jnp.where(c <= 0, 0.0, jnp.where(approaching, jnp.maximum(t, 0.0), jnp.inf))
    mask = active[:, None] & active[None] & ~jnp.eye(xy.shape[0], dtype=bool)
    return jnp.where(mask, t, jnp.inf).min(-1)


def _wrap(a: jax.Array) -> jax.Array:
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


def step_acc(
    acc: dict[str, jax.Array],
    *,
    prev_pose: jax.Array,
    end_xy: jax.Array,
    yaw: jax.Array,
    continued: jax.Array,
    active: jax.Array,
    cmd: jax.Array,
    wall_clearance: jax.Array,
    radius: float,
    dt: float,
) -> dict[str, jax.Array]:
    """One world's accumulators ``[A]`` after a control step.

    Args:
      acc: the accumulators before the step (:func:`init_acc`).
      prev_pose: ``[A, 3]`` poses before the step.
      end_xy: ``[A, 2]`` positions at its end (before a finished robot restarts).
      yaw: ``[A]`` headings after the step (read only where ``continued``).
      continued: ``[A]`` the episode goes on after this step (its heading after it is its own).
      active: ``[A]`` robots that drove this step (not parked).
      cmd: ``[A, 2]`` the commanded (v, omega) of this step.
      wall_clearance: ``[A]`` distance from ``end_xy`` to the nearest obstacle surface - r.
      radius: robot radius r (m).
      dt: control step (s).
    """
    vel = (end_xy - prev_pose[:, :2]) / dt
    robot = robot_clearance(end_xy, active, radius)
    ttc = time_to_collision(end_xy, vel, active, radius)
    near = (jnp.minimum(wall_clearance, robot) < NEAR_MISS_M).astype(jnp.float32)
    jerk = jnp.abs(cmd - 2 * acc["cmd1"] + acc["cmd2"]) / dt**2
    has_jerk = (acc["ncmd"] >= 2).astype(jnp.float32)
    turn = jnp.where(continued, jnp.abs(_wrap(yaw - prev_pose[:, 2])), 0.0)
    new = {
        "wall": jnp.minimum(acc["wall"], wall_clearance),
        "robot": jnp.minimum(acc["robot"], robot),
        "near": acc["near"] + near,
        "jerk_lin": acc["jerk_lin"] + has_jerk * jerk[:, 0],
        "jerk_ang": acc["jerk_ang"] + has_jerk * jerk[:, 1],
        "jerk_n": acc["jerk_n"] + has_jerk,
        "turn": acc["turn"] + turn,
        "ttc": jnp.minimum(acc["ttc"], ttc),
        "cmd1": cmd,
        "cmd2": acc["cmd1"],
        "ncmd": acc["ncmd"] + 1,
    }
    return jax.tree.map(
        lambda n, o: jnp.where(active.reshape(active.shape + (1,) * (n.ndim - 1)), n, o), new, acc
    )


def world_clearance(xy: jax.Array, boxes: jax.Array, circles: jax.Array, radius: float):
    """``[A]`` distance from each robot disc to the nearest obstacle surface (m)."""
    return obstacle_clearance(xy, boxes, circles) - radius


def restart_acc(acc: dict[str, jax.Array], restart: jax.Array) -> dict[str, jax.Array]:
    """Fresh accumulators where ``restart`` (same shape as the per-agent entries)."""
    fresh = init_acc(restart.shape)
    return jax.tree.map(
        lambda f, o: jnp.where(
            restart.reshape(restart.shape + (1,) * (o.ndim - restart.ndim)), f, o
        ),
        fresh,
        acc,
    )


def finish(acc: dict[str, np.ndarray], travelled: np.ndarray) -> dict[str, np.ndarray]:
    """Host side: the :data:`NAV_COLUMNS` of finished episodes from their accumulators ``[n]``."""
    n = np.asarray(acc["jerk_n"], np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        jl = np.where(n > 0, acc["jerk_lin"] / np.maximum(n, 1), np.nan)
        ja = np.where(n > 0, acc["jerk_ang"] / np.maximum(n, 1), np.nan)
        travelled = np.asarray(travelled, np.float64)
        irr = np.where(travelled >= 0.01, acc["turn"] / np.maximum(travelled, 1e-9), np.nan)
    return {
        "min_clearance_world_m": np.asarray(acc["wall"], np.float64),
        "min_clearance_robot_m": np.asarray(acc["robot"], np.float64),
        "near_miss_steps": np.asarray(acc["near"], np.float64),
        "jerk_lin": jl,
        "jerk_ang": ja,
        "irregularity_rad_per_m": irr,
        "min_ttc_s": np.asarray(acc["ttc"], np.float64),
    }


__all__ = [
    "NAV_COLUMNS",
    "NEAR_MISS_M",
    "finish",
    "init_acc",
    "restart_acc",
    "robot_clearance",
    "step_acc",
    "time_to_collision",
    "world_clearance",
]
