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
import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State

from mjnav.errors import ConfigError
from mjnav.learn.config import TrainConfig, as_config_value, parse_world_spec
from mjnav.sim.env import REWARD_TERMS, NavEnv, WorldArrays, make_env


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


# How much padded lidar work a shared step may cost against its worlds' own (group_slots). The
# known preset's 11 worlds then compile as 2 steps (2.24x the lidar work, 5,376 agent slots for its
# 3,968 agents); at 2.5, 3 steps (1.89x, 4,864 slots); at 1.5, 5 steps (1.35x). Measured on the
# 2-core CPU (docs/benchmarks.md): 2 steps compile the known update 1.44x as long as one world's, 3
# steps 1.8x, for 3 % more bytes per agent-step than 3 steps; the environment is a few percent of
# an update's FLOPs, so fewer programs are worth the extra rays.
DEFAULT_MAX_PADDING = 3.5


@dataclasses.dataclass(frozen=True)
class StepGroup:
    """World slots stepped by one compiled step.

    ``env`` (the member with the most agents) resets and steps every instance of every member, each
    instance with its own world's :class:`~mjnav.sim.env.WorldArrays` padded to ``env``'s agents and
    to the group's largest obstacle and node counts (``arrays``, one row per instance, member by
    member). A group of one slot steps that slot's environment as it is (``arrays`` is None).
    """

    env: NavEnv
    members: tuple[int, ...]
    num_worlds: int
    arrays: WorldArrays | None
    # The adaptive mix: each member's arrays once ([members, ...], padded to the group's sizes),
    # indexed per instance by the state's world assignment instead of fixed rows.
    table: WorldArrays | None = None

    @property
    def num_slots(self) -> int:
        """Agent slots of the group's step, padded agents included (``num_worlds x env agents``)."""
        return self.num_worlds * self.env.num_agents


def _lidar_work(num_agents: int, boxes: int, circles: int) -> int:
    """Ray-primitive tests per beam of one world instance: every agent against every primitive and
    every other robot (the caster's cost, which padding raises)."""
    return num_agents * (boxes + circles + num_agents)


def _group_work(slots: Sequence[WorldSlot], members: Sequence[int]) -> tuple[int, int]:
    """(padded, own) lidar work of stepping ``members`` as one group."""
    envs = [slots[k].env for k in members]
    a = max(e.num_agents for e in envs)
    nb = max(e.world.box_array().shape[0] for e in envs)
    nc = max(e.world.circle_array().shape[0] for e in envs)
    padded = sum(slots[k].num_worlds * _lidar_work(a, nb, nc) for k in members)
    own = sum(
        slots[k].num_worlds
        * _lidar_work(
            slots[k].env.num_agents,
            slots[k].env.world.box_array().shape[0],
            slots[k].env.world.circle_array().shape[0],
        )
        for k in members
    )
    return padded, own


def group_slots(slots: Sequence[WorldSlot], max_padding: float | None) -> list[list[int]]:
    """Slots that share one compiled step, as lists of slot indices (in slot order).

    Each slot joins the compatible group (same configuration, a world-independent model: see
    :meth:`NavEnv.can_step`) whose lidar work, padded, stays within ``max_padding`` times the
    members' own and grows least; otherwise it starts a group. Slots are taken by agent count and
    size, so the small worlds fill groups first. ``None``: every slot alone (one step per world).
    """
    if max_padding is None:
        return [[k] for k in range(len(slots))]
    order = sorted(
        range(len(slots)),
        key=lambda k: (slots[k].env.num_agents, _group_work(slots, [k])[1] / slots[k].num_worlds),
    )
    groups: list[list[int]] = []
    for k in order:
        best, best_ratio = None, max_padding
        for g in groups:
            lead = max(g, key=lambda j: slots[j].env.num_agents)
            big, small = (slots[lead].env, slots[k].env)
            if small.num_agents > big.num_agents:
                big, small = small, big
            if not big.can_step(small) or not all(big.can_step(slots[j].env) for j in g):
                continue
            padded, own = _group_work(slots, g + [k])
            if padded / own <= best_ratio:
                best, best_ratio = g, padded / own
        if best is None:
            groups.append([k])
        else:
            best.append(k)
    return [sorted(g) for g in sorted(groups, key=min)]


