"""Double DQN (mjnav.learn.ddqn): loss on a fixed batch, target copies, replay buffer, train loop."""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.base import State

from mjnav.errors import ConfigError
from mjnav.learn import ddqn, networks

BEAMS, FRAMES = 16, 2
OBS = networks.observation_size_for(BEAMS, FRAMES)
CONFIG = ddqn.DDQNConfig(
    num_beams=BEAMS,
    frames=FRAMES,
    buffer_size=512,
    min_replay_size=64,
    epsilon_decay_steps=1_000,
    num_timesteps=8 * 40,
    steps_per_log=20,
)


def _batch(seed: int, n: int = 64) -> ddqn.Transition:
    rng = np.random.default_rng(seed)
    discount = (rng.random(n) > 0.2).astype(np.float32)
    return ddqn.Transition(
        obs=jnp.asarray(rng.uniform(0, 2, (n, OBS)), jnp.float32),
        action=jnp.asarray(rng.integers(0, 10, n), jnp.int32),
        reward=jnp.asarray(rng.normal(size=n), jnp.float32),
        discount=jnp.asarray(discount),
        next_obs=jnp.asarray(rng.uniform(0, 2, (n, OBS)), jnp.float32),
        weight=jnp.ones(n, jnp.float32),
    )


def _equal(a: object, b: object) -> bool:
    leaves = jax.tree_util.tree_leaves(jax.tree_util.tree_map(jnp.array_equal, a, b))
    return all(bool(x) for x in leaves)


def test_paper_defaults() -> None:
    c = ddqn.DDQNConfig()
    assert (c.learning_rate, c.gamma, c.batch_size, c.target_update_period) == (
        5e-5,
        0.95,
        64,
        250,
    )
    assert c.num_actions == 10 and c.obs_size == 4 * (1081 + 5)
    with pytest.raises(ConfigError, match="min_replay_size"):
        ddqn.DDQNConfig(batch_size=64, min_replay_size=10)


def test_loss_decreases_and_target_copies_every_250_steps() -> None:
    """On one fixed batch the loss falls; the target equals the online net only at 250, 500."""
    state = ddqn.init(jax.random.PRNGKey(0), OBS, CONFIG)
    batch = _batch(0)
    initial = state.params

    def run(state: ddqn.TrainState, n: int) -> tuple[ddqn.TrainState, dict]:
        return jax.lax.scan(lambda s, _: ddqn.update(s, batch), state, None, length=n)

    run = jax.jit(run, static_argnums=1)
    state, m1 = run(state, 249)
    assert int(state.grad_steps) == 249
    assert _equal(state.target_params, initial)  # not copied yet
    assert not _equal(state.params, initial)
    state, m2 = run(state, 1)
    assert int(state.grad_steps) == 250
    assert _equal(state.target_params, state.params)  # copied at step 250
    state, m3 = run(state, 249)
    assert not _equal(state.target_params, state.params)  # frozen between copies
    state, _ = run(state, 1)
    assert _equal(state.target_params, state.params)  # and again at 500

    losses = np.concatenate([m1["loss"], m2["loss"], m3["loss"]])
    assert np.all(np.isfinite(losses))
    # The target is fixed over steps 1..249, so the regression problem is too (paper lr 5e-5).
    assert losses[248] < 0.75 * losses[0], (losses[0], losses[248])


def test_double_dqn_target() -> None:
    """The target uses the online argmax and the target network's value of it."""
    config = dataclasses.replace(CONFIG, gamma=0.5)
    state = ddqn.init(jax.random.PRNGKey(1), OBS, config)
    # Give the target network different parameters so the two roles are distinguishable.
    target = ddqn.init(jax.random.PRNGKey(2), OBS, config).params
    state = state.replace(target_params=target)
    batch = _batch(3, n=8)
    _, metrics = ddqn._loss(state.params, target, state.normalizer_params, batch, config)
    net = ddqn.make_network(config)
    a_star = jnp.argmax(net.apply(None, state.params, batch.next_obs), -1)
    q_t = net.apply(None, target, batch.next_obs)[jnp.arange(8), a_star]
    expected = batch.reward + 0.5 * batch.discount * q_t
    np.testing.assert_allclose(metrics["target_mean"], expected.mean(), rtol=1e-5)


