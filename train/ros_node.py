#!/usr/bin/env python3
"""The exported policy as a ROS 1 node: numpy and rospy only, no JAX (docs/dynamics.md, "To a robot").

Usage (ROS 1 Noetic-era ros_comm, e.g. Debian 12's python3-rospy, under the system Python)::

    mjnav export-policy runs/NAME -o policy.npz          # on the training machine
    python3 train/ros_node.py _policy:=policy.npz        # on the robot, beside a roscore

Subscribes to ``~scan_topic`` (``/scan``, sensor_msgs/LaserScan), ``~odom_topic`` (``/odom``,
nav_msgs/Odometry) and ``~goal_topic`` (``/move_base_simple/goal``, geometry_msgs/PoseStamped, in
the odometry frame) and publishes ``~cmd_topic`` (``/cmd_vel``, geometry_msgs/Twist) every
``~control_dt`` seconds (0.25, the policy's control period) of ROS time (so ``/use_sim_time``
works). The rules are :class:`ControlCore` of ``mjnav/scan_mapping.py``: a zero twist before the
first goal, when the scan or odometry is older than ``~max_age`` (0.5 s), and at the goal (within
``~goal_tolerance``, 0.3 m); limits ``~v_max`` and ``~w_max`` (default: the policy's). The scan is
mapped onto the policy's beams by angle, as ``mjnav drive-bag`` maps it.

``mjnav/export.py`` and ``mjnav/scan_mapping.py`` are loaded as files (``import mjnav`` would
import JAX): copy them with ``mjnav/sim/observation.py`` to the robot, or set ``~runtime_dir``.
"""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path
from types import ModuleType
from typing import Any

RUNTIME_DIR = Path(__file__).resolve().parents[1] / "mjnav"


def load_file(name: str, path: Path) -> ModuleType:
    """Import one file as module ``name`` without its package."""
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up while it executes
    spec.loader.exec_module(module)
    return module


class PolicyNode:
    """The rospy wrapper of :class:`ControlCore`: messages in, a twist out every control tick."""

    def __init__(self, rospy: Any, msgs: dict[str, Any], runtime: ModuleType, core_mod: Any):
        """Args: the rospy module, message classes, the export and scan-mapping modules."""
        self.rospy, self.msgs, self.sm = rospy, msgs, core_mod
        param = rospy.get_param
        policy = runtime.NumpyPolicy.load(param("~policy"))
        self.dt = float(param("~control_dt", 0.25))
        self.core = core_mod.ControlCore(
            policy,
            control_dt=self.dt,
            max_age=float(param("~max_age", 0.5)),
            goal_tolerance=float(param("~goal_tolerance", 0.3)),
            v_max=param("~v_max", None),
            w_max=param("~w_max", None),
        )
        self.pub = rospy.Publisher(param("~cmd_topic", "/cmd_vel"), msgs["Twist"], queue_size=10)
        rospy.Subscriber(param("~scan_topic", "/scan"), msgs["LaserScan"], self.on_scan)
        rospy.Subscriber(param("~odom_topic", "/odom"), msgs["Odometry"], self.on_odom)
        goal_topic = param("~goal_topic", "/move_base_simple/goal")
        rospy.Subscriber(goal_topic, msgs["PoseStamped"], self.on_goal)
        self.last_reason = ""

    def _stamp(self, msg: Any) -> float:
        """The header stamp in seconds, or now where it is zero."""
        s = msg.header.stamp
        return s.to_sec() if not s.is_zero() else self.rospy.get_rostime().to_sec()

    def on_scan(self, msg: Any) -> None:
        geo = self.sm.ScanGeometry(
            msg.angle_min, msg.angle_increment, msg.range_min, msg.range_max, len(msg.ranges)
        )
        self.core.set_scan(self._stamp(msg), msg.ranges, geo)

    def on_odom(self, msg: Any) -> None:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        yaw = self.sm.yaw_of_quaternion(q.x, q.y, q.z, q.w)
        tw = msg.twist.twist
        self.core.set_odom(self._stamp(msg), (p.x, p.y, yaw), (tw.linear.x, tw.angular.z))

    def on_goal(self, msg: Any) -> None:
        self.core.set_goal((msg.pose.position.x, msg.pose.position.y))
        self.rospy.loginfo("goal (%.2f, %.2f)", msg.pose.position.x, msg.pose.position.y)

    def tick(self, now: float) -> None:
        v, w, reason = self.core.tick(now)
        twist = self.msgs["Twist"]()
        twist.linear.x, twist.angular.z = v, w
        self.pub.publish(twist)
        if reason != self.last_reason:
            self.rospy.loginfo("cmd_vel: %s", reason)
            self.last_reason = reason

    def spin(self) -> None:
        """Tick every ``control_dt`` of ROS time (polled, so a simulated clock steps it exactly:
        one tick per ``control_dt`` it advances; a larger jump gives one tick)."""
        rospy, next_t = self.rospy, None
        while not rospy.is_shutdown():
            now = rospy.get_rostime().to_sec()
            if now > 0.0:
                if next_t is None:
                    next_t = now + self.dt
                elif now >= next_t - 1e-9:
                    self.tick(now)
                    next_t = next_t + self.dt if now < next_t + self.dt else now + self.dt
            time.sleep(0.002)


def main() -> int:
    import rospy
    from geometry_msgs.msg import PoseStamped, Twist
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import LaserScan

    rospy.init_node("mjnav_policy")
    runtime_dir = Path(rospy.get_param("~runtime_dir", str(RUNTIME_DIR)))
    runtime = load_file("mjnav_policy_runtime", runtime_dir / "export.py")
    core_mod = load_file("mjnav_scan_mapping", runtime_dir / "scan_mapping.py")
    msgs = {
        "Twist": Twist,
        "LaserScan": LaserScan,
        "Odometry": Odometry,
        "PoseStamped": PoseStamped,
    }
    try:
        node = PolicyNode(rospy, msgs, runtime, core_mod)
    except (runtime.MjnavError, KeyError) as e:
        rospy.logfatal("mjnav_policy: %s", e)
        return 2
    rospy.loginfo(
        "mjnav_policy: %d beams, control every %.3f s (jax imported: %s)",
        node.core.driver.layout.num_beams,
        node.dt,
        "jax" in sys.modules,
    )
    node.spin()
    assert "jax" not in sys.modules, "jax was imported"
    return 0


if __name__ == "__main__":
    sys.exit(main())
