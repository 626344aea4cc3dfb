"""Scripted policies: a baseline and the demo's controller until a trained policy ships.

``gap_follower`` reads only what a learned policy sees (the newest observation frame): it steers to the
free beam direction closest to the goal and slows down in front of obstacles. It is a reference point for
the learned policies, not a planner: it has no memory and gets stuck in dead ends.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjnav.sim.env import NavEnv


def last_frame(env: NavEnv, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Split the newest frame of ``obs [A, D]`` into (ranges [A, B], goal_dir [A, 2], dist [A], vel)."""
    parts = env.layout.split_frames(obs)  # [A, frames, width] each, oldest frame first
    return (
        parts["lidar"][:, -1],
        parts["goal_dir"][:, -1],
        parts["goal_dist"][:, -1, 0],
        parts["vel"][:, -1],
    )


def gap_follower(env: NavEnv, clearance: float = 0.55, window_deg: float = 20.0):
    """A reactive goal-seeking policy ``(obs, rng) -> action [A, 2]`` in the env's action space.

    Args:
      env: the environment (for the beam layout and limits).
      clearance: a beam is free if the scan within ``window_deg`` around it is farther than this (m).
      window_deg: angular width used to widen obstacles by about the robot's size.
    """
    angles = jnp.asarray(env.lidar.beam_angles(), jnp.float32)
    step = float(angles[1] - angles[0]) if env.lidar.num_beams > 1 else 1.0
    half = max(1, int(round(window_deg / 2 / abs(jnp.degrees(step)))))
    v_max, w_max = env.config.robot.v_max, env.config.robot.w_max

    def policy(obs: jax.Array, rng: jax.Array) -> jax.Array:
        del rng
        ranges, goal_dir, dist, _ = last_frame(env, obs)
        # Widen obstacles: the free space of a beam is the minimum over its neighbourhood.
        widened = -jax.lax.reduce_window(
            -ranges, -jnp.inf, jax.lax.max, (1, 2 * half + 1), (1, 1), "SAME"
        )
        goal_angle = jnp.arctan2(goal_dir[:, 1], goal_dir[:, 0])
        free = widened > jnp.minimum(clearance, dist[:, None] + 0.2)
        score = jnp.where(free, jnp.cos(angles[None, :] - goal_angle[:, None]), -2.0)
        best = angles[jnp.argmax(score, axis=-1)]
        # No free beam at all: turn on the spot towards the most open side.
        best = jnp.where(free.any(-1), best, angles[jnp.argmax(ranges, axis=-1)])
        w = jnp.clip(2.0 * best, -w_max, w_max)
        # Speed from the nearest return in the front sector: slow near anything ahead or beside.
        ahead = jnp.abs(angles) < jnp.radians(30.0)
        near = jnp.where(ahead[None, :], ranges, jnp.inf).min(-1)
        v = v_max * jnp.clip((near - 0.35) / 0.6, 0.0, 1.0) * jnp.clip(jnp.cos(best), 0.0, 1.0)
        # Blocked ahead: turn on the spot towards the chosen free direction at full rate.
        blocked = near < 0.38
        w = jnp.where(blocked, jnp.where(best >= 0, w_max, -w_max), w)
        v = jnp.minimum(v, 0.8 * dist + 0.05)
        return jnp.stack([2.0 * v / v_max - 1.0, w / w_max], -1)

    return policy


def random_policy(env: NavEnv):
    """Uniformly random actions in the env's action space."""
    A = env.num_agents

    def policy(obs: jax.Array, rng: jax.Array) -> jax.Array:
        del obs
        if env.config.action_space == "discrete":
            return jax.random.randint(rng, (A,), 0, env.action_size)
        return jax.random.uniform(rng, (A, 2), minval=-1.0, maxval=1.0)

    return policy
