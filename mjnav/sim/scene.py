"""World description -> MJCF via ``mujoco.MjSpec``: the second stage of the data flow.

The scene holds a floor, the world's obstacles as static geoms, N robots attached from
``models/kobuki.xml`` with the prefix ``robot{i}/``, one visual-only goal marker per robot (a mocap body
with sites, which rays never hit), and a top-down camera sized to the arena. The joints of the robot
depend on the dynamics model; names are resolved to integer ids once in :class:`SceneIndex` so jitted
code only indexes arrays.
"""

from __future__ import annotations

import colorsys
import dataclasses
import math

import mujoco
import numpy as np

from mjnav.errors import ConfigError
from mjnav.sim.robot import KOBUKI_RADIUS, KOBUKI_WHEEL_RADIUS, LIDAR_HEIGHT, ROBOT_XML, LidarSpec
from mjnav.worlds.schema import World

DYNAMICS = ("planar", "wheeled")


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
            if not getattr(self, k) > 0:
                raise ConfigError(f"wheeled.{k}", f"must be positive, got {getattr(self, k)!r}")
        if self.hull_contacts not in ("all", "robots", "none"):
            raise ConfigError(
                "wheeled.hull_contacts",
                f"unknown {self.hull_contacts!r} (one of all, robots, none)",
            )


# Velocity-actuator gains of the planar model. With the implicitfast integrator a velocity actuator is
# integrated implicitly, so large gains stay stable; these reach ~95% of the command in one 0.05 s substep.
PLANAR_KV_LINEAR = 1000.0
PLANAR_KV_YAW = 20.0


def robot_color(i: int, n: int) -> tuple[float, float, float, float]:
    """A distinct colour for robot ``i`` of ``n`` (evenly spaced hues)."""
    r, g, b = colorsys.hsv_to_rgb((i / max(n, 1)) % 1.0, 0.75, 0.95)
    return (r, g, b, 1.0)


def _yaw_quat(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def beam_site_quat(angle: float) -> np.ndarray:
    """Orientation of a rangefinder site whose +z axis points along the beam at ``angle`` (robot frame)."""
    qy = np.array([math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0])  # z -> x
    qz = np.array(_yaw_quat(angle))
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, qz, qy)
    return out


