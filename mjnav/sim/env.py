"""The batched multi-agent navigation environment on MJX: the core stage of the data flow.

One ``NavEnv`` is one world instance with ``A`` robots; ``reset``/``step`` are pure, jittable and
vmappable over world instances (``jax.vmap(env.step)``). Every array is per agent: observations
``[A, obs_size]``, rewards, dones and truncations ``[A]``. Agents have their own episodes: an agent that
reaches its goal, collides, or times out restarts at once on a free start node with a new goal while the
others carry on (Brax's whole-env auto-reset would be wrong here, so none is needed).

Observation (per agent, flat, float32) of ``frames`` stacked frames, oldest first, laid out as
``[lidar: frames*B | goal_dir: frames*2 | goal_dist: frames*1 | vel: frames*2]`` where ``lidar`` are the
ranges in metres (no return -> ``range_max``; uniform noise of +-``lidar.noise``; clipped to
``[range_min, range_max]``), ``goal_dir`` the unit vector to the goal in the robot frame (x forward,
y left), ``goal_dist`` metres, and ``vel`` the measured (v, omega) of the robot. The layout is
:class:`mjnav.sim.observation.ObsLayout` (``env.layout``); the table with units is docs/observation.md.

Actions: ``continuous`` takes ``[A, 2]`` in ``[-1, 1]`` (a tanh-squashed policy's range) mapped affinely
to ``v in [0, v_max]`` and ``omega in [-w_max, w_max]``; ``discrete`` takes ``[A]`` integer indices into
:data:`DISCRETE_ACTIONS`.

Reward (the paper's section 2.1, Table 2 defaults): goal ``+goal``, world collision ``-c_world``, robot
collision ``-c_robot``, timeout ``0``, otherwise the sum of ``r_dist + r_ori + r_sd + r_mld + r_wig``.
Every term is reported in ``metrics["reward/<term>"]`` (mean over agents).

The dynamics model (``config.dynamics``) is a strategy object of :mod:`mjnav.sim.dynamics`, chosen
once; the per-agent episode state in ``state.info`` is :class:`mjnav.sim.state.AgentInfo` (its
table lists every ``state.info`` key).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

# isort: off
# First, quietly: mujoco.mjx prints "Failed to import warp" on import, and brax imports it.
import mjnav.sim._mjx  # noqa: F401

# isort: on
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env, State
from ml_collections import config_dict

from mjnav.errors import ConfigError, MjnavError, did_you_mean, plural
from mjnav.sim import randomize
from mjnav.sim._mjx import mjx
from mjnav.sim.collision import robot_collisions, world_collisions
from mjnav.sim.dynamics import WheeledParams, get_dynamics, wheel_speeds
from mjnav.sim.lidar import cast
from mjnav.sim.observation import DEFAULT_FRAMES, FIELDS, ObsLayout
from mjnav.sim.reward import (
    combine_rewards,
    distance_reward,
    min_laser_reward,
    orientation_reward,
    shortest_distance_reward,
    wiggle_reward,
)
from mjnav.sim.robot import KOBUKI_WHEEL_RADIUS, KOBUKI_WHEEL_SEPARATION, LidarSpec
from mjnav.sim.scene import SceneIndex, build_spec, set_poses
from mjnav.sim.state import AgentInfo
from mjnav.worlds import get_world
from mjnav.worlds.schema import World

# The ten discrete actions (v m/s, omega rad/s) used for the DDQN/A2C/PPO comparison. The paper does not
# list its set; this one covers straight driving at three speeds, gentle and sharp turns both ways,
# turning on the spot and stopping.
DISCRETE_ACTIONS = np.array(
    [
        [0.6, 0.0],  # 0 fast straight
        [0.3, 0.0],  # 1 slow straight
        [0.6, 0.75],  # 2 fast gentle left
        [0.6, -0.75],  # 3 fast gentle right
        [0.3, 1.5],  # 4 slow sharp left
        [0.3, -1.5],  # 5 slow sharp right
        [0.0, 1.5],  # 6 turn on the spot left
        [0.0, -1.5],  # 7 turn on the spot right
        [0.15, 0.0],  # 8 creep
        [0.0, 0.0],  # 9 stop
    ],
    np.float32,
)

# Outcome codes of a finished agent-episode (``info["outcome"]``; 0 while running).
OUTCOME_NONE, OUTCOME_GOAL, OUTCOME_WORLD, OUTCOME_ROBOT, OUTCOME_TIMEOUT = 0, 1, 2, 3, 4
OUTCOME_NAMES = {1: "goal", 2: "collision_world", 3: "collision_robot", 4: "timeout"}

LIDAR_BACKENDS = ("caster", "mjx")
REWARD_TERMS = ("dist", "ori", "sd", "mld", "wig", "goal", "collision")
ACTION_SPACES = ("continuous", "discrete")

# Parking spot for an agent that finds no free start node; far beyond any lidar's reach.
_PARK = -1000.0

# Padding of WorldArrays (NavEnv.world_arrays): a padded node's group matches no agent and a padded
# agent's group matches no node, so padded agents stay parked and padded nodes are never chosen;
# padded obstacles have zero size and lie farther than any lidar reaches.
_PAD_NODE_GROUP = -2
_PAD_AGENT_GROUP = -1
_PAD_FAR = 1.0e5


class ActionShapeError(ConfigError):
    """An action of the wrong shape given to :meth:`NavEnv.step` (a ``ConfigError`` of key
    ``action``, worded for a caller of the Python API rather than as a configuration value)."""

    def __init__(self, message: str) -> None:
        self.key, self.message = "action", message
        MjnavError.__init__(self, f"env.step action: {message}")


class WorldArrays(NamedTuple):
    """The static arrays of one world that the jitted reset and step read.

    Everything else a step reads (model, configuration, agent count) is the environment's own, so
    one compiled step serves every world whose arrays have the same shapes: see
    :meth:`NavEnv.world_arrays` (padding) and :meth:`NavEnv.with_world`.
    """

    boxes: jax.Array  # [nb, 5] cx, cy, hx, hy, yaw
    circles: jax.Array  # [nc, 3] cx, cy, r
    starts: jax.Array  # [S, 2] start nodes
    goals: jax.Array  # [G, 2] goal nodes
    start_group: jax.Array  # [S] pairing group of each start node
    goal_group: jax.Array  # [G] pairing group of each goal node
    agent_group: jax.Array  # [A] pairing group of each agent


def default_config() -> config_dict.ConfigDict:
    """Default environment configuration (override with dotted keys, e.g. ``lidar.num_beams``)."""
    c = config_dict.ConfigDict()
    c.ctrl_dt = 0.25  # control step (s); four stacked frames are one second, as in the paper
    # Physics timestep (s); ctrl_dt / sim_dt substeps per control step. Two substeps keep the unicycle's
    # chord error under 1 cm per substep at full speed and turn rate; five cost 1.5x the step time
    # (docs/benchmarks.md).
    c.sim_dt = 0.125
    c.max_steps = 500  # steps before a timeout (the paper also evaluates 1000)
    c.frames = DEFAULT_FRAMES  # stacked observations
    c.dynamics = "planar"
    c.action_space = "continuous"
    c.goal_tolerance = 0.3  # goal reached when the robot centre is this close to the goal (m)
    c.collision_margin = 0.0  # extra distance counted as contact (m); touching is a collision
    c.restart_clearance = (
        0.15  # free start node: farther than 2 * radius + this from every robot (m)
    )
    c.min_goal_distance = 1.0  # a new goal lies at least this far from its start node (m)
    c.physics = config_dict.ConfigDict(
        dict(
            # The planar model's wheels only spin for display; welding them in the MJX model saves two
            # degrees of freedom per robot (renders and exports keep the joints).
            wheel_joints=False,
            jacobian="sparse",  # MuJoCo opt.jacobian; sparse was faster in MJX for these chains
            # Physics timestep of the wheeled model (s): wheel-floor contacts need a short step
            # (sim_dt above is the planar model's).
            wheeled_sim_dt=0.0025,
            # "mjx" steps physics batched on the accelerator; "c" steps MuJoCo's C engine on the CPU
            # (mj_step through a host callback, one world at a time): the same env logic on the
            # reference engine, for transfer checks.
            engine="mjx",
        )
    )
    # The wheeled Kobuki (dynamics="wheeled"): see mjnav.sim.dynamics.WheeledParams.
    c.wheeled = config_dict.ConfigDict(dataclasses.asdict(WheeledParams()))
    # Domain randomization, one draw per world instance (mjnav.sim.randomize; off by default).
    c.randomize = randomize.default_config()
    c.lidar = config_dict.ConfigDict(
        dict(
            num_beams=1081,
            fov_deg=270.0,
            range_min=0.06,
            range_max=20.0,
            noise=0.04,  # uniform additive noise amplitude (m); 0 turns it off
            backend="caster",  # "caster" (fused 2D caster) or "mjx" (MJX rangefinder sensors)
            unroll=8,  # primitives fused per loop iteration of the caster
            # Sensor timing (section "sensor timing" of docs/dynamics.md). The UST-20LX sweeps at
            # 40 Hz while the policy acts at 4 Hz: scan_age is how old the latest complete scan is
            # when the policy reads it (s), sweep_time how long one sweep takes (s; 0.025 at 40 Hz,
            # 0 for an instantaneous scan). Beams are cast from the pose at their own time.
            scan_age=0.0,
            sweep_time=0.0,
        )
    )
    c.robot = config_dict.ConfigDict(
        dict(
            radius=0.176,
            v_max=0.6,
            w_max=1.5,
            accel_lin=2.0,  # m/s^2, limit on the change of the commanded v
            accel_ang=6.0,  # rad/s^2, limit on the change of the commanded omega
        )
    )
    c.reward = config_dict.ConfigDict(
        dict(
            goal=1.0,  # theta_goal
            c_world=0.75,
            c_robot=1.0,
            d_pos=0.01,
            d_neg=0.002,
            a_pos=0.001,
            a_neg=0.0002,
            l_pos=0.05,
            l_neg=0.01,
            w_neg=0.01,
            # Left open by the paper, chosen here:
            l_laser=0.3,  # margin beyond the robot radius under which r_mld penalises (m)
            w_dir=0.2,  # threshold on the change of commanded omega between steps (rad/s)
            wig_n=2,  # N: direction changes tolerated within the window
            wig_t=8,  # T: window length in steps (2 s)
        )
    )
    return c


# Environment keys a training run sets from its own settings: an ``--env`` override of one would
# make the environment disagree with the run's network and config, so the CLI points to ``--set``.
TRAIN_OWNED_KEYS: dict[str, str] = {"lidar.num_beams": "num_beams", "max_steps": "max_steps"}


def _type_name(value: Any) -> str:
    if isinstance(value, bool):
        return "a boolean (true/false)"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (tuple, list)):
        return f"a list of {len(value)} numbers [low, high]" if len(value) == 2 else "a list"
    return type(value).__name__


def _coerce(key: str, old: Any, value: Any) -> Any:
    """``value`` converted to the type of the default ``old``; ConfigError naming both otherwise."""
    bad = ConfigError(key, f"invalid value {value!r}: expected {_type_name(old)}")
    if isinstance(old, bool):
        if not isinstance(value, bool):
            raise bad
        return value
    if isinstance(old, int):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise bad
        if value != int(value):
            raise bad
        return int(value)
    if isinstance(old, float):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise bad
        return float(value)
    if isinstance(old, str):
        if not isinstance(value, str):
            raise bad
        return value
    if isinstance(old, (tuple, list)):
        if not isinstance(value, (tuple, list)) or len(value) != len(old):
            raise bad
        return tuple(value) if isinstance(old, tuple) else list(value)
    return value


def check_override(key: str, value: Any, owned: Mapping[str, str] | None = None) -> None:
    """Validate one dotted environment override against :func:`default_config` (nothing is set).

    Args:
      key: the dotted key (``lidar.noise``; ``__`` stands for the dot).
      value: its value.
      owned: keys the caller sets from its own settings, mapped to the setting's name (a
        training run passes :data:`TRAIN_OWNED_KEYS`): overriding one is refused with a pointer to
        ``--set NAME=VALUE``.

    Raises:
      ConfigError: an unknown key, a section given a value, a value of the wrong type, or an owned key.
    """
    dotted = key.replace("__", ".")
    if owned and dotted in owned:
        name = owned[dotted]
        raise ConfigError(
            dotted, f"is set by the run's own settings: use --set {name}={value} instead of --env"
        )
    _apply_overrides(default_config(), {key: value})


def _apply_overrides(cfg: config_dict.ConfigDict, overrides: Mapping[str, Any]) -> None:
    for key, value in overrides.items():
        node = cfg
        parts = key.replace("__", ".").split(".")
        dotted = ".".join(parts)
        for k, p in enumerate(parts[:-1]):
            if p not in node or not isinstance(node[p], config_dict.ConfigDict):
                where = ".".join(parts[:k]) or "the configuration"
                raise ConfigError(
                    dotted, f"unknown configuration key ({p!r} is not a section of {where})"
                )
            node = node[p]
        last = parts[-1]
        if last not in node:
            known = ", ".join(sorted(node.keys()))
            raise ConfigError(dotted, f"unknown configuration key (known here: {known})")
        old = node[last]
        if isinstance(old, config_dict.ConfigDict):
            keys = ", ".join(f"{dotted}.{k}" for k in sorted(old.keys()))
            raise ConfigError(dotted, f"is a section; set one of its keys ({keys})")
        value = _coerce(dotted, old, value)
        try:
            node[last] = value
        except (TypeError, ValueError):
            raise ConfigError(
                dotted, f"invalid value {value!r}: expected {_type_name(old)}"
            ) from None


def physics_dt(cfg: config_dict.ConfigDict) -> float:
    """The physics timestep of ``cfg``'s dynamics model."""
    return get_dynamics(cfg.dynamics).physics_dt(cfg)


