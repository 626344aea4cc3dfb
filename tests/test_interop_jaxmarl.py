"""JaxMARL adapter: JaxMARL's interface and auto-reset, per-agent dones, and IPPO updates over it."""

from __future__ import annotations

import importlib
import sys
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from flax import linen as nn

import mjnav.interop.jaxmarl as marl
from mjnav.worlds.schema import World

BEAMS = 16
HORIZON = 24
# Two robots: NavEnv unrolls its restart placement per agent, so fewer agents compile faster.
AGENTS = 2


def _make(small_world: World, module: Any = marl) -> Any:
    return module.MjnavMultiAgentEnv(
        small_world,
        AGENTS,
        config_overrides={"lidar.num_beams": BEAMS, "max_steps": 12},
        episode_steps=HORIZON,
    )


@pytest.fixture(scope="module")
def env(small_world: World) -> Any:
    return _make(small_world)


def _random_actions(env: Any, key: jax.Array) -> dict[str, jax.Array]:
    keys = jax.random.split(key, env.num_agents)
    return {a: env.action_space(a).sample(keys[i]) for i, a in enumerate(env.agents)}


def _rollout(env: Any, steps: int, seed: int = 0) -> list[tuple[Any, ...]]:
    obs, state = env.reset(jax.random.PRNGKey(seed))
    key = jax.random.PRNGKey(seed + 1)
    out = []
    for _ in range(steps):
        key, k_act, k_step = jax.random.split(key, 3)
        obs, state, rew, dones, info = env.step(k_step, state, _random_actions(env, k_act))
        out.append(jax.device_get((obs, state.step, rew, dones, info)))
    return out


def _fresh(obs: np.ndarray) -> bool:
    """Whether an observation is a fresh agent-episode's: its frames are all the same frame."""
    frames = obs[: 4 * BEAMS].reshape(4, BEAMS)
    return bool(np.all(frames == frames[:1]))


def _check_semantics(env: Any) -> None:
    D = 4 * (BEAMS + 5)
    assert env.agents == [f"agent_{i}" for i in range(AGENTS)]
    assert env.observation_space("agent_0").shape == (D,)
    assert env.action_space("agent_1").shape == (2,)
    _, state = env.reset(jax.random.PRNGKey(0))
    world_state = jax.jit(env.get_world_state)(state)
    assert world_state.shape == (AGENTS, env.world_state_size)
    np.testing.assert_array_equal(world_state[:, :AGENTS], np.eye(AGENTS))
    trace = _rollout(env, HORIZON + 2)
    finished = 0
    for t, (obs, step, rew, dones, info) in enumerate(trace, start=1):
        assert set(dones) == {*env.agents, "__all__"} and set(rew) == set(env.agents)
        assert all(np.isfinite(rew[a]) for a in env.agents)
        assert all(np.shape(v) == (AGENTS,) for v in info.values()), (
            "JaxMARL reshapes infos per actor"
        )
        if t == HORIZON:  # the world's horizon: every agent done, the whole world reset
            assert dones["__all__"] and all(dones[a] for a in env.agents) and step == 0
            assert all(_fresh(obs[a]) for a in env.agents)
            continue
        assert not dones["__all__"] and step == t % HORIZON
        for i, a in enumerate(env.agents):
            ended = info["outcome"][i] > 0
            assert bool(dones[a]) == bool(ended)
            assert bool(info["terminated"][i] | info["time_out"][i]) == bool(ended)
            if ended:  # restarted inside NavEnv: the next observation is a new agent-episode's
                finished += 1
                assert _fresh(obs[a])
    assert finished >= 2, "the rollout should see agent-episodes end (max_steps=12)"


def test_interface_and_per_agent_dones(env: Any) -> None:
    _check_semantics(env)
    # Pure in the key: the same keys give the same rollout.
    a, b = _rollout(env, 3, seed=5), _rollout(env, 3, seed=5)
    np.testing.assert_array_equal(a[-1][0]["agent_1"], b[-1][0]["agent_1"])


def test_fallback_without_jaxmarl(small_world: World, monkeypatch: pytest.MonkeyPatch) -> None:
    """The module imports and behaves the same without jaxmarl (what CI without it runs)."""
    for name in [m for m in sys.modules if m == "jaxmarl" or m.startswith("jaxmarl.")]:
        monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.setitem(sys.modules, "jaxmarl", None)
    try:
        fallback = importlib.reload(marl)
        assert not fallback.HAVE_JAXMARL
        _check_semantics(_make(small_world, fallback))
    finally:
        monkeypatch.undo()
        importlib.reload(marl)


# ------------------------------------------------------------------------------------------------
# An IPPO loop in the shape of JaxMARL's baselines/IPPO/ippo_ff_*.py: vmapped reset/step, agents
# batchified into actors, LogWrapper, GAE cut at each actor's own done, clipped PPO updates.