def build_spec(
    world: World,
    num_agents: int,
    *,
    dynamics: str = "planar",
    lidar: LidarSpec | None = None,
    lidar_sensors: bool = False,
    timestep: float = 0.05,
    wheel_joints: bool = True,
    jacobian: str = "auto",
    wheeled: WheeledParams | None = None,
) -> mujoco.MjSpec:
    """Build the MjSpec of ``world`` with ``num_agents`` robots.

    Args:
      world: the world description.
      num_agents: robots to attach.
      dynamics: the dynamics model that decides the robots' joints and actuators. ``planar``: slide
        x, slide y and hinge yaw driven by velocity actuators, no contacts (collisions are decided in
        2D). ``wheeled``: a free chassis under gravity on two motor-driven wheels and two casters, with
        wheel-floor friction contacts and hull contacts, all as explicit contact pairs (no broadphase
        over every geom, so MJX stays fast).
      lidar: beam layout for the rangefinder sites.
      lidar_sensors: add one site and one rangefinder sensor per beam and robot. Needed for MuJoCo's own
        rangefinder (export, MJX sensor backend); the fast caster does not need them, and leaving them out
        keeps the MJX model small (each site costs kinematics work every physics step).
      timestep: physics timestep in seconds.
      wheel_joints: keep the wheels' hinge joints. The planar model only spins them for display, and
        each joint is two more degrees of freedom per robot in every physics step, so the training
        model may weld them (the exported and rendered models keep them).
      jacobian: MuJoCo's ``opt.jacobian`` ("auto", "dense" or "sparse"); decides MJX's mass-matrix
        factorisation.
      wheeled: motor and contact parameters of the ``wheeled`` model (default :class:`WheeledParams`).
    """
    if dynamics not in DYNAMICS:
        raise ConfigError(
            "dynamics", f"unknown dynamics {dynamics!r} (one of {', '.join(DYNAMICS)})"
        )
    lidar = lidar or LidarSpec()
    spec = mujoco.MjSpec()
    spec.modelname = f"mjnav_{world.name}_{num_agents}"
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    if dynamics == "wheeled":
        # Measured (1 s ramp to 0.4 m/s, reference: Euler at 1 ms): implicitfast at 10 ms and 5 ms
        # overshoots the wheel speed up to 2x in the transient; Euler at 2.5 ms with contact time
        # constants of 2 timesteps stays within 1 mm of the reference, in MuJoCo C and MJX alike.
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    jac = {
        "auto": mujoco.mjtJacobian.mjJAC_AUTO,
        "dense": mujoco.mjtJacobian.mjJAC_DENSE,
        "sparse": mujoco.mjtJacobian.mjJAC_SPARSE,
    }
    if jacobian not in jac:
        raise ConfigError("physics.jacobian", f"unknown {jacobian!r} (one of {', '.join(jac)})")
    spec.option.jacobian = jac[jacobian]
    if dynamics == "planar":
        # Planar robots are driven by velocity actuators on slide/hinge joints; collisions are decided
        # exactly in 2D by mjnav.sim.collision, so MuJoCo's contact pipeline is switched off entirely.
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_GRAVITY
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 1280
    spec.stat.extent = max(world.width, world.height)
    spec.stat.center = [world.width / 2, world.height / 2, 0.0]

    # Every geom gets a material: MJX's ray caster gathers mat_rgba and fails on a model without one.
    floor_tex = spec.add_texture(
        name="floor_grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.92, 0.92, 0.92],
        rgb2=[0.85, 0.85, 0.85],
        width=64,
        height=64,
    )
    del floor_tex
    floor_mat = spec.add_material(name="floor", texrepeat=[world.width, world.height])
    floor_mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_grid"
    spec.add_material(name="wall", rgba=[0.1, 0.1, 0.12, 1.0])
    spec.add_material(name="pillar", rgba=[0.25, 0.25, 0.3, 1.0])
    spec.worldbody.add_light(pos=[world.width / 2, world.height / 2, 10.0], dir=[0, 0, -1])
    spec.worldbody.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[world.width / 2 + 1, world.height / 2 + 1, 0.05],
        pos=[world.width / 2, world.height / 2, 0.0],
        material="floor",
        contype=0,
        conaffinity=0,
    )
    h = world.wall_height
    for i, b in enumerate(world.boxes):
        spec.worldbody.add_geom(
            name=f"box{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[b.size[0] / 2, b.size[1] / 2, h / 2],
            pos=[b.center[0], b.center[1], h / 2],
            quat=_yaw_quat(b.angle),
            material="wall",
            contype=0,
            conaffinity=0,
        )
    for i, c in enumerate(world.circles):
        # A vertical capsule, not a cylinder: MJX's ray caster skips cylinders. Its cylindrical part spans
        # [0, h], so at lidar height its cross-section is exactly the circle.
        spec.worldbody.add_geom(
            name=f"circle{i}",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[c.radius, h / 2, 0],
            pos=[c.center[0], c.center[1], h / 2],
            material="pillar",
            contype=0,
            conaffinity=0,
        )

    # Top-down camera: MuJoCo cameras look along their -z axis, so the identity orientation looks down.
    fovy = 45.0
    half_extent = max(world.width, world.height) / 2 * 1.05
    cam_h = half_extent / math.tan(math.radians(fovy) / 2) + h
    spec.worldbody.add_camera(
        name="top", pos=[world.width / 2, world.height / 2, cam_h], quat=[1, 0, 0, 0], fovy=fovy
    )

    angles = lidar.beam_angles()
    for i in range(num_agents):
        robot = mujoco.MjSpec.from_file(str(ROBOT_XML))
        color = robot_color(i, num_agents)
        robot.geom("deck").rgba = color
        if not wheel_joints and dynamics == "planar":
            for side in ("left_wheel", "right_wheel"):
                robot.delete(robot.joint(side))
        # The base sits at the world origin so the planar joints' qpos are world coordinates.
        frame = spec.worldbody.add_frame(pos=[0.0, 0.0, 0.0])
        spec.attach(robot, prefix=f"robot{i}/", frame=frame)
        base = spec.body(f"robot{i}/base")
        if dynamics == "planar":
            for name, jtype, axis in (
                ("x", mujoco.mjtJoint.mjJNT_SLIDE, [1, 0, 0]),
                ("y", mujoco.mjtJoint.mjJNT_SLIDE, [0, 1, 0]),
                ("yaw", mujoco.mjtJoint.mjJNT_HINGE, [0, 0, 1]),
            ):
                base.add_joint(name=f"robot{i}/{name}", type=jtype, axis=axis)
                act = spec.add_actuator(name=f"robot{i}/{name}", target=f"robot{i}/{name}")
                act.trntype = mujoco.mjtTrn.mjTRN_JOINT
                act.set_to_velocity(kv=PLANAR_KV_YAW if name == "yaw" else PLANAR_KV_LINEAR)
        else:  # wheeled
            _add_wheeled(spec, i, wheeled or WheeledParams())
        if lidar_sensors:
            for k, ang in enumerate(angles):
                base.add_site(
                    name=f"robot{i}/beam{k}",
                    pos=[0, 0, LIDAR_HEIGHT],
                    quat=beam_site_quat(float(ang)),
                    size=[0.005, 0.005, 0.005],
                    group=5,
                )
                spec.add_sensor(
                    name=f"robot{i}/beam{k}",
                    type=mujoco.mjtSensor.mjSENS_RANGEFINDER,
                    objtype=mujoco.mjtObj.mjOBJ_SITE,
                    objname=f"robot{i}/beam{k}",
                    cutoff=lidar.range_max,
                    # Rangefinder data spec bitmask: distance only (one value per beam).
                    intprm=[1 << int(mujoco.mjtRayDataField.mjRAYDATA_DIST), 0, 0],
                )
        goal = spec.worldbody.add_body(name=f"goal{i}", mocap=True, pos=[-2.0 - 1.0 * i, -3.0, 0.0])
        goal.add_site(
            name=f"goal{i}",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[0.12, 0.005, 0],
            pos=[0, 0, 0.005],
            rgba=[color[0], color[1], color[2], 0.6],
        )
    if dynamics == "wheeled":
        _add_hull_pairs(spec, world, num_agents, wheeled or WheeledParams())
    return spec


