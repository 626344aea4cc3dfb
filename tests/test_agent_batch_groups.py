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
SMALL, LEAD = 2, 3  # agents of the padded world and of the group's lead (few: a fast compile)


@pytest.fixture(scope="module")
def slots() -> tuple[WorldSlot, WorldSlot]:
    # The same world at 2 and 3 agents: the 3-agent one leads the group and is not padded at all.
    return (
        WorldSlot(make_env("bottleneck", SMALL, config_overrides=OVERRIDES), 2),
        WorldSlot(make_env("bottleneck", LEAD, config_overrides=OVERRIDES), 2),
    )


def _rollout(env: AgentBatchEnv, steps: int, of: tuple[int, slice, slice] | None = None):
    """``steps`` random steps of ``env``. ``of = (total, instances, agents)``: this batch holds those
    world instances and agents of a ``total``-agent batch, and gets exactly their reset keys (one
    per instance, in order) and actions."""
    total, keys, agents = (env.num_envs, slice(None), slice(None)) if of is None else of

    def run(key):
        state = env.reset(jax.random.split(key, total)[keys])

        def body(s, k):
            a = jax.random.uniform(k, (total, 2), minval=-1.0, maxval=1.0)[agents]
            s = env.step(s, a)
            return s, (s.obs, s.reward, s.info["outcome"], s.info["inner"])

        return jax.lax.scan(body, state, jax.random.split(jax.random.PRNGKey(7), steps))[1]

    return jax.jit(run)(jax.random.PRNGKey(3))


def test_grouped_batch_steps_each_world_as_itself(slots):
    merged = AgentBatchEnv(slots, max_padding=2.0)
    assert len(merged.groups) == 1 and len(AgentBatchEnv(slots, max_padding=None).groups) == 2
    assert merged.num_envs == SMALL * 2 + LEAD * 2
    obs_m, rew_m, out_m, inner_m = _rollout(merged, STEPS)
    # The 3-agent world is the group's lead and is not padded: the same numbers as stepped alone
    # (the first reset keys go to world instances: the lead's are keys 2-3 of the merged batch).
    lead = slice(2 * SMALL, 2 * SMALL + 2 * LEAD)
    alone = AgentBatchEnv(slots[1:], max_padding=None)
    obs_a, rew_a, out_a, _ = _rollout(alone, STEPS, of=(merged.num_envs, slice(2, 4), lead))
    np.testing.assert_array_equal(obs_m[:, lead], obs_a)
    np.testing.assert_array_equal(rew_m[:, lead], rew_a)
    np.testing.assert_array_equal(out_m[:, lead], out_a)
    # The padded 2-agent world: its robots see its own walls and robots, never the padding.
    small, group = slots[0].env, merged.groups[0]
    data = inner_m[0].pipeline_state
    # Its instances are the group's first two, its robots the first of each: [T, 2, SMALL, 3].
    poses = jax.vmap(jax.vmap(group.env.poses))(data)[:, :2, :SMALL]
    world, parked = small.world, np.asarray(inner_m[0].info["parked"])[:, :2]
    real = np.asarray(poses[..., :2])
    inside = (real >= -0.5) & (real <= np.array([world.width, world.height]) + 0.5)
    assert (inside.all(-1) | parked[:, :, :SMALL]).all(), real
    lid, radius = small.lidar, small.config.robot.radius

    def own_scan(p):  # the scan of the small world's own walls and robots
        raw = cast(p, small._beams, small._boxes, small._circles, radius, lid.range_max)
        return jnp.clip(jnp.where(raw < 0, lid.range_max, raw), lid.range_min, lid.range_max)

    want = jax.jit(jax.vmap(jax.vmap(own_scan)))(poses)  # [T, 2, SMALL, beams]
    got = obs_m[:, : 2 * SMALL, 3 * BEAMS : 4 * BEAMS]  # the newest frame's scan, per instance
    np.testing.assert_allclose(got, want.reshape(STEPS, 2 * SMALL, BEAMS), atol=1e-5)
    assert parked[:, :, SMALL:].all()  # padded agents never placed
    assert set(np.unique(np.asarray(out_m))) <= {0, 1, 2, 3, 4}


def test_known_preset_compiles_two_steps_instead_of_eleven():
    from mjnav.learn.agent_batch import build_batch_env
    from mjnav.learn.config import make_config

    env = build_batch_env(make_config("known", out="", num_beams=BEAMS))
    assert len(env.slots) == 11 and len(env.groups) == 2
    members = sorted(k for g in env.groups for k in g.members)
    assert members == list(range(11))  # every world in exactly one group
    padded = sum(g.num_slots for g in env.groups)
    assert env.num_envs == 3968 and padded == 5376
    assert len(group_slots(env.slots, 2.5)) == 3 and len(group_slots(env.slots, 1.5)) == 5
    assert len(group_slots(env.slots, None)) == 11
