"""A JaxMARL ``MultiAgentEnv`` over one mjnav world instance (docs/interop.md).

JaxMARL's algorithms (IPPO, MAPPO in its ``baselines``) take an env with the JaxNav interface:
``env.agents``, ``observation_space(agent)`` / ``action_space(agent)``, ``reset(key) -> (obs,
state)`` and ``step(key, state, actions) -> (obs, state, rewards, dones, infos)`` with every
per-agent value in a dict keyed by agent name, pure and jittable so it can be vmapped over
environments and scanned over time. :class:`MjnavMultiAgentEnv` is one, over
:class:`mjnav.sim.env.NavEnv`.

When jaxmarl is installed the class subclasses ``jaxmarl.environments.multi_agent_env
.MultiAgentEnv`` and uses ``jaxmarl.environments.spaces`` (so ``LogWrapper`` and the baselines'
isinstance checks see a JaxMARL env); without it, a minimal base with the same ``step``
auto-reset and spaces with the same attributes (``Box.low/high/shape/dtype``,
``Discrete.n``) stand in, so this module always imports.

Episodes. NavEnv restarts an agent as soon as its agent-episode ends (goal, collision,
``max_steps`` timeout); that is the per-agent semantics mjnav trains with and it fits how
JaxMARL's IPPO/MAPPO use ``dones``: each agent is one actor whose GAE is cut where its own
``dones[agent]`` is true, and the observation returned with it is already that of the agent's
next agent-episode (as after JaxMARL's auto-reset). So:

* ``dones[agent]``: that agent's agent-episode ended this step (``info["terminated"]`` for a goal
  or a collision, ``info["time_out"]`` for the per-agent step limit, ``info["outcome"]`` the code
  of :data:`mjnav.sim.env.OUTCOME_NAMES`);
* ``dones["__all__"]``: the world's own horizon of ``episode_steps`` steps (default the config's
  ``max_steps``) has passed; JaxMARL's ``step`` then resets the whole world (a fresh
  randomization draw and layout) and every agent's ``dones`` is true. This horizon is also what
  JaxMARL's ``LogWrapper`` reports as an episode (a return summed over that many steps, which
  may hold several agent-episodes of one robot).

Every info value is an array ``[num_agents]`` (JaxMARL's baselines reshape infos to
``[num_actors]``). Randomness: each ``step`` uses the key it is given (NavEnv's own key in its
state is replaced by it), so a rollout is a function of the keys, as JaxMARL users expect.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from mjnav.interop.actions import check_actions
from mjnav.sim.env import DISCRETE_ACTIONS, NavEnv, make_env

try:
    from jaxmarl.environments import spaces as _marl_spaces
    from jaxmarl.environments.multi_agent_env import MultiAgentEnv as _MarlBase

    HAVE_JAXMARL = True
except ImportError:
    HAVE_JAXMARL = False


if HAVE_JAXMARL:
    Box = _marl_spaces.Box
    Discrete = _marl_spaces.Discrete
    MultiAgentEnvBase = _MarlBase
else:

    class Box:  # type: ignore[no-redef]
        """A box space with JaxMARL's attributes (``low``, ``high``, ``shape``, ``dtype``)."""

        def __init__(self, low: Any, high: Any, shape: tuple[int, ...], dtype: Any = jnp.float32):
            """Args: low, high: bounds (scalars or arrays); shape: sample shape; dtype: dtype."""
            self.low, self.high, self.shape, self.dtype = low, high, tuple(shape), dtype

        def sample(self, rng: jax.Array) -> jax.Array:
            """A uniform sample in ``[low, high]``."""
            return jax.random.uniform(rng, self.shape, minval=self.low, maxval=self.high).astype(
                self.dtype
            )

        def contains(self, x: jax.Array) -> jax.Array:
            """Whether every entry of ``x`` lies in the bounds."""
            return jnp.logical_and(jnp.all(x >= self.low), jnp.all(x <= self.high))

    class Discrete:  # type: ignore[no-redef]
        """A discrete space with JaxMARL's attributes (``n``, ``shape == ()``, ``dtype``)."""

        def __init__(self, num_categories: int, dtype: Any = jnp.int32):
            """Args: num_categories: number of actions; dtype: the action dtype."""
            self.n, self.shape, self.dtype = int(num_categories), (), dtype

        def sample(self, rng: jax.Array) -> jax.Array:
            """A uniform action index."""
            return jax.random.randint(rng, self.shape, 0, self.n).astype(self.dtype)

        def contains(self, x: jax.Array) -> jax.Array:
            """Whether ``x`` is a valid index."""
            return jnp.logical_and(x >= 0, x < self.n)

    class MultiAgentEnvBase:  # type: ignore[no-redef]
        """The part of JaxMARL's ``MultiAgentEnv`` its algorithms rely on, for use without it."""

        def __init__(self, num_agents: int) -> None:
            """Args: num_agents: agents, named ``agent_0 ...``."""
            self.num_agents = num_agents
            self.agents = [f"agent_{i}" for i in range(num_agents)]
            self.observation_spaces: dict[str, Any] = {}
            self.action_spaces: dict[str, Any] = {}

        @partial(jax.jit, static_argnums=(0,))
        def step(
            self, key: jax.Array, state: Any, actions: dict[str, jax.Array], reset_state: Any = None
        ) -> tuple[dict, Any, dict, dict, dict]:
            """``step_env``, then a reset of the whole env where ``dones["__all__"]`` (JaxMARL's)."""
            key, key_reset = jax.random.split(key)
            obs_st, states_st, rewards, dones, infos = self.step_env(key, state, actions)
            if reset_state is None:
                obs_re, states_re = self.reset(key_reset)
            else:
                states_re, obs_re = reset_state, self.get_obs(reset_state)
            states = jax.tree.map(
                lambda x, y: jax.lax.select(dones["__all__"], x, y), states_re, states_st
            )
            obs = jax.tree.map(lambda x, y: jax.lax.select(dones["__all__"], x, y), obs_re, obs_st)
            return obs, states, rewards, dones, infos

        def observation_space(self, agent: str) -> Any:
            """The observation space of ``agent``."""
            return self.observation_spaces[agent]

        def action_space(self, agent: str) -> Any:
            """The action space of ``agent``."""
            return self.action_spaces[agent]

        @property
        def name(self) -> str:
            """The env's name."""
            return type(self).__name__


