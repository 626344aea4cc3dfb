"""``mjnav drive-bag``: a robot's recorded scans and odometry through the exported policy.

:func:`read_bag` reads a ROS 1 (``.bag``) or ROS 2 (folder, ``.mcap`` or ``.db3``) bag with
``rosbags``; :func:`drive` resamples it at the policy's control period and runs the numpy policy
(:class:`mjnav.scan_mapping.PolicyDriver`, the same core as the ROS node):

- control step ``k`` is at ``t0 + k * dt``, ``t0`` the first scan stamp at or after the first
  odometry; each step takes the latest scan and the latest odometry stamped at or before it (scans
  at another rate are taken by time), and the 4-frame history advances once per step;
- the scan goes onto the policy's beams by angle (:func:`mjnav.scan_mapping.map_scan`);
- goal direction and distance come from the odometry pose and ``--goal`` (in the odometry frame);
- the velocity is the odometry's twist; where it is zero or missing (some drivers publish none),
  it is differentiated from the odometry poses one control step apart, and the output says how
  many steps that was.

Stamps are the messages' header stamps (the bag's receive time where a header stamp is zero).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from mjnav.errors import MjnavError
from mjnav.scan_mapping import PolicyDriver, ScanGeometry, measured_velocity, yaw_of_quaternion

SCAN_TYPE = "sensor_msgs/msg/LaserScan"
ODOM_TYPE = "nav_msgs/msg/Odometry"
TWIST_TYPES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")


@dataclasses.dataclass
class BagData:
    """What :func:`read_bag` took from a bag (stamps in nanoseconds, sorted)."""

    scan_t: np.ndarray
    scans: list[tuple[np.ndarray, ScanGeometry]]
    odom_t: np.ndarray
    poses: np.ndarray  # [n, 3] x, y, yaw
    twists: np.ndarray  # [n, 2] v, omega (NaN where missing)
    cmd_t: np.ndarray
    cmds: np.ndarray  # [m, 2] recorded cmd_vel (empty without one)


def _stamp(msg: Any, fallback: int) -> int:
    header = getattr(msg, "header", None)
    if header is None:
        return fallback
    ns = int(header.stamp.sec) * 10**9 + int(header.stamp.nanosec)
    return ns if ns > 0 else fallback


def _open_reader(path: Path) -> Any:
    from rosbags.highlevel import AnyReader

    if not path.exists():
        raise MjnavError(f"{path}: no such bag")
    reader = AnyReader([path])
    try:
        reader.open()
    except Exception as e:  # rosbags raises several reader errors; all mean "not a bag we read"
        raise MjnavError(
            f"{path}: not a ROS 1 or ROS 2 bag ({type(e).__name__}: {str(e).splitlines()[0]})"
        ) from None
    return reader


def _connection(reader: Any, path: Path, topic: str, types: tuple[str, ...]) -> Any:
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        have = ", ".join(sorted({c.topic for c in reader.connections})) or "none"
        raise MjnavError(f"{path}: no topic {topic} (topics: {have})")
    if conns[0].msgtype not in types:
        raise MjnavError(
            f"{path}: topic {topic} is {conns[0].msgtype}, expected {' or '.join(types)}"
        )
    return conns


def read_bag(path: str | Path, scan_topic: str, odom_topic: str, cmd_topic: str | None) -> BagData:
    """The scans, odometry and (when present) recorded commands of a bag.

    Raises:
      MjnavError: not a bag, a topic missing or of another message type, or no messages.
    """
    path = Path(path)
    reader = _open_reader(path)
    try:
        scans = _connection(reader, path, scan_topic, (SCAN_TYPE,))
        odoms = _connection(reader, path, odom_topic, (ODOM_TYPE,))
        cmds = []
        if cmd_topic and any(c.topic == cmd_topic for c in reader.connections):
            cmds = _connection(reader, path, cmd_topic, TWIST_TYPES)
        out: dict[str, list[Any]] = {"scan": [], "odom": [], "cmd": []}
        for conn, t, raw in reader.messages(connections=[*scans, *odoms, *cmds]):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == scan_topic:
                out["scan"].append((_stamp(msg, t), _scan(msg)))
            elif conn.topic == odom_topic:
                out["odom"].append((_stamp(msg, t), _odom(msg)))
            else:
                tw = getattr(msg, "twist", msg)
                out["cmd"].append((_stamp(msg, t), (tw.linear.x, tw.angular.z)))
    finally:
        reader.close()
    for key, topic in (("scan", scan_topic), ("odom", odom_topic)):
        if not out[key]:
            raise MjnavError(f"{path}: topic {topic} has no messages")
    return _bag_data(out)


def _scan(msg: Any) -> tuple[np.ndarray, ScanGeometry]:
    ranges = np.asarray(msg.ranges, np.float32)
    geo = ScanGeometry(
        float(msg.angle_min),
        float(msg.angle_increment),
        float(msg.range_min),
        float(msg.range_max),
        int(ranges.size),
    )
    return ranges, geo


def _odom(msg: Any) -> tuple[float, ...]:
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    tw = msg.twist.twist
    return (p.x, p.y, yaw_of_quaternion(q.x, q.y, q.z, q.w), tw.linear.x, tw.angular.z)


def _bag_data(out: dict[str, list[Any]]) -> BagData:
    scan = sorted(out["scan"], key=lambda x: x[0])
    odom = sorted(out["odom"], key=lambda x: x[0])
    cmd = sorted(out["cmd"], key=lambda x: x[0])
    o = np.asarray([v for _, v in odom], np.float64).reshape(-1, 5)
    return BagData(
        scan_t=np.asarray([t for t, _ in scan], np.int64),
        scans=[s for _, s in scan],
        odom_t=np.asarray([t for t, _ in odom], np.int64),
        poses=o[:, :3],
        twists=o[:, 3:],
        cmd_t=np.asarray([t for t, _ in cmd], np.int64),
        cmds=np.asarray([v for _, v in cmd], np.float64).reshape(-1, 2),
    )


def _latest(stamps: np.ndarray, t: int) -> int:
    """Index of the last stamp at or before ``t`` (-1 none)."""
    return int(np.searchsorted(stamps, t, side="right")) - 1


def drive(data: BagData, policy: Any, goal: tuple[float, float], dt: float) -> dict[str, Any]:
    """The policy's command at every control step of the bag (see the module docstring).

    Returns a dict of columns (``t_s``, ``v``, ``omega``, ``action_v``, ``action_omega``,
    ``closest_m``, ``recorded_v``, ``recorded_omega``) and ``differentiated`` (steps whose velocity
    came from poses).
    """
    driver = PolicyDriver(policy)
    dt_ns = int(round(dt * 1e9))
    start = data.scan_t[data.scan_t >= data.odom_t[0]]
    if len(start) == 0:
        raise MjnavError("no scan at or after the first odometry message")
    t0, t_end = int(start[0]), int(data.scan_t[-1])
    cols: dict[str, list[float]] = {k: [] for k in _COLUMNS}
    differentiated, prev_pose = 0, None
    for k in range(int((t_end - t0) // dt_ns) + 1):
        t = t0 + k * dt_ns
        ranges, geo = data.scans[_latest(data.scan_t, t)]
        i = _latest(data.odom_t, t)
        pose = data.poses[i]
        vel, derived = measured_velocity(data.twists[i], prev_pose, pose, dt)
        differentiated += int(derived)
        prev_pose = pose
        action, cmd = driver.step(ranges, geo, pose, vel, goal)
        j = _latest(data.cmd_t, t) if len(data.cmd_t) else -1
        rec = data.cmds[j] if j >= 0 else (math.nan, math.nan)
        closest = float(np.min(driver.mapped(ranges, geo)))
        row = (
            (t - t0) / 1e9,
            cmd[0],
            cmd[1],
            action[0],
            action[1],
            closest,
            rec[0],
            rec[1],
        )
        for key, value in zip(_COLUMNS, row, strict=True):
            cols[key].append(float(value))
    return {"columns": cols, "differentiated": differentiated, "steps": len(cols["t_s"])}


_COLUMNS = (
    "t_s",
    "v",
    "omega",
    "action_v",
    "action_omega",
    "closest_m",
    "recorded_v",
    "recorded_omega",
)


def write_commands(path: Path, result: dict[str, Any], meta: dict[str, Any]) -> None:
    """The commands as JSON (``meta`` and one object per step) or CSV (one row per step)."""
    from mjnav.files import atomic_write

    cols = result["columns"]
    rows = [dict(zip(cols, vals, strict=True)) for vals in zip(*cols.values(), strict=True)]
    if path.suffix.lower() == ".csv":
        import io

        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(cols))
        w.writeheader()
        for r in rows:
            w.writerow({k: "" if math.isnan(v) else f"{v:.6g}" for k, v in r.items()})
        atomic_write(path, buf.getvalue())
        return
    clean = [{k: (None if math.isnan(v) else round(v, 6)) for k, v in r.items()} for r in rows]
    atomic_write(path, json.dumps({**meta, "steps": clean}, indent=1) + "\n")


def plot_commands(path: Path, result: dict[str, Any], title: str) -> None:
    """v, omega and the closest range against time, the recorded cmd_vel dashed beside them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = {k: np.asarray(v) for k, v in result["columns"].items()}
    fig, axes = plt.subplots(3, 1, figsize=(8, 6), sharex=True)
    for ax, key, rec, label in (
        (axes[0], "v", "recorded_v", "v (m/s)"),
        (axes[1], "omega", "recorded_omega", "ω (rad/s)"),
    ):
        ax.plot(c["t_s"], c[key], label="policy")
        if np.isfinite(c[rec]).any():
            ax.plot(c["t_s"], c[rec], "--", label="recorded cmd_vel")
        ax.set_ylabel(label)
        ax.legend(loc="upper right", fontsize=8)
    axes[2].plot(c["t_s"], c["closest_m"], color="tab:red")
    axes[2].set_ylabel("closest range (m)")
    axes[2].set_xlabel("time (s)")
    axes[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


__all__ = ["BagData", "drive", "plot_commands", "read_bag", "write_commands"]
