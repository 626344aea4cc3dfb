"""Data-parallel training over several devices. The two-device run itself (forced host devices,
four smoke updates, the weights of two processes bit for bit, a resume on another count) is part
of tests/test_distributed.py's two-process test, which compares the two."""

from __future__ import annotations

import pytest


def test_uneven_split_is_refused():
    import jax

    from mjnav.errors import ConfigError
    from mjnav.learn.agent_batch import build_batch_env
    from mjnav.learn.config import make_config
    from mjnav.learn.ppo import shard_over_devices

    env = build_batch_env(make_config("smoke", worlds=("tube:2:3",)))
    fake = [jax.devices()[0]] * 2  # only the count matters for the check
    with pytest.raises(ConfigError, match="3 instances do not divide over 2 devices"):
        shard_over_devices(None, None, env, devices=fake)


RESET_SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
import jax
import numpy as np
from conftest import TINY_BEAMS, tiny_world_dict
from mjnav.learn.agent_batch import AgentBatchEnv, WorldSlot
from mjnav.learn.ppo import _batch_devices, _partitioned_reset, reset_over_devices
from mjnav.sim.env import make_env
from mjnav.worlds.schema import world_from_dict

assert len(jax.devices()) == 2
world = make_env(world_from_dict(tiny_world_dict()), 2, lidar__num_beams=TINY_BEAMS)
env = AgentBatchEnv([WorldSlot(world, 4)])
keys = jax.random.split(jax.random.PRNGKey(3), env.num_envs)
spread = reset_over_devices(env, keys)
whole = jax.jit(env.reset)(keys)
for a, b in zip(jax.tree.leaves(spread), jax.tree.leaves(whole), strict=True):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
# Each device holds half the agents and half the world instances.
assert spread.obs.addressable_shards[0].data.shape[0] == env.num_envs // 2
inner = spread.info["inner"][0].obs
assert inner.shape[0] == 4 and inner.addressable_shards[0].data.shape[0] == 2
# ...and computes only its half: the partitioned program's work per device is half the whole's.
reset, placed = _partitioned_reset(env, keys, _batch_devices())
per_device = reset.lower(placed).compile().cost_analysis()["flops"]
alone = jax.jit(env.reset).lower(keys).compile().cost_analysis()["flops"]
print("flops", per_device, alone)
assert per_device < 0.6 * alone, (per_device, alone)
"""


def test_each_device_resets_only_its_share_of_the_worlds(tmp_path):
    """Issue 30 §5: the worlds are reset already spread over the devices (and so over the
    processes of a distributed run), each computing its own share, with the same values as the
    whole reset; before, every process reset the whole global batch and kept a slice."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    # An empty compile cache of its own: the cost analysis is of executables compiled here (and
    # conftest, which the script imports, makes none to leave behind).
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(tmp_path / "cache"))
    flags = os.environ.get("XLA_FLAGS", "")
    env["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count=2".strip()
    script = RESET_SCRIPT.format(tests=str(Path(__file__).parent))
    run = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300
    )
    assert run.returncode == 0, run.stderr[-3000:]
    assert "flops" in run.stdout
