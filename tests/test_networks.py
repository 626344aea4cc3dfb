"""Tests of mjnav.learn.networks: shapes, parameter count, JSON spec, distributions, brax PPO."""

from __future__ import annotations

import functools
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.base import Env, State
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import train as ppo

from mjnav.errors import ConfigError
from mjnav.learn import networks
from mjnav.learn.config import make_config as make_config

BEAMS, FRAMES = 64, 4
OBS = networks.observation_size_for(BEAMS, FRAMES)
BATCH_SHAPES = [(), (2, 5)]


def _obs(shape: tuple[int, ...], seed: int = 0, size: int = OBS) -> jax.Array:
    return jax.random.uniform(jax.random.PRNGKey(seed), shape + (size,), minval=0.0, maxval=5.0)


def _nets(action_space: str = "continuous", **kw: object) -> ppo_networks.PPONetworks:
    spec = networks.default_network_spec(BEAMS, FRAMES, action_space) | kw
    action_size = 2 if action_space == "continuous" else 10
    return networks.network_factory_from_spec(spec)((OBS,), action_size)


def _torso_count(beams: int, frames: int) -> int:
    """Analytic parameter count of the torso (VALID padding)."""
    l1 = (beams - 7) // 3 + 1
    l2 = (l1 - 5) // 2 + 1
    conv = (7 * frames * 16 + 16) + (5 * 16 * 32 + 32)
    lidar_dense = l2 * 32 * 256 + 256
    small = (2 * frames * 32 + 32) + (frames * 16 + 16) + (2 * frames * 32 + 32)
    merge = (256 + 32 + 16 + 32) * 384 + 384
    return conv + lidar_dense + small + merge


@functools.cache
def _nets_and_params(action_space: str) -> tuple[ppo_networks.PPONetworks, object, object]:
    """Networks and (jit-initialised) params, shared by tests to save compile time."""
    nets = _nets(action_space)
    pp = jax.jit(nets.policy_network.init)(jax.random.PRNGKey(0))
    vp = jax.jit(nets.value_network.init)(jax.random.PRNGKey(1))
    return nets, pp, vp


@pytest.mark.parametrize("action_space", ["continuous", "discrete"])
def test_policy_and_value_shapes(action_space: str) -> None:
    nets, pp, vp = _nets_and_params(action_space)
    make_policy = ppo_networks.make_inference_fn(nets, compute_value=True)

    @jax.jit
    def run(obs: jax.Array) -> tuple:
        logits = nets.policy_network.apply(None, pp, obs)
        value = nets.value_network.apply(None, vp, obs)
        # brax's inference fn: sample, postprocess, log_prob; and the deterministic mode.
        action, extras = make_policy((None, pp, vp))(obs, jax.random.PRNGKey(1))
        greedy, _ = make_policy((None, pp, vp), deterministic=True)(obs, jax.random.PRNGKey(1))
        return logits, value, action, extras, greedy

    param_size = 4 if action_space == "continuous" else 10
    assert nets.parametric_action_distribution.param_size == param_size
    for batch_shape in BATCH_SHAPES:
        logits, value, action, extras, greedy = run(_obs(batch_shape))
        assert logits.shape == batch_shape + (param_size,)
        assert value.shape == batch_shape
        assert np.all(np.isfinite(np.asarray(logits))) and np.all(np.isfinite(np.asarray(value)))
        if action_space == "continuous":
            assert action.shape == batch_shape + (2,)
            assert np.all(np.abs(np.asarray(action)) <= 1.0)  # env maps [-1, 1] to the limits
            assert greedy.shape == batch_shape + (2,)
        else:
            assert action.shape == batch_shape and action.dtype == jnp.int32
            assert np.all((np.asarray(action) >= 0) & (np.asarray(action) < 10))
            np.testing.assert_array_equal(greedy, jnp.argmax(logits, -1))
        assert extras["log_prob"].shape == batch_shape
        assert extras["value"].shape == batch_shape


