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
