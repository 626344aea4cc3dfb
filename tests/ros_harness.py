#!/usr/bin/env python3
"""The ROS side of tests/test_ros_node.py, run under the system Python (rospy, numpy): drives the
simulated clock, publishes a rollout's scans and odometry to ``train/ros_node.py`` and records the
``/cmd_vel`` it answers with, phase by phase, into a JSON file.

Usage: ``python3 tests/ros_harness.py INPUT.npz OUTPUT.json`` with ``ROS_MASTER_URI`` set and
``/use_sim_time`` true on that master. Phases: ``no_goal`` (fresh scan and odometry, no goal yet),
``drive`` (a goal, then one step of the rollout per control tick), ``stale`` (no scan for 1 s) and
``at_goal`` (odometry at the goal).
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time

import numpy as np
import rospy
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan

T0 = 10.0  # the simulated clock starts here (s)


class Harness:
    """Publishers, the clock and the recorded commands."""

    def __init__(self, data: dict) -> None:
        self.d = data
        self.dt = float(data["dt"])
        self.now = T0
        self.cmds: list[tuple[float, float]] = []
        self.lock = threading.Lock()
        self.clock = rospy.Publisher("/clock", Clock, queue_size=10)
        self.scan = rospy.Publisher("/scan", LaserScan, queue_size=10)
        self.odom = rospy.Publisher("/odom", Odometry, queue_size=10)
        self.goal = rospy.Publisher("/move_base_simple/goal", PoseStamped, queue_size=1, latch=True)
        rospy.Subscriber("/cmd_vel", Twist, self.on_cmd)

    def on_cmd(self, msg: Twist) -> None:
        with self.lock:
            self.cmds.append((msg.linear.x, msg.angular.z))

    def set_clock(self, t: float) -> None:
        self.now = t
        c = Clock()
        c.clock = rospy.Time.from_sec(t)
        self.clock.publish(c)

    def wait_for_node(self, timeout: float = 60.0) -> None:
        end = time.time() + timeout
        pubs = (self.scan, self.odom, self.goal)
        while time.time() < end:
            self.set_clock(self.now)
            subscribed = all(p.get_num_connections() > 0 for p in pubs)
            if subscribed and self.clock.get_num_connections() > 0:
                return
            time.sleep(0.1)
        raise SystemExit("the node did not subscribe within 60 s")

    def publish_step(self, k: int, pose=None) -> None:
        stamp = rospy.Time.from_sec(self.now)
        d = self.d
        s = LaserScan()
        s.header.stamp, s.header.frame_id = stamp, "laser"
        s.angle_min = float(d["angle_min"])
        s.angle_increment = float(d["angle_increment"])
        s.angle_max = s.angle_min + s.angle_increment * (d["ranges"].shape[1] - 1)
        s.range_min, s.range_max = float(d["range_min"]), float(d["range_max"])
        s.ranges = d["ranges"][k].tolist()
        self.scan.publish(s)
        self.publish_odom(d["poses"][k] if pose is None else pose, d["twists"][k])

    def publish_odom(self, pose, twist) -> None:
        o = Odometry()
        o.header.stamp, o.header.frame_id = rospy.Time.from_sec(self.now), "odom"
        o.pose.pose.position.x, o.pose.pose.position.y = float(pose[0]), float(pose[1])
        o.pose.pose.orientation.z = math.sin(float(pose[2]) / 2)
        o.pose.pose.orientation.w = math.cos(float(pose[2]) / 2)
        o.twist.twist.linear.x, o.twist.twist.angular.z = float(twist[0]), float(twist[1])
        self.odom.publish(o)

    def tick(self, advance: float | None = None) -> tuple[float, float]:
        """Advance the clock (one control step by default) and return the command of that tick."""
        time.sleep(0.15)  # the messages reach the node before its clock moves
        with self.lock:
            n = len(self.cmds)
        self.set_clock(self.now + (self.dt if advance is None else advance))
        end = time.time() + 10.0
        while time.time() < end:
            with self.lock:
                if len(self.cmds) > n:
                    time.sleep(0.05)
                    if len(self.cmds) != n + 1:
                        raise SystemExit(f"{len(self.cmds) - n} commands for one tick")
                    return self.cmds[-1]
            time.sleep(0.005)
        raise SystemExit(f"no /cmd_vel within 10 s at t = {self.now}")


def run(data: dict) -> dict:
    h = Harness(data)
    h.wait_for_node()
    out: dict = {}
    h.publish_step(0)
    h.tick()  # the first tick after the node saw the clock sets its phase
    h.publish_step(0)
    out["no_goal"] = [h.tick()]
    g = PoseStamped()
    g.header.frame_id = "odom"
    g.pose.position.x, g.pose.position.y = (float(v) for v in data["goal"])
    h.goal.publish(g)
    out["drive"] = []
    for k in range(data["ranges"].shape[0]):
        h.publish_step(k)
        out["drive"].append(h.tick())
    h.publish_odom(data["poses"][-1], data["twists"][-1])  # odometry on, the scan stops
    out["stale"] = [h.tick(advance=1.0)]
    gx, gy = (float(v) for v in data["goal"])
    h.publish_step(0, pose=(gx, gy, 0.0))
    out["at_goal"] = [h.tick()]
    return out


def main() -> int:
    rospy.init_node("mjnav_test_harness")
    with np.load(sys.argv[1]) as z:
        data = {k: z[k] for k in z.files}
    out = run(data)
    with open(sys.argv[2], "w") as f:
        json.dump(out, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
