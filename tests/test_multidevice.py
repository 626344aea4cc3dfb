"""Data-parallel training over several devices, tested on CPU with two forced host devices."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent(
    """
    import json, sys
    import jax
    from mjnav.ppo import final_success, train
    from mjnav.training import make_config
    out, updates, resume = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "1"
    cfg = make_config("smoke", out=out, num_timesteps=1024 * updates)
    state, _, rec = train(cfg, resume=resume, checkpoint_every=4, progress_bar=False)
    print(json.dumps({"devices": jax.local_device_count(), "steps": int(state.env_steps),
                      "success": final_success(rec, 10)}))
    """
)


def run(out, updates: int, devices: int, resume: bool = False) -> dict:
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}")
    p = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(out), str(updates), "1" if resume else "0"],
        capture_output=True,
        text=True,
        env=env,
        timeout=1500,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_two_devices_learn_like_one_and_resume_on_one(tmp_path):
    two = run(tmp_path / "two", 48, devices=2)
    assert two["devices"] == 2 and two["steps"] == 48 * 1024
    # The smoke budget learns tube on one device (test_training); split over two devices the same
    # update must learn too (random policy: 0 % goal).
    assert two["success"] > 0.3, two
    split = [json.loads(x) for x in (tmp_path / "two" / "devices.jsonl").read_text().splitlines()]
    assert split[0]["devices"] == 2 and split[0]["agents_per_device"] == 32
    # The replicated checkpoint resumes on another device count.
    one = run(tmp_path / "two", 52, devices=1, resume=True)
    assert one["devices"] == 1 and one["steps"] == 52 * 1024


def test_uneven_split_is_refused():
    import jax

    from mjnav.errors import ConfigError
    from mjnav.ppo import shard_over_devices
    from mjnav.training import build_batch_env, make_config

    env = build_batch_env(make_config("smoke", worlds=("tube:2:3",)))
    fake = [jax.devices()[0]] * 2  # only the count matters for the check
    with pytest.raises(ConfigError, match="3 instances do not divide over 2 devices"):
        shard_over_devices(None, None, env, devices=fake)