def test_batch_dims_do_not_change_results() -> None:
    """A [2, 5] batch gives exactly what the 10 observations give one by one."""
    nets, pp, _ = _nets_and_params("continuous")
    apply = jax.jit(functools.partial(nets.policy_network.apply, None, pp))
    obs = _obs((2, 5))
    batched = apply(obs).reshape(10, -1)
    single = jnp.stack([apply(o) for o in obs.reshape(10, -1)])
    np.testing.assert_allclose(batched, single, rtol=1e-5, atol=1e-6)


def test_policy_and_value_have_separate_params() -> None:
    _, pp, vp = _nets_and_params("continuous")
    assert "torso" in pp["params"] and "torso" in vp["params"]
    assert set(pp["params"]) == {"torso", "mean", "raw_std"}
    assert set(vp["params"]) == {"torso", "value"}


def test_q_network_shapes() -> None:
    q = networks.make_q_network(BEAMS, FRAMES, num_actions=10)
    params = jax.jit(q.init)(jax.random.PRNGKey(0))
    apply = jax.jit(functools.partial(q.apply, None, params))
    for batch_shape in BATCH_SHAPES:
        assert apply(_obs(batch_shape)).shape == batch_shape + (10,)


def test_parameter_count_at_1081_beams() -> None:
    torso = _torso_count(1081, 4)
    assert torso == 1_591_552
    counts = networks.ppo_parameter_counts(networks.default_network_spec(1081, 4))
    # continuous head: mean Dense(384 -> 2) + 2 learned std parameters.
    assert counts["policy"] == torso + 384 * 2 + 2 + 2
    assert counts["value"] == torso + 384 + 1
    q = networks.make_q_network(1081, 4)
    q_count = networks.count_parameters(jax.eval_shape(q.init, jax.random.PRNGKey(0)))
    assert q_count == torso + 384 * 10 + 10
    print(
        f"\nparameters at 1081 beams: torso {torso}, policy {counts['policy']}, "
        f"value {counts['value']}, Q {q_count}"
    )
    # The paper reports ~1.5 M; the Dense(5696 -> 256) on the flattened conv output dominates.
    assert 1.4e6 < counts["policy"] < 1.8e6


def test_spec_json_round_trip_rebuilds_identical_networks() -> None:
    for action_space in ("continuous", "discrete"):
        spec = networks.default_network_spec(BEAMS, FRAMES, action_space)
        restored = json.loads(json.dumps(spec))
        assert restored == spec
        a = networks.network_factory_from_spec(spec)((OBS,), 2)
        b = networks.network_factory_from_spec(restored)((OBS,), 2)
        _, pp, vp = _nets_and_params(action_space)
        # Same param tree structure (so a checkpoint loads) and identical outputs.
        pb = jax.eval_shape(b.policy_network.init, jax.random.PRNGKey(9))
        assert jax.tree_util.tree_structure(pp) == jax.tree_util.tree_structure(pb)
        obs = _obs((7,))

        for net_a, net_b, params in (
            (a.policy_network, b.policy_network, pp),
            (a.value_network, b.value_network, vp),
        ):
            np.testing.assert_array_equal(
                net_a.apply(None, params, obs), net_b.apply(None, params, obs)
            )
        assert type(a.parametric_action_distribution) is type(b.parametric_action_distribution)


def test_spec_rejects_bad_input() -> None:
    spec = networks.default_network_spec(BEAMS, FRAMES)
    with pytest.raises(ConfigError, match="unknown key"):
        networks.network_factory_from_spec(spec | {"hidden": 3})
    with pytest.raises(ConfigError, match="wrong type"):
        networks.network_factory_from_spec(spec | {"num_beams": "64"})
    with pytest.raises(ConfigError, match="version"):
        networks.network_factory_from_spec(spec | {"version": 99})
    with pytest.raises(ConfigError, match="observation size"):
        networks.network_factory_from_spec(spec)((OBS + 1,), 2)


