"""The ROS 1 node ``train/ros_node.py`` against a real ``roscore`` (issue 29 §3).

The node runs under the system Python (Debian 12: python3-rospy, python3-numpy; no JAX); the
harness ``tests/ros_harness.py`` (system Python too) drives a simulated clock and publishes a
rollout's scans and odometry; every ``/cmd_vel`` must be the numpy policy's command to 1e-5, and
the stop rules (no goal, a stale scan, the goal reached) must give zero twists. Skipped, saying
why, where ROS 1 is not installed (``make sysdeps`` installs it when run as root with apt).
The stop rules of the core are also checked here without ROS (fast).
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from mjnav.scan_mapping import ControlCore, ScanGeometry

REPO = Path(__file__).resolve().parents[1]
SYSTEM_PYTHON = "/usr/bin/python3"
ROS_PACKAGES = "python3-rospy python3-roslaunch ros-core python3-sensor-msgs python3-nav-msgs "
ROS_PACKAGES += "python3-geometry-msgs python3-numpy"


def _ros_missing() -> str | None:
    """Why the ROS test cannot run here, or None."""
    if shutil.which("roscore") is None:
        return f"roscore not found (Debian 12: apt-get install {ROS_PACKAGES}; make sysdeps)"
    if not Path(SYSTEM_PYTHON).exists():
        return f"{SYSTEM_PYTHON} not found"
    probe = "import rospy, numpy, sensor_msgs.msg, nav_msgs.msg, geometry_msgs.msg"
    r = subprocess.run([SYSTEM_PYTHON, "-c", probe], capture_output=True, text=True)
    if r.returncode:
        last = (r.stderr.strip().splitlines() or ["?"])[-1]
        return f"the system Python lacks ROS or numpy ({last}; apt-get install {ROS_PACKAGES})"
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc: subprocess.Popen) -> None:
    """End a process group this test started (SIGINT first, as roslaunch expects)."""
    if proc.poll() is None:
        os.killpg(proc.pid, 2)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, 9)
            proc.wait(5)


def _inputs(ro: dict, tmp: Path) -> tuple[Path, dict, int]:
    """The rollout's world 0 robot 0 until its first episode ends, as the harness's input file."""
    res, env = ro["result"], ro["env"]
    ended = res.trace["outcome"][1:, 0, 0] > 0
    n = int(np.argmax(ended)) + 1 if ended.any() else len(ended)
    angles = env.lidar.beam_angles()
    data = {
        "dt": np.asarray(0.25),
        "ranges": np.asarray(res.trace["lidar"][:n, 0, 0], np.float32),
        "poses": np.asarray(res.trace["pose"][:n, 0, 0], np.float64),
        "twists": np.asarray(res.trace["vel"][:n, 0, 0], np.float64),
        "goal": np.asarray(res.trace["goal"][0, 0, 0], np.float64),
        "angle_min": np.asarray(float(angles[0])),
        "angle_increment": np.asarray(float(angles[1] - angles[0])),
        "range_min": np.asarray(float(env.lidar.range_min)),
        "range_max": np.asarray(float(env.lidar.range_max)),
    }
    path = tmp / "inputs.npz"
    np.savez(path, **data)
    return path, data, n


def _expected(npz: Path, data: dict) -> list[tuple[float, float]]:
    """The numpy policy's commands for the drive phase, through the same core without ROS."""
    from mjnav.export import NumpyPolicy

    core = ControlCore(NumpyPolicy.load(npz))
    geo = ScanGeometry(
        float(data["angle_min"]),
        float(data["angle_increment"]),
        float(data["range_min"]),
        float(data["range_max"]),
        data["ranges"].shape[1],
    )
    core.set_goal(data["goal"])
    out, t = [], 10.5
    for k in range(len(data["ranges"])):
        core.set_scan(t, data["ranges"][k], geo)
        core.set_odom(t, data["poses"][k], data["twists"][k])
        v, w, reason = core.tick(t + 0.25)
        assert reason == "drive"
        out.append((v, w))
        t += 0.25
    return out