def _check_config(cfg: config_dict.ConfigDict) -> None:
    dyn = get_dynamics(cfg.dynamics)  # ConfigError naming "dynamics" when unknown
    dt = dyn.physics_dt(cfg)
    n_sub = cfg.ctrl_dt / dt if dt > 0 else 0.0
    if dt <= 0 or cfg.ctrl_dt <= 0 or abs(n_sub - round(n_sub)) > 1e-6:
        raise ConfigError("ctrl_dt", f"must be a positive multiple of {dyn.dt_key} ({dt})")
    WheeledParams(**cfg.wheeled)  # raises ConfigError naming a bad wheeled.* value
    randomize.check(cfg)
    if cfg.lidar.scan_age < 0 or cfg.lidar.sweep_time < 0:
        raise ConfigError("lidar.scan_age", "scan_age and sweep_time must not be negative")
    if cfg.physics.engine not in ("mjx", "c"):
        raise ConfigError(
            "physics.engine",
            f"unknown engine {cfg.physics.engine!r} (one of mjx, c; lower case)"
            f"{did_you_mean(str(cfg.physics.engine).lower(), ('mjx', 'c'))}",
        )
    if cfg.max_steps < 1:
        raise ConfigError("max_steps", f"must be positive, got {cfg.max_steps}")
    if cfg.frames < 1:
        raise ConfigError("frames", f"must be positive, got {cfg.frames}")
    if cfg.lidar.backend not in LIDAR_BACKENDS:
        raise ConfigError(
            "lidar.backend", f"unknown {cfg.lidar.backend!r} (one of {LIDAR_BACKENDS})"
        )
    if cfg.action_space not in ACTION_SPACES:
        raise ConfigError("action_space", f"unknown {cfg.action_space!r} (one of {ACTION_SPACES})")
    for key in ("radius", "v_max", "w_max", "accel_lin", "accel_ang"):
        if cfg.robot[key] <= 0:
            raise ConfigError(f"robot.{key}", f"must be positive, got {cfg.robot[key]}")
    if cfg.reward.wig_t < 1:
        raise ConfigError("reward.wig_t", f"must be positive, got {cfg.reward.wig_t}")


