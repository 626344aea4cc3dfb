"""One compiled step for several worlds (mjnav.learn.agent_batch.StepGroup): padded worlds step as
themselves, an unpadded world steps exactly as alone, and the known preset compiles fewer steps."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjnav.learn.agent_batch import AgentBatchEnv, WorldSlot, group_slots
from mjnav.sim.env import make_env
from mjnav.sim.lidar import cast

BEAMS = 8
STEPS = 4
OVERRIDES = {"lidar.num_beams": BEAMS, "lidar.noise": 0.0, "max_steps": 40}


@pytest.fixture(scope="module")
def slots() -> tuple[WorldSlot, WorldSlot]:
    # The same world at 4 and 8 agents: the 8-agent one leads the group and is not padded at all.
    return (
        WorldSlot(make_env("bottleneck", 4, config_overrides=OVERRIDES), 2),
        WorldSlot(make_env("bottleneck", 8, config_overrides=OVERRIDES), 2),
    )


def _rollout(env: AgentBatchEnv, steps: int):
    def run(key):
        state = env.reset(jax.random.split(key, env.num_envs))

        def body(s, k):
            a = jax.random.uniform(k, (env.num_envs, 2), minval=-1.0, maxval=1.0)
            s = env.step(s, a)
            return s, (s.obs, s.reward, s.info["outcome"], s.info["inner"])

        return jax.lax.scan(body, state, jax.random.split(jax.random.PRNGKey(7), steps))[1]

    return jax.jit(run)(jax.random.PRNGKey(3))


def test_grouped_batch_steps_each_world_as_itself(slots):
    merged = AgentBatchEnv(slots, max_padding=2.0)
    alone = AgentBatchEnv(slots, max_padding=None)
    assert len(merged.groups) == 1 and len(alone.groups) == 2
    assert merged.num_envs == alone.num_envs == 4 * 2 + 8 * 2
    obs_m, rew_m, out_m, inner_m = _rollout(merged, STEPS)
    obs_a, rew_a, out_a, _ = _rollout(alone, STEPS)
    # The 8-agent world is the group's lead and is not padded: the same numbers as alone.
    lead = slice(8, 24)
    np.testing.assert_array_equal(obs_m[:, lead], obs_a[:, lead])
    np.testing.assert_array_equal(rew_m[:, lead], rew_a[:, lead])
    np.testing.assert_array_equal(out_m[:, lead], out_a[:, lead])
    # The padded 4-agent world: its robots see its own walls and robots, never the padding.
    small, group = slots[0].env, merged.groups[0]
    data = inner_m[0].pipeline_state
    poses = jax.vmap(jax.vmap(group.env.poses))(data)  # [T, instances, 8, 3]
    world = small.world
    for t in range(STEPS):
        for w in range(2):
            p = poses[t, w, :4]
            real = np.asarray(p[:, :2])
            inside = (real >= -0.5) & (real <= np.array([world.width, world.height]) + 0.5)
            parked = np.asarray(inner_m[0].info["parked"][t, w, :4])
            assert (inside.all(-1) | parked).all(), real
            lid, radius = small.lidar, small.config.robot.radius
            raw = cast(p, small._beams, small._boxes, small._circles, radius, lid.range_max)
            want = jnp.clip(jnp.where(raw < 0, lid.range_max, raw), lid.range_min, lid.range_max)
            got = obs_m[t, w * 4 : w * 4 + 4, 3 * BEAMS : 4 * BEAMS]  # the newest frame's scan
            np.testing.assert_allclose(got, want, atol=1e-5)
            assert bool(inner_m[0].info["parked"][t, w, 4:].all())  # padded agents never placed
    assert set(np.unique(np.asarray(out_m))) <= {0, 1, 2, 3, 4}


def test_known_preset_compiles_three_steps_instead_of_eleven():
    from mjnav.learn.agent_batch import build_batch_env
    from mjnav.learn.config import make_config

    env = build_batch_env(make_config("known", out="", num_beams=BEAMS))
    assert len(env.slots) == 11 and len(env.groups) == 3
    members = sorted(k for g in env.groups for k in g.members)
    assert members == list(range(11))  # every world in exactly one group
    padded = sum(g.num_slots for g in env.groups)
    assert env.num_envs == 3968 and padded == 4864
    assert len(group_slots(env.slots, None)) == 11