def test_node_against_a_real_roscore(bag_rollout, tmp_path: Path):
    why = _ros_missing()
    if why:
        pytest.skip(why)
    inputs, data, n = _inputs(bag_rollout, tmp_path)
    port = _free_port()
    env = {
        **os.environ,
        "ROS_MASTER_URI": f"http://127.0.0.1:{port}",
        "ROS_HOSTNAME": "127.0.0.1",
        "ROS_HOME": str(tmp_path / "ros"),
        "ROS_LOG_DIR": str(tmp_path / "ros" / "log"),
        "PYTHONPATH": "",  # the system Python's own packages only (no venv, no mjnav package)
    }
    env.pop("VIRTUAL_ENV", None)
    log = open(tmp_path / "roscore.log", "w")
    core = subprocess.Popen(
        ["roscore", "-p", str(port)], env=env, stdout=log, stderr=log, start_new_session=True
    )
    procs = [core]
    try:
        end = time.time() + 60
        while subprocess.run(
            ["rosparam", "set", "/use_sim_time", "true"], env=env, capture_output=True
        ).returncode:
            assert time.time() < end and core.poll() is None, "roscore did not start"
            time.sleep(0.5)
        node_log = open(tmp_path / "node.log", "w")
        node = subprocess.Popen(
            [SYSTEM_PYTHON, str(REPO / "train" / "ros_node.py"), f"_policy:={bag_rollout['npz']}"],
            env=env,
            stdout=node_log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        procs.append(node)
        out = tmp_path / "out.json"
        harness = subprocess.run(
            [SYSTEM_PYTHON, str(REPO / "tests" / "ros_harness.py"), str(inputs), str(out)],
            env=env,
            capture_output=True,
            text=True,
            timeout=240,
        )
        node_text = (tmp_path / "node.log").read_text()
        assert harness.returncode == 0, harness.stderr[-2000:] + node_text[-2000:]
        got = json.loads(out.read_text())
    finally:
        for p in reversed(procs):
            _stop(p)
    assert got["no_goal"] == [[0.0, 0.0]]
    assert got["stale"] == [[0.0, 0.0]] and got["at_goal"] == [[0.0, 0.0]]
    drive = np.asarray(got["drive"])
    assert drive.shape == (n, 2)
    np.testing.assert_allclose(drive, _expected(bag_rollout["npz"], data), atol=1e-5, rtol=0)
    # And the rollout's own (JAX) commands at the same steps.
    np.testing.assert_allclose(drive, bag_rollout["result"].commands[:n, 0, 0], atol=2e-5)
    assert "(jax imported: False)" in node_text  # numpy and rospy only


def _tiny_core(**kw) -> tuple[ControlCore, ScanGeometry]:
    import tempfile

    from test_drive_bag import _tiny_npz

    from mjnav.export import NumpyPolicy

    path = Path(tempfile.mkdtemp()) / "p.npz"
    core = ControlCore(NumpyPolicy.load(_tiny_npz(path)), **kw)
    geo = ScanGeometry(-np.pi / 2, np.pi / 180, 0.05, 30.0, 181)
    return core, geo


def test_core_stop_rules_without_ros():
    core, geo = _tiny_core(max_age=0.5, goal_tolerance=0.3, v_max=0.2)
    scan = np.full(181, 2.0, np.float32)
    assert core.tick(1.0)[2] == "no goal"
    core.set_goal((3.0, 0.0))
    assert core.tick(1.0)[2] == "no scan"
    core.set_scan(1.0, scan, geo)
    assert core.tick(1.0)[2] == "no odometry"
    core.set_odom(1.0, (0.0, 0.0, 0.0), (0.0, 0.0))
    v, w, reason = core.tick(1.25)
    assert reason == "drive" and 0.0 <= v <= 0.2 and abs(w) <= core.w_max
    assert core.tick(1.6)[2] == "stale scan"  # 0.6 s > 0.5 s
    core.set_scan(1.6, scan, geo)
    assert core.tick(1.6)[2] == "stale odometry"
    core.set_odom(1.6, (2.8, 0.0, 0.0), (0.1, 0.0))
    assert core.tick(1.7) == (0.0, 0.0, "at goal")
    core.set_odom(1.7, (2.0, 0.0, 0.0), (0.1, 0.0))  # drifted away: still stopped until a new goal
    assert core.tick(1.8)[2] == "at goal"
    core.set_goal((5.0, 0.0))
    assert core.tick(1.8)[2] == "drive"
