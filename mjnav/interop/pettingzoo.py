"""A PettingZoo ``ParallelEnv`` over one or a batch of mjnav world instances (docs/interop.md).

TorchRL (``PettingZooWrapper``), BenchMARL, RLlib (``ParallelPettingZooEnv``) and SB3 through
SuperSuit take a PettingZoo ``ParallelEnv``; :class:`MjnavParallelEnv` is one, with Gymnasium
spaces and ``render_mode="rgb_array"``.

Agents. ``num_worlds`` world instances of ``A`` robots each are stepped together (one jitted,
vmapped :class:`mjnav.sim.env.NavEnv` step); the agents are ``robot_0 ... robot_{W*A-1}``, robot
``i`` of world ``w`` being ``robot_{w*A + i}``. All agents are homogeneous and share the
``<group>_<index>`` name convention, so TorchRL/BenchMARL put them in one group ``robot`` (one
shared policy, as mjnav trains) and AgileRL treats them as interchangeable. Each agent's
``info`` names its ``world`` and ``robot``.

Episodes. NavEnv restarts an agent the moment its agent-episode ends (goal, collision, timeout)
while the others carry on; PettingZoo instead removes a finished agent until ``reset()`` and
forbids reviving it. The adapter maps one onto the other:

* goal reached or a collision (``info["outcome"]`` 1, 2, 3) -> ``terminations[agent] = True``;
* the per-agent step limit ``max_steps`` (outcome 4, ``time_out``) -> ``truncations[agent] = True``
  (a time limit, so learners bootstrap from the value of the last observation);
* that step's reward is the agent's last one, and the agent leaves ``env.agents``;
* a finished robot leaves the world too: it is moved far outside the arena (beyond every lidar's
  range) and commanded to stand still, so the robots still driving neither see it nor collide with
  it (JaxNav's "evaporating" agents). The step in which it finishes, NavEnv has already put it on a
  free start node, so the others' observation of that one step may show it there;
* the PettingZoo episode ends when every agent has finished (``env.agents == []``); since each
  agent times out after ``max_steps``, that is at most ``max_steps`` steps after ``reset()``.

For the continuing, per-agent-restart training mjnav itself uses, run NavEnv (or the JaxMARL
adapter, :mod:`mjnav.interop.jaxmarl`) directly.
"""

from __future__ import annotations

import atexit
import functools
import weakref
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjnav.errors import MjnavError
from mjnav.interop.actions import check_actions
from mjnav.sim.env import DISCRETE_ACTIONS, OUTCOME_NAMES, NavEnv, make_env

try:
    import gymnasium
    from pettingzoo import ParallelEnv
except ImportError as e:  # pragma: no cover - exercised only without the dev extra
    raise ImportError(
        f"mjnav.interop.pettingzoo needs pettingzoo and gymnasium ({e}); "
        "pip install pettingzoo gymnasium (both are in mjnav's dev extra)"
    ) from None

# Where finished robots wait (m): far beyond any lidar range, 3 m apart, away from NavEnv's own
# parking spot at x = -1000.
_GONE_X = -2000.0
_GONE_SPACING = 3.0
# The discrete "stop" action (v = 0, omega = 0) of mjnav.sim.env.DISCRETE_ACTIONS.
_STOP_INDEX = int(np.flatnonzero((DISCRETE_ACTIONS == 0.0).all(axis=1))[0])


