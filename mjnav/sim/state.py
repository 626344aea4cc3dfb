"""The typed per-agent episode state of :class:`mjnav.sim.env.NavEnv` (``AgentInfo``).

``state.info`` stays a plain dict (Brax's wrappers and the learn/eval stages index it by key), and its
per-agent part is an :class:`AgentInfo` spread into it (:meth:`AgentInfo.to_info`) and read back from
it (:meth:`AgentInfo.from_info`). The whole of ``state.info``:

==============  ===============  ==============================================================
key             shape            meaning
==============  ===============  ==============================================================
``goal``        [A, 2] float32   current goal (m, world frame)
``prev_dist``   [A] float32      distance to the goal after the previous step (m; r_dist)
``best_dist``   [A] float32      shortest distance to the goal this agent-episode (m; r_sd)
``steps``       [A] int32        control steps taken in this agent-episode
``cmd``         [A, 2] float32   ramped (v, omega) command the actuators track
``prev_w``      [A] float32      last target omega (rad/s; r_wig)
``prev_f``      [A] int32        last turn direction flag, -1/0/+1 (r_wig)
``wig``         [A, T] float32   window of the last T direction flips (r_wig)
``wheel``       [A, 2] float32   display wheel angles (rad; the planar model's spinning wheels)
``parked``      [A] bool         agent found no free start node and waits off the map
``end_xy``      [A, 2] float32   position at the end of the last step's physics (before restart)
``queue``       [A, L+1, 2]      commands waiting out the control latency (queue[:, k]: k steps ago)
``rng``         [2] uint32       the world's key
``dr``          dict of scalars  the world's domain-randomization draw (mjnav.sim.randomize)
``truncation``  [A] float32      1 where this step ended an agent-episode by timeout
``outcome``     [A] int32        outcome code of the agent-episode this step ended (0 running)
``terms``       dict of [A]      this step's reward terms (mjnav.sim.env.REWARD_TERMS)
==============  ===============  ==============================================================

The first twelve are :class:`AgentInfo`; ``rng`` and ``dr`` belong to the world and the last three
report the step.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class AgentInfo:
    """Per-agent episode state carried from one step to the next (see the module's table)."""

    goal: jax.Array
    prev_dist: jax.Array
    best_dist: jax.Array
    steps: jax.Array
    cmd: jax.Array
    prev_w: jax.Array
    prev_f: jax.Array
    wig: jax.Array
    wheel: jax.Array
    parked: jax.Array
    end_xy: jax.Array
    queue: jax.Array

    @classmethod
    def fresh(
        cls,
        goal: jax.Array,
        dist: jax.Array,
        end_xy: jax.Array,
        parked: jax.Array,
        wheel: jax.Array,
        wig_window: int,
        queue_len: int,
    ) -> AgentInfo:
        """The state of agents that start an agent-episode at distance ``dist`` from ``goal``.

        Args:
          goal: ``[A, 2]`` goals.
          dist: ``[A]`` distance from the start to the goal (the first r_dist/r_sd reference).
          end_xy: ``[A, 2]`` start positions.
          parked: ``[A]`` agents that found no free start node.
          wheel: ``[A, 2]`` display wheel angles (kept across restarts: the wheels keep turning).
          wig_window: T, the window length of r_wig.
          queue_len: slots of the latency queue (longest latency + 1).
        """
        A = goal.shape[0]
        return cls(
            goal=goal,
            prev_dist=dist,
            best_dist=dist,
            steps=jnp.zeros(A, jnp.int32),
            cmd=jnp.zeros((A, 2)),
            prev_w=jnp.zeros(A),
            prev_f=jnp.zeros(A, jnp.int32),
            wig=jnp.zeros((A, wig_window)),
            wheel=wheel,
            parked=parked,
            end_xy=end_xy,
            queue=jnp.zeros((A, queue_len, 2)),
        )

    def restart(self, mask: jax.Array, fresh: AgentInfo) -> AgentInfo:
        """This state where ``mask [A]`` is false, ``fresh`` where it is true."""

        def pick(new: jax.Array, old: jax.Array) -> jax.Array:
            m = mask.reshape(mask.shape + (1,) * (old.ndim - 1))
            return jnp.where(m, new, old)

        return jax.tree.map(pick, fresh, self)

    def to_info(self) -> dict[str, jax.Array]:
        """The fields as ``state.info`` entries."""
        return {name: getattr(self, name) for name in FIELDS}

    @classmethod
    def from_info(cls, info: dict[str, Any]) -> AgentInfo:
        """The per-agent part of ``state.info``."""
        return cls(**{name: info[name] for name in FIELDS})


FIELDS: tuple[str, ...] = tuple(AgentInfo.__dataclass_fields__)

__all__ = ["AgentInfo", "FIELDS"]
