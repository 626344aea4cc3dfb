"""The resumable PPO loop: checkpoints, resume after kill -9, saved policy gives identical actions."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

from mjnav.errors import ConfigError
from mjnav.ppo import train
from mjnav.training import load_run, make_config, make_policy


def tiny(out, updates: int, **kw):
    # smoke preset: 64 agents x 16 steps = 1024 agent-steps per update
    return make_config("smoke", out=str(out), num_timesteps=1024 * updates, **kw)


def test_resume_continues_steps_and_curve(tmp_path):
    out = tmp_path / "run"
    state, spec, rec = train(
        tiny(out, 2), checkpoint_every=1, progress_bar=False, log=lambda s: None
    )
    assert int(state.env_steps) == 2048 and [r["update"] for r in rec] == [1, 2]
    with pytest.raises(ConfigError, match="already holds a run"):
        train(tiny(out, 3), progress_bar=False)
    state2, _, rec2 = train(
        tiny(out, 3), resume=True, checkpoint_every=1, progress_bar=False, log=lambda s: None
    )
    assert int(state2.env_steps) == 3072 and [r["update"] for r in rec2] == [3]
    curve = [json.loads(line) for line in (out / "progress.jsonl").read_text().splitlines()]
    assert [r["update"] for r in curve] == [1, 2, 3]
    assert {"episode/goal_rate", "reward/dist", "loss/total_loss", "perf/agent_steps_per_s"} <= set(
        curve[-1]
    )
    assert any((out / "tb").iterdir())  # TensorBoard event file written

    # The saved policy file reproduces the trained state's actions exactly.
    cfg, spec, params = load_run(out)
    obs_size = 4 * (cfg.num_beams + 5)
    obs = jax.random.normal(jax.random.PRNGKey(0), (5, obs_size)) * 3
    a_saved = make_policy(spec, params, obs_size)(obs, jax.random.PRNGKey(1))
    live = (state2.normalizer_params, state2.params.policy, state2.params.value)
    a_live = make_policy(spec, live, obs_size)(obs, jax.random.PRNGKey(1))
    np.testing.assert_array_equal(np.asarray(a_saved), np.asarray(a_live))


def test_resume_without_run_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="no run to resume"):
        train(tiny(tmp_path / "none", 1), resume=True, progress_bar=False)


@pytest.mark.slow
def test_kill_9_then_resume(tmp_path):
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "mjnav.cli",
        "train",
        "--preset",
        "smoke",
        "--out",
        str(out),
        "--checkpoint-every",
        "2",
        "--timesteps",
        str(1024 * 40),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ckpt = out / "checkpoints"
    deadline = time.time() + 300
    while time.time() < deadline and not (
        ckpt.is_dir() and any(p.name.isdigit() for p in ckpt.iterdir())
    ):
        time.sleep(0.5)
    time.sleep(2.0)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    saved = sorted(int(p.name) for p in ckpt.iterdir() if p.name.isdigit())
    assert saved, "no checkpoint before the kill"
    state, _, rec = train(
        tiny(out, saved[-1] + 1), resume=True, progress_bar=False, log=lambda s: None
    )
    assert rec[0]["update"] == saved[-1] + 1
    curve = [
        json.loads(line)["update"] for line in (out / "progress.jsonl").read_text().splitlines()
    ]
    assert curve == list(range(1, saved[-1] + 2))  # no gap, no duplicate


def test_resume_with_another_network_is_refused(tmp_path):
    from mjnav.errors import MjnavError

    out = tmp_path / "run"
    train(tiny(out, 1), checkpoint_every=1, progress_bar=False)
    with pytest.raises(MjnavError, match="cannot restore"):
        train(tiny(out, 2, num_beams=32), resume=True, progress_bar=False, log=lambda s: None)


def test_a2c_runs_updates(tmp_path):
    state, _, rec = train(tiny(tmp_path / "a2c", 2, algo="a2c"), progress_bar=False)
    assert int(state.env_steps) == 2048
    assert all(np.isfinite(r["loss/total_loss"]) for r in rec)
