"""Generalised advantage estimation (Schulman et al. 2016) as a reverse ``jax.lax.scan``.

Inputs are time-major ``[T, ...]`` (any trailing batch dims, e.g. ``[T, envs, agents]``) and use
the brax conventions of ``types.Transition`` and ``state.info['truncation']``:

* ``discount[t]`` is ``1 - done[t]``: 0 when step t ended the episode (terminal *or* timeout),
* ``truncation[t]`` is 1 when step t ended it by a timeout (then ``done = 1`` too),
* so the true termination is ``termination = (1 - discount) * (1 - truncation)``.

Episode boundaries follow brax's ``compute_gae`` (brax/training/agents/ppo/losses.py) exactly:

* at a **terminal** step the TD target has no bootstrap (``gamma * (1 - termination) = 0``) and
  the accumulated advantage of the next (new) episode is cut off;
* at a **truncated** step brax's auto-reset has already replaced the next observation by the
  reset one, so that transition has no valid next state. Its delta is masked to 0 and the
  accumulator is reset there: the truncated step gets ``vs = V(s_t)`` and advantage 0 (it
  carries no learning signal), and nothing flows back across the boundary. The previous step
  ``t-1`` is *not* terminal, so it bootstraps from ``V(s_t)``, the value of the last real state
  of the truncated episode - that is the "bootstrap at a timeout" of both brax and this module.

The value targets ``vs`` are identical to brax's. The advantages differ on purpose:

* ``advantage="gae"`` (default): the standard GAE advantage ``A_t = vs_t - V(s_t)``, the
  ``lastgaelam`` recursion of OpenAI baselines that the paper's PPO/A2C follow;
* ``advantage="brax"``: brax's ``A_t = r_t + gamma * (1 - term_t) * vs_{t+1} - V(s_t)``
  (a V-trace style one-step advantage on lambda-returns). Both coincide for ``lambda = 1``.

With ``lambda_ = 1`` the value targets are the bootstrapped discounted returns (the A2C n-step
targets of baselines). A value function is needed even then, because a truncated episode's
last real step bootstraps from ``V(s_t)``.

Note that brax's own PPO loss always calls its ``compute_gae``; this module is for the trainers
written here (A2C, custom PPO) and to state the semantics once.
"""

from __future__ import annotations

from typing import Literal

import jax
import jax.numpy as jnp

AdvantageKind = Literal["gae", "brax"]


def compute_gae(
    rewards: jax.Array,
    values: jax.Array,
    bootstrap_value: jax.Array,
    discount: jax.Array,
    truncation: jax.Array,
    *,
    gamma: float,
    lambda_: float,
    advantage: AdvantageKind = "gae",
) -> tuple[jax.Array, jax.Array]:
    """Value targets and advantages of a time-major rollout.

    Args:
        rewards: ``[T, ...]`` reward of step t.
        values: ``[T, ...]`` V(s_t) of the observation step t acted on.
        bootstrap_value: ``[...]`` V(s_T) of the observation after the last step.
        discount: ``[T, ...]`` ``1 - done_t`` (0 at terminal and at timeout).
        truncation: ``[T, ...]`` 1 where step t hit the time limit.
        gamma: discount factor.
        lambda_: GAE lambda (0 = one-step TD, 1 = Monte Carlo).
        advantage: ``"gae"`` (standard, ``vs - values``) or ``"brax"`` (see module docstring).

    Returns:
        ``(vs, advantages)``, both ``[T, ...]`` and gradient-stopped; ``vs`` are the
        lambda-return value targets.
    """
    rewards = jnp.asarray(rewards, jnp.float32)
    values = jnp.asarray(values, jnp.float32)
    bootstrap_value = jnp.asarray(bootstrap_value, jnp.float32)
    truncation = jnp.asarray(truncation, jnp.float32)
    termination = (1.0 - jnp.asarray(discount, jnp.float32)) * (1.0 - truncation)
    truncation_mask = 1.0 - truncation
    continuing = gamma * (1.0 - termination)

    values_t_plus_1 = jnp.concatenate([values[1:], bootstrap_value[None]], axis=0)
    deltas = (rewards + continuing * values_t_plus_1 - values) * truncation_mask

    def step(
        acc: jax.Array, xs: tuple[jax.Array, jax.Array, jax.Array]
    ) -> tuple[jax.Array, jax.Array]:
        delta, cont, mask = xs
        # mask=0 at a truncated step resets the accumulator: no advantage crosses the boundary.
        acc = delta + cont * mask * lambda_ * acc
        return acc, acc

    _, vs_minus_v = jax.lax.scan(
        step,
        jnp.zeros_like(bootstrap_value),
        (deltas, continuing, truncation_mask),
        reverse=True,
    )
    vs = vs_minus_v + values
    if advantage == "gae":
        advantages = vs_minus_v
    elif advantage == "brax":
        vs_t_plus_1 = jnp.concatenate([vs[1:], bootstrap_value[None]], axis=0)
        advantages = (rewards + continuing * vs_t_plus_1 - values) * truncation_mask
    else:
        raise ValueError(f"advantage must be 'gae' or 'brax', got {advantage!r}")
    return jax.lax.stop_gradient(vs), jax.lax.stop_gradient(advantages)
