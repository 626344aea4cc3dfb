"""Rollouts as ROS 2 bags (MCAP storage), written with the pure-Python ``rosbags`` (no ROS install).

:func:`write_bag` turns a rollout recorded with :func:`bag_trace` (``mjnav eval --bag``, ``mjnav
replay --bag``) into one ``.mcap`` file that Foxglove opens and ``ros2 bag play`` plays. Per world
instance ``k`` and robot ``i``, under ``/world_<k>/robot_<i>/``:

- ``scan`` (``sensor_msgs/msg/LaserScan``): the sensor's geometry (``angle_min`` = -fov/2, the beam
  spacing as increment, ``range_min``/``range_max`` as simulated) and the ranges the policy saw
  (noise, clipping and randomization included; no return reads ``range_max``);
- ``odom`` (``nav_msgs/msg/Odometry``): the simulated pose, and the measured (v, omega) the policy
  saw, in ``base_link``;
- ``cmd_vel`` (``geometry_msgs/msg/Twist``): the policy's command in m/s and rad/s;
- ``goal`` (``geometry_msgs/msg/PoseStamped``): the current goal (orientation identity);
- ``events`` (``std_msgs/msg/String``): ``goal``, ``collision_world``, ``collision_robot`` or
  ``timeout`` when an episode ends, stamped at the end of that step.

Step ``t`` (sim time ``t * ctrl_dt``) carries the observation the policy acted on and the command it
gave; a rollout of ``T`` steps has ``T`` messages per robot on each of the four per-step topics.
``/tf`` holds ``map -> world_<k>/robot_<i>/odom`` (identity: the simulator localises perfectly),
``odom -> base_link`` (the pose) and ``base_link -> laser`` (identity: the lidar is cast from the
robot centre) every step; ``/map`` (``nav_msgs/msg/OccupancyGrid``, 5 cm cells, 100 occupied, 0
free) once at time 0. Stamps are simulation time from 0.
"""

from __future__ import annotations

import math
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from mjnav.errors import MjnavError
from mjnav.eval.replay import bag_trace
from mjnav.eval.rollout import EvalResult
from mjnav.sim.env import OUTCOME_NAMES, NavEnv
from mjnav.worlds.grid import occupancy_grid

MAP_RESOLUTION = 0.05
TOPICS = ("scan", "odom", "cmd_vel", "goal")


def require_rosbags(what: str = "--bag") -> None:
    """A one-line MjnavError unless the ``rosbags`` package is installed (checked before any work)."""
    import importlib.util

    if importlib.util.find_spec("rosbags") is None:
        raise MjnavError(
            f"{what} needs the rosbags package: pip install -c constraints.txt '.[ros]' "
            "(docs/interop.md)"
        )


def robot_ns(world: int, robot: int) -> str:
    """The topic and frame prefix of one robot of one world instance."""
    return f"world_{world}/robot_{robot}"