@struct.dataclass
class MjnavMarlState:
    """The adapter's state: NavEnv's brax ``State`` plus the world's step count and done flag.

    ``done``/``step`` mirror JaxMARL's base ``State`` fields.
    """

    nav: Any
    step: jax.Array
    done: jax.Array


class MjnavMultiAgentEnv(MultiAgentEnvBase):
    """JaxMARL ``MultiAgentEnv`` of one mjnav world with ``num_agents`` robots (module docstring).

    Args:
        world: a registered world name, a world file or a :class:`mjnav.worlds.schema.World`.
        num_agents: robots (default the world's).
        config_overrides: NavEnv configuration overrides (``{"lidar.num_beams": 64}``).
        env: an already built :class:`NavEnv` to use instead of ``world``/``num_agents``.
        episode_steps: the world's horizon (``dones["__all__"]``); default ``max_steps``.
    """

    def __init__(
        self,
        world: str | Path | Any = "tube",
        num_agents: int | None = None,
        *,
        config_overrides: dict[str, Any] | None = None,
        env: NavEnv | None = None,
        episode_steps: int | None = None,
    ) -> None:
        nav = env if env is not None else make_env(world, num_agents, config_overrides)
        super().__init__(num_agents=nav.num_agents)
        self.nav = nav
        self.episode_steps = int(episode_steps or nav.config.max_steps)
        if self.episode_steps < 1:
            raise ValueError(f"episode_steps must be positive, got {episode_steps}")
        self.agents = [f"agent_{i}" for i in range(nav.num_agents)]
        self.continuous = nav.config.action_space == "continuous"
        obs_space = Box(-jnp.inf, jnp.inf, (nav.observation_size,), jnp.float32)
        act_space = (
            Box(-1.0, 1.0, (2,), jnp.float32)
            if self.continuous
            else Discrete(len(DISCRETE_ACTIONS))
        )
        self.observation_spaces = {a: obs_space for a in self.agents}
        self.action_spaces = {a: act_space for a in self.agents}

    def _obs(self, nav_state: Any) -> dict[str, jax.Array]:
        return {a: nav_state.obs[i] for i, a in enumerate(self.agents)}

    @partial(jax.jit, static_argnums=(0,))
    def reset(self, key: jax.Array) -> tuple[dict[str, jax.Array], MjnavMarlState]:
        """Every agent starts an agent-episode; returns (observations, state)."""
        nav_state = self.nav.reset(key)
        state = MjnavMarlState(nav=nav_state, step=jnp.zeros((), jnp.int32), done=jnp.array(False))
        return self._obs(nav_state), state

    def _checked(self, actions: Any) -> dict[str, Any]:
        return check_actions(
            actions, self.agents, continuous=self.continuous, num_discrete=len(DISCRETE_ACTIONS)
        )

    def step(
        self,
        key: jax.Array,
        state: MjnavMarlState,
        actions: dict[str, jax.Array],
        reset_state: Any = None,
    ) -> tuple[dict, MjnavMarlState, dict, dict, dict]:
        """JaxMARL's ``step`` (``step_env``, then a whole-world reset on ``dones["__all__"]``).

        The actions are checked first (:func:`mjnav.interop.actions.check_actions`): the dict, its
        keys, shapes and dtypes always (at trace time under ``jit``), the values where they are
        concrete (a call outside ``jit``). Inside a trace, values are NavEnv's: clipped to
        ``[-1, 1]``, and a NaN action is the stop command.
        """
        return super().step(key, state, self._checked(actions), reset_state)

    def step_env(
        self, key: jax.Array, state: MjnavMarlState, actions: dict[str, jax.Array]
    ) -> tuple[dict, MjnavMarlState, dict, dict, dict]:
        """One control step without the whole-world reset (JaxMARL's ``step`` adds it)."""
        checked = self._checked(actions)
        act = jnp.stack([jnp.asarray(checked[a]) for a in self.agents])
        if self.continuous:
            act = act.astype(jnp.float32)
        else:
            act = act.reshape(self.num_agents).astype(jnp.int32)
        nav_state = state.nav.replace(info={**state.nav.info, "rng": key})
        nav_state = self.nav.step(nav_state, act)
        t = state.step + 1
        horizon = t >= self.episode_steps
        info = nav_state.info
        outcome = info["outcome"]
        agent_done = (nav_state.done > 0) | horizon
        dones = {a: agent_done[i] for i, a in enumerate(self.agents)}
        dones["__all__"] = horizon
        rewards = {a: nav_state.reward[i] for i, a in enumerate(self.agents)}
        A = self.num_agents
        infos = {
            "outcome": outcome,
            "terminated": (outcome >= 1) & (outcome <= 3),
            "time_out": outcome == 4,
            "goal": outcome == 1,
            "collision": (outcome == 2) | (outcome == 3),
            "horizon": jnp.full((A,), horizon),
        }
        new_state = MjnavMarlState(nav=nav_state, step=t, done=horizon)
        return self._obs(nav_state), new_state, rewards, dones, infos

    def get_obs(self, state: MjnavMarlState) -> dict[str, jax.Array]:
        """The observations of ``state``, keyed by agent."""
        return self._obs(state.nav)

    @property
    def world_state_size(self) -> int:
        """Length of one row of :meth:`get_world_state`."""
        A = self.num_agents
        return A + 7 * A + 1 + self.nav.observation_size

    def get_world_state(self, state: MjnavMarlState) -> jax.Array:
        """A centralised critic's input ``[num_agents, world_state_size]`` (as JaxNav's MAPPO uses).

        Row ``i``: agent ``i``'s one-hot, then every robot's position and goal (scaled to the arena,
        centred), heading / pi and commanded (v, omega) / limits, the world's step / horizon, then
        agent ``i``'s own observation. The obstacles are the world's and never change, so they are
        not repeated here.
        """
        nav, A = self.nav, self.num_agents
        size = jnp.array([nav.world.width, nav.world.height], jnp.float32)
        poses = nav.poses(state.nav.pipeline_state)
        r = nav.config.robot
        shared = jnp.concatenate(
            [
                (poses[:, :2] / size - 0.5).reshape(-1),
                (poses[:, 2] / jnp.pi).reshape(-1),
                (state.nav.info["goal"] / size - 0.5).reshape(-1),
                (state.nav.info["cmd"] / jnp.array([r.v_max, r.w_max])).reshape(-1),
                (state.step / self.episode_steps)[None].astype(jnp.float32),
            ]
        )
        return jnp.concatenate(
            [jnp.eye(A), jnp.broadcast_to(shared, (A, shared.size)), state.nav.obs], axis=1
        )

    def get_avail_actions(self, state: MjnavMarlState) -> dict[str, jax.Array]:
        """Every action is always available (ones of the action count, or of 2 for continuous)."""
        n = 2 if self.continuous else len(DISCRETE_ACTIONS)
        return {a: jnp.ones((n,), bool) for a in self.agents}

    @property
    def agent_classes(self) -> dict[str, list[str]]:
        """One class: every robot is the same robot."""
        return {"robot": list(self.agents)}

    @property
    def name(self) -> str:
        """The env's name (the world's)."""
        return f"mjnav_{self.nav.world.name}"


__all__ = [
    "HAVE_JAXMARL",
    "Box",
    "Discrete",
    "MjnavMarlState",
    "MjnavMultiAgentEnv",
    "MultiAgentEnvBase",
]