def _make_group(slots: Sequence[WorldSlot], members: Sequence[int]) -> StepGroup:
    """The :class:`StepGroup` of ``members``: its step's environment and padded arrays."""
    envs = [slots[k].env for k in members]
    lead = max(envs, key=lambda e: e.num_agents)
    worlds = sum(slots[k].num_worlds for k in members)
    if len(members) == 1:
        return StepGroup(lead, tuple(members), worlds, None, None)
    sizes = {
        "num_agents": lead.num_agents,
        "num_boxes": max(e.world.box_array().shape[0] for e in envs),
        "num_circles": max(e.world.circle_array().shape[0] for e in envs),
        "num_starts": max(int(e.world_arrays().starts.shape[0]) for e in envs),
        "num_goals": max(int(e.world_arrays().goals.shape[0]) for e in envs),
    }
    per_slot = [slots[k].env.world_arrays(**sizes) for k in members]
    table = jax.tree.map(lambda *xs: jnp.stack(xs), *per_slot)
    rows = [
        jax.tree.map(lambda x, n=slots[k].num_worlds: jnp.repeat(x[None], n, axis=0), arrays)
        for k, arrays in zip(members, per_slot, strict=True)
    ]
    stacked = jax.tree.map(lambda *xs: jnp.concatenate(xs), *rows)
    return StepGroup(lead, tuple(members), worlds, stacked, table)


