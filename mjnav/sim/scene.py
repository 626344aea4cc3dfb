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
from collections.abc import Callable

import mujoco
import numpy as np

from mjnav.errors import ConfigError
from mjnav.sim.dynamics import (  # noqa: F401  (DYNAMICS, WheeledParams re-exported)
    DYNAMICS,
    PLANAR_KV_LINEAR,
    PLANAR_KV_YAW,
    Dynamics,
    WheeledParams,
    dynamics_of_model,
    get_dynamics,
    yaw_quat,
)
from mjnav.sim.robot import LIDAR_HEIGHT, ROBOT_XML, LidarSpec
from mjnav.worlds.schema import World


def robot_color(i: int, n: int) -> tuple[float, float, float, float]:
    """A distinct colour for robot ``i`` of ``n`` (evenly spaced hues)."""
    r, g, b = colorsys.hsv_to_rgb((i / max(n, 1)) % 1.0, 0.75, 0.95)
    return (r, g, b, 1.0)


def beam_site_quat(angle: float) -> np.ndarray:
    """Orientation of a rangefinder site whose +z axis points along the beam at ``angle`` (robot frame)."""
    qy = np.array([math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0])  # z -> x
    qz = np.array(yaw_quat(angle))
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
    dyn = get_dynamics(dynamics)
    params = wheeled or WheeledParams()
    lidar = lidar or LidarSpec()
    spec = mujoco.MjSpec()
    spec.modelname = f"mjnav_{world.name}_{num_agents}"
    _set_options(spec, world, dyn, timestep, jacobian)
    _add_arena(spec, world)
    _add_top_camera(spec, world)
    angles = lidar.beam_angles()
    for i in range(num_agents):
        color = robot_color(i, num_agents)
        base = _attach_robot(spec, i, color, dyn, params, wheel_joints)
        if lidar_sensors:
            _add_beam_sensors(spec, base, i, angles, lidar.range_max)
        _add_goal_marker(spec, i, color)
    dyn.finish_scene(spec, world, num_agents, params)
    return spec


_JACOBIANS = {
    "auto": mujoco.mjtJacobian.mjJAC_AUTO,
    "dense": mujoco.mjtJacobian.mjJAC_DENSE,
    "sparse": mujoco.mjtJacobian.mjJAC_SPARSE,
}


def _set_options(
    spec: mujoco.MjSpec, world: World, dyn: Dynamics, timestep: float, jacobian: str
) -> None:
    """Physics options (timestep, integrator, the dynamics' own, Jacobian), the offscreen buffer
    and the model's statistics (the viewer's default view of the arena)."""
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    dyn.configure_options(spec)
    if jacobian not in _JACOBIANS:
        raise ConfigError(
            "physics.jacobian", f"unknown {jacobian!r} (one of {', '.join(_JACOBIANS)})"
        )
    spec.option.jacobian = _JACOBIANS[jacobian]
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 1280
    spec.stat.extent = max(world.width, world.height)
    spec.stat.center = [world.width / 2, world.height / 2, 0.0]


def _add_arena(spec: mujoco.MjSpec, world: World) -> None:
    """Materials, light, floor and the world's obstacles as static geoms (no contacts: collisions
    are decided in 2D, and the wheeled model adds its contact pairs explicitly)."""
    # Every geom gets a material: MJX's ray caster gathers mat_rgba and fails on a model without one.
    spec.add_texture(
        name="floor_grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.92, 0.92, 0.92],
        rgb2=[0.85, 0.85, 0.85],
        width=64,
        height=64,
    )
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
            quat=yaw_quat(b.angle),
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


def _add_top_camera(spec: mujoco.MjSpec, world: World) -> None:
    """A top-down camera that sees the whole arena."""
    # MuJoCo cameras look along their -z axis, so the identity orientation looks down.
    fovy = 45.0
    half_extent = max(world.width, world.height) / 2 * 1.05
    cam_h = half_extent / math.tan(math.radians(fovy) / 2) + world.wall_height
    spec.worldbody.add_camera(
        name="top", pos=[world.width / 2, world.height / 2, cam_h], quat=[1, 0, 0, 0], fovy=fovy
    )


def _attach_robot(
    spec: mujoco.MjSpec,
    i: int,
    color: tuple[float, float, float, float],
    dyn: Dynamics,
    params: WheeledParams,
    wheel_joints: bool,
) -> mujoco.MjsBody:
    """Robot ``i`` from ``kobuki.xml`` under the prefix ``robot{i}/``, with the joints and actuators
    of the dynamics model; returns its base body."""
    robot = mujoco.MjSpec.from_file(str(ROBOT_XML))
    robot.geom("deck").rgba = color
    if not dyn.keep_wheel_joints(wheel_joints):
        for side in ("left_wheel", "right_wheel"):
            robot.delete(robot.joint(side))
    # The base sits at the world origin so the planar joints' qpos are world coordinates.
    frame = spec.worldbody.add_frame(pos=[0.0, 0.0, 0.0])
    spec.attach(robot, prefix=f"robot{i}/", frame=frame)
    base = spec.body(f"robot{i}/base")
    dyn.add_robot(spec, i, params)
    return base