def _add_wheeled(spec: mujoco.MjSpec, i: int, p: WheeledParams) -> None:
    """Free joint, wheel motors and wheel/caster-floor contact pairs of robot ``i``."""
    base = spec.body(f"robot{i}/base")
    base.add_freejoint(name=f"robot{i}/root")
    for side in ("left_wheel", "right_wheel"):
        # The wheel touches the floor as a sphere of the wheel's radius (same rolling kinematics;
        # sphere-plane is MJX's cheapest contact). Transparent: rays skip it.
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
        solref = [2.0 * spec.option.timestep, 1.0]  # the stiffest contact the step resolves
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


def _add_hull_pairs(spec: mujoco.MjSpec, world: World, num_agents: int, p: WheeledParams) -> None:
    """Hull contact pairs: robot-robot and (``all``) robot-wall/pillar, frictionless bumps."""
    if p.hull_contacts == "none":
        return
    solref = [2.0 * spec.option.timestep, 1.0]
    for i in range(num_agents):
        for j in range(i + 1, num_agents):
            spec.add_pair(
                geomname1=f"robot{i}/hull", geomname2=f"robot{j}/hull", condim=1, solref=solref
            )
        if p.hull_contacts == "all":
            others = [f"box{k}" for k in range(len(world.boxes))]
            others += [f"circle{k}" for k in range(len(world.circles))]
            for g in others:
                spec.add_pair(geomname1=f"robot{i}/hull", geomname2=g, condim=1, solref=solref)


