"""The training batch: multi-agent, multi-world, one batch element per agent, for Brax's PPO parts.

Brax's PPO wants one reward, value, done and truncation per batch element, and its whole-env auto-reset
is wrong for per-agent episodes. :class:`AgentBatchEnv` therefore makes every *agent* of every world
instance one batch element: it holds several worlds, each with its own agent count and number of
parallel instances, steps them all, and concatenates their agents into one flat batch, so each update
merges the data of all worlds (the paper trains all known worlds in parallel). Agents restart inside
``NavEnv``; nothing is reset from outside.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

from mjnav.errors import ConfigError
from mjnav.learn.config import TrainConfig, as_config_value, parse_world_spec
from mjnav.sim.env import REWARD_TERMS, NavEnv, make_env


@dataclasses.dataclass(frozen=True)
class WorldSlot:
    """One world of a training batch: its environment and how many parallel instances run."""

    env: NavEnv
    num_worlds: int

    @property
    def num_agents(self) -> int:
        """Agents of this slot in the batch: the world's agents times its instances."""
        return self.env.num_agents * self.num_worlds

    @property
    def label(self) -> str:
        """``<world>_<agents>``, the key of this world's metrics (e.g. ``intersection_16``)."""
        return f"{self.env.world.name}_{self.env.num_agents}"


class AgentBatchEnv(Env):
    """Several ``NavEnv`` worlds flattened into one batch of agents (``[N, ...]``, N = sum W_k A_k).

    ``reset(keys)`` takes ``[N, 2]`` keys (Brax passes one per batch element; the first ``sum W_k``
    are used, one per world instance) and ``step(state, action [N, ...])`` steps every instance.
    ``state.info`` holds what Brax's training loop reads: ``truncation``, ``time_out`` (timeouts
    bootstrap), ``episode_done`` and ``episode_metrics``; per-agent outcome codes are in ``outcome``.
    """

    def __init__(self, slots: Sequence[WorldSlot]) -> None:
        if not slots:
            raise ConfigError("worlds", "at least one world is needed")
        sizes = {s.env.observation_size for s in slots}
        if len(sizes) != 1:
            raise ConfigError("worlds", f"worlds disagree on the observation size: {sorted(sizes)}")
        spaces = {s.env.config.action_space for s in slots}
        if len(spaces) != 1:
            raise ConfigError("worlds", f"worlds disagree on the action space: {sorted(spaces)}")
        self.slots = tuple(slots)
        self.num_envs = sum(s.num_agents for s in slots)
        self._obs_size = sizes.pop()
        self._action_space = spaces.pop()
        self._action_size = slots[0].env.action_size

    @property
    def observation_size(self) -> int:
        return self._obs_size

    @property
    def action_size(self) -> int:
        return self._action_size

    @property
    def backend(self) -> str:
        return "mjx"

    def _flatten(self, states: Sequence[State]) -> State:
        cat = lambda xs: jnp.concatenate([x.reshape((-1,) + x.shape[2:]) for x in xs])  # noqa: E731
        done = cat([s.done for s in states])
        trunc = cat([s.info["truncation"] for s in states])
        outcome = cat([s.info["outcome"] for s in states])
        terms = {k: cat([s.info["terms"][k] for s in states]) for k in REWARD_TERMS}
        info = {
            "inner": tuple(states),
            "truncation": trunc,
            "time_out": trunc,
            "episode_done": done,
            "episode_metrics": {"reward": cat([s.reward for s in states])},
            "outcome": outcome,
            "terms": terms,
        }
        return State(
            pipeline_state=None,
            obs=cat([s.obs for s in states]),
            reward=cat([s.reward for s in states]),
            done=done,
            metrics={},
            info=info,
        )

    def reset(self, rng: jax.Array) -> State:
        keys = (
            rng.reshape(-1, rng.shape[-1]) if rng.ndim > 1 else jax.random.split(rng, self.num_envs)
        )
        states, start = [], 0
        for slot in self.slots:
            k = keys[start : start + slot.num_worlds]
            if k.shape[0] < slot.num_worlds:  # fewer keys than instances: derive the rest
                k = jax.random.split(keys[0], slot.num_worlds)
            states.append(jax.vmap(slot.env.reset)(k))
            start += slot.num_worlds
        return self._flatten(states)

    def step(self, state: State, action: jax.Array) -> State:
        states, start = [], 0
        for slot, inner in zip(self.slots, state.info["inner"], strict=True):
            n = slot.num_agents
            a = action[start : start + n].reshape(
                (slot.num_worlds, slot.env.num_agents) + action.shape[1:]
            )
            states.append(jax.vmap(slot.env.step)(inner, a))
            start += n
        return self._flatten(states)


def build_batch_env(cfg: TrainConfig, action_space: str | None = None) -> AgentBatchEnv:
    """The training batch of ``cfg.worlds`` (continuous actions for PPO/A2C, discrete for DDQN)."""
    if action_space is None:
        action_space = "discrete" if cfg.algo == "ddqn" else "continuous"
    slots = []
    for entry in cfg.worlds:
        name, agents, worlds = parse_world_spec(entry, cfg.worlds_per_entry)
        env = make_env(
            name,
            agents,
            config_overrides={
                "lidar.num_beams": cfg.num_beams,
                "max_steps": cfg.max_steps,
                **{k: as_config_value(v) for k, v in cfg.env_overrides.items()},
                "action_space": action_space,
            },
        )
        slots.append(WorldSlot(env, worlds))
    return AgentBatchEnv(slots)


__all__ = ["AgentBatchEnv", "WorldSlot", "build_batch_env"]
