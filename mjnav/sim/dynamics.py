"""The robots' dynamics models as strategy objects: ``planar`` and ``wheeled``.

Everything that differs between the two models lives here, behind one interface
(:class:`Dynamics`), and is chosen once from the configuration (:func:`get_dynamics`):

* scene building (:meth:`Dynamics.configure_options`, :meth:`Dynamics.add_robot`,
  :meth:`Dynamics.finish_scene`): the joints, actuators, contacts and integrator of the model;
* the integer addresses the model's joints and actuators have (:meth:`Dynamics.index_fields`);
* applying a (v, omega) command to the actuators (:meth:`Dynamics.apply_command`);
* reading poses and velocities from ``qpos``/``qvel`` (:meth:`Dynamics.poses`,
  :meth:`Dynamics.velocities`);
* teleporting restarted robots in jitted code (:meth:`Dynamics.write_poses`) and writing poses
  into a MuJoCo C ``MjData`` for export keyframes and rendering (:meth:`Dynamics.set_poses_c`);
* domain randomization of the model (:meth:`Dynamics.randomize_model`).

``planar``: slide x, slide y and hinge yaw on each chassis driven by velocity actuators, no gravity
and no contacts (collisions are decided exactly in 2D by :mod:`mjnav.sim.collision`); the wheels
only spin for display. ``wheeled``: a free chassis under gravity on two motor-driven wheels and two
casters, wheel-floor friction contacts and hull contacts, all as explicit contact pairs.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjnav.errors import ConfigError, did_you_mean
from mjnav.sim.robot import KOBUKI_WHEEL_RADIUS, KOBUKI_WHEEL_SEPARATION
from mjnav.worlds.schema import World

DYNAMICS = ("planar", "wheeled")

# Velocity-actuator gains of the planar model. With the implicitfast integrator a velocity actuator is
# integrated implicitly, so large gains stay stable; these reach ~95% of the command in one 0.05 s substep.
PLANAR_KV_LINEAR = 1000.0
PLANAR_KV_YAW = 20.0


@dataclasses.dataclass(frozen=True)
class WheeledParams:
    """Motor and contact parameters of the wheeled Kobuki model (nominal; randomisable per world).

    Kobuki facts: 0.7 m/s and pi rad/s hardware maxima (wheel speed 0.7 / 0.035 = 20 rad/s). The
    motor is a velocity servo ``tau = kv (a - qdot)`` on each wheel whose set-point ``a`` follows the
    command with a first-order lag ``lag`` (MuJoCo's exact filter dynamics), its torque clipped to
    ``max_torque``. Torque limit and gain are not in the datasheet: 0.25 N m per wheel accelerates
    2.35 kg at up to ~6 m/s^2 (the policy's command ramp asks for 2 m/s^2) and stays below the
    torque that would lift the front caster (m g x 0.115 m ~ 2.5 N m for both wheels).
    """

    max_wheel_speed: float = 0.7 / 0.035  # rad/s
    max_torque: float = 0.25  # N m per wheel
    kv: float = 0.6  # N m s / rad
    lag: float = 0.04  # s, first-order time constant of the motor set-point
    wheel_friction: float = 1.0  # sliding friction of the wheel-floor contacts
    hull_contacts: str = "all"  # "all" (walls, pillars, robots), "robots" or "none"

    def __post_init__(self) -> None:
        for k in ("max_wheel_speed", "max_torque", "kv", "lag", "wheel_friction"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise ConfigError(f"wheeled.{k}", f"must be a positive number, got {v!r}")
        if self.hull_contacts not in ("all", "robots", "none"):
            raise ConfigError(
                "wheeled.hull_contacts",
                f"unknown {self.hull_contacts!r} (one of all, robots, none)",
            )


def yaw_quat(yaw: float) -> list[float]:
    """The quaternion (w, x, y, z) of a rotation by ``yaw`` about +z."""
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def wheel_speeds(cmd: jax.Array, max_wheel_speed: float) -> jax.Array:
    """Differential-drive inverse kinematics: (v, omega) ``[A, 2]`` -> (left, right) rad/s, clipped."""
    half = 0.5 * KOBUKI_WHEEL_SEPARATION
    wl = (cmd[:, 0] - half * cmd[:, 1]) / KOBUKI_WHEEL_RADIUS
    wr = (cmd[:, 0] + half * cmd[:, 1]) / KOBUKI_WHEEL_RADIUS
    return jnp.clip(jnp.stack([wl, wr], -1), -max_wheel_speed, max_wheel_speed)


def _ids(model: mujoco.MjModel, obj: mujoco.mjtObj, fmt: str, n: int, attr: Any) -> np.ndarray:
    """Per-robot ``attr(id)`` of the objects named ``fmt.format(i=i)``; empty if any is absent."""
    found = [mujoco.mj_name2id(model, obj, fmt.format(i=i)) for i in range(n)]
    if not found or min(found) < 0:
        return np.zeros(0, np.int32)
    return np.array([attr(j) for j in found], np.int32)


class Dynamics:
    """The interface of a dynamics model (one instance per model, stateless, static under jit)."""

    name: ClassVar[str]
    # The configuration key of this model's physics timestep (named in ConfigErrors).
    dt_key: ClassVar[str]

    def physics_dt(self, cfg: Any) -> float:
        """The physics timestep (s) of this model under the environment config ``cfg``."""
        raise NotImplementedError

    # -- scene building --------------------------------------------------------------------------

    def configure_options(self, spec: mujoco.MjSpec) -> None:
        """Set the integrator and the disabled physics features of the model."""

    def keep_wheel_joints(self, wheel_joints: bool) -> bool:
        """Whether the robots keep their wheel hinges (``wheel_joints`` is the caller's wish)."""
        return True

    def add_robot(self, spec: mujoco.MjSpec, i: int, params: WheeledParams) -> None:
        """Add robot ``i``'s joints, actuators and its own contact pairs (attached as ``robot{i}/``)."""
        raise NotImplementedError

    def finish_scene(
        self, spec: mujoco.MjSpec, world: World, num_agents: int, params: WheeledParams
    ) -> None:
        """Add what spans several robots (contact pairs between them and with the world)."""

    def index_fields(self, model: mujoco.MjModel, num_agents: int) -> dict[str, np.ndarray]:
        """The :class:`mjnav.sim.scene.SceneIndex` fields this model's joints and actuators fill."""
        raise NotImplementedError

    # -- jitted env code -------------------------------------------------------------------------

    def apply_command(
        self, ctrl: jax.Array, qpos: jax.Array, ix: Any, cmd: jax.Array, max_wheel_speed: float
    ) -> jax.Array:
        """The actuator controls that track the command (v, omega) ``cmd [A, 2]``."""
        raise NotImplementedError

    def poses(self, qpos: jax.Array, ix: Any) -> jax.Array:
        """``[A, 3]`` robot poses (x, y, yaw)."""
        raise NotImplementedError

    def velocities(self, qvel: jax.Array, ix: Any, yaw: jax.Array) -> jax.Array:
        """``[A, 2]`` measured (v, omega): forward speed in the robot frame and yaw rate."""
        vx, vy, wz = self._planar_velocity(qvel, ix)
        return jnp.stack([vx * jnp.cos(yaw) + vy * jnp.sin(yaw), wz], -1)

    def _planar_velocity(self, qvel: jax.Array, ix: Any) -> tuple[jax.Array, ...]:
        raise NotImplementedError

    def write_poses(
        self, data: Any, ix: Any, pos: jax.Array, yaw: jax.Array, mask: jax.Array
    ) -> Any:
        """Teleport the robots in ``mask`` to ``pos [A, 2]``, ``yaw [A]`` at rest (MJX data)."""
        raise NotImplementedError

    def spin_wheels(self, qpos: jax.Array, ix: Any, wheel: jax.Array) -> jax.Array:
        """``qpos`` with the display wheel angles ``wheel [A, 2]`` written (a no-op by default)."""
        return qpos

    def set_poses_c(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        ix: Any,
        poses: np.ndarray,
        wheel: np.ndarray | None = None,
    ) -> None:
        """Write poses ``[A, 3]`` (and display wheel angles) into MuJoCo C ``data``; no mj_forward."""
        raise NotImplementedError

    def randomize_model(self, model: Any, ix: Any, dr: dict[str, jax.Array], kv: float) -> Any:
        """The MJX model of one world with its randomization draw applied (unchanged by default)."""
        return model


class Planar(Dynamics):
    """Velocity actuators on slide x, slide y and hinge yaw; no gravity, no contacts."""

    name = "planar"
    dt_key = "sim_dt"

    def physics_dt(self, cfg: Any) -> float:
        return cfg.sim_dt

    def configure_options(self, spec: mujoco.MjSpec) -> None:
        # Collisions are decided exactly in 2D by mjnav.sim.collision, so MuJoCo's contact
        # pipeline is switched off entirely.
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_GRAVITY

    def keep_wheel_joints(self, wheel_joints: bool) -> bool:
        return wheel_joints

    def add_robot(self, spec: mujoco.MjSpec, i: int, params: WheeledParams) -> None:
        base = spec.body(f"robot{i}/base")
        for name, jtype, axis in (
            ("x", mujoco.mjtJoint.mjJNT_SLIDE, [1, 0, 0]),
            ("y", mujoco.mjtJoint.mjJNT_SLIDE, [0, 1, 0]),
            ("yaw", mujoco.mjtJoint.mjJNT_HINGE, [0, 0, 1]),
        ):
            base.add_joint(name=f"robot{i}/{name}", type=jtype, axis=axis)
            act = spec.add_actuator(name=f"robot{i}/{name}", target=f"robot{i}/{name}")
            act.trntype = mujoco.mjtTrn.mjTRN_JOINT
            act.set_to_velocity(kv=PLANAR_KV_YAW if name == "yaw" else PLANAR_KV_LINEAR)

    def index_fields(self, model: mujoco.MjModel, num_agents: int) -> dict[str, np.ndarray]:
        J, A_ = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_ACTUATOR
        out: dict[str, np.ndarray] = {}
        for axis in ("x", "y", "yaw"):
            fmt = "robot{i}/" + axis
            out[f"qpos_{axis}"] = _ids(model, J, fmt, num_agents, lambda j: model.jnt_qposadr[j])
            out[f"dof_{axis}"] = _ids(model, J, fmt, num_agents, lambda j: model.jnt_dofadr[j])
            out[f"act_{axis}"] = _ids(model, A_, fmt, num_agents, lambda j: j)
        return out

    def apply_command(
        self, ctrl: jax.Array, qpos: jax.Array, ix: Any, cmd: jax.Array, max_wheel_speed: float
    ) -> jax.Array:
        del max_wheel_speed
        yaw = qpos[ix.qpos_yaw]
        ctrl = ctrl.at[ix.act_x].set(cmd[:, 0] * jnp.cos(yaw))
        ctrl = ctrl.at[ix.act_y].set(cmd[:, 0] * jnp.sin(yaw))
        return ctrl.at[ix.act_yaw].set(cmd[:, 1])

    def poses(self, qpos: jax.Array, ix: Any) -> jax.Array:
        return jnp.stack([qpos[ix.qpos_x], qpos[ix.qpos_y], qpos[ix.qpos_yaw]], -1)

    def _planar_velocity(self, qvel: jax.Array, ix: Any) -> tuple[jax.Array, ...]:
        return qvel[ix.dof_x], qvel[ix.dof_y], qvel[ix.dof_yaw]

    def write_poses(
        self, data: Any, ix: Any, pos: jax.Array, yaw: jax.Array, mask: jax.Array
    ) -> Any:
        q, v = data.qpos, data.qvel
        q = q.at[ix.qpos_x].set(jnp.where(mask, pos[:, 0], q[ix.qpos_x]))
        q = q.at[ix.qpos_y].set(jnp.where(mask, pos[:, 1], q[ix.qpos_y]))
        q = q.at[ix.qpos_yaw].set(jnp.where(mask, yaw, q[ix.qpos_yaw]))
        for adr in (ix.dof_x, ix.dof_y, ix.dof_yaw):
            v = v.at[adr].set(jnp.where(mask, 0.0, v[adr]))
        return data.replace(qpos=q, qvel=v)

    def spin_wheels(self, qpos: jax.Array, ix: Any, wheel: jax.Array) -> jax.Array:
        # The planar model's wheels are visual (and may be welded in the training model).
        if not len(ix.qpos_wheel_l):
            return qpos
        return qpos.at[ix.qpos_wheel_l].set(wheel[:, 0]).at[ix.qpos_wheel_r].set(wheel[:, 1])

    def set_poses_c(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        ix: Any,
        poses: np.ndarray,
        wheel: np.ndarray | None = None,
    ) -> None:
        data.qpos[ix.qpos_x] = poses[:, 0]
        data.qpos[ix.qpos_y] = poses[:, 1]
        data.qpos[ix.qpos_yaw] = poses[:, 2]
        if wheel is not None and len(ix.qpos_wheel_l):
            data.qpos[ix.qpos_wheel_l], data.qpos[ix.qpos_wheel_r] = wheel[:, 0], wheel[:, 1]


class Wheeled(Dynamics):
    """A free chassis under gravity on two velocity-servo wheels and two casters, with contacts."""

    name = "wheeled"
    dt_key = "physics.wheeled_sim_dt"

    def physics_dt(self, cfg: Any) -> float:
        # Wheel-floor contacts need a short step (sim_dt is the planar model's).
        return cfg.physics.wheeled_sim_dt

    def configure_options(self, spec: mujoco.MjSpec) -> None:
        # Measured (1 s ramp to 0.4 m/s, reference: Euler at 1 ms): implicitfast at 10 ms and 5 ms
        # overshoots the wheel speed up to 2x in the transient; Euler at 2.5 ms with contact time
        # constants of 2 timesteps stays within 1 mm of the reference, in MuJoCo C and MJX alike.
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER

    def add_robot(self, spec: mujoco.MjSpec, i: int, params: WheeledParams) -> None:
        """Free joint, wheel motors and wheel/caster-floor contact pairs of robot ``i``."""
        p = params
        base = spec.body(f"robot{i}/base")
        base.add_freejoint(name=f"robot{i}/root")
        solref = [2.0 * spec.option.timestep, 1.0]  # the stiffest contact the step resolves
        for side in ("left_wheel", "right_wheel"):
            # The wheel touches the floor as a sphere of the wheel's radius (same rolling
            # kinematics; sphere-plane is MJX's cheapest contact). Transparent: rays skip it.
            spec.body(f"robot{i}/{side}").add_geom(
                name=f"robot{i}/{side}_contact",
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[KOBUKI_WHEEL_RADIUS, 0, 0],
                contype=0,
                conaffinity=0,
                density=0,
                group=4,
                rgba=[0, 0, 0, 0],
            )
            act = spec.add_actuator(name=f"robot{i}/{side}", target=f"robot{i}/{side}")
            act.trntype = mujoco.mjtTrn.mjTRN_JOINT
            act.set_to_velocity(kv=p.kv)
            # First-order lag of the set-point: act' = (ctrl - act) / lag, integrated exactly.
            act.dyntype = mujoco.mjtDyn.mjDYN_FILTEREXACT
            act.dynprm = [p.lag] + [0.0] * 9
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.ctrlrange = [-p.max_wheel_speed, p.max_wheel_speed]
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.forcerange = [-p.max_torque, p.max_torque]
            spec.add_pair(
                name=f"robot{i}/{side}_floor",
                geomname1=f"robot{i}/{side}_contact",
                geomname2="floor",
                condim=3,
                friction=[p.wheel_friction, p.wheel_friction, 0.005, 0.0001, 0.0001],
                solref=solref,
            )
        for caster in ("caster_front", "caster_back"):
            # Casters roll freely: frictionless (condim 1) normal contacts.
            spec.add_pair(
                name=f"robot{i}/{caster}_floor",
                geomname1=f"robot{i}/{caster}",
                geomname2="floor",
                condim=1,
                solref=[2.0 * spec.option.timestep, 1.0],
            )

    def finish_scene(
        self, spec: mujoco.MjSpec, world: World, num_agents: int, params: WheeledParams
    ) -> None:
        """Hull contact pairs: robot-robot and (``all``) robot-wall/pillar, frictionless bumps."""
        if params.hull_contacts == "none":
            return
        solref = [2.0 * spec.option.timestep, 1.0]
        for i in range(num_agents):
            for j in range(i + 1, num_agents):
                spec.add_pair(
                    geomname1=f"robot{i}/hull", geomname2=f"robot{j}/hull", condim=1, solref=solref
                )
            if params.hull_contacts == "all":
                others = [f"box{k}" for k in range(len(world.boxes))]
                others += [f"circle{k}" for k in range(len(world.circles))]
                for g in others:
                    spec.add_pair(geomname1=f"robot{i}/hull", geomname2=g, condim=1, solref=solref)

    def index_fields(self, model: mujoco.MjModel, num_agents: int) -> dict[str, np.ndarray]:
        J, A_, P_ = (
            mujoco.mjtObj.mjOBJ_JOINT,
            mujoco.mjtObj.mjOBJ_ACTUATOR,
            mujoco.mjtObj.mjOBJ_PAIR,
        )
        n = num_agents
        root, wl, wr = "robot{i}/root", "robot{i}/left_wheel", "robot{i}/right_wheel"
        pairs = [
            _ids(model, P_, "robot{i}/" + side + "_floor", n, lambda j: j)
            for side in ("left_wheel", "right_wheel")
        ]
        return dict(
            qpos_root=_ids(model, J, root, n, lambda j: model.jnt_qposadr[j]),
            dof_root=_ids(model, J, root, n, lambda j: model.jnt_dofadr[j]),
            dof_wheel_l=_ids(model, J, wl, n, lambda j: model.jnt_dofadr[j]),
            dof_wheel_r=_ids(model, J, wr, n, lambda j: model.jnt_dofadr[j]),
            act_wheel_l=_ids(model, A_, wl, n, lambda j: j),
            act_wheel_r=_ids(model, A_, wr, n, lambda j: j),
            actadr_wheel_l=_ids(model, A_, wl, n, lambda j: model.actuator_actadr[j]),
            actadr_wheel_r=_ids(model, A_, wr, n, lambda j: model.actuator_actadr[j]),
            pair_wheel=np.concatenate(pairs),
        )

    def apply_command(
        self, ctrl: jax.Array, qpos: jax.Array, ix: Any, cmd: jax.Array, max_wheel_speed: float
    ) -> jax.Array:
        # Wheel motors track the inverse kinematics of the ramped command.
        w = wheel_speeds(cmd, max_wheel_speed)
        return ctrl.at[ix.act_wheel_l].set(w[:, 0]).at[ix.act_wheel_r].set(w[:, 1])

    def poses(self, qpos: jax.Array, ix: Any) -> jax.Array:
        # Free joint: position, then quaternion (w, x, y, z).
        r = jnp.asarray(ix.qpos_root)
        w, x, y, z = (qpos[r + 3 + k] for k in range(4))
        yaw = jnp.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        return jnp.stack([qpos[r], qpos[r + 1], yaw], -1)

    def _planar_velocity(self, qvel: jax.Array, ix: Any) -> tuple[jax.Array, ...]:
        # Free joint: world-frame linear velocity, body-frame angular velocity.
        d = jnp.asarray(ix.dof_root)
        return qvel[d], qvel[d + 1], qvel[d + 5]

    def write_poses(
        self, data: Any, ix: Any, pos: jax.Array, yaw: jax.Array, mask: jax.Array
    ) -> Any:
        q, v = data.qpos, data.qvel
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
        return data.replace(qpos=q, qvel=v, act=act)

    def set_poses_c(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        ix: Any,
        poses: np.ndarray,
        wheel: np.ndarray | None = None,
    ) -> None:
        # Resting on its wheels (z = 0 is the base frame on the floor); the wheels' angles are
        # their own joint state here, so ``wheel`` (the planar display angles) is not written.
        del model, wheel
        for k, adr in enumerate(ix.qpos_root):
            data.qpos[adr : adr + 7] = [poses[k, 0], poses[k, 1], 0.0, *yaw_quat(poses[k, 2])]

    def randomize_model(self, model: Any, ix: Any, dr: dict[str, jax.Array], kv: float) -> Any:
        """Scale the chassis mass and inertia, set wheel friction, servo gain and set-point lag.

        The servo gain is ``kv * motor_gain_scale`` in both the gain and the velocity bias.
        """
        base = jnp.asarray(ix.body_base)
        acts = jnp.concatenate([jnp.asarray(ix.act_wheel_l), jnp.asarray(ix.act_wheel_r)])
        pairs = jnp.asarray(ix.pair_wheel)
        gain = kv * dr["motor_gain_scale"]
        return model.replace(
            body_mass=model.body_mass.at[base].multiply(dr["mass_scale"]),
            body_inertia=model.body_inertia.at[base].multiply(dr["mass_scale"]),
            pair_friction=model.pair_friction.at[pairs, 0]
            .set(dr["wheel_friction"])
            .at[pairs, 1]
            .set(dr["wheel_friction"]),
            actuator_gainprm=model.actuator_gainprm.at[acts, 0].set(gain),
            actuator_biasprm=model.actuator_biasprm.at[acts, 2].set(-gain),
            actuator_dynprm=model.actuator_dynprm.at[acts, 0].set(dr["motor_lag"]),
        )


_STRATEGIES: dict[str, Dynamics] = {"planar": Planar(), "wheeled": Wheeled()}


def get_dynamics(name: str) -> Dynamics:
    """The strategy object of the dynamics model ``name`` (ConfigError naming ``dynamics`` if unknown)."""
    if not isinstance(name, str) or name not in _STRATEGIES:
        raise ConfigError(
            "dynamics",
            f"unknown dynamics {name!r} (one of {', '.join(DYNAMICS)}){did_you_mean(name, DYNAMICS)}",
        )
    return _STRATEGIES[name]


def dynamics_of_model(model: mujoco.MjModel) -> Dynamics:
    """The dynamics model a compiled scene was built with (from its robot joints' names)."""
    planar = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "robot0/x") >= 0
    return _STRATEGIES["planar" if planar else "wheeled"]


__all__ = [
    "DYNAMICS",
    "Dynamics",
    "Planar",
    "WheeledParams",
    "Wheeled",
    "dynamics_of_model",
    "get_dynamics",
    "wheel_speeds",
    "yaw_quat",
]