class _Msgs:
    """Message builders over one rosbags typestore (ROS 2 Humble definitions)."""

    def __init__(self) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.store = get_typestore(Stores.ROS2_HUMBLE)
        self.t = self.store.types

    def stamp(self, ns: int) -> Any:
        return self.t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)

    def header(self, ns: int, frame: str) -> Any:
        return self.t["std_msgs/msg/Header"](stamp=self.stamp(ns), frame_id=frame)

    def pose(self, x: float, y: float, yaw: float) -> Any:
        t = self.t
        q = t["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
        )
        return t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=q
        )

    def vec(self, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
        return self.t["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

    def twist(self, v: float, w: float) -> Any:
        return self.t["geometry_msgs/msg/Twist"](linear=self.vec(v), angular=self.vec(z=w))

    def transform(self, ns: int, parent: str, child: str, x: float, y: float, yaw: float) -> Any:
        t = self.t
        q = t["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
        )
        tf = t["geometry_msgs/msg/Transform"](translation=self.vec(x, y), rotation=q)
        return t["geometry_msgs/msg/TransformStamped"](
            header=self.header(ns, parent), child_frame_id=child, transform=tf
        )

    def cdr(self, msg: Any) -> bytes:
        return bytes(self.store.serialize_cdr(msg, msg.__msgtype__))


def occupancy_message(m: _Msgs, env: NavEnv) -> Any:
    """``/map``: the world's obstacles on a 5 cm grid (row 0 at y = 0, as OccupancyGrid is)."""
    grid, origin, res = occupancy_grid(env.world, resolution=MAP_RESOLUTION)
    t = m.t
    info = t["nav_msgs/msg/MapMetaData"](
        map_load_time=m.stamp(0),
        resolution=float(res),
        width=grid.shape[1],
        height=grid.shape[0],
        origin=m.pose(float(origin[0]), float(origin[1]), 0.0),
    )
    data = np.where(grid, 100, 0).astype(np.int8).reshape(-1)
    return t["nav_msgs/msg/OccupancyGrid"](header=m.header(0, "map"), info=info, data=data)


def _check_result(result: EvalResult) -> dict[str, np.ndarray]:
    tr = result.trace
    if tr is None or "lidar" not in tr or result.commands is None:
        raise MjnavError("the rollout carries no bag trace: run it with trace=bag_trace(env)")
    return tr


def write_bag(path: str | Path, env: NavEnv, result: EvalResult) -> Path:
    """Write the rollout ``result`` (recorded with :func:`bag_trace`) as a ROS 2 bag in one
    ``.mcap`` file at ``path`` (written beside it first, then moved: never half a file)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    tr = _check_result(result)
    path = Path(path)
    m = _Msgs()
    tmp = Path(tempfile.mkdtemp(prefix=".mjnav-bag-", dir=path.parent))
    try:
        inner = tmp / "bag"
        with Writer(inner, version=9, storage_plugin=StoragePlugin.MCAP) as w:
            _write_all(w, m, env, result, tr)
        shutil.move(str(inner / "bag.mcap"), path)
    except OSError as e:
        raise MjnavError(f"{path}: cannot write the bag: {e}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return path


def _write_all(w: Any, m: _Msgs, env: NavEnv, result: EvalResult, tr: dict[str, Any]) -> None:
    """Every connection and message of the bag (see the module docstring)."""
    conn = {
        "map": w.add_connection("/map", "nav_msgs/msg/OccupancyGrid", typestore=m.store),
        "tf": w.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=m.store),
    }
    T, W, A = result.commands.shape[:3]
    types = {
        "scan": "sensor_msgs/msg/LaserScan",
        "odom": "nav_msgs/msg/Odometry",
        "cmd_vel": "geometry_msgs/msg/Twist",
        "goal": "geometry_msgs/msg/PoseStamped",
        "events": "std_msgs/msg/String",
    }
    for k in range(W):
        for i in range(A):
            for name, msgtype in types.items():
                topic = f"/{robot_ns(k, i)}/{name}"
                conn[(k, i, name)] = w.add_connection(topic, msgtype, typestore=m.store)
    w.write(conn["map"], 0, m.cdr(occupancy_message(m, env)))
    dt_ns = int(round(float(env.config.ctrl_dt) * 1e9))
    for t in range(T):
        ns = t * dt_ns
        transforms = []
        for k in range(W):
            for i in range(A):
                transforms += _robot_step(w, m, env, conn, tr, result, t, k, i, ns)
                out = int(tr["outcome"][t + 1, k, i])
                if out > 0:
                    text = m.t["std_msgs/msg/String"](data=OUTCOME_NAMES[out])
                    w.write(conn[(k, i, "events")], ns + dt_ns, m.cdr(text))
        tf = m.t["tf2_msgs/msg/TFMessage"](transforms=transforms)
        w.write(conn["tf"], ns, m.cdr(tf))


def _robot_step(
    w: Any,
    m: _Msgs,
    env: NavEnv,
    conn: dict[Any, Any],
    tr: dict[str, Any],
    result: EvalResult,
    t: int,
    k: int,
    i: int,
    ns: int,
) -> list[Any]:
    """One robot's scan, odom, cmd_vel and goal at step ``t``; returns its three transforms."""
    lid = env.lidar
    angles = np.asarray(lid.beam_angles(), np.float64)
    ns_frame = robot_ns(k, i)
    x, y, yaw = (float(v) for v in tr["pose"][t, k, i])
    v, om = (float(c) for c in tr["vel"][t, k, i])
    scan = m.t["sensor_msgs/msg/LaserScan"](
        header=m.header(ns, f"{ns_frame}/laser"),
        angle_min=float(angles[0]),
        angle_max=float(angles[-1]),
        angle_increment=float(angles[1] - angles[0]) if len(angles) > 1 else 0.0,
        time_increment=0.0,
        scan_time=float(env.config.ctrl_dt),
        range_min=float(lid.range_min),
        range_max=float(lid.range_max),
        ranges=np.asarray(tr["lidar"][t, k, i], np.float32),
        intensities=np.zeros(0, np.float32),
    )
    cov = np.zeros(36, np.float64)
    odom = m.t["nav_msgs/msg/Odometry"](
        header=m.header(ns, f"{ns_frame}/odom"),
        child_frame_id=f"{ns_frame}/base_link",
        pose=m.t["geometry_msgs/msg/PoseWithCovariance"](pose=m.pose(x, y, yaw), covariance=cov),
        twist=m.t["geometry_msgs/msg/TwistWithCovariance"](twist=m.twist(v, om), covariance=cov),
    )
    cv, cw = (float(c) for c in result.commands[t, k, i])
    gx, gy = (float(g) for g in tr["goal"][t, k, i])
    goal = m.t["geometry_msgs/msg/PoseStamped"](header=m.header(ns, "map"), pose=m.pose(gx, gy, 0))
    for name, msg in (("scan", scan), ("odom", odom), ("cmd_vel", m.twist(cv, cw)), ("goal", goal)):
        w.write(conn[(k, i, name)], ns, m.cdr(msg))
    return [
        m.transform(ns, "map", f"{ns_frame}/odom", 0.0, 0.0, 0.0),
        m.transform(ns, f"{ns_frame}/odom", f"{ns_frame}/base_link", x, y, yaw),
        m.transform(ns, f"{ns_frame}/base_link", f"{ns_frame}/laser", 0.0, 0.0, 0.0),
    ]


def bag_summary(path: Path, result: EvalResult) -> str:
    """The line a command prints after writing a bag."""
    T, W, A = result.commands.shape[:3]
    return (
        f"wrote {path}: ROS 2 bag (MCAP), {T} steps x {W * A} robots on "
        f"/world_<k>/robot_<i>/{{scan,odom,cmd_vel,goal,events}}, /tf, /map"
    )


__all__ = [
    "MAP_RESOLUTION",
    "TOPICS",
    "bag_summary",
    "bag_trace",
    "require_rosbags",
    "robot_ns",
    "write_bag",
]
