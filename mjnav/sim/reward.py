"""The paper's reward terms (section 2.1), one pure function each, so each can be tested by hand.

All functions are elementwise over agents; :func:`combine_rewards` combines them: goal ``+goal``; collision with
the world ``-c_world``, with a robot ``-c_robot``; timeout ``0``; otherwise the sum of the dense terms.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def distance_reward(prev_dist: jax.Array, dist: jax.Array, d_pos: float, d_neg: float) -> jax.Array:
    """r_dist: the progress ``prev_dist - dist`` scaled by ``d_pos``, or by ``d_neg`` when negative."""
    delta = prev_dist - dist
    return jnp.where(delta < 0, delta * d_neg, delta * d_pos)


def orientation_reward(
    yaw: jax.Array, position: jax.Array, goal: jax.Array, a_pos: float, a_neg: float
) -> jax.Array:
    """r_ori: ``alpha_norm = 1 - 2 alpha / pi`` of the heading-to-goal angle alpha, scaled by sign."""
    heading = jnp.stack([jnp.cos(yaw), jnp.sin(yaw)], -1)
    g = goal - position
    cross = jnp.abs(heading[..., 0] * g[..., 1] - heading[..., 1] * g[..., 0])
    alpha = jnp.abs(jnp.arctan2(cross, (heading * g).sum(-1)))
    a_norm = 1.0 - 2.0 * alpha / jnp.pi
    return jnp.where(a_norm < 0, a_norm * a_neg, a_norm * a_pos)


def shortest_distance_reward(
    best: jax.Array, dist: jax.Array, l_pos: float
) -> tuple[jax.Array, jax.Array]:
    """r_sd: ``(l - dist) * l_pos`` when the distance beats the episode's best ``l``; returns new ``l``."""
    r = jnp.where(dist < best, (best - dist) * l_pos, 0.0)
    return r, jnp.minimum(best, dist)


def min_laser_reward(l_min: jax.Array, radius: float, l_laser: float, l_neg: float) -> jax.Array:
    """r_mld: ``-(radius + l_laser - l_min) * l_neg`` when the nearest return is closer than the sum."""
    thresh = radius + l_laser
    return jnp.where(l_min < thresh, (thresh - l_min) * (-l_neg), 0.0)


def wiggle_reward(
    prev_w: jax.Array,
    w: jax.Array,
    prev_f: jax.Array,
    window: jax.Array,
    w_dir: float,
    n_max: int,
    w_neg: float,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """r_wig, the limitation of redirection.

    ``F`` is left (+1) when the commanded omega grew by more than ``w_dir``, right (-1) when it fell by
    more than ``w_dir`` (the paper prints ``< w_dir``; the minus is meant), straight (0) otherwise. A
    change ``R = 1`` is a flip between left and right from one step to the next. With ``window [.., T]``
    the last T values of R (this step's included), the penalty is ``-(w_neg / T) * sum(R)`` when
    ``sum(R) > n_max`` (the paper writes the magnitude; the term is a penalty).

    Returns:
      (reward, F of this step, updated window).
    """
    d_w = w - prev_w
    f = jnp.where(d_w > w_dir, 1, jnp.where(d_w < -w_dir, -1, 0)).astype(jnp.int32)
    change = (f * prev_f == -1).astype(jnp.float32)
    window = jnp.concatenate([window[..., 1:], change[..., None]], axis=-1)
    n = window.sum(-1)
    T = window.shape[-1]
    return jnp.where(n > n_max, -w_neg / T * n, 0.0), f, window


def combine_rewards(
    dense: dict[str, jax.Array],
    *,
    reached: jax.Array,
    hit_world: jax.Array,
    hit_robot: jax.Array,
    timeout: jax.Array,
    parked: jax.Array,
    goal: float,
    c_world: float,
    c_robot: float,
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """The step reward of each agent and the terms reported in ``metrics["reward/<term>"]``.

    Goal ``+goal``; collision with the world ``-c_world`` and/or with a robot ``-c_robot``;
    timeout ``0``; otherwise the sum ``r_dist + r_ori + r_sd + r_mld + r_wig`` of ``dense``. A
    parked agent (no free start node) gets 0. Dense terms are reported only for running agents.

    Args:
      dense: the dense terms ``dist``, ``ori``, ``sd``, ``mld``, ``wig`` (``[A]`` each).
      reached, hit_world, hit_robot, timeout, parked: ``[A]`` bools of this step's events.
      goal, c_world, c_robot: the event rewards (Table 2).

    Returns:
      ``reward [A]`` float32 and the terms ``dist, ori, sd, mld, wig, goal, collision`` (float32).
    """
    total = dense["dist"] + dense["ori"] + dense["sd"] + dense["mld"] + dense["wig"]
    collision = jnp.where(hit_world, -c_world, 0.0) + jnp.where(hit_robot, -c_robot, 0.0)
    reward = jnp.where(
        reached,
        goal,
        jnp.where(hit_world | hit_robot, collision, jnp.where(timeout, 0.0, total)),
    )
    reward = jnp.where(parked, 0.0, reward)
    running = ~parked & ~(reached | hit_world | hit_robot) & ~timeout
    terms = {k: jnp.where(running, dense[k], 0.0) for k in ("dist", "ori", "sd", "mld", "wig")}
    terms["goal"] = jnp.where(reached, goal, 0.0)
    terms["collision"] = collision
    # Strong float32 (config constants make weak types), so the state's types never change
    # between steps and a jitted training update is compiled once.
    terms = {k: v.astype(jnp.float32) for k, v in terms.items()}
    return reward.astype(jnp.float32), terms
