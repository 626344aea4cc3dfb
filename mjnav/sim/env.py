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
y left), ``goal_dist`` metres, and ``vel`` the measured (v, omega) of the robot.

Actions: ``continuous`` takes ``[A, 2]`` in ``[-1, 1]`` (a tanh-squashed policy's range) mapped affinely
to ``v in [0, v_max]`` and ``omega in [-w_max, w_max]``; ``discrete`` takes ``[A]`` integer indices into
:data:`DISCRETE_ACTIONS`.

Reward (the paper's section 2.1, Table 2 defaults): goal ``+goal``, world collision ``-c_world``, robot
collision ``-c_robot``, timeout ``0``, otherwise the sum of ``r_dist + r_ori + r_sd + r_mld + r_wig``.
Every term is reported in ``metrics["reward/<term>"]`` (mean over agents).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env, State
from ml_collections import config_dict

from mjnav.errors import ConfigError
from mjnav.sim import randomize
from mjnav.sim._mjx import mjx
from mjnav.sim.collision import robot_collisions, world_collisions
from mjnav.sim.lidar import cast
from mjnav.sim.reward import (
    distance_reward,
    min_laser_reward,
    orientation_reward,
    shortest_distance_reward,
    wiggle_reward,
)
from mjnav.sim.robot import KOBUKI_WHEEL_RADIUS, KOBUKI_WHEEL_SEPARATION, LIDAR_HEIGHT, LidarSpec
from mjnav.sim.scene import DYNAMICS, SceneIndex, WheeledParams, build_spec, set_poses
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


def default_config() -> config_dict.ConfigDict:
    """Default environment configuration (override with dotted keys, e.g. ``lidar.num_beams``)."""
    c = config_dict.ConfigDict()
    c.ctrl_dt = 0.25  # control step (s); four stacked frames are one second, as in the paper
    # Physics timestep (s); ctrl_dt / sim_dt substeps per control step. Two substeps keep the unicycle's
    # chord error under 1 cm per substep at full speed and turn rate; five cost 1.5x the step time
    # (docs/benchmarks.md).
    c.sim_dt = 0.125
    c.max_steps = 500  # steps before a timeout (the paper also evaluates 1000)
    c.frames = 4  # stacked observations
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
    # The wheeled Kobuki (dynamics="wheeled"): see mjnav.sim.scene.WheeledParams.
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


def _apply_overrides(cfg: config_dict.ConfigDict, overrides: dict[str, Any]) -> None:
    for key, value in overrides.items():
        node = cfg
        parts = key.replace("__", ".").split(".")
        for p in parts[:-1]:
            if p not in node or not isinstance(node[p], config_dict.ConfigDict):
                raise ConfigError(key, "unknown configuration key")
            node = node[p]
        if parts[-1] not in node:
            raise ConfigError(key, "unknown configuration key")
        old = node[parts[-1]]
        if isinstance(old, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        try:
            node[parts[-1]] = value
        except (TypeError, ValueError) as e:
            raise ConfigError(key, f"invalid value {value!r}: {e}") from None


def physics_dt(cfg: config_dict.ConfigDict) -> float:
    """The physics timestep of ``cfg``'s dynamics model."""
    return cfg.physics.wheeled_sim_dt if cfg.dynamics == "wheeled" else cfg.sim_dt


def _check_config(cfg: config_dict.ConfigDict) -> None:
    if cfg.dynamics not in DYNAMICS:
        raise ConfigError(
            "dynamics", f"unknown dynamics {cfg.dynamics!r} (one of {', '.join(DYNAMICS)})"
        )
    dt = physics_dt(cfg)
    key = "physics.wheeled_sim_dt" if cfg.dynamics == "wheeled" else "sim_dt"
    n_sub = cfg.ctrl_dt / dt if dt > 0 else 0.0
    if dt <= 0 or cfg.ctrl_dt <= 0 or abs(n_sub - round(n_sub)) > 1e-6:
        raise ConfigError("ctrl_dt", f"must be a positive multiple of {key} ({dt})")
    WheeledParams(**cfg.wheeled)  # raises ConfigError naming a bad wheeled.* value
    randomize.check(cfg)
    if cfg.lidar.scan_age < 0 or cfg.lidar.sweep_time < 0:
        raise ConfigError("lidar.scan_age", "scan_age and sweep_time must not be negative")
    if cfg.physics.engine not in ("mjx", "c"):
        raise ConfigError("physics.engine", f"unknown {cfg.physics.engine!r} (one of mjx, c)")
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


class NavEnv(Env):
    """N Kobuki-like robots with 270-degree lidars navigating to goals in one world (MJX).

    Attributes:
      world: the world description.
      num_agents: robots in the world.
      config: the resolved configuration.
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
        self.spec = build_spec(
            self.world,
            self.num_agents,
            dynamics=cfg.dynamics,
            lidar=self.lidar,
            lidar_sensors=cfg.lidar.backend == "mjx",
            timestep=physics_dt(cfg),
            wheel_joints=cfg.physics.wheel_joints,
            jacobian=cfg.physics.jacobian,
            wheeled=WheeledParams(**cfg.wheeled),
        )
        self.mj_model = self.spec.compile()
        self.mjx_model = mjx.put_model(self.mj_model)
        self.index = SceneIndex.from_model(self.mj_model, self.num_agents, self.lidar.num_beams)
        self.sim_dt = physics_dt(cfg)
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
        self._frame_size = self.lidar.num_beams + 5

    # ------------------------------------------------------------------------------------------
    # Brax Env interface

    @property
    def observation_size(self) -> int:
        return self.config.frames * self._frame_size

    @property
    def action_size(self) -> int:
        return 2 if self.config.action_space == "continuous" else len(DISCRETE_ACTIONS)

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
        q, ix = data.qpos, self.index
        if ix.wheeled:  # free joint: position, then quaternion (w, x, y, z)
            r = jnp.asarray(ix.qpos_root)
            w, x, y, z = (q[r + 3 + k] for k in range(4))
            yaw = jnp.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
            return jnp.stack([q[r], q[r + 1], yaw], -1)
        return jnp.stack([q[ix.qpos_x], q[ix.qpos_y], q[ix.qpos_yaw]], -1)

    def velocities(self, data: mjx.Data, yaw: jax.Array) -> jax.Array:
        """``[A, 2]`` measured (v, omega): forward speed in the robot frame and yaw rate."""
        v, ix = data.qvel, self.index
        if ix.wheeled:  # free joint: world-frame linear velocity, body-frame angular velocity
            d = jnp.asarray(ix.dof_root)
            vx, vy, wz = v[d], v[d + 1], v[d + 5]
        else:
            vx, vy, wz = v[ix.dof_x], v[ix.dof_y], v[ix.dof_yaw]
        return jnp.stack([vx * jnp.cos(yaw) + vy * jnp.sin(yaw), wz], -1)

    def wheel_speeds(self, cmd: jax.Array) -> jax.Array:
        """Differential-drive inverse kinematics: (v, omega) ``[A, 2]`` -> (left, right) rad/s."""
        half = 0.5 * KOBUKI_WHEEL_SEPARATION
        wl = (cmd[:, 0] - half * cmd[:, 1]) / KOBUKI_WHEEL_RADIUS
        wr = (cmd[:, 0] + half * cmd[:, 1]) / KOBUKI_WHEEL_RADIUS
        lim = self.config.wheeled.max_wheel_speed
        return jnp.clip(jnp.stack([wl, wr], -1), -lim, lim)

    def action_to_command(self, action: jax.Array) -> jax.Array:
        """Map the policy's action to target (v, omega) ``[A, 2]`` within the robot's limits."""
        r = self.config.robot
        if self.config.action_space == "discrete":
            return self._discrete[jnp.asarray(action).astype(jnp.int32).reshape(-1)]
        a = jnp.clip(action, -1.0, 1.0)
        return jnp.stack([(a[:, 0] + 1.0) * 0.5 * r.v_max, a[:, 1] * r.w_max], -1)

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
        """One observation frame ``[A, B + 5]`` and the lidar ranges it holds.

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
        frame = jnp.concatenate([ranges, jnp.stack([ux, uy, dist], -1), vel], axis=-1)
        return frame, ranges

    def _obs_fresh(self, frame: jax.Array) -> jax.Array:
        """The observation of a fresh agent-episode: its first frame repeated ``frames`` times."""
        F = self.config.frames
        return self._push(jnp.zeros((frame.shape[0], self.observation_size)), frame, F)

    def _push(self, obs: jax.Array, frame: jax.Array, n_new: int = 1) -> jax.Array:
        """Shift ``frame [A, B + 5]`` into the observation history ``obs [A, D]`` (layout above).

        The observation itself is the history (no separate buffer), which saves one copy of the
        largest array of the step. ``n_new`` frames are replaced (``frames`` for a fresh episode).
        """
        B, F = self.lidar.num_beams, self.config.frames
        A = obs.shape[0]
        sizes = (B, 2, 1, 2)
        out, start, col = [], 0, 0
        for size in sizes:
            part = obs[:, start : start + F * size].reshape(A, F, size)
            new = jnp.repeat(frame[:, None, col : col + size], n_new, axis=1)
            out.append(jnp.concatenate([part[:, n_new:], new], axis=1).reshape(A, F * size))
            start += F * size
            col += size
        return jnp.concatenate(out, axis=-1)

    def _place(self, rng, pos, goals, mask):
        """Restart the agents in ``mask``: free start node, new goal, random heading.

        Agents are placed one after another (a static loop) so two restarting agents never pick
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
        parked = jnp.zeros(A, bool)
        idx = jnp.arange(A)
        for i in range(A):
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
        return pos, yaws, goals, parked

    def _write_poses(self, data, pos, yaw, mask, goals):
        """Teleport the restarted agents (``mask``) and move the goal markers."""
        ix = self.index
        q, v = data.qpos, data.qvel
        if ix.wheeled:
            r, d = jnp.asarray(ix.qpos_root), jnp.asarray(ix.dof_root)
            vals = [pos[:, 0], pos[:, 1], jnp.zeros_like(yaw), jnp.cos(yaw / 2)]
            vals += [jnp.zeros_like(yaw), jnp.zeros_like(yaw), jnp.sin(yaw / 2)]
            for k, val in enumerate(vals):
                q = q.at[r + k].set(jnp.where(mask, val, q[r + k]))
            for adr in [d + k for k in range(6)] + [ix.dof_wheel_l, ix.dof_wheel_r]:
                v = v.at[adr].set(jnp.where(mask, 0.0, v[adr]))
            act = data.act
            for adr in (ix.actadr_wheel_l, ix.actadr_wheel_r):
                act = act.at[adr].set(jnp.where(mask, 0.0, act[adr]))
            mocap = data.mocap_pos.at[ix.mocap_goal, :2].set(goals)
            return data.replace(qpos=q, qvel=v, act=act, mocap_pos=mocap)
        q = q.at[ix.qpos_x].set(jnp.where(mask, pos[:, 0], q[ix.qpos_x]))
        q = q.at[ix.qpos_y].set(jnp.where(mask, pos[:, 1], q[ix.qpos_y]))
        q = q.at[ix.qpos_yaw].set(jnp.where(mask, yaw, q[ix.qpos_yaw]))
        for adr in (ix.dof_x, ix.dof_y, ix.dof_yaw):
            v = v.at[adr].set(jnp.where(mask, 0.0, v[adr]))
        mocap = data.mocap_pos.at[ix.mocap_goal, :2].set(goals)
        return data.replace(qpos=q, qvel=v, mocap_pos=mocap)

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

    # ------------------------------------------------------------------------------------------

    def reset(self, rng: jax.Array) -> State:
        """Place every agent on a free start node with a goal; all agent-episodes begin."""
        A = self.num_agents
        rng, k_place, k_noise, k_dr = jax.random.split(rng, 4)
        dr = randomize.sample(k_dr, self.config)
        data = mjx.make_data(self.mjx_model)
        mask = jnp.ones(A, bool)
        pos, yaw, goals, parked = self._place(k_place, self._park, jnp.full((A, 2), jnp.inf), mask)
        data = self._write_poses(data, pos, yaw, mask, goals)
        poses = self.poses(data)
        raw = self.scan(data, poses)
        frame, _ = self._frame(k_noise, raw, poses, jnp.zeros((A, 2)), goals, dr)
        obs = self._obs_fresh(frame)
        dist = jnp.linalg.norm(goals - poses[:, :2], axis=-1)
        zeros = jnp.zeros(A)
        info = {
            "rng": rng,
            "goal": goals,
            "prev_dist": dist,
            "best_dist": dist,
            "steps": jnp.zeros(A, jnp.int32),
            "cmd": jnp.zeros((A, 2)),
            "prev_w": zeros,
            "prev_f": jnp.zeros(A, jnp.int32),
            "wig": jnp.zeros((A, self.config.reward.wig_t)),
            "wheel": jnp.zeros((A, 2)),
            "parked": parked,
            "truncation": zeros,
            "outcome": jnp.zeros(A, jnp.int32),
            "terms": {k: zeros for k in REWARD_TERMS},
            "end_xy": poses[:, :2],
            "dr": dr,
            # Commands waiting out the control latency: queue[:, k] was asked k steps ago.
            "queue": jnp.zeros((A, randomize.max_latency(self.config) + 1, 2)),
        }
        metrics = self._metrics(
            info["terms"],
            zeros,
            jnp.zeros(A, jnp.int32),
            parked,
        )
        return State(data, obs, zeros, zeros, metrics, info)

    def _metrics(self, terms, reward, outcome, parked):
        m = {f"reward/{k}": v.mean() for k, v in terms.items()}
        m["reward/total"] = reward.mean()
        for code, name in OUTCOME_NAMES.items():
            m[f"events/{name}"] = (outcome == code).sum().astype(jnp.float32)
        m["events/parked"] = parked.sum().astype(jnp.float32)
        return m

    def step(self, state: State, action: jax.Array) -> State:
        """Advance all agents by one control step (``ctrl_dt``) and restart finished agents."""
        cfg, rw, ix = self.config, self.config.reward, self.index
        info = state.info
        rng, k_place, k_noise = jax.random.split(info["rng"], 3)
        parked = info["parked"]
        target = self.action_to_command(action)
        target = jnp.where(parked[:, None], 0.0, target)
        # Control latency: the robot executes the command given latency_steps steps ago.
        queue = jnp.concatenate([target[:, None], info["queue"][:, :-1]], axis=1)
        applied = jnp.take(queue, jnp.minimum(info["dr"]["latency_steps"], queue.shape[1] - 1), 1)
        # Only a randomized world needs its own model; the nominal draw equals the built model.
        model = (
            randomize.apply_to_model(self.mjx_model, ix, info["dr"], cfg.wheeled.kv)
            if cfg.randomize.enabled
            else self.mjx_model
        )

        # Physics: ramp the command under the acceleration limits and track it with the actuators.
        dv = cfg.robot.accel_lin * self.sim_dt
        dw = cfg.robot.accel_ang * self.sim_dt

        def substep(_, carry):
            data, cmd = carry
            cmd = jnp.stack(
                [
                    jnp.clip(applied[:, 0], cmd[:, 0] - dv, cmd[:, 0] + dv),
                    jnp.clip(applied[:, 1], cmd[:, 1] - dw, cmd[:, 1] + dw),
                ],
                -1,
            )
            if ix.wheeled:  # wheel motors track the inverse kinematics of the ramped command
                w = self.wheel_speeds(cmd)
                ctrl = data.ctrl.at[ix.act_wheel_l].set(w[:, 0]).at[ix.act_wheel_r].set(w[:, 1])
            else:  # planar: velocity actuators on the chassis joints
                yaw = data.qpos[ix.qpos_yaw]
                ctrl = data.ctrl.at[ix.act_x].set(cmd[:, 0] * jnp.cos(yaw))
                ctrl = ctrl.at[ix.act_y].set(cmd[:, 0] * jnp.sin(yaw))
                ctrl = ctrl.at[ix.act_yaw].set(cmd[:, 1])
            return self._physics_step(data.replace(ctrl=ctrl), model), cmd

        data, cmd = jax.lax.fori_loop(
            0, self.n_substeps, substep, (state.pipeline_state, info["cmd"])
        )
        poses = self.poses(data)
        vel = self.velocities(data, poses[:, 2])
        # The planar model's wheels are visual: spin them with the measured motion.
        half = 0.5 * KOBUKI_WHEEL_SEPARATION
        wheel = info["wheel"] + cfg.ctrl_dt / KOBUKI_WHEEL_RADIUS * jnp.stack(
            [vel[:, 0] - half * vel[:, 1], vel[:, 0] + half * vel[:, 1]], -1
        )
        if len(ix.qpos_wheel_l) and not ix.wheeled:
            q = data.qpos.at[ix.qpos_wheel_l].set(wheel[:, 0]).at[ix.qpos_wheel_r].set(wheel[:, 1])
            data = data.replace(qpos=q)

        # Events, decided exactly in 2D.
        active = ~parked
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
        goals = info["goal"]
        dist = jnp.linalg.norm(goals - centers, axis=-1)
        reached = (dist < cfg.goal_tolerance) & active & ~hit_robot & ~hit_world
        terminal = reached | hit_robot | hit_world
        steps = info["steps"] + 1
        timeout = (steps >= cfg.max_steps) & ~terminal & active
        outcome = jnp.select(
            [reached, hit_world, hit_robot, timeout],
            [OUTCOME_GOAL, OUTCOME_WORLD, OUTCOME_ROBOT, OUTCOME_TIMEOUT],
            OUTCOME_NONE,
        ).astype(jnp.int32)

        # Dense reward terms (section 2.1).
        r_dist = distance_reward(info["prev_dist"], dist, rw.d_pos, rw.d_neg)
        r_ori = orientation_reward(poses[:, 2], centers, goals, rw.a_pos, rw.a_neg)
        r_sd, best = shortest_distance_reward(info["best_dist"], dist, rw.l_pos)
        r_wig, f, wig = wiggle_reward(
            info["prev_w"], target[:, 1], info["prev_f"], info["wig"], rw.w_dir, rw.wig_n, rw.w_neg
        )

        # Restart finished (and parked) agents, then take the scan the next observation holds.
        restart = terminal | timeout | parked
        new_pos, new_yaw, new_goals, new_parked = self._place(k_place, centers, goals, restart)
        data = self._write_poses(data, new_pos, new_yaw, restart, new_goals)
        poses2 = self.poses(data)
        vel2 = jnp.where(restart[:, None], 0.0, vel)
        cmd = jnp.where(restart[:, None], 0.0, cmd)
        raw = self.scan(data, poses2, vel2)
        frame, ranges = self._frame(k_noise, raw, poses2, vel2, new_goals, info["dr"])

        # Minimum laser distance, from the scan the agent observes (before its own restart).
        r_mld = min_laser_reward(ranges.min(-1), cfg.robot.radius, rw.l_laser, rw.l_neg)
        dense = r_dist + r_ori + r_sd + r_mld + r_wig
        collision_r = jnp.where(hit_world, -rw.c_world, 0.0) + jnp.where(
            hit_robot, -rw.c_robot, 0.0
        )
        reward = jnp.where(
            reached,
            rw.goal,
            jnp.where(hit_world | hit_robot, collision_r, jnp.where(timeout, 0.0, dense)),
        )
        reward = jnp.where(parked, 0.0, reward)
        running = active & ~terminal & ~timeout
        terms = {
            "dist": jnp.where(running, r_dist, 0.0),
            "ori": jnp.where(running, r_ori, 0.0),
            "sd": jnp.where(running, r_sd, 0.0),
            "mld": jnp.where(running, r_mld, 0.0),
            "wig": jnp.where(running, r_wig, 0.0),
            "goal": jnp.where(reached, rw.goal, 0.0),
            "collision": collision_r,
        }
        # Strong float32 (config constants make weak types), so the state's types never change
        # between steps and a jitted training update is compiled once.
        terms = {k: v.astype(jnp.float32) for k, v in terms.items()}

        obs = jnp.where(restart[:, None], self._obs_fresh(frame), self._push(state.obs, frame))
        new_dist = jnp.linalg.norm(new_goals - poses2[:, :2], axis=-1)
        new_info = {
            "rng": rng,
            "goal": new_goals,
            "prev_dist": jnp.where(restart, new_dist, dist),
            "best_dist": jnp.where(restart, new_dist, best),
            "steps": jnp.where(restart, 0, steps),
            "cmd": cmd,
            "prev_w": jnp.where(restart, 0.0, target[:, 1]),
            "prev_f": jnp.where(restart, 0, f),
            "wig": jnp.where(restart[:, None], 0.0, wig),
            "wheel": wheel,
            "parked": new_parked,
            "truncation": timeout.astype(jnp.float32),
            "outcome": outcome,
            "terms": terms,
            # Where each agent stood at the end of this step's physics, before a finished agent
            # is moved to its next start: exact path lengths for evaluation.
            "end_xy": centers,
            "dr": info["dr"],
            "queue": jnp.where(restart[:, None, None], 0.0, queue),
        }
        done = (terminal | timeout).astype(jnp.float32)
        metrics = self._metrics(terms, reward, outcome, new_parked)
        return state.replace(
            pipeline_state=data,
            obs=obs,
            reward=reward.astype(jnp.float32),
            done=done,
            metrics=metrics,
            info=new_info,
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
        dist = jnp.linalg.norm(goals - poses[:, :2], axis=-1)
        info = dict(state.info)
        info.update(
            rng=rng,
            goal=goals,
            prev_dist=dist,
            best_dist=dist,
            steps=jnp.zeros(A, jnp.int32),
            cmd=jnp.zeros((A, 2)),
            prev_w=jnp.zeros(A),
            prev_f=jnp.zeros(A, jnp.int32),
            wig=jnp.zeros_like(state.info["wig"]),
            parked=jnp.zeros(A, bool),
            end_xy=poses[:, :2],
            queue=jnp.zeros_like(state.info["queue"]),
        )
        return state.replace(pipeline_state=data, obs=self._obs_fresh(frame), info=info)

    # ------------------------------------------------------------------------------------------

    def export_spec(self, poses: np.ndarray | None = None) -> mujoco.MjSpec:
        """A standalone MjSpec of this scene with one rangefinder per beam (for MuJoCo C / viewer).

        ``poses`` ``[A, 3]`` become the keyframe ``start`` so the viewer opens on a valid layout.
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
        if poses is not None:
            model = spec.compile()
            data = mujoco.MjData(model)
            ix = SceneIndex.from_model(model, self.num_agents, self.lidar.num_beams)
            set_poses(model, data, ix, np.asarray(poses, np.float64))
            spec.add_key(name="start", qpos=data.qpos.tolist())
        return spec

    def lidar_height(self) -> float:
        """Height of the lidar plane (m)."""
        return LIDAR_HEIGHT


def make_env(
    world: str | Path | World,
    num_agents: int | None = None,
    config_overrides: dict[str, Any] | None = None,
    **overrides: Any,
) -> NavEnv:
    """Build the environment of ``world`` (a registered name, a file, or a :class:`World`).

    Overrides are dotted keys (``config_overrides={"lidar.num_beams": 64}``) or keyword arguments, where
    ``__`` stands for the dot (``lidar__num_beams=64``).
    """
    merged = dict(config_overrides or {})
    merged.update(overrides)
    return NavEnv(world, num_agents, config_overrides=merged)


def episode_seconds(config: config_dict.ConfigDict) -> float:
    """Wall-clock length of a full episode in simulated seconds."""
    return config.max_steps * config.ctrl_dt


__all__ = [
    "DISCRETE_ACTIONS",
    "NavEnv",
    "default_config",
    "make_env",
    "episode_seconds",
    "OUTCOME_NAMES",
]