def _move_away(env: NavEnv, data: Any, gone: jax.Array) -> Any:
    """Put the robots in ``gone [A]`` at their waiting spots outside the arena, at rest."""
    ix, A = env.index, env.num_agents
    x = jnp.full(A, _GONE_X)
    y = _GONE_X + _GONE_SPACING * jnp.arange(A, dtype=jnp.float32)
    q, v = data.qpos, data.qvel
    if ix.wheeled:  # free joint: x, y of the root; the orientation and height are kept
        r, d = jnp.asarray(ix.qpos_root), jnp.asarray(ix.dof_root)
        q = q.at[r].set(jnp.where(gone, x, q[r])).at[r + 1].set(jnp.where(gone, y, q[r + 1]))
        for adr in [d + k for k in range(6)] + [ix.dof_wheel_l, ix.dof_wheel_r]:
            v = v.at[adr].set(jnp.where(gone, 0.0, v[adr]))
    else:
        q = q.at[ix.qpos_x].set(jnp.where(gone, x, q[ix.qpos_x]))
        q = q.at[ix.qpos_y].set(jnp.where(gone, y, q[ix.qpos_y]))
        for adr in (ix.dof_x, ix.dof_y, ix.dof_yaw):
            v = v.at[adr].set(jnp.where(gone, 0.0, v[adr]))
    return data.replace(qpos=q, qvel=v)


def _releaser(owner: Any, renderer: Any) -> weakref.finalize:
    """Close ``renderer`` once: when the returned finalizer is called (``close()``), when ``owner``
    is collected, or at interpreter exit.

    The exit hook is registered now, after MuJoCo's EGL module registered its ``eglTerminate``, so
    it runs before that and before the modules are torn down: an unreleased renderer otherwise
    prints two "Exception ignored in Renderer.__del__ ... eglGetCurrentContext" tracebacks at exit.
    """

    def release() -> None:
        atexit.unregister(release)
        renderer.close()  # idempotent in MuJoCo

    atexit.register(release)
    finalizer = weakref.finalize(owner, release)
    finalizer.atexit = False  # the atexit hook above does it, in the right order
    return finalizer


