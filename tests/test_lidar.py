"""The fast caster equals MuJoCo's C rangefinder on the exported model (< 1e-4 m)."""

from __future__ import annotations

import jax
import mujoco
import numpy as np
import pytest

from mjnav.sim.env import make_env
from mjnav.sim.lidar import cast_numpy
from mjnav.sim.robot import KOBUKI_RADIUS, LidarSpec
from mjnav.sim.scene import SceneIndex, build_spec, set_poses
from mjnav.worlds import get_world

TOL = 1e-4


def random_free_poses(world, n, rng, min_sep=2 * KOBUKI_RADIUS + 0.01):
    """Random non-overlapping robot poses clear of the obstacles."""
    out = []
    while len(out) < n:
        p = np.array(
            [rng.uniform(0, world.width), rng.uniform(0, world.height), rng.uniform(-4, 4)]
        )
        if world.clearance(p[None, :2])[0] <= KOBUKI_RADIUS + 0.01:
            continue
        if any(np.hypot(*(p[:2] - q[:2])) < min_sep for q in out):
            continue
        out.append(p)
    return np.array(out)


@pytest.mark.parametrize(
    "world_name, agents, lidar",
    [
        ("tube", 2, LidarSpec(noise=0.0)),  # full UST-20LX: 1081 beams, 20 m
        ("roblab", 6, LidarSpec(num_beams=361, noise=0.0)),  # small obstacles, pillars
        ("four_rooms", 5, LidarSpec(num_beams=181, range_max=4.0, noise=0.0)),  # cutoff active
        ("small", 3, LidarSpec(num_beams=360, fov_deg=360.0, range_max=3.0, noise=0.0)),
    ],
)
def test_caster_matches_c_rangefinder(world_name, agents, lidar, small_world):
    world = small_world if world_name == "small" else get_world(world_name)
    model = build_spec(world, agents, lidar=lidar, lidar_sensors=True).compile()
    data = mujoco.MjData(model)
    index = SceneIndex.from_model(model, agents, lidar.num_beams)
    rng = np.random.default_rng(0)
    cutoff_seen = False
    for _ in range(5):
        poses = random_free_poses(world, agents, rng)
        set_poses(model, data, index, poses)
        c_ranges = data.sensordata[index.sensor_adr]
        ours = cast_numpy(
            poses,
            lidar.beam_angles(),
            world.box_array(),
            world.circle_array(),
            KOBUKI_RADIUS,
            lidar.range_max,
        )
        assert ours.shape == (agents, lidar.num_beams)
        np.testing.assert_allclose(ours, c_ranges, atol=TOL, rtol=0)
        cutoff_seen |= bool((c_ranges == lidar.range_max).any())
    if lidar.range_max < 5:
        assert cutoff_seen  # the cutoff case was exercised


def test_no_hit_is_minus_one():
    # A world without boundary walls: beams pointing away from the only box return -1, as in C.
    from mjnav.worlds.schema import world_from_dict

    world = world_from_dict(
        {
            "name": "open",
            "arena": {"width": 10, "height": 10, "boundary": False},
            "obstacles": [{"type": "box", "center": [8, 5], "size": [0.5, 2]}],
            "nodes": [[2, 5], [5, 5], [2, 8]],
            "agents": [1],
        }
    )
    lidar = LidarSpec(num_beams=73, fov_deg=360.0, noise=0.0)
    model = build_spec(world, 1, lidar=lidar, lidar_sensors=True).compile()
    data = mujoco.MjData(model)
    index = SceneIndex.from_model(model, 1, lidar.num_beams)
    poses = np.array([[2.0, 5.0, 0.3]])
    set_poses(model, data, index, poses)
    c_ranges = data.sensordata[index.sensor_adr]
    ours = cast_numpy(
        poses,
        lidar.beam_angles(),
        world.box_array(),
        world.circle_array(),
        KOBUKI_RADIUS,
        lidar.range_max,
    )
    assert (c_ranges == -1).any() and (c_ranges > 0).any()
    np.testing.assert_allclose(ours, c_ranges, atol=TOL, rtol=0)


def test_mjx_rangefinder_backend_matches_caster(small_world):
    """The env's two lidar backends agree (MJX's sensor vs the fused caster)."""
    kw = dict(lidar__num_beams=24, lidar__noise=0.0, lidar__range_max=4.0)
    fast = make_env(small_world, 3, lidar__backend="caster", **kw)
    slow = make_env(small_world, 3, lidar__backend="mjx", **kw)
    s_fast = jax.jit(fast.reset)(jax.random.PRNGKey(0))
    s_slow = jax.jit(slow.reset)(jax.random.PRNGKey(0))
    poses = fast.poses(s_fast.pipeline_state)
    np.testing.assert_allclose(poses, slow.poses(s_slow.pipeline_state))
    raw_fast = fast.scan(s_fast.pipeline_state, poses)
    raw_slow = jax.jit(slow.scan)(s_slow.pipeline_state, poses)
    np.testing.assert_allclose(raw_fast, raw_slow, atol=TOL)
    np.testing.assert_allclose(s_fast.obs, s_slow.obs, atol=TOL)