class AgentBatchEnv(Env):
    """Several ``NavEnv`` worlds flattened into one batch of agents (``[N, ...]``, N = sum W_k A_k).

    ``reset(keys)`` takes ``[N, 2]`` keys (Brax passes one per batch element; the first ``sum W_k``
    are used, one per world instance) and ``step(state, action [N, ...])`` steps every instance.
    ``state.info`` holds what Brax's training loop reads: ``truncation``, ``time_out`` (timeouts
    bootstrap), ``episode_done`` and ``episode_metrics``; per-agent outcome codes are in ``outcome``.

    Worlds that can share one compiled step are stepped as one batch (:func:`group_slots`,
    ``max_padding``; ``None`` steps each world alone): the program compiles one step per group
    instead of one per world, and each step runs on a larger batch. The agents of the flat batch
    stay in slot order (slot ``k``'s agents are the ``k``-th range), padded agents left out.
    """

    def __init__(
        self,
        slots: Sequence[WorldSlot],
        max_padding: float | None = DEFAULT_MAX_PADDING,
        mix: str = "fixed",
    ) -> None:
        if not slots:
            raise ConfigError("worlds", "at least one world is needed")
        sizes = {s.env.observation_size for s in slots}
        if len(sizes) != 1:
            raise ConfigError("worlds", f"worlds disagree on the observation size: {sorted(sizes)}")
        spaces = {s.env.config.action_space for s in slots}
        if len(spaces) != 1:
            raise ConfigError("worlds", f"worlds disagree on the action space: {sorted(spaces)}")
        self.slots = tuple(slots)
        self.mix = mix
        self._obs_size = sizes.pop()
        self._action_space = spaces.pop()
        self._action_size = slots[0].env.action_size
        if mix == "adaptive":
            # Instances move between the worlds of a group only: every compatible world joins one
            # group, so any instance can take any world (its padded agents stay parked).
            self.groups = tuple(_make_group(slots, g) for g in group_slots(slots, math.inf))
            self.num_envs = sum(g.num_slots for g in self.groups)
            self._index_adaptive()
        else:
            self.groups = tuple(_make_group(slots, g) for g in group_slots(slots, max_padding))
            self.num_envs = sum(s.num_agents for s in slots)
            self._index_groups()

    def _index_groups(self) -> None:
        """Static index arrays between the groups' padded agent slots and the flat batch."""
        slot_key = np.cumsum([0] + [s.num_worlds for s in self.slots])  # first key of each slot
        gather, keys, sources, offset = np.zeros(self.num_envs, np.int64), [], [], 0
        slot_start = np.cumsum([0] + [s.num_agents for s in self.slots])
        for g in self.groups:
            A, row = g.env.num_agents, 0
            src = np.full(g.num_slots, self.num_envs, np.int64)  # the zero action row
            for k in g.members:
                W, a = self.slots[k].num_worlds, self.slots[k].env.num_agents
                pos = offset + (row + np.arange(W)[:, None]) * A + np.arange(a)[None, :]
                flat = slot_start[k] + np.arange(W * a)
                gather[flat] = pos.reshape(-1)
                src[pos.reshape(-1) - offset] = flat
                keys.append(slot_key[k] + np.arange(W))
                row += W
            sources.append(src)
            offset += g.num_slots
        self._gather = None if np.array_equal(gather, np.arange(offset)) else jnp.asarray(gather)
        self._sources = tuple(jnp.asarray(s) for s in sources)
        self._keys = np.concatenate(keys)
        self._key_split = np.cumsum([g.num_worlds for g in self.groups])[:-1]

    def _index_adaptive(self) -> None:
        """The adaptive layout: every agent slot of every group is a batch element (group by
        group, instance by instance), weighted 0 where it is a padded agent of its instance's
        current world; the starting assignment is the fixed mix's (each world its instances)."""
        self._member_agents = tuple(
            jnp.asarray([self.slots[k].env.num_agents for k in g.members], jnp.int32)
            for g in self.groups
        )
        self._member_slot = tuple(jnp.asarray(g.members, jnp.int32) for g in self.groups)
        self._gather = None  # group slots are the batch, in order
        self._key_split = np.cumsum([g.num_worlds for g in self.groups])[:-1]

    def initial_assignment(self) -> tuple[np.ndarray, ...]:
        """Per group, each instance's member index (into ``group.members``) of the fixed mix."""
        return tuple(
            np.repeat(np.arange(len(g.members)), [self.slots[k].num_worlds for k in g.members])
            for g in self.groups
        )

    def assignment(self, state: State) -> tuple[np.ndarray, ...]:
        """Per group, each instance's current member index (adaptive mix)."""
        return tuple(np.asarray(jax.device_get(w)) for w in state.info["assign"])

    def _group_arrays(self, g: StepGroup, assign: jax.Array) -> WorldArrays:
        """The per-instance world arrays of group ``g`` under ``assign`` (adaptive mix)."""
        if g.table is None:
            return jax.tree.map(
                lambda x: jnp.repeat(x[None], g.num_worlds, axis=0), g.env.world_arrays()
            )
        return jax.tree.map(lambda t: t[assign], g.table)

    def _reset_group(self, gi: int, keys: jax.Array, assign: jax.Array) -> State:
        g = self.groups[gi]
        arrays = self._group_arrays(g, assign)
        return jax.vmap(lambda a, kk, e=g.env: e.with_world(a).reset(kk))(arrays, keys)

    def _flatten_adaptive(self, states: Sequence[State], assign: Sequence[jax.Array]) -> State:
        """The flat batch of the adaptive layout, with each element's weight and world (slot
        index; -1 for a padded agent)."""
        flat = self._flatten_plain(states)
        weights, worlds = [], []
        for gi, g in enumerate(self.groups):
            A = g.env.num_agents
            live = jnp.arange(A)[None, :] < self._member_agents[gi][assign[gi]][:, None]
            weights.append(live.reshape(-1).astype(jnp.float32))
            slot = jnp.broadcast_to(self._member_slot[gi][assign[gi]][:, None], live.shape)
            worlds.append(jnp.where(live, slot, -1).reshape(-1))
        flat.info["weight"] = jnp.concatenate(weights)
        flat.info["world"] = jnp.concatenate(worlds)
        flat.info["assign"] = tuple(assign)
        return flat

    def reassign(self, state: State, assign: Sequence[jax.Array], key: jax.Array) -> State:
        """Give instances another world of their group (adaptive mix): an instance whose member
        index changes restarts all its robots in the new world; the others go on untouched.

        Jit it: the assignment is data, so a new mix never compiles anything again.
        """
        if self.mix != "adaptive":
            raise ConfigError("world_mix", "only the adaptive mix reassigns world instances")
        assign = tuple(jnp.asarray(a, jnp.int32) for a in assign)
        keys = jnp.split(
            jax.random.split(key, sum(g.num_worlds for g in self.groups)), self._key_split
        )
        states = []
        for gi, inner in enumerate(state.info["inner"]):
            fresh = self._reset_group(gi, keys[gi], assign[gi])
            moved = assign[gi] != state.info["assign"][gi]

            def pick(new: jax.Array, old: jax.Array, moved: jax.Array = moved) -> jax.Array:
                m = moved.reshape(moved.shape + (1,) * (new.ndim - 1))
                return jnp.where(m, new, old)

            states.append(jax.tree.map(pick, fresh, inner))
        return self._flatten_adaptive(states, assign)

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
        return self._flatten_plain(states)

    def _flatten_plain(self, states: Sequence[State]) -> State:
        def cat(xs: Sequence[jax.Array]) -> jax.Array:
            flat = jnp.concatenate([x.reshape((-1,) + x.shape[2:]) for x in xs])
            return flat if self._gather is None else flat[self._gather]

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
        if self.mix == "adaptive":
            n = sum(g.num_worlds for g in self.groups)
            if keys.shape[0] < n:
                keys = jax.random.split(keys[0], n)
            per = jnp.split(keys[:n], self._key_split)
            assign = tuple(jnp.asarray(a, jnp.int32) for a in self.initial_assignment())
            states = [self._reset_group(gi, per[gi], assign[gi]) for gi in range(len(self.groups))]
            return self._flatten_adaptive(states, assign)
        if keys.shape[0] < len(self._keys):  # fewer keys than instances: derive them all
            keys = jax.random.split(keys[0], len(self._keys))
        per_group = jnp.split(keys[self._keys], self._key_split)
        states = []
        for g, k in zip(self.groups, per_group, strict=True):
            if g.arrays is None:
                states.append(jax.vmap(g.env.reset)(k))
            else:
                states.append(
                    jax.vmap(lambda a, kk, e=g.env: e.with_world(a).reset(kk))(g.arrays, k)
                )
        return self._flatten(states)

    def step(self, state: State, action: jax.Array) -> State:
        if self.mix == "adaptive":
            return self._step_adaptive(state, action)
        padded = jnp.concatenate([action, jnp.zeros((1,) + action.shape[1:], action.dtype)])
        states = []
        for g, inner, src in zip(self.groups, state.info["inner"], self._sources, strict=True):
            a = padded[src].reshape((g.num_worlds, g.env.num_agents) + action.shape[1:])
            if g.arrays is None:
                states.append(jax.vmap(g.env.step)(inner, a))
            else:
                step = lambda arr, s, act, e=g.env: e.with_world(arr).step(s, act)  # noqa: E731
                states.append(jax.vmap(step)(g.arrays, inner, a))
        return self._flatten(states)

    def _step_adaptive(self, state: State, action: jax.Array) -> State:
        """Step every group slot; each instance with the arrays of its assigned world."""
        assign = state.info["assign"]
        states, start = [], 0
        for gi, (g, inner) in enumerate(zip(self.groups, state.info["inner"], strict=True)):
            a = action[start : start + g.num_slots].reshape(
                (g.num_worlds, g.env.num_agents) + action.shape[1:]
            )
            start += g.num_slots
            arrays = self._group_arrays(g, assign[gi])
            step = lambda arr, s, act, e=g.env: e.with_world(arr).step(s, act)  # noqa: E731
            states.append(jax.vmap(step)(arrays, inner, a))
        return self._flatten_adaptive(states, assign)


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
    return AgentBatchEnv(slots, mix=cfg.world_mix)


__all__ = ["AgentBatchEnv", "StepGroup", "WorldSlot", "build_batch_env", "group_slots"]
