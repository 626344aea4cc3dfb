"""The wheeled Kobuki: command tracking, MJX against MuJoCo C, the C engine path, bad config."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjnav.env import make_env
from mjnav.errors import ConfigError
from mjnav.world import world_from_dict

OPEN = {
    "name": "open",
    "arena": {"width": 8, "height": 8},
    "obstacles": [],
    "nodes": [[2.0, 2.0], [6.0, 6.0], [2.0, 6.0], [6.0, 2.0]],
    "agents": [2],
}


def wheeled(**kw):
    kw.setdefault("lidar__num_beams", 8)
    kw.setdefault("max_steps", 1000)
    kw.setdefault("goal_tolerance", 0.01)  # keep the agents driving
    return make_env(world_from_dict(OPEN), 2, dynamics="wheeled", **kw)


@pytest.fixture(scope="module")
def env():
    return wheeled()


def run(env, commands, key=0):
    """Drive every agent with ``commands [T, 2]`` (v, omega); poses [T, A, 3] and velocities."""
    state = jax.jit(env.reset)(jax.random.PRNGKey(key))
    step = jax.jit(env.step)
    A = env.num_agents
    poses, vels = [], []
    for v, w in commands:
        action = env.command_to_action(jnp.full(A, v), jnp.full(A, w))
        state = step(state, action)
        p = env.poses(state.pipeline_state)
        poses.append(np.asarray(p))
        vels.append(np.asarray(env.velocities(state.pipeline_state, p[:, 2])))
    return np.stack(poses), np.stack(vels), state


# Steady-state tracking tolerance: 2 % of the command plus 0.01 (m/s or rad/s).
@pytest.mark.parametrize("v,w", [(0.3, 0.0), (0.5, 1.0), (0.2, -1.5), (0.0, 0.8)])
def test_steady_state_tracks_the_command(env, v, w):
    _, vel, _ = run(env, [(v, w)] * 8)
    measured = vel[-2:].mean(0)  # [A, 2] after 1.5 s
    np.testing.assert_allclose(measured[:, 0], v, atol=0.01 + 0.02 * abs(v))
    np.testing.assert_allclose(measured[:, 1], w, atol=0.01 + 0.02 * abs(w))


def test_wheel_speed_limit_caps_the_turn_rate(env):
    # pi rad/s asked of a robot already at 0.6 m/s: one wheel would need 25 rad/s > 20 rad/s.
    cmd = env.wheel_speeds(jnp.array([[0.6, 3.0]]))
    assert float(jnp.abs(cmd).max()) == pytest.approx(env.config.wheeled.max_wheel_speed)


@pytest.mark.slow
def test_mjx_and_mujoco_c_agree_over_100_steps():
    """The same controls in MJX (float32) and MuJoCo C (float64 mj_step): 100 steps, 25 s."""
    rng = np.random.default_rng(0)
    cmds = [(rng.uniform(0, 0.6), rng.uniform(-1.5, 1.5)) for _ in range(10) for _ in range(10)]
    p_mjx, _, _ = run(wheeled(), cmds)
    p_c, _, _ = run(wheeled(physics__engine="c"), cmds)
    # Tolerance: 2 cm and 0.02 rad after 25 s of driving (float32 vs float64 contact dynamics).
    dxy = np.linalg.norm(p_mjx[..., :2] - p_c[..., :2], axis=-1)
    dyaw = np.abs(np.angle(np.exp(1j * (p_mjx[..., 2] - p_c[..., 2]))))
    assert dxy.max() < 0.02 and dyaw.max() < 0.02, (dxy.max(), dyaw.max())
    travelled = np.linalg.norm(np.diff(p_c[..., :2], axis=0), axis=-1).sum(0)
    assert (travelled > 3.0).all()  # they did drive


def test_bad_wheeled_config_is_named():
    with pytest.raises(ConfigError, match="dynamics"):
        make_env(world_from_dict(OPEN), 2, dynamics="hover")
    with pytest.raises(ConfigError, match="wheeled.max_torque"):
        wheeled(wheeled__max_torque=-1.0)
    with pytest.raises(ConfigError, match="hull_contacts"):
        wheeled(wheeled__hull_contacts="some")
    with pytest.raises(ConfigError, match="physics.engine"):
        wheeled(physics__engine="gpu")
