"""A real scanner's LaserScan onto the policy's beams, and the control core a robot runs: numpy only.

Used by ``mjnav drive-bag`` (:mod:`mjnav.interop.drive_bag`) and by the ROS node
(``train/ros_node.py``), which loads this file on its own under the robot's system Python (it
imports only numpy and the standard library, as ``mjnav/export.py`` does).

The mapping rule (:func:`map_scan`), per policy beam at angle ``theta`` (robot frame, 0 ahead,
positive left):

1. the scanner beam nearest in angle is taken: index ``round((theta - angle_min) / increment)``
   (a scan with a negative increment is read in reverse; a scan covering the full circle wraps
   around);
2. a policy beam more than half an increment outside the scanner's field reads ``range_max`` of
   the policy, as the simulated lidar reports no return;
3. a reading that is NaN, +-inf, below the scan's ``range_min`` or above its ``range_max`` (invalid
   in ``sensor_msgs/LaserScan``) reads the policy's ``range_max`` too (no return);
4. a valid reading is clipped to the policy's ``[range_min, range_max]``, as the simulator clips.

A scan with the policy's own geometry (``mjnav eval --bag``) maps onto itself unchanged.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np


@dataclasses.dataclass(frozen=True)
class ScanGeometry:
    """The angular layout and valid range of a LaserScan (its ROS fields, radians and metres)."""

    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    count: int


def scan_indices(geometry: ScanGeometry, angles: np.ndarray) -> np.ndarray:
    """For each angle, the index of the nearest scanner beam, or -1 outside the scanner's field."""
    n, inc, start = geometry.count, float(geometry.angle_increment), float(geometry.angle_min)
    angles = np.asarray(angles, np.float64)
    if n == 0:
        return np.full(angles.shape, -1, np.int64)
    if inc == 0.0 or n == 1:
        inside = np.abs(np.remainder(angles - start + math.pi, 2 * math.pi) - math.pi) <= 1e-9
        return np.where(inside, 0, -1).astype(np.int64)
    if inc < 0:  # left to right: the same beams read from the other end
        rev = ScanGeometry(start + inc * (n - 1), -inc, geometry.range_min, geometry.range_max, n)
        idx = scan_indices(rev, angles)
        return np.where(idx >= 0, n - 1 - idx, -1)
    full = n * inc >= 2 * math.pi - 1e-6
    rel = angles - start
    if full:
        rel = np.remainder(rel, 2 * math.pi)
        return np.round(rel / inc).astype(np.int64) % n
    # Angles measured the shortest way round from the middle of the field (any 2 pi turn of an
    # angle maps the same).
    half = 0.5 * (n - 1) * inc
    rel = np.remainder(rel - half + math.pi, 2 * math.pi) - math.pi + half
    k = np.round(rel / inc).astype(np.int64)
    return np.where((k >= 0) & (k <= n - 1), k, -1)


def map_scan(
    ranges: Any,
    geometry: ScanGeometry,
    angles: np.ndarray,
    range_min: float,
    range_max: float,
) -> np.ndarray:
    """The scan on the policy's beams ``angles``, ``[len(angles)]`` float32 (rule: module docstring).

    Args:
      ranges: the LaserScan's ranges.
      geometry: its angles and valid range.
      angles: the policy's beam angles (rad, robot frame).
      range_min, range_max: the policy's (simulated lidar's) clip range; no return reads
        ``range_max``.
    """
    r = np.asarray(ranges, np.float64).reshape(-1)
    if r.size != geometry.count:
        geometry = dataclasses.replace(geometry, count=int(r.size))
    idx = scan_indices(geometry, angles)
    picked = np.where(idx >= 0, r[np.maximum(idx, 0)] if r.size else np.nan, np.nan)
    with np.errstate(invalid="ignore"):
        valid = (
            (idx >= 0)
            & np.isfinite(picked)
            & (picked >= geometry.range_min)
            & (picked <= geometry.range_max)
        )
    out = np.where(valid, np.clip(picked, range_min, range_max), range_max)
    return out.astype(np.float32)