class ActorCritic(nn.Module):
    action_dim: int

    @nn.compact
    def __call__(self, x: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        h = nn.tanh(nn.Dense(32)(x))
        mean = nn.Dense(self.action_dim, kernel_init=nn.initializers.orthogonal(0.01))(h)
        log_std = self.param("log_std", nn.initializers.zeros, (self.action_dim,))
        value = nn.Dense(1)(nn.tanh(nn.Dense(32)(x)))
        return mean, log_std, value.squeeze(-1)


class Transition(NamedTuple):
    done: jax.Array
    action: jax.Array
    value: jax.Array
    reward: jax.Array
    log_prob: jax.Array
    obs: jax.Array
    info: Any


def _batchify(x: dict[str, jax.Array], agents: list[str], num_actors: int) -> jax.Array:
    return jnp.stack([x[a] for a in agents]).reshape((num_actors, -1))


def _unbatchify(x: jax.Array, agents: list[str], num_envs: int, num_agents: int) -> dict:
    x = x.reshape((num_agents, num_envs, -1))
    return {a: x[i] for i, a in enumerate(agents)}


def _log_prob(mean: jax.Array, log_std: jax.Array, a: jax.Array) -> jax.Array:
    return (-0.5 * ((a - mean) / jnp.exp(log_std)) ** 2 - log_std - 0.5 * jnp.log(2 * jnp.pi)).sum(
        -1
    )


def make_train(env: Any, num_envs: int, num_steps: int, num_updates: int, epochs: int = 2):
    if marl.HAVE_JAXMARL:
        from jaxmarl.wrappers.baselines import LogWrapper

        env = LogWrapper(env)
    num_actors = env.num_agents * num_envs
    obs_dim = env.observation_space(env.agents[0]).shape[0]
    act_dim = env.action_space(env.agents[0]).shape[0]
    net = ActorCritic(act_dim)
    tx = optax.chain(optax.clip_by_global_norm(0.5), optax.adam(3e-4))

    def train(rng: jax.Array) -> tuple[Any, dict[str, jax.Array]]:
        rng, k_init, k_reset = jax.random.split(rng, 3)
        params = net.init(k_init, jnp.zeros((obs_dim,)))
        opt_state = tx.init(params)
        obs, env_state = jax.vmap(env.reset)(jax.random.split(k_reset, num_envs))

        def update_step(carry: Any, _: Any) -> tuple[Any, dict[str, jax.Array]]:
            params, opt_state, env_state, last_obs, rng = carry

            def env_step(c: Any, _: Any) -> tuple[Any, Transition]:
                params, env_state, last_obs, rng = c
                rng, k_act, k_step = jax.random.split(rng, 3)
                obs_b = _batchify(last_obs, env.agents, num_actors)
                mean, log_std, value = net.apply(params, obs_b)
                action = mean + jnp.exp(log_std) * jax.random.normal(k_act, mean.shape)
                env_act = _unbatchify(action, env.agents, num_envs, env.num_agents)
                obs, env_state, reward, done, info = jax.vmap(env.step)(
                    jax.random.split(k_step, num_envs), env_state, env_act
                )
                info = jax.tree.map(lambda x: x.reshape((num_actors,)), info)
                tr = Transition(
                    _batchify(done, env.agents, num_actors).squeeze(-1),
                    action,
                    value,
                    _batchify(reward, env.agents, num_actors).squeeze(-1),
                    _log_prob(mean, log_std, action),
                    obs_b,
                    info,
                )
                return (params, env_state, obs, rng), tr

            (_, env_state, last_obs, rng), traj = jax.lax.scan(
                env_step, (params, env_state, last_obs, rng), None, num_steps
            )
            _, _, last_val = net.apply(params, _batchify(last_obs, env.agents, num_actors))

            def gae(carry: Any, tr: Transition) -> tuple[Any, jax.Array]:
                adv, next_val = carry
                delta = tr.reward + 0.99 * next_val * (1 - tr.done) - tr.value
                adv = delta + 0.99 * 0.95 * (1 - tr.done) * adv
                return (adv, tr.value), adv

            _, advantages = jax.lax.scan(
                gae, (jnp.zeros_like(last_val), last_val), traj, reverse=True
            )
            targets = advantages + traj.value

            def loss_fn(p: Any) -> jax.Array:
                mean, log_std, value = net.apply(p, traj.obs)
                ratio = jnp.exp(_log_prob(mean, log_std, traj.action) - traj.log_prob)
                adv = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
                pg = -jnp.minimum(ratio * adv, jnp.clip(ratio, 0.8, 1.2) * adv).mean()
                return pg + 0.5 * ((value - targets) ** 2).mean()

            def epoch(c: Any, _: Any) -> tuple[Any, jax.Array]:
                params, opt_state = c
                loss, grads = jax.value_and_grad(loss_fn)(params)
                updates, opt_state = tx.update(grads, opt_state)
                return (optax.apply_updates(params, updates), opt_state), loss

            (params, opt_state), losses = jax.lax.scan(epoch, (params, opt_state), None, epochs)
            metric = {"loss": losses[-1], "done": traj.done, "info": traj.info}
            return (params, opt_state, env_state, last_obs, rng), metric

        carry, metrics = jax.lax.scan(
            update_step, (params, opt_state, env_state, obs, rng), None, num_updates
        )
        return carry[0], {"init": params, **metrics}

    return train


def test_ippo_updates_run(env: Any) -> None:
    # ~19 s on a 2-core CPU, nearly all of it compiling the whole train loop as one program.
    num_envs, num_steps, num_updates = 2, 16, 3
    params, metrics = jax.jit(make_train(env, num_envs, num_steps, num_updates))(
        jax.random.PRNGKey(0)
    )
    metrics = jax.device_get(metrics)
    assert metrics["loss"].shape == (num_updates,) and np.all(np.isfinite(metrics["loss"]))
    moved = jax.tree.map(
        lambda a, b: float(np.abs(np.asarray(a) - b).max()), params, metrics["init"]
    )
    assert max(jax.tree.leaves(moved)) > 0, "the updates changed no parameter"
    done = metrics["done"]  # [updates, steps, actors]
    assert done.shape == (num_updates, num_steps, num_envs * AGENTS)
    # Per-agent restarts show up as actor dones before the world's horizon (HORIZON > 16 steps).
    assert done[0].any()
    if marl.HAVE_JAXMARL:  # JaxMARL's LogWrapper saw the world's horizon end an episode
        assert metrics["info"]["returned_episode"][1:].any()
