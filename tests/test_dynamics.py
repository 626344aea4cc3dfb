"""The wheeled Kobuki: command tracking, MJX against MuJoCo C, the C engine path, bad config."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import OPEN_WORLD as OPEN
from conftest import wheeled_env as wheeled

from mjnav.errors import ConfigError
from mjnav.sim.env import make_env
from mjnav.worlds.schema import world_from_dict


@pytest.fixture(scope="module")
def env(open_wheeled_env):
    return open_wheeled_env


_JIT: dict[int, tuple] = {}  # one compilation per env object across the tests


def run(env, commands, key=0):
    """Drive the agents with ``commands [T, 2]`` (all agents) or ``[T, A, 2]`` (v, omega each);
    returns poses [T, A, 3], velocities [T, A, 2] and the final state."""
    if id(env) not in _JIT:

        def readout(state):
            p = env.poses(state.pipeline_state)
            return p, env.velocities(state.pipeline_state, p[:, 2])

        # Jitted, the per-step helpers too (op by op, each step would dispatch dozens of them).
        _JIT[id(env)] = (
            env,
            jax.jit(env.reset),
            jax.jit(env.step),
            jax.jit(env.command_to_action),
            jax.jit(readout),
        )
    _, reset, step, to_action, readout = _JIT[id(env)]
    state = reset(jax.random.PRNGKey(key))
    A = env.num_agents
    cmds = np.broadcast_to(
        np.asarray(commands, np.float32).reshape(len(commands), -1, 2), (len(commands), A, 2)
    )
    poses, vels = [], []
    for c in cmds:
        state = step(state, to_action(jnp.asarray(c[:, 0]), jnp.asarray(c[:, 1])))
        p, v = readout(state)
        poses.append(np.asarray(p))
        vels.append(np.asarray(v))
    return np.stack(poses), np.stack(vels), state


# Steady-state tracking tolerance: 2 % of the command plus 0.01 (m/s or rad/s).
@pytest.mark.parametrize("pair", [((0.3, 0.0), (0.5, 1.0)), ((0.2, -1.5), (0.0, 0.8))])
def test_steady_state_tracks_the_command(env, pair):
    cmd = np.asarray(pair)  # one command per agent
    _, vel, _ = run(env, [cmd] * 8)
    measured = vel[-2:].mean(0)  # [A, 2] after 1.5 s
    np.testing.assert_allclose(
        measured[:, 0], cmd[:, 0], atol=0.01 + 0.02 * np.abs(cmd[:, 0]).max()
    )
    np.testing.assert_allclose(
        measured[:, 1], cmd[:, 1], atol=0.01 + 0.02 * np.abs(cmd[:, 1]).max()
    )


def test_wheel_speed_limit_caps_the_turn_rate(env):
    # pi rad/s asked of a robot already at 0.6 m/s: one wheel would need 25 rad/s > 20 rad/s.
    cmd = env.wheel_speeds(jnp.array([[0.6, 3.0]]))
    assert float(jnp.abs(cmd).max()) == pytest.approx(env.config.wheeled.max_wheel_speed)


def test_mjx_and_mujoco_c_agree_over_100_steps(env):
    """The same controls in MJX (float32) and MuJoCo C (float64 mj_step): 100 steps, 25 s."""
    rng = np.random.default_rng(0)
    cmds = [(rng.uniform(0, 0.6), rng.uniform(-1.5, 1.5)) for _ in range(10) for _ in range(10)]
    p_mjx, _, _ = run(env, cmds)  # the module's env: its compiled step serves every test here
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