def _add_beam_sensors(
    spec: mujoco.MjSpec, base: mujoco.MjsBody, i: int, angles: np.ndarray, cutoff: float
) -> None:
    """One site and one rangefinder sensor per beam of robot ``i`` (MuJoCo's own lidar)."""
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
            cutoff=cutoff,
            # Rangefinder data spec bitmask: distance only (one value per beam).
            intprm=[1 << int(mujoco.mjtRayDataField.mjRAYDATA_DIST), 0, 0],
        )


def _add_goal_marker(spec: mujoco.MjSpec, i: int, color: tuple[float, float, float, float]) -> None:
    """Robot ``i``'s goal: a visual-only mocap disc in its colour (rays never hit sites)."""
    goal = spec.worldbody.add_body(name=f"goal{i}", mocap=True, pos=[-2.0 - 1.0 * i, -3.0, 0.0])
    goal.add_site(
        name=f"goal{i}",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.12, 0.005, 0],
        pos=[0, 0, 0.005],
        rgba=[color[0], color[1], color[2], 0.6],
    )


def _empty() -> np.ndarray:
    return np.zeros(0, np.int32)


@dataclasses.dataclass(frozen=True)
class SceneIndex:
    """Integer addresses into ``qpos``/``qvel``/``ctrl``/``mocap_pos`` resolved once from names.

    The fields of the other dynamics model are empty arrays; ``dynamics`` names the model (the
    strategy object is :attr:`dyn`).
    """

    mocap_goal: np.ndarray
    # [A, B] sensordata address of each beam, or shape [A, 0] without sensors.
    sensor_adr: np.ndarray
    dynamics: str = "planar"
    # The planar model: slide x, slide y, hinge yaw and their velocity actuators.
    qpos_x: np.ndarray = dataclasses.field(default_factory=_empty)
    qpos_y: np.ndarray = dataclasses.field(default_factory=_empty)
    qpos_yaw: np.ndarray = dataclasses.field(default_factory=_empty)
    dof_x: np.ndarray = dataclasses.field(default_factory=_empty)
    dof_y: np.ndarray = dataclasses.field(default_factory=_empty)
    dof_yaw: np.ndarray = dataclasses.field(default_factory=_empty)
    act_x: np.ndarray = dataclasses.field(default_factory=_empty)
    act_y: np.ndarray = dataclasses.field(default_factory=_empty)
    act_yaw: np.ndarray = dataclasses.field(default_factory=_empty)
    # Wheel hinges (empty when the planar training model welds them).
    qpos_wheel_l: np.ndarray = dataclasses.field(default_factory=_empty)
    qpos_wheel_r: np.ndarray = dataclasses.field(default_factory=_empty)
    body_base: np.ndarray = dataclasses.field(default_factory=_empty)
    # The wheeled model: free joint and wheel motors.
    qpos_root: np.ndarray = dataclasses.field(default_factory=_empty)
    dof_root: np.ndarray = dataclasses.field(default_factory=_empty)
    dof_wheel_l: np.ndarray = dataclasses.field(default_factory=_empty)
    dof_wheel_r: np.ndarray = dataclasses.field(default_factory=_empty)
    act_wheel_l: np.ndarray = dataclasses.field(default_factory=_empty)
    act_wheel_r: np.ndarray = dataclasses.field(default_factory=_empty)
    actadr_wheel_l: np.ndarray = dataclasses.field(default_factory=_empty)
    actadr_wheel_r: np.ndarray = dataclasses.field(default_factory=_empty)
    pair_wheel: np.ndarray = dataclasses.field(default_factory=_empty)

    @property
    def dyn(self) -> Dynamics:
        """The dynamics strategy of this scene."""
        return get_dynamics(self.dynamics)

    @property
    def wheeled(self) -> bool:
        """Whether the scene has the wheeled dynamics model."""
        return self.dynamics == "wheeled"

    @staticmethod
    def from_model(model: mujoco.MjModel, num_agents: int, num_beams: int) -> SceneIndex:
        """Resolve the addresses of every robot's joints, actuators, goal marker and beams."""
        dyn = dynamics_of_model(model)
        mocap = np.array(
            [int(model.body_mocapid[model.body(f"goal{i}").id]) for i in range(num_agents)],
            np.int32,
        )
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

        def opt(fmt: str, obj: mujoco.mjtObj, attr: Callable[[int], int]) -> np.ndarray:
            # Per-robot ids of objects a model may lack (an empty array if absent).
            found = [mujoco.mj_name2id(model, obj, fmt.format(i=i)) for i in range(num_agents)]
            if min(found) < 0:
                return np.zeros(0, np.int32)
            return np.array([attr(j) for j in found], np.int32)

        J, B_ = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_BODY
        return SceneIndex(
            mocap_goal=mocap,
            sensor_adr=sens,
            dynamics=dyn.name,
            qpos_wheel_l=opt("robot{i}/left_wheel", J, lambda j: model.jnt_qposadr[j]),
            qpos_wheel_r=opt("robot{i}/right_wheel", J, lambda j: model.jnt_qposadr[j]),
            body_base=opt("robot{i}/base", B_, lambda j: j),
            **dyn.index_fields(model, num_agents),
        )


def set_poses(
    model: mujoco.MjModel, data: mujoco.MjData, index: SceneIndex, poses: np.ndarray
) -> None:
    """Write robot poses ``[A, 3]`` (x, y, yaw) into a MuJoCo C ``data`` and run forward kinematics."""
    index.dyn.set_poses_c(model, data, index, np.asarray(poses, np.float64))
    mujoco.mj_forward(model, data)