@dataclasses.dataclass(frozen=True)
class SceneIndex:
    """Integer addresses into ``qpos``/``qvel``/``ctrl``/``mocap_pos`` resolved once from names."""

    qpos_x: np.ndarray
    qpos_y: np.ndarray
    qpos_yaw: np.ndarray
    dof_x: np.ndarray
    dof_y: np.ndarray
    dof_yaw: np.ndarray
    qpos_wheel_l: np.ndarray
    qpos_wheel_r: np.ndarray
    act_x: np.ndarray
    act_y: np.ndarray
    act_yaw: np.ndarray
    mocap_goal: np.ndarray
    sensor_adr: (
        np.ndarray
    )  # [A, B] sensordata address of each beam, or shape [A, 0] without sensors
    # The wheeled model (empty arrays for the planar one): free joint and wheel motors.
    qpos_root: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int32))
    dof_root: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int32))
    dof_wheel_l: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int32))
    dof_wheel_r: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int32))
    act_wheel_l: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int32))
    act_wheel_r: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int32))
    actadr_wheel_l: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int32))
    actadr_wheel_r: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int32))
    body_base: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int32))
    pair_wheel: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int32))

    @property
    def wheeled(self) -> bool:
        return len(self.qpos_root) > 0

    @staticmethod
    def from_model(model: mujoco.MjModel, num_agents: int, num_beams: int) -> SceneIndex:
        """Resolve the addresses of every robot's joints, actuators, goal marker and beams."""

        def jnt(name: str) -> mujoco._structs._MjModelJointViews:
            return model.joint(name)

        def ids(fmt: str, fn) -> np.ndarray:
            return np.array([fn(fmt.format(i=i)) for i in range(num_agents)], np.int32)

        qpos = lambda fmt: ids(fmt, lambda n: int(jnt(n).qposadr[0]))  # noqa: E731

        def opt_qpos(fmt: str) -> np.ndarray:
            # Optional joints (the wheels may be welded): an empty index array when absent.
            names = [fmt.format(i=i) for i in range(num_agents)]
            found = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
            if min(found) < 0:
                return np.zeros(0, np.int32)
            return np.array([model.jnt_qposadr[j] for j in found], np.int32)

        dof = lambda fmt: ids(fmt, lambda n: int(jnt(n).dofadr[0]))  # noqa: E731
        act = lambda fmt: ids(fmt, lambda n: int(model.actuator(n).id))  # noqa: E731
        mocap = ids("goal{i}", lambda n: int(model.body_mocapid[model.body(n).id]))
        if model.nsensor:
            sens = np.array(
                [
                    [int(model.sensor(f"robot{i}/beam{k}").adr[0]) for k in range(num_beams)]
                    for i in range(num_agents)
                ],
                np.int32,
            )
        else:
            sens = np.zeros((num_agents, 0), np.int32)

        def opt(fmt: str, obj: mujoco.mjtObj, attr) -> np.ndarray:
            # Per-robot ids of objects one dynamics model has and the other lacks (empty if absent).
            found = [mujoco.mj_name2id(model, obj, fmt.format(i=i)) for i in range(num_agents)]
            if min(found) < 0:
                return np.zeros(0, np.int32)
            return np.array([attr(j) for j in found], np.int32)

        J, A_, B_, P_ = (
            mujoco.mjtObj.mjOBJ_JOINT,
            mujoco.mjtObj.mjOBJ_ACTUATOR,
            mujoco.mjtObj.mjOBJ_BODY,
            mujoco.mjtObj.mjOBJ_PAIR,
        )
        planar = mujoco.mj_name2id(model, J, "robot0/x") >= 0
        common = dict(
            qpos_wheel_l=opt_qpos("robot{i}/left_wheel"),
            qpos_wheel_r=opt_qpos("robot{i}/right_wheel"),
            mocap_goal=mocap,
            sensor_adr=sens,
            body_base=opt("robot{i}/base", B_, lambda j: j),
        )
        if not planar:
            pairs = [
                opt("robot{i}/" + side + "_floor", P_, lambda j: j)
                for side in ("left_wheel", "right_wheel")
            ]
            empty = np.zeros(0, np.int32)
            return SceneIndex(
                qpos_x=empty,
                qpos_y=empty,
                qpos_yaw=empty,
                dof_x=empty,
                dof_y=empty,
                dof_yaw=empty,
                act_x=empty,
                act_y=empty,
                act_yaw=empty,
                qpos_root=opt("robot{i}/root", J, lambda j: model.jnt_qposadr[j]),
                dof_root=opt("robot{i}/root", J, lambda j: model.jnt_dofadr[j]),
                dof_wheel_l=opt("robot{i}/left_wheel", J, lambda j: model.jnt_dofadr[j]),
                dof_wheel_r=opt("robot{i}/right_wheel", J, lambda j: model.jnt_dofadr[j]),
                act_wheel_l=opt("robot{i}/left_wheel", A_, lambda j: j),
                act_wheel_r=opt("robot{i}/right_wheel", A_, lambda j: j),
                actadr_wheel_l=opt("robot{i}/left_wheel", A_, lambda j: model.actuator_actadr[j]),
                actadr_wheel_r=opt("robot{i}/right_wheel", A_, lambda j: model.actuator_actadr[j]),
                pair_wheel=np.concatenate(pairs),
                **common,
            )
        return SceneIndex(
            qpos_x=qpos("robot{i}/x"),
            qpos_y=qpos("robot{i}/y"),
            qpos_yaw=qpos("robot{i}/yaw"),
            dof_x=dof("robot{i}/x"),
            dof_y=dof("robot{i}/y"),
            dof_yaw=dof("robot{i}/yaw"),
            act_x=act("robot{i}/x"),
            act_y=act("robot{i}/y"),
            act_yaw=act("robot{i}/yaw"),
            **common,
        )


def set_poses(
    model: mujoco.MjModel, data: mujoco.MjData, index: SceneIndex, poses: np.ndarray
) -> None:
    """Write robot poses ``[A, 3]`` (x, y, yaw) into a MuJoCo C ``data`` and run forward kinematics."""
    if index.wheeled:
        for k, adr in enumerate(index.qpos_root):
            data.qpos[adr : adr + 7] = [poses[k, 0], poses[k, 1], 0.0, *_yaw_quat(poses[k, 2])]
    else:
        data.qpos[index.qpos_x] = poses[:, 0]
        data.qpos[index.qpos_y] = poses[:, 1]
        data.qpos[index.qpos_yaw] = poses[:, 2]
    mujoco.mj_forward(model, data)


def robot_radius() -> float:
    """Radius of the robot's disc (the hull capsule's radius)."""
    return KOBUKI_RADIUS