def test_normalisation_is_applied() -> None:
    """With brax's normaliser the network sees (obs - mean) / std."""
    nets = networks.network_factory_from_spec(networks.default_network_spec(BEAMS, FRAMES))(
        (OBS,), 2, preprocess_observations_fn=running_statistics.normalize
    )
    _, pp, _ = _nets_and_params("continuous")
    obs = _obs((32,))
    stats = running_statistics.init_state(specs.Array((OBS,), jnp.dtype("float32")))
    stats = running_statistics.update(stats, obs)
    raw = networks.make_ppo_networks((OBS,), 2, num_beams=BEAMS, frames=FRAMES)
    expected = raw.policy_network.apply(None, pp, (obs - stats.mean) / stats.std)
    np.testing.assert_allclose(nets.policy_network.apply(stats, pp, obs), expected, atol=1e-5)


def test_continuous_initial_std() -> None:
    """The pre-tanh std starts at init_noise_std (exactly for "param", about for "head")."""
    nets, pp, _ = _nets_and_params("continuous")  # std_type "param", init_noise_std 1.0
    dist = nets.parametric_action_distribution.create_dist(
        nets.policy_network.apply(None, pp, _obs((4,)))
    )
    np.testing.assert_allclose(dist.scale, 1.0, atol=1e-6)
    # The head's std output is its offset plus a small (gain 0.01) random term.
    nets = _nets(std_type="head", init_noise_std=0.5)
    pp = jax.jit(nets.policy_network.init)(jax.random.PRNGKey(0))
    params = jax.jit(nets.policy_network.apply)(None, pp, _obs((4,)))
    dist = nets.parametric_action_distribution.create_dist(params)
    assert dist.scale.shape == (4, 2)
    np.testing.assert_allclose(dist.scale, 0.5, atol=0.05)


def test_categorical_distribution() -> None:
    dist = networks.CategoricalDistribution(10)
    logits = jax.random.normal(jax.random.PRNGKey(0), (6, 10)) * 2.0
    probs = jax.nn.softmax(logits)
    all_actions = jnp.broadcast_to(jnp.arange(10), (6, 10))
    log_probs = jax.vmap(lambda a: dist.log_prob(logits, a), in_axes=1, out_axes=1)(all_actions)
    np.testing.assert_allclose(jnp.exp(log_probs).sum(-1), 1.0, rtol=1e-5)
    np.testing.assert_allclose(jnp.exp(log_probs), probs, rtol=1e-5)
    entropy = dist.entropy(logits, jax.random.PRNGKey(1))
    np.testing.assert_allclose(entropy, -(probs * jnp.log(probs)).sum(-1), rtol=1e-5)
    uniform = dist.entropy(jnp.zeros((3, 10)), jax.random.PRNGKey(1))
    np.testing.assert_allclose(uniform, math.log(10), rtol=1e-6)
    np.testing.assert_array_equal(dist.mode(logits), jnp.argmax(logits, -1))
    # Sample frequencies follow the probabilities.
    keys = jax.random.split(jax.random.PRNGKey(2), 20000)
    samples = jax.vmap(lambda k: dist.sample(logits[0], k))(keys)
    freq = jnp.bincount(samples, length=10) / samples.shape[0]
    np.testing.assert_allclose(freq, probs[0], atol=0.015)
    # KL(p || p) = 0 and KL >= 0.
    d_new, d_old = dist.create_dist(logits), dist.create_dist(logits[::-1])
    np.testing.assert_allclose(d_new.kl_divergence(d_new), 0.0, atol=1e-6)
    assert np.all(np.asarray(d_new.kl_divergence(d_old)) >= -1e-6)


class _TinyNavEnv(Env):
    """Single-env brax Env with the mjnav observation layout: reward for steering to the goal.

    ``brax...ppo.train`` wraps it (episode limit, auto-reset, vmap) like any brax env.
    """

    def __init__(self, action_space: str, beams: int = 16, frames: int = 2) -> None:
        self._action_space = action_space
        self._obs_size = networks.observation_size_for(beams, frames)

    @property
    def observation_size(self) -> int:
        return self._obs_size

    @property
    def action_size(self) -> int:
        return 2 if self._action_space == "continuous" else 10

    @property
    def backend(self) -> str:
        return "generalized"

    def _observe(self, key: jax.Array) -> jax.Array:
        return jax.random.uniform(key, (self._obs_size,), minval=-1.0, maxval=1.0)

    def reset(self, rng: jax.Array) -> State:
        obs = self._observe(rng)
        zero = jnp.zeros(())
        return State(None, obs, zero, zero, {}, {"rng": rng})

    def step(self, state: State, action: jax.Array) -> State:
        key, sub = jax.random.split(state.info["rng"])
        if self._action_space == "continuous":
            reward = -jnp.sum((action - state.obs[-2:]) ** 2)
        else:
            reward = (action == 3).astype(jnp.float32)
        info = {**state.info, "rng": key}
        return state.replace(obs=self._observe(sub), reward=reward, info=info)