def test_weighted_transitions_are_ignored() -> None:
    state = ddqn.init(jax.random.PRNGKey(0), OBS, CONFIG)
    batch = _batch(4)
    garbage = batch.replace(
        reward=batch.reward.at[:8].set(1e4), weight=batch.weight.at[:8].set(0.0)
    )
    args = (state.params, state.target_params, state.normalizer_params)
    loss = jax.jit(ddqn._loss, static_argnums=4)  # op by op, each operation would compile alone
    full = loss(*args, garbage, CONFIG)[0]
    clean = loss(*args, jax.tree_util.tree_map(lambda x: x[8:], batch), CONFIG)[0]
    np.testing.assert_allclose(full, clean, rtol=1e-5)


def test_buffer_wraps_and_samples_uniformly() -> None:
    buf = ddqn.buffer_init(10, 3)
    for i in range(4):  # 4 batches of 4 -> 16 writes into 10 slots
        obs = jnp.full((4, 3), float(i))
        t = ddqn.Transition(
            obs=obs,
            action=jnp.arange(4, dtype=jnp.int32) + 4 * i,
            reward=jnp.zeros(4),
            discount=jnp.ones(4),
            next_obs=obs,
            weight=jnp.ones(4),
        )
        buf = ddqn.buffer_add(buf, t)
    assert int(buf.size) == 10 and int(buf.insert_pos) == 6
    # The 10 newest actions (6..15) are stored; the oldest 6 were overwritten.
    assert sorted(np.asarray(buf.data.action).tolist()) == list(range(6, 16))
    sample = ddqn.buffer_sample(buf, jax.random.PRNGKey(0), 5000)
    counts = np.bincount(np.asarray(sample.action) - 6, minlength=10)
    assert counts.min() > 400 and counts.max() < 600
    assert sample.obs.dtype == jnp.float32


def test_buffer_float16_storage() -> None:
    buf = ddqn.buffer_init(4, 3, "float16")
    t = ddqn.Transition(
        obs=jnp.full((2, 3), 1.5),
        action=jnp.zeros(2, jnp.int32),
        reward=jnp.ones(2),
        discount=jnp.ones(2),
        next_obs=jnp.full((2, 3), 2.5),
        weight=jnp.ones(2),
    )
    buf = ddqn.buffer_add(buf, t)
    assert buf.data.obs.dtype == jnp.float16
    sample = ddqn.buffer_sample(buf, jax.random.PRNGKey(0), 3)
    assert sample.obs.dtype == jnp.float32
    np.testing.assert_array_equal(sample.next_obs, 2.5)


def test_epsilon_schedule_and_act() -> None:
    assert float(ddqn.epsilon_at(CONFIG, 0)) == pytest.approx(1.0)
    assert float(ddqn.epsilon_at(CONFIG, 500)) == pytest.approx(0.525)
    assert float(ddqn.epsilon_at(CONFIG, 10**6)) == pytest.approx(0.05)
    state = ddqn.init(jax.random.PRNGKey(0), OBS, CONFIG)
    obs = _batch(5, n=256).obs
    params = (state.normalizer_params, state.params)
    act = jax.jit(ddqn.act, static_argnames="config")
    greedy = act(params, obs, jax.random.PRNGKey(1), 0.0, config=CONFIG)
    q = ddqn.make_network(CONFIG).apply(None, state.params, obs)
    np.testing.assert_array_equal(greedy, jnp.argmax(q, -1))
    random = act(params, obs, jax.random.PRNGKey(1), 1.0, config=CONFIG)
    assert random.dtype == jnp.int32 and len(np.unique(np.asarray(random))) == 10


