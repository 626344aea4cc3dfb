"""Training: the multi-world agent batch, Table 1 mapping, and a smoke run that beats random."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjnav.errors import ConfigError
from mjnav.eval.policies import random_policy
from mjnav.eval.rollout import evaluate
from mjnav.learn.agent_batch import AgentBatchEnv, WorldSlot
from mjnav.learn.config import make_config, parse_world_spec, ppo_kwargs
from mjnav.learn.runs import load_run, make_policy
from mjnav.sim.env import make_env


def test_agent_batch_merges_worlds(small_world):
    # Two worlds of other agent counts and instance counts (small ones: the compile time of each
    # world's step grows with its agents).
    a = make_env(small_world, 2, lidar__num_beams=8)
    b = make_env(small_world, 1, lidar__num_beams=8)
    env = AgentBatchEnv([WorldSlot(a, 2), WorldSlot(b, 3)])
    assert env.num_envs == 2 * 2 + 1 * 3 == 7

    def reset_and_step(keys):  # one program, one compilation
        s0 = env.reset(keys)
        return s0, env.step(s0, jnp.zeros((7, 2)))

    s0, s = jax.jit(reset_and_step)(jax.random.split(jax.random.PRNGKey(0), env.num_envs))
    assert s0.obs.shape == (7, a.observation_size) and s0.reward.shape == (7,)
    for key in ("truncation", "time_out", "episode_done"):
        assert s.info[key].shape == (7,)
    assert np.isfinite(s.obs).all()


def test_world_spec_parsing():
    assert parse_world_spec("tube", 8) == ("tube", None, 8)
    assert parse_world_spec("swap:16:32", 8) == ("swap", 16, 32)
    with pytest.raises(ConfigError):
        parse_world_spec("swap:x", 8)


def test_table1_mapping_and_a2c():
    cfg = make_config("compare")
    kw = ppo_kwargs(cfg, 4096)
    assert kw["batch_size"] * cfg.unroll_length == 4096  # PPO minibatch of 4096 transitions
    assert (kw["learning_rate"], kw["discounting"], kw["gae_lambda"]) == (3e-4, 0.99, 0.95)
    assert kw["clipping_epsilon"] == 0.2 and kw["unroll_length"] == 64
    a2c = ppo_kwargs(make_config("compare", algo="a2c"), 4096)
    assert a2c["num_minibatches"] == 1 and a2c["num_updates_per_batch"] == 1
    assert a2c["clipping_epsilon"] > 1e6


def test_unknown_preset_and_algo():
    with pytest.raises(ConfigError, match="preset"):
        make_config("everything")
    with pytest.raises(ConfigError, match="algo"):
        make_config("smoke", algo="sac")


@pytest.mark.slow
def test_smoke_training_beats_random_on_tube(tmp_path):
    """The default loop (``mjnav train``'s engine) learns tube within the smoke budget."""
    from mjnav.learn.loop import train

    cfg = make_config("smoke", out=str(tmp_path / "smoke"))
    state, _, records = train(cfg, progress_bar=False, log=lambda s: None)
    assert int(state.env_steps) >= cfg.num_timesteps and len(records) == 48
    _, spec, params = load_run(tmp_path / "smoke")
    env = make_env("tube", 2, lidar__num_beams=cfg.num_beams, max_steps=cfg.max_steps)
    key = jax.random.PRNGKey(7)
    # 4 worlds for the timeout's 200 steps: the programs of the evaluation table `mjnav train`
    # prints (compiled by test_learn_runs too). Measured: 17 episodes, all goals, against 108
    # random ones, none a goal.
    trained = evaluate(env, make_policy(spec, params, env.observation_size), key, 4, 200)
    rand = evaluate(env, random_policy(env), key, 4, 200)
    assert trained.step_metrics["reward/total"] > rand.step_metrics["reward/total"] + 0.01
    assert trained.rates()["goal"] > rand.rates()["goal"]


def test_env_overrides_reach_every_trained_world():
    from mjnav.learn.agent_batch import build_batch_env
    from mjnav.learn.config import parse_env_override

    assert parse_env_override("randomize.enabled=true") == ("randomize.enabled", True)
    assert parse_env_override("dynamics=wheeled") == ("dynamics", "wheeled")
    assert parse_env_override("randomize.latency_steps=[0, 2]") == (
        "randomize.latency_steps",
        [0, 2],
    )
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        parse_env_override("oops")
    cfg = make_config(
        "smoke",
        worlds=("tube:2:4", "room:5:2"),
        env_overrides={"randomize.enabled": True, "randomize.latency_steps": [0, 2]},
    )
    env = build_batch_env(cfg)
    for slot in env.slots:
        assert slot.env.config.randomize.enabled
        assert tuple(slot.env.config.randomize.latency_steps) == (0, 2)
    with pytest.raises(ConfigError, match="unknown configuration key"):
        build_batch_env(make_config("smoke", env_overrides={"lidar.beams": 3}))


def test_config_overrides_are_typed_and_checked():
    from mjnav.learn.config import parse_config_override

    assert parse_config_override("learning_rate=1e-4") == ("learning_rate", 1e-4)
    assert parse_config_override("minibatch_size=1024") == ("minibatch_size", 1024)
    assert parse_config_override("success_target=none") == ("success_target", None)
    with pytest.raises(ConfigError, match="unknown or fixed field 'lr'"):
        parse_config_override("lr=1e-4")
    with pytest.raises(ConfigError, match="set.minibatch_size"):
        parse_config_override("minibatch_size=10.5")
    with pytest.raises(ConfigError, match="FIELD=VALUE"):
        parse_config_override("learning_rate")