@pytest.fixture
def brax_jax_shim(monkeypatch: pytest.MonkeyPatch) -> None:
    """brax 0.14.2's PPO calls ``jax.device_put_replicated``, which jax 0.10 removed from the
    public namespace (the implementation is still in ``jax._src.api``); restore it for the test.
    """
    if not hasattr(jax, "device_put_replicated"):
        from jax._src import api

        monkeypatch.setattr(jax, "device_put_replicated", api.device_put_replicated, raising=False)


@pytest.mark.parametrize("action_space", ["continuous", "discrete"])
def test_brax_ppo_train_runs(action_space: str, brax_jax_shim: None) -> None:
    """The factory plugs into brax's PPO trainer (normalised observations, tiny budget)."""
    spec = networks.default_network_spec(16, 2, action_space)
    _, params, metrics = ppo.train(
        environment=_TinyNavEnv(action_space),
        num_timesteps=256,
        episode_length=8,
        num_envs=8,
        batch_size=8,
        num_minibatches=2,
        unroll_length=8,
        num_updates_per_batch=1,
        normalize_observations=True,
        num_evals=1,
        run_evals=False,  # the eval unroll is brax's own code; skip its compile
        network_factory=networks.network_factory_from_spec(spec),
        seed=0,
    )
    del metrics
    normalizer, policy, value = params
    assert "torso" in policy["params"] and "torso" in value["params"]
    assert int(normalizer.count) > 0  # brax updated the running observation statistics
    leaves = jax.tree_util.tree_leaves((policy, value))
    assert all(np.all(np.isfinite(np.asarray(x))) for x in leaves)


def test_factory_is_partial_of_make_ppo_networks() -> None:
    factory = networks.network_factory_from_spec(networks.default_network_spec(BEAMS, FRAMES))
    assert isinstance(factory, functools.partial)
    assert factory.func is networks.make_ppo_networks


def test_bfloat16_torso_matches_float32_with_float32_outputs() -> None:
    """bfloat16 arithmetic keeps the parameter tree, returns float32 and stays near float32."""
    n = 64
    size = networks.observation_size_for(n, 4)
    nets = {
        dt: networks.network_factory_from_spec(
            networks.default_network_spec(n, 4, "continuous", dt)
        )(size, 2, preprocess_observations_fn=running_statistics.normalize)
        for dt in ("float32", "bfloat16")
    }
    # The float32 policy's parameters of the tests above (the same network; jit-initialised once).
    assert n == BEAMS and networks.observation_size_for(n, 4) == OBS
    params = _nets_and_params("continuous")[1]
    norm = running_statistics.init_state(jax.ShapeDtypeStruct((size,), jnp.float32))
    obs = jax.random.uniform(jax.random.PRNGKey(1), (8, size), minval=0.0, maxval=5.0)
    # Jitted (one program each; op by op, every layer's operations would compile one by one).
    ref = jax.jit(nets["float32"].policy_network.apply)(norm, params, obs)
    low = jax.jit(nets["bfloat16"].policy_network.apply)(norm, params, obs)
    assert low.dtype == jnp.float32
    assert jax.tree_util.tree_structure(
        jax.eval_shape(nets["bfloat16"].policy_network.init, jax.random.PRNGKey(0))
    ) == jax.tree_util.tree_structure(params)
    np.testing.assert_allclose(
        np.asarray(low), np.asarray(ref), atol=2e-2 * float(jnp.abs(ref).max()) + 1e-3
    )


def test_unknown_compute_dtype_is_refused() -> None:
    with pytest.raises(ConfigError, match="compute_dtype"):
        make_config("smoke", compute_dtype="float8")
