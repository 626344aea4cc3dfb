"""The adaptive world mix (``--world-mix adaptive``) and the warm-up of a run from trained weights
(issue 28 §0 and §1)."""

from __future__ import annotations

import json
import subprocess
import sys

import jax
import numpy as np
import pytest

from mjnav.errors import ConfigError
from mjnav.learn.config import make_config, resumed_config
from mjnav.learn.mix import WorldMix, next_assignment, priorities, target_instances

SHIPPED_64 = "assets/policies/swap_tube64"  # 64 beams, trained on tube and swap


def test_target_instances_follow_failure_with_a_floor():
    # Agent-step shares ~ priority: n_w ~ q_w / a_w, whole, one each at least.
    q = priorities({"a": 1.0, "b": 0.0}, ["a", "b"], floor=0.05)
    np.testing.assert_allclose(q, [0.05, 1.05])
    n = target_instances(q, agents=[2, 2], total=22)
    assert n.tolist() == [1, 21]  # the solved world keeps one instance, never zero
    n = target_instances(np.array([1.0, 1.0]), agents=[2, 8], total=10)
    assert n.sum() == 10 and n[0] > n[1]  # equal agent-step shares: more of the small world
    assert abs(n[0] * 2 - n[1] * 8) <= 8  # within one instance of equal agent-steps
    with pytest.raises(ValueError, match="3 worlds"):
        target_instances(np.ones(3), [1, 1, 1], 2)


def test_next_assignment_moves_at_most_the_rate():
    assign = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    nxt = next_assignment(assign, target=np.array([1, 7]), max_moves=2)
    assert np.bincount(nxt).tolist() == [2, 6]
    assert (nxt != assign).sum() == 2
    done = next_assignment(nxt, target=np.array([2, 6]), max_moves=5)
    assert np.array_equal(done, nxt)  # on target: nothing moves


def _adaptive_cfg(**kw):
    return make_config(
        "smoke",
        worlds=("tube:2:4", "room:5:4"),
        world_mix="adaptive",
        minibatch_size=320,
        out="",
        **kw,
    )


def test_hard_world_gains_share_and_nothing_recompiles():
    from mjnav.learn.ppo import make_trainer

    cfg = _adaptive_cfg()
    env, _, _, init, update = make_trainer(cfg)
    state = init(jax.random.PRNGKey(0))
    env_state = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(1), env.num_envs))
    mix = WorldMix(env, cfg.mix_floor, cfg.mix_rate)
    reassign = jax.jit(env.reassign)
    # room fails on purpose (windowed success 0), tube is solved.
    rates = {"tube_2": 1.0, "room_5": 0.0}
    shares, instances = [], []
    for u in range(4):
        state, env_state, m = update(state, env_state)
        shares.append(float(m["world/room_5/share"]))
        instances.append((float(m["world/tube_2/instances"]), float(m["world/room_5/instances"])))
        env_state = reassign(
            env_state, mix.step(env.assignment(env_state), rates), jax.random.PRNGKey(u)
        )
    assert instances[0] == (4.0, 4.0)  # the fixed mix to start with
    assert instances[-1][1] > instances[0][1] and shares[-1] > shares[0]
    assert instances[-1][0] >= 1.0  # the solved world keeps its floor: at least one instance
    final = mix.step(env.assignment(env_state), rates)
    for _ in range(8):
        final = mix.step(final, rates)
    assert np.bincount(final[0]).tolist() == [1, 7]  # the floor's instance, the rest to room
    # A changing mix is data: the update and the reassignment compiled once each.
    assert update._cache_size() == 1
    assert reassign._cache_size() == 1
    # Padded agent slots (room has 5 agents in a 5-agent step; tube's 2 of 5 are live) weigh 0.
    w = np.asarray(env_state.info["weight"]).reshape(8, 5)
    live = np.asarray(env.assignment(env_state)[0])
    assert np.array_equal(w.sum(axis=1), np.where(live == 0, 2, 5))