class _FakeBatchedEnv:
    """Batched brax-style env of A agents with the mjnav observation layout.

    Reward 1 when the action equals the index of the largest of the first 10 lidar entries.
    Agents restart on their own: a terminal when they pick action 9, a timeout after 5 steps.
    """

    def __init__(self, num_agents: int = 8, final_obs: bool = False) -> None:
        self.num_agents = num_agents
        self.final_obs = final_obs

    def _obs(self, key: jax.Array) -> jax.Array:
        return jax.random.uniform(key, (self.num_agents, OBS))

    def reset(self, rng: jax.Array) -> State:
        zeros = jnp.zeros(self.num_agents)
        obs = self._obs(rng)
        info = {"rng": rng, "steps": jnp.zeros(self.num_agents, jnp.int32), "truncation": zeros}
        info["parked"] = jnp.arange(self.num_agents) == 0  # agent 0 never really plays
        if self.final_obs:
            info["final_obs"] = obs
        return State(None, obs, zeros, zeros, {}, info)

    def step(self, state: State, action: jax.Array) -> State:
        assert action.shape == (self.num_agents,)
        key, sub = jax.random.split(state.info["rng"])
        reward = (action == jnp.argmax(state.obs[:, :10], -1)).astype(jnp.float32)
        steps = state.info["steps"] + 1
        terminal = action == 9
        timeout = (steps >= 5) & ~terminal
        done = terminal | timeout
        info = {
            "rng": key,
            "steps": jnp.where(done, 0, steps),
            "truncation": timeout.astype(jnp.float32),
            "parked": state.info["parked"],
        }
        obs = self._obs(sub)
        if self.final_obs:
            # A recognisable "pre-reset" observation: the trainer must store it as next_obs.
            info["final_obs"] = obs + 100.0
        return state.replace(obs=obs, reward=reward, done=done.astype(jnp.float32), info=info)


def test_train_runs_on_fake_env() -> None:
    reports: list[tuple[int, dict[str, float]]] = []
    state, metrics = ddqn.train(
        _FakeBatchedEnv(8),
        CONFIG,
        jax.random.PRNGKey(0),
        progress_fn=lambda step, m: reports.append((step, m)),
    )
    # 320 transitions = 2 chunks of 20 batched steps of 8 agents.
    assert [step for step, _ in reports] == [160, 320]
    assert int(state.env_steps) == 320
    # Learning starts once 64 transitions are stored (after 8 steps): 40 - 7 = 33 updates.
    assert int(state.grad_steps) == 33
    assert int(state.buffer.size) == 320
    assert metrics["episodes"] > 0 and metrics["timeouts"] > 0
    assert np.isfinite(metrics["loss"]) and metrics["loss"] > 0
    assert 0.05 <= metrics["epsilon"] < 1.0
    # Timeouts are masked out of the loss, terminals have discount 0, the rest discount 1.
    n = int(state.buffer.size)
    data = jax.tree_util.tree_map(lambda x: np.asarray(x[:n]), state.buffer.data)
    assert np.all(data.weight[data.discount == 0] == 1)
    assert 0 < (data.weight == 0).sum() < n
    assert np.all(data.discount[data.weight == 0] == 1)  # a timeout is not a terminal
    np.testing.assert_array_equal(data.action[data.discount == 0], 9)
    # The greedy policy acts through brax's make_policy convention.
    policy = ddqn.make_policy(CONFIG)((state.normalizer_params, state.params), deterministic=True)
    actions, extras = policy(jnp.zeros((3, OBS)), jax.random.PRNGKey(0))
    assert actions.shape == (3,) and extras == {}


def test_train_uses_final_obs_and_ignore_key() -> None:
    config = dataclasses.replace(
        CONFIG, final_obs_key="final_obs", ignore_key="parked", num_timesteps=8 * 20
    )
    state, _ = ddqn.train(_FakeBatchedEnv(8, final_obs=True), config, jax.random.PRNGKey(1))
    n = int(state.buffer.size)
    data = jax.tree_util.tree_map(lambda x: np.asarray(x[:n]), state.buffer.data)
    # Slots are written agent by agent (8 per step): agent 0 is "parked" and ignored; every
    # other transition, timeouts included, is kept and bootstraps from final_obs.
    np.testing.assert_array_equal(data.weight[0::8], 0.0)
    np.testing.assert_array_equal(np.delete(data.weight, np.s_[0::8]), 1.0)
    ended = data.next_obs.min(-1) >= 100.0
    assert ended.sum() > 0
    # Exactly the finished transitions (terminals and timeouts) got the pre-reset obs.
    timeouts = (data.discount == 1) & ended
    assert timeouts.sum() > 0
    assert np.all(data.next_obs[~ended] < 1.0)


