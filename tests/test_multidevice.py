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
    from mjnav.learn.config import make_config
    from mjnav.learn.loop import train
    out, updates, resume = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "1"
    cfg = make_config("smoke", out=out, num_timesteps=1024 * updates)
    state, _, rec = train(cfg, resume=resume, checkpoint_every=4, progress_bar=False)
    print(json.dumps({"devices": jax.local_device_count(), "steps": int(state.env_steps)}))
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
def test_two_devices_compute_what_one_does_and_resume_on_one(tmp_path):
    """The data-parallel update is the same computation: 4 updates split over two (forced host)
    devices give the parameters of 4 updates on one, and the checkpoint resumes on one device."""
    import jax
    import numpy as np

    from mjnav.learn.config import make_config
    from mjnav.learn.loop import train
    from mjnav.learn.ppo import make_trainer
    from mjnav.learn.runs import load_run

    two = run(tmp_path / "two", 4, devices=2)
    assert two["devices"] == 2 and two["steps"] == 4 * 1024
    split = [json.loads(x) for x in (tmp_path / "two" / "devices.jsonl").read_text().splitlines()]
    assert split[0]["devices"] == 2 and split[0]["agents_per_device"] == 32
    assert jax.local_device_count() == 1
    train(
        make_config("smoke", out=str(tmp_path / "one"), num_timesteps=4 * 1024), progress_bar=False
    )
    a, b = load_run(tmp_path / "two")[2], load_run(tmp_path / "one")[2]
    # Reductions (the normaliser's sums, the minibatch means) run in another order over two
    # devices, so the runs agree to float32 accumulation error, not bit for bit: the normalisers
    # leaf by leaf, the weights as a whole (Adam amplifies rounding in a few near-zero weights;
    # measured: 3 % of the update's norm after 4 updates).
    for x, y in zip(jax.tree_util.tree_leaves(a[0]), jax.tree_util.tree_leaves(b[0]), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-2, atol=5e-4)
    init = make_trainer(make_config("smoke"))[3](jax.random.PRNGKey(0)).params

    def flat(tree) -> np.ndarray:
        return np.concatenate([np.ravel(np.asarray(x)) for x in jax.tree_util.tree_leaves(tree)])

    w2, w1, w0 = flat(a[1:]), flat(b[1:]), flat((init.policy, init.value))
    assert np.linalg.norm(w2 - w1) < 0.1 * np.linalg.norm(w1 - w0), (
        np.linalg.norm(w2 - w1),
        np.linalg.norm(w1 - w0),
    )
    # The replicated checkpoint resumes on another device count.
    cfg = make_config("smoke", out=str(tmp_path / "two"), num_timesteps=6 * 1024)
    state, _, rec = train(cfg, resume=True, progress_bar=False, log=lambda s: None)
    assert int(state.env_steps) == 6 * 1024 and [r["update"] for r in rec] == [5, 6]
    assert (
        json.loads((tmp_path / "two" / "devices.jsonl").read_text().splitlines()[-1])["devices"]
        == 1
    )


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