def test_fixed_mix_reproduces_the_curve_before_the_adaptive_mix(tmp_path):
    """Numbers from main 94ebf01 (before the mix existed), the same config, on the 2-core CPU."""
    from mjnav.learn.loop import train

    cfg = make_config(
        "smoke",
        worlds=("tube:2:8", "room:5:2"),
        num_timesteps=16 * 26 * 3,
        minibatch_size=208,
        out=str(tmp_path / "r"),
    )
    state, _, curve = train(cfg, log=lambda s: None, progress_bar=False)
    want = [
        (0.0, -0.03896542266011238, 0.04188424348831177, 17.0, 3.0),
        (0.0, -0.051821157336235046, 0.016916077584028244, 20.0, 8.0),
        (0.03846153989434242, -0.0442863367497921, 0.026670202612876892, 19.0, 7.0),
    ]
    got = [
        (
            r["episode/goal_rate"],
            r["reward/total"],
            r["loss/total_loss"],
            r["world/tube_2/ended"],
            r["world/room_5/ended"],
        )
        for r in curve
    ]
    np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-5, atol=1e-7)
    total = float(sum(np.abs(np.asarray(x)).sum() for x in jax.tree.leaves(state.params)))
    assert total == pytest.approx(25218.123046875, rel=1e-5)
    assert all("world/tube_2/share" not in r for r in curve)  # fixed: no share lines


def test_bad_mix_settings_are_refused_in_words():
    with pytest.raises(ConfigError, match="unknown world mix 'adaptiv'"):
        make_config("smoke", world_mix="adaptiv")
    with pytest.raises(ConfigError, match="the only one"):
        make_config("smoke", world_mix="adaptive")  # smoke trains tube alone
    saved = make_config("smoke", worlds=("tube:2:4", "room:5:4"), out="runs/r")
    with pytest.raises(ConfigError, match="--set world_mix=adaptive"):
        resumed_config(saved, world_mix="adaptive", out="runs/r")
    now = resumed_config(saved, world_mix="adaptive", explicit=("world_mix",), out="runs/r")
    assert now.world_mix == "adaptive"


def test_cli_refuses_an_unknown_mix_before_any_work(tmp_path):
    out = tmp_path / "r"
    p = subprocess.run(
        [sys.executable, "-m", "mjnav", "train", "--world-mix", "greedy", "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert "unknown world mix 'greedy'" in p.stderr and not out.exists()


@pytest.mark.slow
def test_a_run_from_trained_weights_starts_with_spread_episodes(tmp_path):
    """Issue 28 §0: every world used to restart at once, so the first updates of a resumed (or
    fine-tuned) run saw only the episodes that end early, robots meeting head-on: goal rate 0.
    Tube's goals are farther than 16 steps of travel, so without the warm-up no goal can be
    reached in the first update at all."""
    from mjnav.learn.loop import train

    lines: list[str] = []

    def first_update(warmup: int | None, name: str) -> dict:
        cfg = make_config(  # the smoke preset's worlds (tube:2:32): its update is compiled
            "smoke",
            num_timesteps=16 * 64,
            init_from=SHIPPED_64,
            warmup_steps=warmup,
            out=str(tmp_path / name),
        )
        return train(cfg, log=lines.append, progress_bar=False)[2][0]

    cold, warm = first_update(0, "cold"), first_update(None, "warm")
    # A shipped policy holds no value network, and the run says what that means.
    assert sum("it holds no value network (a shipped policy)" in x for x in lines) == 2, lines
    assert cold["world/tube_2/goals"] == 0.0  # the synchronised start: nobody is near a goal yet
    # Any goal at all is the spread start: 2 on this AVX-512 CPU, at least 3 on the CPUs of earlier
    # sessions (XLA:CPU's kernels differ in their last bits by instruction set, and so do the 16
    # steps' trajectories).
    assert warm["world/tube_2/goals"] >= 1.0 and warm["episode/goal_rate"] >= 0.5
    rec = json.loads((tmp_path / "warm" / "config.json").read_text())
    assert rec["warmup_steps"] is None  # the default (max_steps) is what ran
