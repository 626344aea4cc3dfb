"""TrainConfig range checks, counts as people write them, resuming from a run's own settings."""

from __future__ import annotations

import dataclasses

import pytest

from mjnav.errors import ConfigError
from mjnav.learn.config import (
    TrainConfig,
    make_config,
    parse_config_override,
    parse_count,
    ppo_kwargs,
    resumed_config,
)


@pytest.mark.parametrize(
    "field, value",
    [
        ("learning_rate", -1.0),
        ("learning_rate", 0.0),
        ("learning_rate", float("nan")),
        ("minibatch_size", 0),
        ("discounting", 5.0),
        ("discounting", 0.0),
        ("unroll_length", 0),
        ("gae_lambda", 1.5),
        ("clipping_epsilon", 0.0),
        ("entropy_cost", -0.1),
        ("num_updates_per_batch", 0),
        ("num_timesteps", 0),
        ("num_beams", 0),
        ("max_steps", 0),
        ("worlds_per_entry", 0),
        ("success_window", 0),
        ("success_target", 1.5),
        ("seed", -1),
        ("compute_dtype", "float8"),
        ("algo", "sac"),
        ("worlds", ()),
        ("unroll_length", True),
        ("desired_kl", 0.0),
        ("desired_kl", float("inf")),
    ],
)
def test_every_field_is_range_checked_by_name(field: str, value: object) -> None:
    with pytest.raises(ConfigError) as e:
        make_config("smoke", **{field: value})
    assert e.value.key == field


def test_minibatch_that_does_not_split_the_batch_says_what_would() -> None:
    # smoke: 64 agents, unroll 16; 1000 transitions are 62 sequences, which do not divide 64.
    cfg = make_config("smoke", minibatch_size=1000)
    with pytest.raises(ConfigError, match="minibatch_size") as e:
        ppo_kwargs(cfg, 64)
    msg = str(e.value)
    assert "do not split the 64 agents" in msg and "1024" in msg and "512" in msg
    assert ppo_kwargs(make_config("smoke", minibatch_size=1024), 64)["num_minibatches"] == 1


def test_ppo_with_discrete_actions_is_a_clear_error() -> None:
    with pytest.raises(ConfigError, match="continuous") as e:
        make_config("smoke", env_overrides={"action_space": "discrete"})
    assert e.value.key == "env.action_space"
    make_config("smoke", algo="ddqn", env_overrides={"action_space": "discrete"})  # fine
    with pytest.raises(ConfigError, match="discrete"):
        make_config("smoke", algo="ddqn", env_overrides={"action_space": "continuous"})


def test_counts_as_people_write_them() -> None:
    assert parse_count("1e6") == 1_000_000
    assert parse_count("2_000_000") == 2_000_000
    assert parse_count("2,048") == 2048
    for bad in ("1.5", "0", "-3", "abc", "inf"):
        with pytest.raises(ValueError):
            parse_count(bad)
    assert parse_config_override("minibatch_size=1_024") == ("minibatch_size", 1024)


def test_resume_takes_the_runs_own_settings() -> None:
    saved = make_config("compare", algo="a2c", num_timesteps=30_000, out="runs/x")
    assert resumed_config(saved) == saved  # --resume alone: nothing falls back to a preset
    longer = resumed_config(saved, num_timesteps=60_000, algo="a2c")
    assert longer.num_timesteps == 60_000 and longer.algo == "a2c"
    moved = resumed_config(saved, out="elsewhere/x")  # a run folder moved to another machine
    assert moved.out == "elsewhere/x"
    with pytest.raises(ConfigError, match="learning_rate: 0.0003 there, 0.0001 now"):
        resumed_config(saved, learning_rate=1e-4)
    with pytest.raises(ConfigError, match="preset"):
        resumed_config(saved, preset="smoke")
    with pytest.raises(ConfigError, match="algo"):
        resumed_config(saved, algo="ppo")
    # Said with the run's file and the options a user has, no internal key ("config resume").
    with pytest.raises(ConfigError) as refused:
        resumed_config(saved, algo="ppo", out="runs/x")
    text = str(refused.value)
    assert text.startswith("runs/x/config.json: the run was trained with other settings (algo:")
    assert "--resume continues it with its own" in text and "config resume" not in text


def test_config_round_trips_through_json() -> None:
    import json

    cfg = make_config("known", env_overrides={"randomize.latency_steps": [0, 2]})
    again = TrainConfig(**json.loads(cfg.to_json()))
    assert again == dataclasses.replace(cfg) and isinstance(again.worlds, tuple)


def test_desired_kl_is_set_by_name_and_not_for_ddqn() -> None:
    assert parse_config_override("desired_kl=0.01") == ("desired_kl", 0.01)
    assert parse_config_override("desired_kl=none") == ("desired_kl", None)
    assert make_config("smoke").desired_kl is None  # the paper's fixed learning rate
    with pytest.raises(ConfigError, match="DDQN") as e:
        make_config("smoke", algo="ddqn", desired_kl=0.01)
    assert e.value.key == "desired_kl"