class MjnavParallelEnv(ParallelEnv):
    """PettingZoo ``ParallelEnv`` of ``num_worlds`` mjnav world instances (module docstring).

    Args:
        world: a registered world name, a world file or a :class:`mjnav.worlds.schema.World`.
        num_agents: robots per world (default the world's).
        num_worlds: world instances stepped together; agents are named ``robot_{w*A + i}``.
        render_mode: ``None`` or ``"rgb_array"`` (``render()`` returns world 0's top view).
        config_overrides: NavEnv configuration overrides (``{"lidar.num_beams": 64}``).
        env: an already built :class:`NavEnv` to use instead of ``world``/``num_agents``.
        width, height: frame size of ``render()`` in pixels (height default: the arena's aspect).
    """

    metadata = {
        "name": "mjnav_v0",
        "render_modes": ["rgb_array"],
        "is_parallelizable": True,
        "render_fps": 4,
    }

    def __init__(
        self,
        world: str | Path | Any = "tube",
        num_agents: int | None = None,
        *,
        num_worlds: int = 1,
        render_mode: str | None = None,
        config_overrides: dict[str, Any] | None = None,
        env: NavEnv | None = None,
        width: int = 480,
        height: int | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise MjnavError(f"render_mode {render_mode!r} is not supported (None or 'rgb_array')")
        if int(num_worlds) < 1:
            raise MjnavError(f"num_worlds must be positive, got {num_worlds}")
        self.nav = env if env is not None else make_env(world, num_agents, config_overrides)
        self.render_mode = render_mode
        self.num_worlds = int(num_worlds)
        self.robots_per_world = self.nav.num_agents
        world_ = self.nav.world
        # The frame follows the arena's aspect ratio unless a height is given (even, for encoders).
        aspect = float(world_.height) / float(world_.width)
        self.width = int(width)
        self.height = int(height) if height is not None else max(2, 2 * round(width * aspect / 2))
        n = self.num_worlds * self.robots_per_world
        self.possible_agents = [f"robot_{k}" for k in range(n)]
        self.agents: list[str] = []
        self._index = {a: k for k, a in enumerate(self.possible_agents)}
        self._continuous = self.nav.config.action_space == "continuous"
        self._observation_spaces = {a: self._make_observation_space() for a in self.possible_agents}
        self._action_spaces = {a: self._make_action_space() for a in self.possible_agents}
        self._rng = jax.random.PRNGKey(0)
        self._state: Any = None
        self._gone = np.zeros(n, bool)
        self._renderer: Any = None
        self._render_data: Any = None
        self._release_renderer: weakref.finalize | None = None

        nav, W = self.nav, self.num_worlds

        def reset(keys: jax.Array) -> Any:
            return jax.vmap(nav.reset)(keys)

        def step(state: Any, actions: jax.Array, gone: jax.Array) -> tuple[Any, dict[str, Any]]:
            state = jax.vmap(nav.step)(state, actions)
            finished = gone | (state.info["outcome"] > 0)
            data = jax.vmap(functools.partial(_move_away, nav))(state.pipeline_state, finished)
            state = state.replace(pipeline_state=data)
            out = {"obs": state.obs, "reward": state.reward, "outcome": state.info["outcome"]}
            return state, out

        self._reset_fn = jax.jit(reset)
        self._poses_fn = jax.jit(jax.vmap(nav.poses))
        self._step_fn = jax.jit(step)
        self._stop = (
            np.tile(np.array([-1.0, 0.0], np.float32), (W, self.robots_per_world, 1))
            if self._continuous
            else np.full((W, self.robots_per_world), _STOP_INDEX, np.int32)
        )

    # ------------------------------------------------------------------------------------------
    # Spaces

    def _make_observation_space(self) -> gymnasium.spaces.Box:
        lid, F = self.nav.lidar, self.nav.config.frames
        B = lid.num_beams
        low = np.full(self.nav.observation_size, -np.inf, np.float32)
        high = np.full(self.nav.observation_size, np.inf, np.float32)
        # Ranges are clipped to [range_min, range_max]; goal distance is >= 0; the goal direction
        # and the measured velocity carry no hard bound worth asserting (noise, rounding).
        low[: F * B], high[: F * B] = lid.range_min, lid.range_max
        low[F * B + 2 * F : F * B + 3 * F] = 0.0
        return gymnasium.spaces.Box(low, high, dtype=np.float32)

    def _make_action_space(self) -> gymnasium.spaces.Space:
        if self._continuous:
            return gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
        return gymnasium.spaces.Discrete(len(DISCRETE_ACTIONS))

    def observation_space(self, agent: str) -> gymnasium.spaces.Space:
        """The observation space of ``agent`` (the same object on every call)."""
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Space:
        """The action space of ``agent`` (the same object on every call)."""
        return self._action_spaces[agent]

    # ------------------------------------------------------------------------------------------
    # Episodes

    def _infos(self, outcome: np.ndarray | None, agents: list[str]) -> dict[str, dict[str, Any]]:
        A = self.robots_per_world
        infos = {}
        for a in agents:
            k = self._index[a]
            info: dict[str, Any] = {"world": k // A, "robot": k % A}
            if outcome is not None:
                code = int(outcome[k])
                info["outcome"] = OUTCOME_NAMES.get(code, "running")
            infos[a] = info
        return infos

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start a new episode for every agent of every world; returns (observations, infos)."""
        if seed is not None:
            self._rng = jax.random.PRNGKey(int(seed))
            for k, a in enumerate(self.possible_agents):
                self._action_spaces[a].seed(int(seed) + k)
        self._rng, key = jax.random.split(self._rng)
        self._state = self._reset_fn(jax.random.split(key, self.num_worlds))
        self._gone[:] = False
        self.agents = list(self.possible_agents)
        obs = np.asarray(self._state.obs).reshape(len(self.possible_agents), -1)
        return {a: obs[self._index[a]] for a in self.agents}, self._infos(None, self.agents)

    def _action_array(self, actions: dict[str, Any]) -> np.ndarray:
        checked = check_actions(
            actions,
            self.possible_agents,
            self.agents,
            continuous=self._continuous,
            num_discrete=len(DISCRETE_ACTIONS),
        )
        out = self._stop.copy().reshape(len(self.possible_agents), -1)
        for a, act in checked.items():
            out[self._index[a]] = act.reshape(-1)
        return out.reshape(self._stop.shape)

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Advance every world one control step; see the module docstring for the episode rules.

        Returns:
            ``(observations, rewards, terminations, truncations, infos)``, each keyed by the agents
            that were live before this step.
        """
        if self._state is None:
            raise MjnavError("call reset() before step()")
        live = list(self.agents)
        acts = self._action_array(actions)
        self._state, out = self._step_fn(
            self._state, acts, self._gone.reshape(self._stop.shape[:2])
        )
        out = jax.device_get(out)
        n = len(self.possible_agents)
        obs = np.asarray(out["obs"]).reshape(n, -1)
        reward = np.asarray(out["reward"]).reshape(n)
        outcome = np.asarray(out["outcome"]).reshape(n)
        observations = {a: obs[self._index[a]] for a in live}
        rewards = {a: float(reward[self._index[a]]) for a in live}
        terminations, truncations = {}, {}
        for a in live:
            code = int(outcome[self._index[a]])
            terminations[a] = code in (1, 2, 3)
            truncations[a] = code == 4
        infos = self._infos(outcome, live)
        for a in live:
            if terminations[a] or truncations[a]:
                self._gone[self._index[a]] = True
        self.agents = [a for a in live if not self._gone[self._index[a]]]
        return observations, rewards, terminations, truncations, infos

    def positions(self) -> np.ndarray:
        """Robot positions ``[num_worlds, robots_per_world, 2]`` (m); finished robots are far away."""
        if self._state is None:
            raise MjnavError("call reset() first")
        poses = self._poses_fn(self._state.pipeline_state)
        return np.asarray(poses)[..., :2]

    # ------------------------------------------------------------------------------------------
    # Rendering

    def render(self) -> np.ndarray | None:
        """World 0's top view as ``uint8 [height, width, 3]`` (``render_mode="rgb_array"``).

        Raises:
            MjnavError: no OpenGL backend can render here (names what to install), or no
                ``reset()`` yet.
        """
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() called without a render_mode; pass render_mode='rgb_array'"
            )
            return None
        import mujoco

        from mjnav.eval.render import gl_backend

        if self._renderer is None:
            backend = gl_backend()  # MjnavError naming OSMesa/EGL when none works
            model = self.nav.mj_model
            model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), self.width)
            model.vis.global_.offheight = max(int(model.vis.global_.offheight), self.height)
            try:
                self._renderer = mujoco.Renderer(model, height=self.height, width=self.width)
            except Exception as e:  # GL errors come in several types
                raise MjnavError(
                    f"cannot create a {backend} GL context for render(): {e}"
                ) from None
            self._release_renderer = _releaser(self, self._renderer)
            self._render_data = mujoco.MjData(model)
            self._render_opt = mujoco.MjvOption()
            self._render_opt.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = 0
        if self._state is None:  # checked after the GL set-up, so a missing backend shows first
            raise MjnavError("call reset() before render()")
        # NavEnv's own model holds exactly its MJX data's qpos/mocap layout: copy world 0 over.
        data, model = self._render_data, self.nav.mj_model
        pipeline = jax.device_get(self._state.pipeline_state)
        data.qpos[:] = np.asarray(pipeline.qpos)[0]
        data.mocap_pos[:] = np.asarray(pipeline.mocap_pos)[0]
        mujoco.mj_forward(model, data)
        self._renderer.update_scene(data, camera="top", scene_option=self._render_opt)
        return self._renderer.render().copy()

    def close(self) -> None:
        """Release the renderer and its GL context (the env can still be reset, stepped and
        rendered again: ``render()`` then makes a new one). Also done at interpreter exit for an
        env that was not closed."""
        if self._release_renderer is not None:
            self._release_renderer()  # calls the renderer's close() once, and only once
            self._release_renderer = None
        self._renderer = None
        self._render_data = None


def parallel_env(**kwargs: Any) -> MjnavParallelEnv:
    """PettingZoo's conventional constructor name: ``MjnavParallelEnv(**kwargs)``."""
    return MjnavParallelEnv(**kwargs)


__all__ = ["MjnavParallelEnv", "parallel_env"]
