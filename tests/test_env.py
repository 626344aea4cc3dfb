"""The multi-agent environment: shapes, determinism, events, rewards, restarts."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import SMALL_BEAMS

from mjnav.errors import ConfigError, WorldError
from mjnav.eval.policies import random_policy
from mjnav.sim.env import OUTCOME_GOAL, OUTCOME_ROBOT, OUTCOME_TIMEOUT, OUTCOME_WORLD, make_env

R = 0.176


@pytest.fixture(scope="module")
def quiet_env(small_world):
    """Noise-free lidar so rewards are exactly reproducible."""
    return make_env(small_world, 3, lidar__num_beams=SMALL_BEAMS, lidar__noise=0.0)


@pytest.fixture(scope="module")
def jitted(quiet_env):
    return jax.jit(quiet_env.reset), jax.jit(quiet_env.step), jax.jit(quiet_env.place)


@pytest.fixture(scope="module")
def rollout(small_env):
    """One program for the next two tests: per world of a batch, a reset with its seed and 20
    steps of the random policy; returns the reset states, the last states and the [2, 20]
    observations and rewards."""
    env = small_env
    pol = random_policy(env)

    def one(seed):
        def body(s, k):
            s = env.step(s, pol(s.obs, k))
            return s, (s.obs, s.reward)

        s0 = env.reset(jax.random.PRNGKey(seed))
        s, seen = jax.lax.scan(body, s0, jax.random.split(jax.random.PRNGKey(seed + 1), 20))
        return s0, s, seen

    return jax.jit(jax.vmap(one))  # the seeds are arguments: one compilation for all of them


def test_shapes_and_finite(small_env, rollout):
    env = small_env
    A, D = env.num_agents, env.observation_size
    assert D == 4 * (SMALL_BEAMS + 5)
    first, states, _ = rollout(jnp.array([0, 1]))  # two worlds
    assert first.obs.shape == (2, A, D)
    assert states.obs.shape == (2, A, D)
    assert states.reward.shape == (2, A) and states.done.shape == (2, A)
    assert states.info["truncation"].shape == (2, A)
    assert np.isfinite(states.obs).all() and np.isfinite(states.reward).all()
    for k, v in states.metrics.items():
        assert v.shape == (2,), k
        assert np.isfinite(v).all(), k
    assert {f"reward/{t}" for t in ("dist", "ori", "sd", "mld", "wig")} <= set(states.metrics)


def test_observation_layout(jitted, quiet_env):
    reset, step, place = jitted
    env = quiet_env
    s = reset(jax.random.PRNGKey(0))
    poses = jnp.array([[1.0, 1.0, 0.0], [5.0, 1.0, np.pi / 2], [4.5, 3.2, np.pi]])
    goals = jnp.array([[1.0, 3.5], [3.0, 3.5], [5.3, 0.7]])
    s = place(s, poses, goals)
    B, F = SMALL_BEAMS, 4
    obs = np.asarray(s.obs[0])
    gdir = obs[F * B : F * B + 2]
    np.testing.assert_allclose(gdir, [0.0, 1.0], atol=1e-6)  # goal straight to the left
    np.testing.assert_allclose(obs[F * (B + 2)], 2.5, atol=1e-6)  # distance
    np.testing.assert_allclose(obs[F * (B + 3) :], 0.0)  # at rest
    lidar = obs[: F * B].reshape(F, B)
    assert (lidar >= env.lidar.range_min).all() and (lidar <= env.lidar.range_max).all()
    np.testing.assert_allclose(lidar[0], lidar[-1])  # a fresh episode repeats its first frame


def test_same_seed_same_rollout(rollout):
    a = rollout(jnp.array([3, 4]))[2]
    b = rollout(jnp.array([3, 3]))[2]  # seed 3 in both worlds, and again in another call
    for x, y in zip(a, b, strict=True):  # observations, rewards: [world, step, ...]
        np.testing.assert_array_equal(y[0], y[1])
        np.testing.assert_array_equal(x[0], y[0])
    assert not np.array_equal(a[0][0], a[0][1])  # seed 4 rolls out otherwise


def _step_in_place(jitted, poses, goals, action=None, **kw):
    reset, step, place = jitted
    s = place(reset(jax.random.PRNGKey(0)), jnp.asarray(poses), jnp.asarray(goals))
    a = jnp.asarray(action) if action is not None else jnp.tile(jnp.array([[-1.0, 0.0]]), (3, 1))
    return s, step(s, a)


FAR = [[0.7, 2.0, 0.0], [5.3, 3.3, 0.0], [3.0, 3.5, 0.0]]
GOALS = [[5.3, 0.7], [0.7, 0.7], [4.5, 2.0]]


def test_world_collision_touching_and_just_apart(jitted):
    # The arena's left wall has its inner face at x = 0. Touching: centre at x = R.
    touch = [[R, 1.0, 0.0], FAR[1], FAR[2]]
    _, s = _step_in_place(jitted, touch, GOALS)
    assert int(s.info["outcome"][0]) == OUTCOME_WORLD
    assert float(s.reward[0]) == pytest.approx(-0.75)
    assert float(s.done[0]) == 1.0 and float(s.info["truncation"][0]) == 0.0
    apart = [[R + 0.002, 1.0, 0.0], FAR[1], FAR[2]]
    _, s = _step_in_place(jitted, apart, GOALS)
    assert int(s.info["outcome"][0]) == 0 and float(s.done[0]) == 0.0


def test_pillar_collision(jitted):
    # Pillar of radius 0.3 at (1.5, 3): touching at distance 0.3 + R.
    poses = [[1.5 + 0.3 + R - 1e-4, 3.0, 0.0], FAR[1], [4.5, 1.0, 0.0]]
    _, s = _step_in_place(jitted, poses, GOALS)
    assert int(s.info["outcome"][0]) == OUTCOME_WORLD


def test_robot_collision_both_agents(jitted):
    poses = [[2.0, 1.0, 0.0], [2.0 + 2 * R - 1e-4, 1.0, 0.0], FAR[2]]
    _, s = _step_in_place(jitted, poses, GOALS)
    assert s.info["outcome"][:2].tolist() == [OUTCOME_ROBOT, OUTCOME_ROBOT]
    np.testing.assert_allclose(s.reward[:2], [-1.0, -1.0])
    assert int(s.info["outcome"][2]) == 0
    poses = [[2.0, 1.0, 0.0], [2.0 + 2 * R + 2e-3, 1.0, 0.0], FAR[2]]
    _, s = _step_in_place(jitted, poses, GOALS)
    assert s.info["outcome"].tolist() == [0, 0, 0]


def test_goal_reached(jitted):
    poses = [[5.3 - 0.2, 0.7, 0.0], FAR[1], FAR[2]]
    _, s = _step_in_place(jitted, poses, GOALS)
    assert int(s.info["outcome"][0]) == OUTCOME_GOAL
    assert float(s.reward[0]) == pytest.approx(1.0)
    # The agent restarted: a new goal and a fresh step counter.
    assert int(s.info["steps"][0]) == 0


def test_dense_reward_matches_terms(jitted, quiet_env):
    env = quiet_env
    poses = [[1.0, 1.0, 0.0], [5.3, 3.3, np.pi], [4.2, 3.4, -np.pi / 2]]
    s0, s1 = _step_in_place(jitted, poses, GOALS, action=[[1.0, 0.0], [0.0, 0.5], [-1.0, 0.0]])
    p0, p1 = np.asarray(env.poses(s0.pipeline_state)), np.asarray(env.poses(s1.pipeline_state))
    g = np.asarray(GOALS)
    d0, d1 = np.linalg.norm(g - p0[:, :2], axis=1), np.linalg.norm(g - p1[:, :2], axis=1)
    delta = d0 - d1
    r_dist = np.where(delta < 0, delta * 0.002, delta * 0.01)
    np.testing.assert_allclose(s1.info["terms"]["dist"], r_dist, atol=1e-7)
    r_sd = np.where(d1 < d0, (d0 - d1) * 0.05, 0.0)
    np.testing.assert_allclose(s1.info["terms"]["sd"], r_sd, atol=1e-7)
    total = sum(np.asarray(s1.info["terms"][k]) for k in ("dist", "ori", "sd", "mld", "wig"))
    np.testing.assert_allclose(s1.reward, total, atol=1e-7)
    assert p1[0, 0] > p0[0, 0]  # drove forward along +x


def test_timeout_is_truncation(jitted, quiet_env):
    # The module's compiled step (an env of its own with a short timeout would compile for 15 s):
    # the robots stand still, their step counters count, and the last step before the timeout
    # (max_steps = 500) is skipped to by setting the counters, as 497 more steps would leave them.
    reset, step, place = jitted
    s = place(reset(jax.random.PRNGKey(1)), jnp.asarray(FAR), jnp.asarray(GOALS))
    stop = jnp.tile(jnp.array([[-1.0, 0.0]]), (3, 1))
    for _ in range(2):
        s = step(s, stop)
    assert s.info["steps"].tolist() == [2, 2, 2] and s.info["outcome"].tolist() == [0, 0, 0]
    last = quiet_env.config.max_steps - 1
    s = s.replace(info={**s.info, "steps": jnp.full_like(s.info["steps"], last)})
    s = step(s, stop)
    assert s.info["outcome"].tolist() == [OUTCOME_TIMEOUT] * 3
    np.testing.assert_allclose(s.info["truncation"], 1.0)
    np.testing.assert_allclose(s.done, 1.0)
    np.testing.assert_allclose(s.reward, 0.0)
    assert s.info["steps"].tolist() == [0, 0, 0]


def test_restarts_never_overlap(small_world):
    # Five robots on six nodes: restarts often compete for the few free nodes.
    env = make_env(small_world, 5, lidar__num_beams=8)
    pol = random_policy(env)

    def body(s, k):
        s2 = env.step(s, pol(s.obs, k))
        return s2, (env.poses(s2.pipeline_state), s2.done, s2.info["parked"])

    _, (poses, done, parked) = jax.jit(
        lambda k: jax.lax.scan(body, env.reset(k), jax.random.split(jax.random.PRNGKey(1), 300))
    )(jax.random.PRNGKey(0))
    poses, done, parked = np.asarray(poses), np.asarray(done) > 0, np.asarray(parked)
    assert done.sum() > 50  # many restarts happened
    d = np.linalg.norm(poses[:, :, None, :2] - poses[:, None, :, :2], axis=-1)
    for t, i in zip(*np.nonzero(done & ~parked), strict=True):
        others = [j for j in range(5) if j != i and not parked[t, j]]
        assert (d[t, i, others] > 2 * R).all(), (t, i, d[t, i, others])
    # Restarted robots are placed on start nodes, clear of the obstacles.
    placed = poses[done & ~parked][:, :2]
    assert (small_world.clearance(placed) > R).all()


def test_discrete_actions(small_world):
    env = make_env(small_world, 3, lidar__num_beams=8, action_space="discrete")
    assert env.action_size == 10
    # One program (reset, then a step): one compilation instead of two.
    s = jax.jit(lambda k, a: env.step(env.reset(k), a))(jax.random.PRNGKey(0), jnp.array([0, 6, 9]))
    assert np.isfinite(s.obs).all()


@pytest.mark.parametrize(
    "overrides, key",
    [
        ({"lidar.num_beams": 0}, "lidar.num_beams"),
        ({"lidar.fov_deg": 400.0}, "lidar.fov_deg"),
        ({"robot.radius": -0.1}, "robot.radius"),
        ({"lidar.backend": "laser"}, "lidar.backend"),
        ({"lidar.nope": 1}, "lidar.nope"),
    ],
)
def test_bad_config(small_world, overrides, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        make_env(small_world, 3, config_overrides=overrides)


def test_too_many_agents(small_world):
    with pytest.raises(WorldError, match="nodes"):
        make_env(small_world, 6, lidar__num_beams=8)


def test_unknown_world():
    with pytest.raises(WorldError, match="unknown world"):
        make_env("atlantis")
