"""Rollouts as ROS 2 bags (issue 29 §1): read back with rosbags and with the independent mcap reader.

The rollout (``bag_rollout`` in conftest.py) is one compiled chunk shared with test_drive_bag.py.
"""

from __future__ import annotations

import math
from collections import Counter

import jax
import numpy as np
import pytest
from conftest import BAG_STEPS, BAG_WORLDS

pytest.importorskip("rosbags")

from mjnav.cli import main  # noqa: E402
from mjnav.eval.policies import last_frame  # noqa: E402
from mjnav.worlds.grid import occupancy_grid  # noqa: E402


def _read_rosbags(path):
    """``{topic: [(stamp_ns, message), ...]}`` and ``{topic: msgtype}`` through rosbags."""
    from rosbags.highlevel import AnyReader

    out: dict[str, list] = {}
    with AnyReader([path]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, reader.deserialize(raw, conn.msgtype)))
    return out, types


@pytest.fixture(scope="module")
def bag(bag_rollout):
    msgs, types = _read_rosbags(bag_rollout["bag"])
    return bag_rollout, msgs, types


def test_topics_types_and_counts(bag):
    ro, msgs, types = bag
    A = ro["env"].num_agents
    per_type = Counter()
    for topic, items in msgs.items():
        per_type[topic.rsplit("/", 1)[-1]] += len(items)
    for name in ("scan", "odom", "cmd_vel", "goal"):
        assert per_type[name] == BAG_STEPS * BAG_WORLDS * A, name
    assert types["/world_1/robot_0/scan"] == "sensor_msgs/msg/LaserScan"
    assert types["/world_0/robot_1/odom"] == "nav_msgs/msg/Odometry"
    assert types["/world_0/robot_0/cmd_vel"] == "geometry_msgs/msg/Twist"
    assert types["/world_0/robot_0/goal"] == "geometry_msgs/msg/PoseStamped"
    assert len(msgs["/map"]) == 1 and len(msgs["/tf"]) == BAG_STEPS
    # Stamps are simulation time: step t at t * ctrl_dt.
    stamps = [s for s, _ in msgs["/world_0/robot_0/scan"]]
    assert stamps == [int(t * 0.25e9) for t in range(BAG_STEPS)]
    tf = msgs["/tf"][0][1].transforms
    chain = {(t.header.frame_id, t.child_frame_id) for t in tf}
    assert ("map", "world_0/robot_0/odom") in chain
    assert ("world_0/robot_0/odom", "world_0/robot_0/base_link") in chain
    assert ("world_0/robot_0/base_link", "world_0/robot_0/laser") in chain
    # Every ended episode is one event.
    events = sum(len(v) for k, v in msgs.items() if k.endswith("/events"))
    assert events == ro["result"].episodes


def test_scan_is_the_envs_lidar_and_odometry_the_simulated_pose(bag):
    ro, msgs, _ = bag
    env, result = ro["env"], ro["result"]
    # The reset evaluate_episodes ran, redone here: the first scan and pose come from the env itself.
    k_reset, _ = jax.random.split(jax.random.PRNGKey(1))
    state = jax.vmap(env.reset)(jax.random.split(k_reset, BAG_WORLDS))
    lidar0 = np.asarray(jax.vmap(lambda o: last_frame(env, o)[0])(state.obs))
    pose0 = np.asarray(jax.vmap(env.poses)(state.pipeline_state))
    for k in range(BAG_WORLDS):
        for i in range(env.num_agents):
            scans = msgs[f"/world_{k}/robot_{i}/scan"]
            s = scans[0][1]
            assert len(s.ranges) == env.lidar.num_beams and s.ranges.dtype == np.float32
            np.testing.assert_array_equal(s.ranges, lidar0[k, i].astype(np.float32))
            assert s.angle_min == pytest.approx(-math.radians(135)) and s.range_max == 20.0
            assert s.angle_increment == pytest.approx(math.radians(270) / (env.lidar.num_beams - 1))
            for t, (_, sc) in enumerate(scans):
                np.testing.assert_array_equal(sc.ranges, result.trace["lidar"][t, k, i])
            odoms = msgs[f"/world_{k}/robot_{i}/odom"]
            p = odoms[0][1].pose.pose
            assert (p.position.x, p.position.y) == (float(pose0[k, i, 0]), float(pose0[k, i, 1]))
            yaw = 2 * math.atan2(p.orientation.z, p.orientation.w)
            assert math.remainder(yaw - float(pose0[k, i, 2]), 2 * math.pi) == pytest.approx(
                0.0, abs=1e-6
            )
            for t, (_, od) in enumerate(odoms):
                pp = od.pose.pose.position
                np.testing.assert_allclose(
                    [pp.x, pp.y], result.trace["pose"][t, k, i, :2], rtol=0, atol=0
                )
                cmd = msgs[f"/world_{k}/robot_{i}/cmd_vel"][t][1]
                assert (cmd.linear.x, cmd.angular.z) == tuple(
                    float(c) for c in result.commands[t, k, i]
                )


def test_map_cells_match_the_world_grid(bag):
    ro, msgs, _ = bag
    grid, origin, res = occupancy_grid(ro["env"].world, resolution=0.05)
    m = msgs["/map"][0][1]
    assert (m.info.width, m.info.height) == (grid.shape[1], grid.shape[0])
    assert m.info.resolution == pytest.approx(res) and m.header.frame_id == "map"
    cells = np.asarray(m.data).reshape(m.info.height, m.info.width)
    np.testing.assert_array_equal(cells == 100, grid)
    assert set(np.unique(cells)) <= {0, 100}


def test_independent_mcap_reader(bag):
    mcap_reader = pytest.importorskip("mcap.reader")
    from mcap_ros2.decoder import DecoderFactory

    ro, msgs, _ = bag
    counts: Counter = Counter()
    first_scan = None
    with open(ro["bag"], "rb") as f:
        reader = mcap_reader.make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages():
            counts[channel.topic] += 1
            if channel.topic == "/world_1/robot_1/scan" and first_scan is None:
                first_scan = decoded
    assert counts == Counter({k: len(v) for k, v in msgs.items()})
    ref = msgs["/world_1/robot_1/scan"][0][1]
    np.testing.assert_array_equal(np.asarray(first_scan.ranges, np.float32), ref.ranges)
    assert first_scan.header.frame_id == "world_1/robot_1/laser"


def test_bag_suffix_is_checked_before_any_rollout(capsys, tmp_path):
    argv = ["eval", "--policy", "scripted", "--world", "tube", "--bag", str(tmp_path / "x.bag")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--bag" in err and ".mcap" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_bag_without_rosbags_is_one_line_before_any_rollout(capsys, tmp_path, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "rosbags" else real(name, *a)
    )
    argv = ["eval", "--policy", "scripted", "--world", "tube", "--bag", str(tmp_path / "x.mcap")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--bag needs the rosbags package" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.mcap").exists()