class _Events(NamedTuple):
    """What one control step decided for each agent (``[A]`` arrays), exactly in 2D."""

    dist: jax.Array  # distance to the goal after the physics (m)
    reached: jax.Array
    hit_world: jax.Array
    hit_robot: jax.Array
    timeout: jax.Array
    steps: jax.Array  # steps taken in the agent-episode, this one included
    outcome: jax.Array  # OUTCOME_* code of the agent-episode this step ended

    @property
    def terminal(self) -> jax.Array:
        """Goal or collision: the agent-episode ended by an event (timeouts are truncations)."""
        return self.reached | self.hit_robot | self.hit_world


class NavEnv(Env):
    """N Kobuki-like robots with 270-degree lidars navigating to goals in one world (MJX).

    Attributes:
      world: the world description.
      num_agents: robots in the world.
      config: the resolved configuration.
      dynamics: the dynamics strategy (:mod:`mjnav.sim.dynamics`) chosen by ``config.dynamics``.
      layout: the observation layout (:class:`mjnav.sim.observation.ObsLayout`).
      mj_model: the compiled MuJoCo model (C), for export, rendering and C-engine evaluation.
      mjx_model: the same model on the accelerator.
      index: integer addresses of each robot's joints, actuators and goal marker.
    """

    def __init__(
        self,
        world: str | Path | World,
        num_agents: int | None = None,
        config: config_dict.ConfigDict | None = None,
        config_overrides: dict[str, Any] | None = None,
    ) -> None:
        cfg = config.copy_and_resolve_references() if config is not None else default_config()
        _apply_overrides(cfg, config_overrides or {})
        _check_config(cfg)
        self.config = cfg
        self.dynamics = get_dynamics(cfg.dynamics)
        self.world = get_world(world)
        self.num_agents = int(num_agents if num_agents is not None else self.world.default_agents)
        self.world.validate_for(self.num_agents, cfg.robot.radius)
        self.lidar = LidarSpec(
            num_beams=cfg.lidar.num_beams,
            fov_deg=cfg.lidar.fov_deg,
            range_min=cfg.lidar.range_min,
            range_max=cfg.lidar.range_max,
            noise=cfg.lidar.noise,
        )
        self.layout = ObsLayout(self.lidar.num_beams, cfg.frames)
        self.sim_dt = self.dynamics.physics_dt(cfg)
        self.spec = build_spec(
            self.world,
            self.num_agents,
            dynamics=cfg.dynamics,
            lidar=self.lidar,
            lidar_sensors=cfg.lidar.backend == "mjx",
            timestep=self.sim_dt,
            wheel_joints=cfg.physics.wheel_joints,
            jacobian=cfg.physics.jacobian,
            wheeled=WheeledParams(**cfg.wheeled),
        )
        self.mj_model = self.spec.compile()
        # This process's first device: MJX's default, jax.devices()[0], belongs to process 0 under
        # jax.distributed, and a model there cannot be used by the other processes' programs.
        self.mjx_model = mjx.put_model(self.mj_model, device=jax.local_devices()[0])
        self.index = SceneIndex.from_model(self.mj_model, self.num_agents, self.lidar.num_beams)
        self.n_substeps = int(round(cfg.ctrl_dt / self.sim_dt))

        # Static geometry and nodes, as device arrays closed over by the jitted functions.
        self._boxes = jnp.asarray(self.world.box_array(), jnp.float32)
        self._circles = jnp.asarray(self.world.circle_array(), jnp.float32)
        self._beams = jnp.asarray(self.lidar.beam_angles(), jnp.float32)
        A = self.num_agents
        if self.world.pairing == "random":
            nodes = np.asarray(self.world.nodes, np.float32)
            starts, goals = nodes, nodes
            s_grp = np.zeros(len(nodes), np.int32)
            g_grp = np.zeros(len(nodes), np.int32)
            a_grp = np.zeros(A, np.int32)
        else:
            groups = self.world.groups
            starts = np.concatenate([np.asarray(g.starts, np.float32) for g in groups])
            goals = np.concatenate([np.asarray(g.goals, np.float32) for g in groups])
            s_grp = np.concatenate(
                [np.full(len(g.starts), k, np.int32) for k, g in enumerate(groups)]
            )
            g_grp = np.concatenate(
                [np.full(len(g.goals), k, np.int32) for k, g in enumerate(groups)]
            )
            a_grp = (np.arange(A) % len(groups)).astype(np.int32)
        self._starts, self._goals = jnp.asarray(starts), jnp.asarray(goals)
        self._start_group, self._goal_group = jnp.asarray(s_grp), jnp.asarray(g_grp)
        self._agent_group = jnp.asarray(a_grp)
        self._park = jnp.stack(
            [jnp.full(A, _PARK), _PARK + 3.0 * jnp.arange(A, dtype=jnp.float32)], axis=-1
        )
        self._discrete = jnp.asarray(DISCRETE_ACTIONS)

    # ------------------------------------------------------------------------------------------
    # Worlds as data: one compiled step for several worlds

    def world_arrays(
        self,
        num_agents: int | None = None,
        num_boxes: int | None = None,
        num_circles: int | None = None,
        num_starts: int | None = None,
        num_goals: int | None = None,
    ) -> WorldArrays:
        """This world's :class:`WorldArrays`, padded to the given sizes (default: its own).

        Padded agents never find a start node (they stay parked, take no part in collisions and
        finish no episode), padded nodes are never chosen, and padded obstacles are zero-sized and
        farther than any lidar range, so a padded world steps as the world itself.
        """

        def pad(x: jax.Array, n: int | None, fill: Any) -> jax.Array:
            n = x.shape[0] if n is None else n
            if n < x.shape[0]:
                raise ConfigError("worlds", f"{self.world.name}: cannot pad {x.shape[0]} to {n}")
            extra = jnp.broadcast_to(jnp.asarray(fill, x.dtype), (n - x.shape[0],) + x.shape[1:])
            return jnp.concatenate([x, extra])

        far = _PAD_FAR
        return WorldArrays(
            boxes=pad(self._boxes, num_boxes, [far, far, 0.0, 0.0, 0.0]),
            circles=pad(self._circles, num_circles, [far, far, 0.0]),
            starts=pad(self._starts, num_starts, [far, far]),
            goals=pad(self._goals, num_goals, [far, far]),
            start_group=pad(self._start_group, num_starts, _PAD_NODE_GROUP),
            goal_group=pad(self._goal_group, num_goals, _PAD_NODE_GROUP),
            agent_group=pad(self._agent_group, num_agents, _PAD_AGENT_GROUP),
        )

    def with_world(self, arrays: WorldArrays) -> NavEnv:
        """A shallow copy of this environment that resets and steps ``arrays`` (under ``vmap``, one
        world per instance): the model, configuration and agent count stay this environment's.

        Only for worlds this one :meth:`can_step` (their padded agents included).
        """
        if arrays.agent_group.shape[-1] != self.num_agents:
            raise ConfigError(
                "worlds",
                f"arrays of {arrays.agent_group.shape[-1]} agents for a {self.num_agents}-agent step",
            )
        env = copy.copy(self)
        env._boxes, env._circles = arrays.boxes, arrays.circles
        env._starts, env._goals = arrays.starts, arrays.goals
        env._start_group, env._goal_group = arrays.start_group, arrays.goal_group
        env._agent_group = arrays.agent_group
        return env

    def can_step(self, other: NavEnv) -> bool:
        """Whether this environment's compiled step can step ``other``'s world (padded to this
        one's agents): the same configuration, no more agents, and a model whose physics does not
        depend on the world (planar dynamics, whose static geoms do not collide, on MJX, with the
        2D lidar caster; wheeled robots collide with the world's walls, which are the model's)."""
        cfg = self.config
        return (
            cfg.dynamics == "planar"
            and cfg.lidar.backend == "caster"
            and cfg.physics.engine == "mjx"
            and other.num_agents <= self.num_agents
            and cfg.to_json() == other.config.to_json()
        )

    # ------------------------------------------------------------------------------------------
    # Brax Env interface

    @property
    def observation_size(self) -> int:
        return self.layout.size

    @property
    def action_size(self) -> int:
        return 2 if self.config.action_space == "continuous" else len(DISCRETE_ACTIONS)

    @property
    def action_shape(self) -> tuple[int, ...]:
        """The shape ``step`` takes its action in: ``(A, 2)`` continuous, ``(A,)`` discrete."""
        if self.config.action_space == "continuous":
            return (self.num_agents, 2)
        return (self.num_agents,)

    @property
    def backend(self) -> str:
        return "mjx"

    @staticmethod
    def default_config() -> config_dict.ConfigDict:
        """The default configuration (see :func:`default_config`)."""
        return default_config()

    # ------------------------------------------------------------------------------------------
    # Helpers

    def poses(self, data: mjx.Data) -> jax.Array:
        """``[A, 3]`` robot poses (x, y, yaw) from MJX (or C) data."""
        return self.dynamics.poses(data.qpos, self.index)

    def velocities(self, data: mjx.Data, yaw: jax.Array) -> jax.Array:
        """``[A, 2]`` measured (v, omega): forward speed in the robot frame and yaw rate."""
        return self.dynamics.velocities(data.qvel, self.index, yaw)

    def wheel_speeds(self, cmd: jax.Array) -> jax.Array:
        """Differential-drive inverse kinematics: (v, omega) ``[A, 2]`` -> (left, right) rad/s."""
        return wheel_speeds(cmd, self.config.wheeled.max_wheel_speed)

    def action_to_command(self, action: jax.Array) -> jax.Array:
        """Map the policy's action to target (v, omega) ``[A, 2]`` within the robot's limits.

        A NaN action (any entry) is the stop command (0, 0) for that agent: see :meth:`step`.
        """
        r = self.config.robot
        action = jnp.asarray(action)
        if self.config.action_space == "discrete":
            flat = action.reshape(-1)
            cmd = self._discrete[flat.astype(jnp.int32)]
        else:
            a = jnp.clip(action, -1.0, 1.0)
            cmd = jnp.stack([(a[:, 0] + 1.0) * 0.5 * r.v_max, a[:, 1] * r.w_max], -1)
            flat = action
        if jnp.issubdtype(action.dtype, jnp.floating):
            nan = jnp.isnan(flat)
            nan = nan.any(-1) if nan.ndim > 1 else nan
            cmd = jnp.where(nan[:, None], 0.0, cmd)
        return cmd

    @staticmethod
    def command_to_action(v: jax.Array, w: jax.Array, v_max: float = 0.6, w_max: float = 1.5):
        """Inverse of the continuous mapping: a (v, omega) command as a ``[-1, 1]`` action."""
        return jnp.stack([2.0 * v / v_max - 1.0, w / w_max], -1)

    def scan(self, data: mjx.Data, poses: jax.Array, vel: jax.Array | None = None) -> jax.Array:
        """``[A, B]`` ranges with MuJoCo rangefinder semantics (``-1`` no hit, cutoff clamp).

        With ``lidar.scan_age`` / ``lidar.sweep_time`` and the measured velocities ``vel [A, 2]``,
        beam ``k`` is cast from the pose the robot had when the sweep passed it (moving back along
        its current (v, omega)); other robots are where they are now.
        """
        lc = self.config.lidar
        if lc.backend == "mjx":
            data = mjx.forward(self.mjx_model, data)
            return data.sensordata[self.index.sensor_adr]
        if vel is not None and (lc.scan_age > 0 or lc.sweep_time > 0):
            B = self.lidar.num_beams
            frac = jnp.linspace(1.0, 0.0, B) if B > 1 else jnp.zeros(1)  # sweep right -> left
            age = lc.scan_age + frac * lc.sweep_time  # [B] seconds before now
            yaw = poses[:, 2:3] - vel[:, 1:2] * age[None]  # [A, B]
            mid = 0.5 * (yaw + poses[:, 2:3])
            x = poses[:, 0:1] - vel[:, 0:1] * jnp.cos(mid) * age[None]
            y = poses[:, 1:2] - vel[:, 0:1] * jnp.sin(mid) * age[None]
            return cast(
                jnp.stack([x, y, yaw], -1),
                self._beams,
                self._boxes,
                self._circles,
                self.config.robot.radius,
                self.lidar.range_max,
                unroll=lc.unroll,
                centers=poses[:, :2],
            )
        return cast(
            poses,
            self._beams,
            self._boxes,
            self._circles,
            self.config.robot.radius,
            self.lidar.range_max,
            unroll=self.config.lidar.unroll,
        )

    def _frame(self, rng, raw, poses, vel, goals, dr):
        """One observation frame ``[A, B + 5]`` (``self.layout``) and the lidar ranges it holds.

        ``dr`` (the world's randomization draw) sets the range noise, beam dropout, range bias and
        the noise on the observed goal distance and direction.
        """
        lid = self.lidar
        k_noise, k_drop, k_goal = jax.random.split(rng, 3)
        ranges = jnp.where(raw < 0, lid.range_max, raw)
        if lid.noise > 0 or self.config.randomize.enabled:
            amp = dr["lidar_noise"]
            ranges = ranges + amp * jax.random.uniform(k_noise, ranges.shape, minval=-1, maxval=1)
        if self.config.randomize.enabled:
            dropped = jax.random.uniform(k_drop, ranges.shape) < dr["beam_dropout"]
            ranges = jnp.where(dropped, lid.range_max, ranges + dr["range_bias"])
        ranges = jnp.clip(ranges, lid.range_min, lid.range_max)
        gvec = goals - poses[:, :2]
        dist = jnp.linalg.norm(gvec, axis=-1)
        c, s = jnp.cos(poses[:, 2]), jnp.sin(poses[:, 2])
        gx, gy = c * gvec[:, 0] + s * gvec[:, 1], -s * gvec[:, 0] + c * gvec[:, 1]
        safe = jnp.maximum(dist, 1e-6)
        ux, uy = gx / safe, gy / safe
        if self.config.randomize.enabled:  # localisation noise on the goal in the robot frame
            kd, ka = jax.random.split(k_goal)
            A = dist.shape[0]
            dist = jnp.maximum(dist + dr["goal_dist_noise"] * jax.random.normal(kd, (A,)), 0.0)
            da = dr["goal_dir_noise"] * jax.random.normal(ka, (A,))
            ux, uy = ux * jnp.cos(da) - uy * jnp.sin(da), ux * jnp.sin(da) + uy * jnp.cos(da)
        # The order of mjnav.sim.observation.FIELDS: lidar, goal_dir, goal_dist, vel.
        frame = jnp.concatenate([ranges, jnp.stack([ux, uy, dist], -1), vel], axis=-1)
        return frame, ranges

    def _obs_fresh(self, frame: jax.Array) -> jax.Array:
        """The observation of a fresh agent-episode: its first frame repeated ``frames`` times."""
        F = self.config.frames
        return self._push(jnp.zeros((frame.shape[0], self.observation_size)), frame, F)

    def _push(self, obs: jax.Array, frame: jax.Array, n_new: int = 1) -> jax.Array:
        """Shift ``frame [A, B + 5]`` into the observation history ``obs [A, D]`` (``self.layout``).

        The observation itself is the history (no separate buffer), which saves one copy of the
        largest array of the step. ``n_new`` frames are replaced (``frames`` for a fresh episode).
        """
        lay, A = self.layout, obs.shape[0]
        F = lay.frames
        out = []
        for name, _ in FIELDS:
            size = lay.width(name)
            part = obs[:, lay.obs_slice(name)].reshape(A, F, size)
            new = jnp.repeat(frame[:, None, lay.frame_slice(name)], n_new, axis=1)
            out.append(jnp.concatenate([part[:, n_new:], new], axis=1).reshape(A, F * size))
        return jnp.concatenate(out, axis=-1)

    def _place(self, rng, pos, goals, mask):
        """Restart the agents in ``mask``: free start node, new goal, random heading.

        Agents are placed one after another (a sequential loop) so two restarting agents never pick
        overlapping nodes. Returns positions, yaws, goals and the agents that found no free node.
        """
        A = self.num_agents
        r = self.config.robot.radius
        min_sep2 = (2 * r + self.config.restart_clearance) ** 2
        pos = jnp.where(mask[:, None], self._park, pos)
        keys = jax.random.split(rng, 3 * A).reshape(A, 3, -1)
        yaws = jax.vmap(lambda k: jax.random.uniform(k, (), minval=-jnp.pi, maxval=jnp.pi))(
            keys[:, 2]
        )
        idx = jnp.arange(A)

        def place_one(i, carry):
            pos, goals, parked = carry
            grp = self._agent_group[i]
            d2 = ((self._starts[:, None, :] - pos[None, :, :]) ** 2).sum(-1)  # [S, A]
            d2 = jnp.where(idx[None, :] == i, jnp.inf, d2)
            free = (d2 > min_sep2).all(-1) & (self._start_group == grp)
            ok = free.any()
            k = jax.random.categorical(keys[i, 0], jnp.where(free, 0.0, -jnp.inf))
            start = self._starts[k]
            gd = jnp.linalg.norm(self._goals - start, axis=-1)
            cand = (self._goal_group == grp) & (gd >= self.config.min_goal_distance)
            cand = jnp.where(cand.any(), cand, (self._goal_group == grp) & (gd > 1e-3))
            others = jnp.where((idx != i)[:, None], goals, jnp.inf)
            used = (jnp.linalg.norm(self._goals[:, None] - others[None], axis=-1) < 1e-3).any(-1)
            pref = jnp.where((cand & ~used).any(), cand & ~used, cand)
            g = jax.random.categorical(keys[i, 1], jnp.where(pref, 0.0, -jnp.inf))
            new_pos = jnp.where(ok, start, self._park[i])
            pos = pos.at[i].set(jnp.where(mask[i], new_pos, pos[i]))
            goals = goals.at[i].set(jnp.where(mask[i] & ok, self._goals[g], goals[i]))
            parked = parked.at[i].set(mask[i] & ~ok)
            return pos, goals, parked

        # A loop, not a Python loop: the program holds one placement instead of one per agent
        # (the step of a 16-robot world compiled that many copies).
        pos, goals, parked = jax.lax.fori_loop(0, A, place_one, (pos, goals, jnp.zeros(A, bool)))
        return pos, yaws, goals, parked

    def _write_poses(self, data, pos, yaw, mask, goals):
        """Teleport the restarted agents (``mask``) and move the goal markers."""
        data = self.dynamics.write_poses(data, self.index, pos, yaw, mask)
        return data.replace(mocap_pos=data.mocap_pos.at[self.index.mocap_goal, :2].set(goals))

    def _physics_step(self, data: mjx.Data, model: Any = None) -> mjx.Data:
        """One physics step on the configured engine (MJX, or MuJoCo C through a host callback).

        ``model`` is this world's (randomized) MJX model; the C engine steps the nominal model.
        """
        if self.config.physics.engine == "mjx":
            return mjx.step(self.mjx_model if model is None else model, data)
        c_model, c_data = self.mj_model, mujoco.MjData(self.mj_model)

        def c_step(qpos, qvel, act, ctrl, mocap_pos):
            # Unbatched: vmap calls this once per world (vmap_method="sequential").
            c_data.qpos[:], c_data.qvel[:], c_data.ctrl[:] = qpos, qvel, ctrl
            if c_model.na:
                c_data.act[:] = act
            c_data.mocap_pos[:] = mocap_pos
            mujoco.mj_step(c_model, c_data)
            return (
                c_data.qpos.astype(np.float32),
                c_data.qvel.astype(np.float32),
                c_data.act.astype(np.float32),
            )

        shapes = (
            jax.ShapeDtypeStruct(data.qpos.shape, jnp.float32),
            jax.ShapeDtypeStruct(data.qvel.shape, jnp.float32),
            jax.ShapeDtypeStruct(data.act.shape, jnp.float32),
        )
        qpos, qvel, act = jax.pure_callback(
            c_step,
            shapes,
            data.qpos,
            data.qvel,
            data.act,
            data.ctrl,
            data.mocap_pos,
            vmap_method="sequential",
        )
        return data.replace(qpos=qpos, qvel=qvel, act=act, time=data.time + self.sim_dt)

    def _fresh_agents(
        self,
        goals: jax.Array,
        poses: jax.Array,
        parked: jax.Array,
        wheel: jax.Array,
    ) -> AgentInfo:
        """:meth:`AgentInfo.fresh` for agents standing at ``poses`` with ``goals``."""
        dist = jnp.linalg.norm(goals - poses[:, :2], axis=-1)
        return AgentInfo.fresh(
            goals,
            dist,
            poses[:, :2],
            parked,
            wheel,
            wig_window=self.config.reward.wig_t,
            queue_len=randomize.max_latency(self.config) + 1,
        )

    # ------------------------------------------------------------------------------------------

    def reset(self, rng: jax.Array) -> State:
        """Place every agent on a free start node with a goal; all agent-episodes begin."""
        A = self.num_agents
        rng, k_place, k_noise, k_dr = jax.random.split(rng, 4)
        dr = randomize.sample(k_dr, self.config)
        data = mjx.make_data(self.mjx_model)
        mask = jnp.ones(A, bool)
        # An agent that finds no start node keeps its parking spot as its goal: a finite goal marker
        # (an infinite mocap position makes MJX's whole step NaN) and a finite observation.
        pos, yaw, goals, parked = self._place(k_place, self._park, self._park, mask)
        data = self._write_poses(data, pos, yaw, mask, goals)
        poses = self.poses(data)
        raw = self.scan(data, poses)
        frame, _ = self._frame(k_noise, raw, poses, jnp.zeros((A, 2)), goals, dr)
        obs = self._obs_fresh(frame)
        zeros = jnp.zeros(A)
        agent = self._fresh_agents(goals, poses, parked, jnp.zeros((A, 2)))
        info = {
            **agent.to_info(),
            "rng": rng,
            "dr": dr,
            "truncation": zeros,
            "outcome": jnp.zeros(A, jnp.int32),
            "terms": {k: zeros for k in REWARD_TERMS},
        }
        metrics = self._metrics(info["terms"], zeros, jnp.zeros(A, jnp.int32), parked)
        return State(data, obs, zeros, zeros, metrics, info)

    def _metrics(self, terms, reward, outcome, parked):
        m = {f"reward/{k}": v.mean() for k, v in terms.items()}
        m["reward/total"] = reward.mean()
        for code, name in OUTCOME_NAMES.items():
            m[f"events/{name}"] = (outcome == code).sum().astype(jnp.float32)
        m["events/parked"] = parked.sum().astype(jnp.float32)
        return m

    def check_action(self, action: Any) -> jax.Array:
        """``action`` as an array of :attr:`action_shape`; ConfigError naming both shapes otherwise.

        Shapes are static under ``jit``, so the check runs once, at trace time. A discrete action
        may also come as ``(A, 1)``.
        """
        action = jnp.asarray(action)
        want = self.action_shape
        ok = action.shape == want
        if self.config.action_space == "discrete":
            ok = ok or action.shape == (self.num_agents, 1)
        if not ok:
            what = (
                "(agents, 2): (v, omega) in [-1, 1]"
                if self.config.action_space == "continuous"
                else "(agents,): indices into DISCRETE_ACTIONS"
            )
            raise ActionShapeError(
                f"expected shape {want} {what}, got {tuple(action.shape)} "
                f"(one world of {plural(self.num_agents, 'agent')}; vmap env.step over worlds)",
            )
        return action

    def step(self, state: State, action: jax.Array) -> State:
        """Advance all agents by one control step (``ctrl_dt``) and restart finished agents.

        Args:
          state: the current state (from :meth:`reset`, :meth:`step` or :meth:`place`).
          action: ``[A, 2]`` floats in ``[-1, 1]`` (continuous; clipped) or ``[A]`` indices into
            :data:`DISCRETE_ACTIONS` (discrete). An agent whose action holds a NaN gets the stop
            command (v, omega) = (0, 0) for this step, so one bad policy output cannot poison the
            simulation state (Brax and Playground pass NaN through; a NaN in the physics state would
            never recover). Check your policy's outputs if you see agents stop.

        Raises:
          ConfigError: the action has the wrong shape (checked at trace time).

        The step runs, in order: :meth:`_command` (action mapping, latency queue),
        :meth:`_simulate` (substeps), :meth:`_events` (goal, collisions, timeouts),
        :meth:`_progress_terms` (dense reward terms from the physics), :meth:`_restart_and_observe`
        (restart finished agents, next observation) and :meth:`_reward` (r_mld and the combination).
        """
        action = self.check_action(action)
        info = state.info
        agent = AgentInfo.from_info(info)
        dr = info["dr"]
        rng, k_place, k_noise = jax.random.split(info["rng"], 3)
        target, queue, applied = self._command(action, agent, dr)
        data, cmd, poses, vel, wheel = self._simulate(state.pipeline_state, agent, dr, applied)
        ev = self._events(poses, agent)
        dense, best, f, wig = self._progress_terms(poses, agent, ev, target)
        carried = AgentInfo(
            goal=agent.goal,
            prev_dist=ev.dist,
            best_dist=best,
            steps=ev.steps,
            cmd=cmd,
            prev_w=target[:, 1],
            prev_f=f,
            wig=wig,
            wheel=wheel,
            parked=agent.parked,
            # Where each agent stood at the end of this step's physics, before a finished agent
            # is moved to its next start: exact path lengths for evaluation.
            end_xy=poses[:, :2],
            queue=queue,
        )
        restart = ev.terminal | ev.timeout | agent.parked
        data, obs, ranges, new_agent = self._restart_and_observe(
            k_place, k_noise, data, state.obs, carried, restart, vel, dr
        )
        reward, terms = self._reward(dense, ranges, ev, agent.parked)
        new_info = {
            **new_agent.to_info(),
            "rng": rng,
            "dr": dr,
            "truncation": ev.timeout.astype(jnp.float32),
            "outcome": ev.outcome,
            "terms": terms,
        }
        done = (ev.terminal | ev.timeout).astype(jnp.float32)
        metrics = self._metrics(terms, reward, ev.outcome, new_agent.parked)
        return state.replace(
            pipeline_state=data,
            obs=obs,
            reward=reward,
            done=done,
            metrics=metrics,
            info=new_info,
        )

    def _command(
        self, action: jax.Array, agent: AgentInfo, dr: dict[str, jax.Array]
    ) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Target command of the action, the latency queue with it, and the command executed now."""
        target = self.action_to_command(action)
        target = jnp.where(agent.parked[:, None], 0.0, target)
        # Control latency: the robot executes the command given latency_steps steps ago.
        queue = jnp.concatenate([target[:, None], agent.queue[:, :-1]], axis=1)
        applied = jnp.take(queue, jnp.minimum(dr["latency_steps"], queue.shape[1] - 1), 1)
        return target, queue, applied

    def _simulate(
        self, data: mjx.Data, agent: AgentInfo, dr: dict[str, jax.Array], applied: jax.Array
    ) -> tuple[mjx.Data, jax.Array, jax.Array, jax.Array, jax.Array]:
        """The physics substeps of one control step: (data, ramped cmd, poses, velocities, wheels).

        The command is ramped under the acceleration limits and tracked by the dynamics model's
        actuators.
        """
        cfg, ix, dyn = self.config, self.index, self.dynamics
        # Only a randomized world needs its own model; the nominal draw equals the built model.
        model = (
            randomize.apply_to_model(self.mjx_model, ix, dr, cfg.wheeled.kv)
            if cfg.randomize.enabled
            else self.mjx_model
        )
        dv = cfg.robot.accel_lin * self.sim_dt
        dw = cfg.robot.accel_ang * self.sim_dt
        max_wheel = cfg.wheeled.max_wheel_speed

        def substep(_, carry):
            data, cmd = carry
            cmd = jnp.stack(
                [
                    jnp.clip(applied[:, 0], cmd[:, 0] - dv, cmd[:, 0] + dv),
                    jnp.clip(applied[:, 1], cmd[:, 1] - dw, cmd[:, 1] + dw),
                ],
                -1,
            )
            ctrl = dyn.apply_command(data.ctrl, data.qpos, ix, cmd, max_wheel)
            return self._physics_step(data.replace(ctrl=ctrl), model), cmd

        data, cmd = jax.lax.fori_loop(0, self.n_substeps, substep, (data, agent.cmd))
        poses = self.poses(data)
        vel = self.velocities(data, poses[:, 2])
        # Display wheel angles from the measured motion (the planar model's wheels are visual).
        half = 0.5 * KOBUKI_WHEEL_SEPARATION
        wheel = agent.wheel + cfg.ctrl_dt / KOBUKI_WHEEL_RADIUS * jnp.stack(
            [vel[:, 0] - half * vel[:, 1], vel[:, 0] + half * vel[:, 1]], -1
        )
        data = data.replace(qpos=dyn.spin_wheels(data.qpos, ix, wheel))
        return data, cmd, poses, vel, wheel

    def _events(self, poses: jax.Array, agent: AgentInfo) -> _Events:
        """Goal, collisions and timeouts of this step, decided exactly in 2D."""
        cfg = self.config
        active = ~agent.parked
        centers = poses[:, :2]
        hit_robot = (
            robot_collisions(centers, cfg.robot.radius, cfg.collision_margin, active) & active
        )
        hit_world = (
            world_collisions(
                centers, self._boxes, self._circles, cfg.robot.radius, cfg.collision_margin
            )
            & active
            & ~hit_robot
        )
        dist = jnp.linalg.norm(agent.goal - centers, axis=-1)
        reached = (dist < cfg.goal_tolerance) & active & ~hit_robot & ~hit_world
        terminal = reached | hit_robot | hit_world
        steps = agent.steps + 1
        timeout = (steps >= cfg.max_steps) & ~terminal & active
        outcome = jnp.select(
            [reached, hit_world, hit_robot, timeout],
            [OUTCOME_GOAL, OUTCOME_WORLD, OUTCOME_ROBOT, OUTCOME_TIMEOUT],
            OUTCOME_NONE,
        ).astype(jnp.int32)
        return _Events(dist, reached, hit_world, hit_robot, timeout, steps, outcome)

    def _progress_terms(
        self, poses: jax.Array, agent: AgentInfo, ev: _Events, target: jax.Array
    ) -> tuple[dict[str, jax.Array], jax.Array, jax.Array, jax.Array]:
        """The dense terms the physics decides (section 2.1): r_dist, r_ori, r_sd and r_wig.

        Returns the terms, and the new best distance, turn flag and wiggle window.
        """
        rw = self.config.reward
        r_dist = distance_reward(agent.prev_dist, ev.dist, rw.d_pos, rw.d_neg)
        r_ori = orientation_reward(poses[:, 2], poses[:, :2], agent.goal, rw.a_pos, rw.a_neg)
        r_sd, best = shortest_distance_reward(agent.best_dist, ev.dist, rw.l_pos)
        r_wig, f, wig = wiggle_reward(
            agent.prev_w, target[:, 1], agent.prev_f, agent.wig, rw.w_dir, rw.wig_n, rw.w_neg
        )
        return {"dist": r_dist, "ori": r_ori, "sd": r_sd, "wig": r_wig}, best, f, wig

    def _restart_and_observe(
        self,
        k_place: jax.Array,
        k_noise: jax.Array,
        data: mjx.Data,
        obs: jax.Array,
        carried: AgentInfo,
        restart: jax.Array,
        vel: jax.Array,
        dr: dict[str, jax.Array],
    ) -> tuple[mjx.Data, jax.Array, jax.Array, AgentInfo]:
        """Restart finished (and parked) agents, then take the scan the next observation holds.

        Returns the data, the next observation, the lidar ranges of the new frame and the agents'
        state (fresh where restarted).
        """
        centers = carried.end_xy
        new_pos, new_yaw, new_goals, new_parked = self._place(
            k_place, centers, carried.goal, restart
        )
        data = self._write_poses(data, new_pos, new_yaw, restart, new_goals)
        poses = self.poses(data)
        vel = jnp.where(restart[:, None], 0.0, vel)
        raw = self.scan(data, poses, vel)
        frame, ranges = self._frame(k_noise, raw, poses, vel, new_goals, dr)
        obs = jnp.where(restart[:, None], self._obs_fresh(frame), self._push(obs, frame))
        carried = carried.replace(goal=new_goals, parked=new_parked)
        fresh = self._fresh_agents(new_goals, poses, new_parked, carried.wheel)
        # A restarted agent's end_xy stays where its episode ended (for path lengths).
        fresh = fresh.replace(end_xy=carried.end_xy)
        return data, obs, ranges, carried.restart(restart, fresh)

    def _reward(
        self, dense: dict[str, jax.Array], ranges: jax.Array, ev: _Events, parked: jax.Array
    ) -> tuple[jax.Array, dict[str, jax.Array]]:
        """r_mld from the scan the agent observes (before its own restart), and the combination."""
        cfg = self.config
        r_mld = min_laser_reward(
            ranges.min(-1), cfg.robot.radius, cfg.reward.l_laser, cfg.reward.l_neg
        )
        return combine_rewards(
            {**dense, "mld": r_mld},
            reached=ev.reached,
            hit_world=ev.hit_world,
            hit_robot=ev.hit_robot,
            timeout=ev.timeout,
            parked=parked,
            goal=cfg.reward.goal,
            c_world=cfg.reward.c_world,
            c_robot=cfg.reward.c_robot,
        )

    def place(self, state: State, poses: jax.Array, goals: jax.Array) -> State:
        """Put every agent at ``poses [A, 3]`` with ``goals [A, 2]`` and start fresh agent-episodes.

        For scripted scenarios and tests; the result is a valid state to ``step`` from.
        """
        A = self.num_agents
        mask = jnp.ones(A, bool)
        poses = jnp.asarray(poses, jnp.float32)
        goals = jnp.asarray(goals, jnp.float32)
        data = self._write_poses(state.pipeline_state, poses[:, :2], poses[:, 2], mask, goals)
        rng, k_noise = jax.random.split(state.info["rng"])
        raw = self.scan(data, poses)
        frame, _ = self._frame(k_noise, raw, poses, jnp.zeros((A, 2)), goals, state.info["dr"])
        agent = self._fresh_agents(goals, poses, jnp.zeros(A, bool), state.info["wheel"])
        info = {**state.info, **agent.to_info(), "rng": rng}
        return state.replace(pipeline_state=data, obs=self._obs_fresh(frame), info=info)

    # ------------------------------------------------------------------------------------------

    def start_poses(self, seed: int = 0) -> np.ndarray:
        """``[A, 3]`` start poses (x, y, yaw) that :meth:`reset` with ``PRNGKey(seed)`` would place.

        Only the placement is compiled (no scan), so this is cheap enough for writing MJCFs.
        """
        A = self.num_agents

        def place(key: jax.Array) -> jax.Array:
            _, k_place, _, _ = jax.random.split(key, 4)
            mask = jnp.ones(A, bool)
            pos, yaw, _, _ = self._place(k_place, self._park, jnp.full((A, 2), jnp.inf), mask)
            return jnp.concatenate([pos, yaw[:, None]], -1)

        return np.asarray(jax.jit(place)(jax.random.PRNGKey(seed)))

    def export_spec(
        self, poses: np.ndarray | None = None, *, seed: int | None = None
    ) -> mujoco.MjSpec:
        """A standalone MjSpec of this scene with one rangefinder per beam (for MuJoCo C / viewer).

        The model has this env's dynamics: ``planar`` (velocity actuators on x/y/yaw, no contacts) or
        ``wheeled`` (gravity, wheel-floor and hull contacts, wheel motors).

        Args:
          poses: ``[A, 3]`` poses that become the keyframe ``start``, so the viewer opens on a
            valid layout.
          seed: without ``poses``, the keyframe holds :meth:`start_poses` of this seed. Neither:
            no keyframe.
        """
        spec = build_spec(
            self.world,
            self.num_agents,
            dynamics=self.config.dynamics,
            lidar=self.lidar,
            lidar_sensors=True,
            timestep=self.sim_dt,
            wheeled=WheeledParams(**self.config.wheeled),
        )
        if poses is None and seed is not None:
            poses = self.start_poses(seed)
        if poses is not None:
            model = spec.compile()
            data = mujoco.MjData(model)
            ix = SceneIndex.from_model(model, self.num_agents, self.lidar.num_beams)
            set_poses(model, data, ix, np.asarray(poses, np.float64))
            spec.add_key(name="start", qpos=data.qpos.tolist())
        return spec


def make_env(
    world: str | Path | World,
    num_agents: int | None = None,
    config_overrides: dict[str, Any] | None = None,
    **overrides: Any,
) -> NavEnv:
    """Build the environment of ``world`` (a registered name, a file, or a :class:`World`).

    Overrides are dotted keys (``config_overrides={"lidar.num_beams": 64}``) or keyword arguments, where
    ``__`` stands for the dot (``lidar__num_beams=64``).

    Raises:
      ConfigError: an unknown key or a value of the wrong type (names the key, the expected type
        and the value), or a value out of range.
      WorldError: the world cannot be found or does not fit ``num_agents`` robots.
    """
    merged = dict(config_overrides or {})
    merged.update(overrides)
    return NavEnv(world, num_agents, config_overrides=merged)


__all__ = [
    "DISCRETE_ACTIONS",
    "NavEnv",
    "WorldArrays",
    "OUTCOME_NAMES",
    "TRAIN_OWNED_KEYS",
    "check_override",
    "default_config",
    "make_env",
]
