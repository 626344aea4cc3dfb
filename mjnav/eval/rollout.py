"""Batched rollouts and per-agent-episode outcome tables (the paper's Reached goal / Timeout / Collision).

A rollout runs ``num_worlds`` instances of one environment for ``num_steps`` control steps under a policy
``(obs [A, D], rng) -> action`` and counts every agent-episode that ends, by outcome. Episodes still
running at the end are not counted.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from mjnav.sim.env import OUTCOME_NAMES, NavEnv

Policy = Callable[[jax.Array, jax.Array], jax.Array]


@dataclasses.dataclass
class Outcomes:
    """Counts of finished agent-episodes by outcome, plus the sum of per-step reward-term metrics."""

    counts: dict[str, int]
    steps: int
    num_worlds: int
    num_agents: int
    metrics: dict[str, float]

    @property
    def episodes(self) -> int:
        return int(sum(self.counts.values()))

    def rates(self) -> dict[str, float]:
        """Fraction of finished agent-episodes per outcome (NaN when none finished)."""
        n = self.episodes
        return {k: (v / n if n else float("nan")) for k, v in self.counts.items()}


def rollout(
    env: NavEnv, policy: Policy, rng: jax.Array, num_worlds: int, num_steps: int
) -> Outcomes:
    """Run the policy in ``num_worlds`` parallel worlds for ``num_steps`` steps and count outcomes."""
    k_reset, k_run = jax.random.split(rng)

    def run(k_reset, k_run):
        state = jax.vmap(env.reset)(jax.random.split(k_reset, num_worlds))

        def body(carry, key):
            state, counts, msum = carry
            keys = jax.random.split(key, num_worlds)
            action = jax.vmap(policy)(state.obs, keys)
            state = jax.vmap(env.step)(state, action)
            out = state.info["outcome"]
            counts = counts + jnp.stack([(out == c).sum() for c in OUTCOME_NAMES])
            msum = jax.tree.map(lambda a, b: a + b.sum(), msum, state.metrics)
            return (state, counts, msum), None

        msum = jax.tree.map(lambda x: jnp.zeros((), jnp.float32), state.metrics)
        init = (state, jnp.zeros(len(OUTCOME_NAMES), jnp.int32), msum)
        (state, counts, msum), _ = jax.lax.scan(body, init, jax.random.split(k_run, num_steps))
        return counts, msum

    counts, msum = jax.jit(run)(k_reset, k_run)
    counts = np.asarray(counts)
    return Outcomes(
        counts={name: int(c) for name, c in zip(OUTCOME_NAMES.values(), counts, strict=True)},
        steps=num_steps,
        num_worlds=num_worlds,
        num_agents=env.num_agents,
        metrics={k: float(v) / (num_steps * num_worlds) for k, v in msum.items()},
    )


def outcome_table(rows: list[tuple[str, int, Outcomes]]) -> str:
    """A Markdown table in the paper's layout, one row per (world, agents, outcomes)."""
    head = (
        "| Environment | Num. agents | Episodes | Reached goal | Timeout | Collision "
        "(world) | Collision (robot) |\n|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for world, agents, o in rows:
        r = o.rates()
        lines.append(
            f"| {world} | {agents} | {o.episodes} | {100 * r['goal']:.2f} % | "
            f"{100 * r['timeout']:.2f} % | {100 * r['collision_world']:.2f} % | "
            f"{100 * r['collision_robot']:.2f} % |"
        )
    return "\n".join(lines)
