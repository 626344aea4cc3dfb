"""Domain randomization: draws in range and per world, latency, sensor timing, bad ranges."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjnav.errors import ConfigError
from mjnav.sim import randomize
from mjnav.sim.env import default_config, make_env
from mjnav.worlds.schema import world_from_dict

ROOM = {
    "name": "room4",
    "arena": {"width": 6, "height": 6},
    "obstacles": [{"type": "circle", "center": [3.0, 3.0], "radius": 0.3}],
    "nodes": [[1.0, 1.0], [5.0, 5.0], [1.0, 5.0], [5.0, 1.0]],
    "agents": [2],
}


def env_with(**kw):
    kw.setdefault("lidar__num_beams", 16)
    return make_env(world_from_dict(ROOM), 2, **kw)


def test_draws_stay_in_range_and_differ_per_world():
    cfg = default_config()
    cfg.randomize.enabled = True
    draws = jax.vmap(lambda k: randomize.sample(k, cfg))(
        jax.random.split(jax.random.PRNGKey(0), 64)
    )
    for key in randomize.RANGES:
        lo, hi = cfg.randomize[key]
        x = np.asarray(draws[key])
        assert (x >= lo).all() and (x <= hi).all(), key
        assert len(np.unique(x)) > 1, key  # per world, not one value for all
    lat = np.asarray(draws["latency_steps"])
    assert set(np.unique(lat)) == {0, 1}
    off = randomize.sample(jax.random.PRNGKey(0), default_config())
    assert float(off["mass_scale"]) == 1.0 and int(off["latency_steps"]) == 0


def _velocities(env, commands, key=0):
    state = jax.jit(env.reset)(jax.random.PRNGKey(key))
    step = jax.jit(env.step)
    out = []
    for v, w in commands:
        state = step(state, env.command_to_action(jnp.full(2, v), jnp.full(2, w)))
        p = env.poses(state.pipeline_state)
        out.append(np.asarray(env.velocities(state.pipeline_state, p[:, 2])))
    return np.stack(out)


def test_latency_shifts_actions_by_the_configured_steps():
    latency = 2
    fixed = {
        f"randomize__{k}": (v, v)
        for k, v in randomize.nominal(default_config()).items()
        if k not in ("latency_steps", "wheel_friction", "motor_lag")
    }
    env0 = env_with()
    envl = env_with(randomize__enabled=True, randomize__latency_steps=(latency, latency), **fixed)
    cmds = [(0.5, 0.0), (0.5, 1.0), (0.2, -0.5), (0.0, 0.0), (0.4, 0.3), (0.1, 0.1)]
    v0 = _velocities(env0, cmds + [(0.0, 0.0)] * latency)
    vl = _velocities(envl, cmds + [(0.0, 0.0)] * latency)
    np.testing.assert_allclose(vl[:latency], 0.0, atol=1e-5)  # nothing executed yet
    np.testing.assert_allclose(vl[latency:], v0[: len(cmds)], atol=1e-4)


def test_sweep_and_scan_age_cast_from_earlier_poses():
    env0 = env_with(lidar__noise=0.0)
    env1 = env_with(lidar__noise=0.0, lidar__sweep_time=0.025, lidar__scan_age=0.0125)
    state = jax.jit(env0.reset)(jax.random.PRNGKey(2))
    poses = env0.poses(state.pipeline_state)
    still = env1.scan(state.pipeline_state, poses, jnp.zeros((2, 2)))
    np.testing.assert_allclose(still, env0.scan(state.pipeline_state, poses), atol=1e-6)
    moving = env1.scan(state.pipeline_state, poses, jnp.array([[0.6, 1.5], [0.6, 1.5]]))
    diff = np.abs(np.asarray(moving - still))
    # Up to 37.5 ms of motion at 0.6 m/s and 1.5 rad/s: centimetres, and every beam is affected
    # unequally (the first beam is oldest).
    assert 1e-4 < diff.max() < 0.5


@pytest.mark.parametrize(
    "override,match",
    [
        ({"randomize__mass_scale": (1.2, 0.8)}, "min 1.2 > max 0.8"),
        ({"randomize__latency_steps": (0, 5)}, "longer than the observation history"),
        ({"randomize__beam_dropout": (0.0, 1.5)}, "at most 1"),
        ({"randomize__lidar_noise": (-0.1, 0.0)}, "negative"),
        ({"randomize__latency_steps": "x"}, "invalid value"),
        ({"lidar__sweep_time": -1.0}, "must not be negative"),
    ],
)
def test_bad_ranges_are_named(override, match):
    with pytest.raises(ConfigError, match=match):
        env_with(**override)