class _BanditEnv:
    """Contextual bandit: action 2 pays 1 when the first goal_dir entry exceeds 0.5, else 5."""

    def __init__(self, num_agents: int = 64) -> None:
        self.num_agents = num_agents

    @staticmethod
    def best_action(obs: jax.Array) -> jax.Array:
        return jnp.where(obs[..., FRAMES * BEAMS] > 0.5, 2, 5)

    def _obs(self, key: jax.Array) -> jax.Array:
        return jax.random.uniform(key, (self.num_agents, OBS))

    def reset(self, rng: jax.Array) -> State:
        zeros = jnp.zeros(self.num_agents)
        return State(None, self._obs(rng), zeros, zeros, {}, {"rng": rng, "truncation": zeros})

    def step(self, state: State, action: jax.Array) -> State:
        key, sub = jax.random.split(state.info["rng"])
        reward = (action == self.best_action(state.obs)).astype(jnp.float32)
        zeros = jnp.zeros(self.num_agents)
        info = {"rng": key, "truncation": zeros}
        return state.replace(obs=self._obs(sub), reward=reward, done=zeros, info=info)


def test_train_learns_a_contextual_bandit() -> None:
    config = dataclasses.replace(
        CONFIG,
        learning_rate=5e-4,
        gamma=0.0,
        buffer_size=10_000,
        min_replay_size=500,
        epsilon_decay_steps=6_000,
        num_timesteps=64 * 200,
        steps_per_log=100,
    )
    state, metrics = ddqn.train(_BanditEnv(64), config, jax.random.PRNGKey(0))
    policy = ddqn.make_policy(config)((state.normalizer_params, state.params), deterministic=True)
    obs = jax.random.uniform(jax.random.PRNGKey(5), (1000, OBS))
    actions, _ = policy(obs, jax.random.PRNGKey(0))
    accuracy = float(jnp.mean(actions == _BanditEnv.best_action(obs)))
    assert accuracy > 0.85, accuracy  # chance is 0.1
    assert metrics["reward_per_step"] > 0.6


@pytest.mark.slow
def test_ddqn_run_trains_its_budget_and_reads_like_a_ppo_run(tmp_path) -> None:
    """``mjnav train --algo ddqn --timesteps 2048``: about 2048 agent-steps (not a 64,000-step
    chunk), one curve line per log interval, and a run that load_run / make_policy / ship_policy
    read like a PPO run (network.json, params.msgpack); --resume says it cannot."""
    from mjnav.learn.config import make_config
    from mjnav.learn.loop import train_ddqn
    from mjnav.learn.runs import load_run, make_policy, ship_policy

    cfg = make_config(
        "smoke",
        algo="ddqn",
        worlds=("tube:2:4",),
        num_timesteps=2048,
        num_evals=8,
        out=str(tmp_path / "ddqn"),
    )
    state, spec, records = train_ddqn(cfg, log=lambda s: None)
    assert 2048 <= int(state.env_steps) < 2048 + 8 * 64  # whole log intervals of 8 agents
    assert len(records) == 8 and records[-1]["agent_steps"] == int(state.env_steps)
    curve = (tmp_path / "ddqn" / "progress.jsonl").read_text().splitlines()
    assert len(curve) == 8 and {"agent_steps", "episode/goal_rate"} <= set(json.loads(curve[0]))
    _, spec2, params = load_run(tmp_path / "ddqn")
    assert spec2 == spec and spec["action_space"] == "discrete"
    obs = jnp.zeros((3, networks.observation_size_for(cfg.num_beams, 4)))
    act = make_policy(spec2, params, obs.shape[-1])(obs, jax.random.PRNGKey(0))
    assert act.shape == (3,) and act.dtype == jnp.int32
    shipped = ship_policy(tmp_path / "ddqn", tmp_path / "ship")
    _, _, shipped_params = load_run(shipped)
    act2 = make_policy(spec2, shipped_params, obs.shape[-1])(obs, jax.random.PRNGKey(0))
    np.testing.assert_array_equal(np.asarray(act), np.asarray(act2))
    with pytest.raises(ConfigError, match="cannot be resumed"):
        train_ddqn(cfg, resume=True, log=lambda s: None)
