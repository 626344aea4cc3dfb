"""``mjnav drive-bag`` (issue 29 §2): the scan mapping by hand, ROS 1 and ROS 2 bags, the round trip
through a bag of ``eval --bag``, and one-line errors for bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")

from mjnav.cli import main  # noqa: E402
from mjnav.scan_mapping import ScanGeometry, map_scan, scan_indices  # noqa: E402

POLICY_ANGLES = np.linspace(-math.radians(135), math.radians(135), 64)  # the 64-beam policy's


def _nearest_by_hand(angles: np.ndarray, theta: float, full: bool) -> int | None:
    """The scanner beam nearest to ``theta`` by searching all of them (None: outside the field)."""
    diff = np.abs(np.remainder(angles - theta + math.pi, 2 * math.pi) - math.pi)
    k = int(np.argmin(diff))
    inc = abs(angles[1] - angles[0])
    if not full and diff[k] > inc / 2 + 1e-9:
        return None
    return k


@pytest.mark.parametrize(
    "fov_deg, beams, full", [(180.0, 181, False), (360.0, 720, True), (270.0, 1081, False)]
)
def test_scanner_variants_map_by_angle(fov_deg: float, beams: int, full: bool):
    if full:
        angles = -math.pi + np.arange(beams) * (2 * math.pi / beams)
    else:
        angles = np.linspace(-math.radians(fov_deg / 2), math.radians(fov_deg / 2), beams)
    ranges = (1.0 + 0.01 * np.arange(beams)).astype(np.float32)
    geo = ScanGeometry(float(angles[0]), float(angles[1] - angles[0]), 0.05, 30.0, beams)
    got = map_scan(ranges, geo, POLICY_ANGLES, 0.06, 20.0)
    want = []
    for theta in POLICY_ANGLES:
        k = _nearest_by_hand(angles, theta, full)
        want.append(20.0 if k is None else ranges[k])
    np.testing.assert_array_equal(got, np.asarray(want, np.float32))
    if fov_deg == 180.0:  # the 270 deg policy sees 45 deg on each side that the scanner does not
        outside = np.abs(POLICY_ANGLES) > math.radians(90.5)
        assert (got[outside] == 20.0).all() and (got[~outside] < 20.0).all()
    # Read from the left (a negative increment), the same beams map to the same angles.
    rev = ScanGeometry(float(angles[-1]), -float(angles[1] - angles[0]), 0.05, 30.0, beams)
    np.testing.assert_array_equal(map_scan(ranges[::-1], rev, POLICY_ANGLES, 0.06, 20.0), got)


def test_invalid_readings_read_as_no_return():
    # A 270 deg scanner with the policy's own 64 beams: each beam maps onto itself.
    inc = float(POLICY_ANGLES[1] - POLICY_ANGLES[0])
    geo = ScanGeometry(float(POLICY_ANGLES[0]), inc, 0.1, 25.0, 64)
    ranges = np.full(64, 3.0, np.float32)
    ranges[:6] = [np.nan, np.inf, -np.inf, 30.0, 0.05, 0.08]  # all six invalid for this scan
    ranges[6:9] = [0.1, 25.0, 21.0]  # valid (inside the scan's range); 25 and 21 clip to 20
    got = map_scan(ranges, geo, POLICY_ANGLES, 0.06, 20.0)
    # NaN, +inf, -inf, above range_max (30 > 25) and below range_min (0.05, 0.08 < 0.1): no return.
    np.testing.assert_array_equal(got[:6], np.full(6, 20.0, np.float32))
    np.testing.assert_allclose(got[6:9], [0.1, 20.0, 20.0], rtol=1e-6)
    assert (got[9:] == 3.0).all()
    assert (scan_indices(geo, POLICY_ANGLES) == np.arange(64)).all()


# --------------------------------------------------------------------------------------------------
# Small bags written here with rosbags (ROS 1 and ROS 2) and a small numpy policy (no JAX)


def _tiny_npz(path: Path, beams: int = 64) -> Path:
    """A random policy in the export format (the paper's layer chain, small widths)."""
    from mjnav.export import FORMAT_NAME, LAYOUT_VERSION

    rng = np.random.default_rng(0)
    F = 4
    D = F * (beams + 5)

    def w(*shape):
        return rng.normal(0, 0.3, shape).astype(np.float32)

    l1 = (beams - 5) // 3 + 1
    l2 = (l1 - 3) // 2 + 1
    arrays = {
        "format": np.asarray(FORMAT_NAME),
        "layout_version": np.asarray(LAYOUT_VERSION, np.int64),
        "num_beams": np.asarray(beams, np.int64),
        "frames": np.asarray(F, np.int64),
        "fov_deg": np.asarray(270.0),
        "range_min": np.asarray(0.06),
        "range_max": np.asarray(20.0),
        "v_max": np.asarray(0.6),
        "w_max": np.asarray(1.5),
        "obs_mean": np.zeros(D, np.float32),
        "obs_std": np.ones(D, np.float32),
        "conv1/kernel": w(5, F, 4),
        "conv1/bias": w(4),
        "conv1/stride": np.asarray(3, np.int64),
        "conv2/kernel": w(3, 4, 4),
        "conv2/bias": w(4),
        "conv2/stride": np.asarray(2, np.int64),
        "lidar_dense/kernel": w(l2 * 4, 8),
        "lidar_dense/bias": w(8),
        "goal_dir_dense/kernel": w(2 * F, 8),
        "goal_dir_dense/bias": w(8),
        "goal_dist_dense/kernel": w(F, 8),
        "goal_dist_dense/bias": w(8),
        "vel_dense/kernel": w(2 * F, 8),
        "vel_dense/bias": w(8),
        "merge_dense/kernel": w(32, 8),
        "merge_dense/bias": w(8),
        "mean/kernel": w(8, 2),
        "mean/bias": w(2),
    }
    np.savez(path, **arrays)
    return path


def _write_bag(path: Path, ros1: bool, n: int = 9, scan_type: str = "sensor_msgs/msg/LaserScan"):
    """A robot driving along x at 0.2 m/s, scans (180 deg, 181 beams) at 10 Hz and odometry at 20 Hz
    with a zero twist (velocity to differentiate), and a recorded cmd_vel."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types

    def header(ns: int, frame: str):
        stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        if ros1:
            return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def vec(x=0.0, z=0.0):
        return T["geometry_msgs/msg/Vector3"](x=x, y=0.0, z=z)

    def ser(msg, typ):
        return ts.serialize_ros1(msg, typ) if ros1 else ts.serialize_cdr(msg, typ)

    if ros1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    with writer as w:
        kw = {"typestore": ts}
        c_scan = w.add_connection("/scan", scan_type, **kw)
        c_odom = w.add_connection("/odom", "nav_msgs/msg/Odometry", **kw)
        c_cmd = w.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", **kw)
        base = 10**9
        for k in range(2 * n):
            ns = base + k * 50_000_000
            x = 0.01 * k
            pose = T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=x, y=0.0, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            )
            cov = np.zeros(36)
            odom = T["nav_msgs/msg/Odometry"](
                header=header(ns, "odom"),
                child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=vec(), angular=vec()), covariance=cov
                ),
            )
            w.write(c_odom, ns, ser(odom, "nav_msgs/msg/Odometry"))
            if k % 2 == 0 and scan_type == "sensor_msgs/msg/LaserScan":
                scan = T["sensor_msgs/msg/LaserScan"](
                    header=header(ns, "laser"),
                    angle_min=-math.pi / 2,
                    angle_max=math.pi / 2,
                    angle_increment=math.pi / 180,
                    time_increment=0.0,
                    scan_time=0.1,
                    range_min=0.05,
                    range_max=30.0,
                    ranges=np.full(181, 2.0 + 0.1 * k, np.float32),
                    intensities=np.zeros(0, np.float32),
                )
                w.write(c_scan, ns, ser(scan, "sensor_msgs/msg/LaserScan"))
                tw = T["geometry_msgs/msg/Twist"](linear=vec(0.2), angular=vec(z=0.1))
                w.write(c_cmd, ns, ser(tw, "geometry_msgs/msg/Twist"))
    return path


@pytest.mark.parametrize("ros1", [True, False])
def test_ros1_and_ros2_bags_at_the_control_period(tmp_path: Path, ros1: bool, capsys):
    bag = _write_bag(tmp_path / ("in.bag" if ros1 else "in.mcap"), ros1)
    npz = _tiny_npz(tmp_path / "p.npz")
    out = tmp_path / "cmds.csv"
    argv = ["drive-bag", str(bag), "--policy", str(npz), "--goal", "3", "1", "-o", str(out)]
    assert main([*argv, "--plot", str(tmp_path / "c.png")]) == 0
    text = capsys.readouterr().out
    # Scans at 10 Hz over 0.8 s: control steps at 0, 0.25, 0.5 and 0.75 s (latest scan by time).
    assert "4 control steps of 0.25 s" in text
    assert "velocity differentiated from poses in 4 of 4 steps" in text
    import csv

    rows = list(csv.DictReader(out.open()))
    assert [float(r["t_s"]) for r in rows] == [0.0, 0.25, 0.5, 0.75]
    # The scan at or before each step: k = 0, 4, 10, 14 (of the 20 Hz odometry) -> 2.0 + 0.1 k.
    assert [float(r["closest_m"]) for r in rows] == pytest.approx([2.0, 2.4, 3.0, 3.4])
    assert all(float(r["recorded_v"]) == pytest.approx(0.2) for r in rows)
    assert (tmp_path / "c.png").stat().st_size > 1000
    # Same answer from the library: the velocity after the first step is 0.01 m / 0.05 s ... per
    # control step 0.05 m / 0.25 s = 0.2 m/s forward.
    from mjnav.export import NumpyPolicy
    from mjnav.interop.drive_bag import drive, read_bag

    res = drive(read_bag(bag, "/scan", "/odom", None), NumpyPolicy.load(npz), (3.0, 1.0), 0.25)
    assert res["columns"]["v"] == pytest.approx([float(r["v"]) for r in rows], abs=1e-4)
    assert all(math.isnan(v) for v in res["columns"]["recorded_v"])


def _err(capsys, argv: list[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err


def test_bad_input_is_one_line_each(tmp_path: Path, capsys):
    npz = str(_tiny_npz(tmp_path / "p.npz"))
    bag = str(_write_bag(tmp_path / "in.mcap", ros1=False, n=2))
    base = ["drive-bag", bag, "--policy", npz, "--goal", "1", "2"]
    err = _err(capsys, [*base, "--scan-topic", "/laser"])
    assert "no topic /laser" in err and "/scan" in err
    err = _err(capsys, [*base, "--scan-topic", "/odom"])
    assert "topic /odom is nav_msgs/msg/Odometry, expected sensor_msgs/msg/LaserScan" in err
    err = _err(capsys, ["drive-bag", bag, "--policy", npz, "--goal", "1", "x"])
    assert "--goal expects two numbers" in err
    err = _err(capsys, ["drive-bag", bag, "--policy", npz, "--goal", "1", "2", "3"])
    assert "--goal expects two numbers" in err
    junk = tmp_path / "junk.bag"
    junk.write_text("not a bag at all\n")
    err = _err(capsys, ["drive-bag", str(junk), "--policy", npz, "--goal", "1", "2"])
    assert "not a ROS 1 or ROS 2 bag" in err
    junk2 = tmp_path / "junk.mcap"
    junk2.write_bytes(b"\x00" * 64)
    err = _err(capsys, ["drive-bag", str(junk2), "--policy", npz, "--goal", "1", "2"])
    assert "not a ROS 1 or ROS 2 bag" in err
    err = _err(capsys, [*base, "-o", str(tmp_path / "c.txt")])
    assert ".json or .csv" in err


def test_a_rollout_bag_replays_to_the_rollouts_actions(bag_rollout, tmp_path: Path, capsys):
    # The bag of a rollout (noise off) through the same policy, exported to numpy: the actions of
    # the rollout, step for step, until the robot's first episode ends (the env restarts it then).
    res, npz, bag = bag_rollout["result"], bag_rollout["npz"], bag_rollout["bag"]
    outcome = res.trace["outcome"][1:, 0, 0]
    n = int(np.argmax(outcome > 0)) + 1 if (outcome > 0).any() else len(outcome)
    goal = [str(float(g)) for g in res.trace["goal"][0, 0, 0]]
    out = tmp_path / "cmds.json"
    ns = "/world_0/robot_0"
    argv = ["drive-bag", str(bag), "--policy", str(npz), "--goal", *goal, "-o", str(out)]
    argv += [
        "--scan-topic",
        f"{ns}/scan",
        "--odom-topic",
        f"{ns}/odom",
        "--cmd-topic",
        f"{ns}/cmd_vel",
    ]
    assert main(argv) == 0
    steps = json.loads(out.read_text())["steps"]
    assert len(steps) == len(outcome)
    got = np.array([[s["action_v"], s["action_omega"]] for s in steps])[:n]
    np.testing.assert_allclose(got, res.actions[:n, 0, 0], atol=1e-5, rtol=0)
    rec = np.array([[s["recorded_v"], s["recorded_omega"]] for s in steps])[:n]
    np.testing.assert_allclose(rec, res.commands[:n, 0, 0], atol=1e-6)
    cmd = np.array([[s["v"], s["omega"]] for s in steps])[:n]
    np.testing.assert_allclose(cmd, res.commands[:n, 0, 0], atol=2e-5)
    # Every robot of every world, through the library.
    from mjnav.export import NumpyPolicy
    from mjnav.interop.drive_bag import drive, read_bag

    policy, compared = NumpyPolicy.load(npz), 0
    for k in range(res.num_worlds):
        for i in range(res.num_agents):
            ended = res.trace["outcome"][1:, k, i] > 0
            n = int(np.argmax(ended)) + 1 if ended.any() else len(ended)
            ns = f"/world_{k}/robot_{i}"
            data = read_bag(bag, f"{ns}/scan", f"{ns}/odom", None)
            out = drive(data, policy, tuple(res.trace["goal"][0, k, i].tolist()), 0.25)["columns"]
            got = np.stack([out["action_v"], out["action_omega"]], -1)[:n]
            np.testing.assert_allclose(got, res.actions[:n, k, i], atol=1e-5, rtol=0)
            compared += n
    assert compared >= 12, compared  # most of the 4 x 12 steps ran before an episode ended