def yaw_of_quaternion(x: float, y: float, z: float, w: float) -> float:
    """The heading (rotation about z) of a quaternion."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def goal_in_robot_frame(pose: Any, goal: Any) -> np.ndarray:
    """The goal ``(x, y)`` in the frame of the robot at ``pose = (x, y, yaw)`` (float32, as the
    simulator computes it)."""
    p = np.asarray(pose, np.float32)
    g = np.asarray(goal, np.float32)
    d = g - p[:2]
    c, s = np.cos(p[2]), np.sin(p[2])
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]], np.float32)


def velocity_from_poses(prev: Any, pose: Any, dt: float) -> tuple[float, float]:
    """``(v, omega)`` in the robot frame from two poses ``dt`` seconds apart."""
    p0 = np.asarray(prev, np.float64)
    p1 = np.asarray(pose, np.float64)
    dx, dy = p1[0] - p0[0], p1[1] - p0[1]
    v = (math.cos(p0[2]) * dx + math.sin(p0[2]) * dy) / dt
    dyaw = math.remainder(p1[2] - p0[2], 2 * math.pi)
    return v, dyaw / dt


def measured_velocity(
    twist: Any, prev_pose: Any, pose: Any, dt: float
) -> tuple[tuple[float, float], bool]:
    """``((v, omega), differentiated)``: the odometry's twist, or where it is zero, NaN or missing
    (``None``) the velocity differentiated from the pose one control step earlier (zero without
    one)."""
    if twist is not None:
        tw = np.asarray(twist, np.float64)
        if np.all(np.isfinite(tw)) and np.any(tw != 0.0):
            return (float(tw[0]), float(tw[1])), False
    if prev_pose is None:
        return (0.0, 0.0), True
    return velocity_from_poses(prev_pose, pose, dt), True


class PolicyDriver:
    """The control core of a robot: mapped scan, goal and velocity -> the policy's (v, omega).

    Keeps the policy's frame history (an ``ObservationBuilder`` of ``mjnav/export.py``); call
    :meth:`step` once per control period. :meth:`reset` starts a new history (a new goal).
    """

    def __init__(self, policy: Any) -> None:
        """Args: policy: a ``NumpyPolicy`` (``mjnav/export.py``)."""
        self.policy = policy
        self.layout = policy.layout
        self.angles = policy.layout.beam_angles()
        self.builder = policy.observation_builder()
        self._scan_cls = _laser_scan_class(policy)

    def reset(self) -> None:
        """Forget the frame history."""
        self.builder.reset()

    def mapped(self, ranges: Any, geometry: ScanGeometry) -> np.ndarray:
        """The scan on the policy's beams (:func:`map_scan`)."""
        lay = self.layout
        return map_scan(ranges, geometry, self.angles, lay.range_min, lay.range_max)

    def step(
        self, ranges: Any, geometry: ScanGeometry, pose: Any, velocity: Any, goal: Any
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(action [2] in [-1, 1], command (v, omega))`` for this control step.

        Args:
          ranges, geometry: the latest LaserScan.
          pose: the robot's ``(x, y, yaw)`` in the goal's frame.
          velocity: its measured ``(v, omega)``.
          goal: the goal ``(x, y)``.
        """
        lay = self.layout
        mapped = self.mapped(ranges, geometry)
        inc = float(self.angles[1] - self.angles[0]) if len(self.angles) > 1 else 0.0
        scan = self._scan_cls(mapped, float(self.angles[0]), inc, lay.range_min, lay.range_max)
        obs = self.builder.step(scan, goal_in_robot_frame(pose, goal), velocity)
        action = np.clip(self.policy.act(obs), -1.0, 1.0)
        cmd = np.array([(action[0] + 1.0) * 0.5 * lay.v_max, action[1] * lay.w_max], np.float64)
        return action, cmd


class ControlCore:
    """What a ROS node does, without ROS (rospy's node in ``train/ros_node.py``; an rclpy node
    would wrap the same): keeps the latest scan, odometry and goal, and at every control tick
    gives the command, or a zero twist with the reason when it must not drive.

    Zero twist: before the first goal (``no goal``), without a scan or odometry yet, when the latest
    scan or odometry is older than ``max_age`` seconds (``stale scan``, ``stale odometry``), and once
    the robot is within ``goal_tolerance`` of the goal (``at goal``, until a new goal). Commands are
    clipped to ``[0, v_max]`` and ``[-w_max, w_max]``. A new goal starts a new frame history.
    """

    def __init__(
        self,
        policy: Any,
        *,
        control_dt: float = 0.25,
        max_age: float = 0.5,
        goal_tolerance: float = 0.3,
        v_max: float | None = None,
        w_max: float | None = None,
    ) -> None:
        """Args: policy: a ``NumpyPolicy``; the rest as the class docstring says (s, m, m/s, rad/s)."""
        self.driver = PolicyDriver(policy)
        lay = policy.layout
        self.control_dt, self.max_age, self.goal_tolerance = control_dt, max_age, goal_tolerance
        self.v_max = lay.v_max if v_max is None else min(float(v_max), lay.v_max)
        self.w_max = lay.w_max if w_max is None else min(float(w_max), lay.w_max)
        self.scan: tuple[float, Any, ScanGeometry] | None = None
        self.odom: tuple[float, Any, Any] | None = None
        self.goal: tuple[float, float] | None = None
        self.reached = False
        self._prev_pose: Any = None

    def set_scan(self, stamp: float, ranges: Any, geometry: ScanGeometry) -> None:
        """The latest LaserScan (``stamp`` in seconds of the clock :meth:`tick` is given)."""
        self.scan = (stamp, ranges, geometry)

    def set_odom(self, stamp: float, pose: Any, twist: Any) -> None:
        """The latest odometry: ``pose (x, y, yaw)`` in the goal's frame, ``twist (v, omega)``."""
        self.odom = (stamp, pose, twist)

    def set_goal(self, xy: Any) -> None:
        """A new goal ``(x, y)``: a fresh frame history."""
        self.goal = (float(xy[0]), float(xy[1]))
        self.reached = False
        self.driver.reset()
        self._prev_pose = None

    def tick(self, now: float) -> tuple[float, float, str]:
        """``(v, omega, reason)`` at time ``now``: reason ``drive`` or why the twist is zero."""
        if self.goal is None:
            return 0.0, 0.0, "no goal"
        if self.scan is None or self.odom is None:
            return 0.0, 0.0, "no scan" if self.scan is None else "no odometry"
        if now - self.scan[0] > self.max_age:
            return 0.0, 0.0, "stale scan"
        if now - self.odom[0] > self.max_age:
            return 0.0, 0.0, "stale odometry"
        _, pose, twist = self.odom
        if self.reached or math.hypot(self.goal[0] - pose[0], self.goal[1] - pose[1]) < (
            self.goal_tolerance
        ):
            self.reached = True
            return 0.0, 0.0, "at goal"
        vel, _ = measured_velocity(twist, self._prev_pose, pose, self.control_dt)
        self._prev_pose = pose
        _, cmd = self.driver.step(self.scan[1], self.scan[2], pose, vel, self.goal)
        v = float(np.clip(cmd[0], 0.0, self.v_max))
        return v, float(np.clip(cmd[1], -self.w_max, self.w_max)), "drive"


def _laser_scan_class(policy: Any) -> Any:
    """The ``LaserScan`` class of the module the policy came from (package or standalone file)."""
    import sys

    return sys.modules[type(policy).__module__].LaserScan


__all__ = [
    "ControlCore",
    "PolicyDriver",
    "measured_velocity",
    "ScanGeometry",
    "goal_in_robot_frame",
    "map_scan",
    "scan_indices",
    "velocity_from_poses",
    "yaw_of_quaternion",
]
