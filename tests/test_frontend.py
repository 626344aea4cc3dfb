"""The lidar front end: all beams cast and observed, the network sees the minimum over windows of
k adjacent beams (``lidar_pool``), identically in JAX, the numpy export and ONNX."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjnav.errors import ConfigError
from mjnav.export import NumpyPolicy, PolicyLayout
from mjnav.export import pool_lidar_min as np_pool
from mjnav.learn import networks
from mjnav.sim.observation import ObsLayout


def _loop_pool(scan: np.ndarray, k: int) -> np.ndarray:
    n = scan.shape[-1]
    return np.stack([scan[..., i : min(i + k, n)].min(-1) for i in range(0, n, k)], -1)


@pytest.mark.parametrize("beams,k", [(1081, 8), (1081, 1), (64, 3), (40, 40)])
def test_pool_is_the_window_minimum(beams: int, k: int):
    scan = np.random.default_rng(beams + k).uniform(0.1, 20.0, (3, 4, beams)).astype(np.float32)
    want = _loop_pool(scan, k)
    assert want.shape == (3, 4, -(-beams // k))
    np.testing.assert_array_equal(np.asarray(networks.pool_lidar_min(jnp.asarray(scan), k)), want)
    np.testing.assert_array_equal(np_pool(scan, k), want)


def test_a_thin_obstacle_seen_by_one_beam_stays_visible():
    scan = np.full((1, 1, 1081), 20.0, np.float32)
    scan[0, 0, 1080] = 0.4  # the last beam, in the padded last window
    scan[0, 0, 517] = 0.7
    pooled = np.asarray(networks.pool_lidar_min(jnp.asarray(scan), 8))
    assert pooled[0, 0, 517 // 8] == pytest.approx(0.7)
    assert pooled[0, 0, -1] == pytest.approx(0.4)
    assert np.sum(pooled < 20.0) == 2


@pytest.mark.parametrize("k", [0, -2, 1.5, True, 70])
def test_bad_window_sizes_are_clear_errors(k):
    with pytest.raises(ConfigError, match="lidar_pool"):
        networks.check_lidar_pool(1081, k)


def test_pooled_network_is_smaller_and_spec_round_trips():
    spec = networks.default_network_spec(1081, 4, lidar_pool=8)
    assert spec["lidar_pool"] == 8
    factory = networks.network_factory_from_spec(spec)
    obs_size = ObsLayout(1081, 4).size
    pooled = factory(obs_size, 2)
    full = networks.make_ppo_networks(obs_size, 2, num_beams=1081, frames=4)
    key = jax.random.PRNGKey(0)
    n_pooled = networks.count_parameters(jax.eval_shape(pooled.policy_network.init, key))
    n_full = networks.count_parameters(jax.eval_shape(full.policy_network.init, key))
    assert n_pooled < 0.25 * n_full
    # An old spec without the key rebuilds the paper's full-scan network.
    old = {k: v for k, v in networks.default_network_spec(1081, 4).items() if k != "lidar_pool"}
    rebuilt = networks.network_factory_from_spec(old)(obs_size, 2)
    assert networks.count_parameters(jax.eval_shape(rebuilt.policy_network.init, key)) == n_full


def test_numpy_policy_matches_jax_with_a_front_end():
    from brax.training.acme import running_statistics, specs

    from mjnav.export import _policy_arrays  # the export's own array extraction

    beams, frames, k = 64, 4, 3
    obs_size = ObsLayout(beams, frames).size
    nets = networks.make_ppo_networks(
        obs_size,
        2,
        running_statistics.normalize,
        num_beams=beams,
        frames=frames,
        lidar_pool=k,
    )
    key = jax.random.PRNGKey(1)
    policy = nets.policy_network.init(key)
    rng = np.random.default_rng(0)
    norm = running_statistics.init_state(specs.Array((obs_size,), jnp.float32))
    batch = jnp.asarray(rng.uniform(0.1, 6.0, (256, obs_size)), jnp.float32)
    norm = running_statistics.update(norm, batch)
    spec = networks.default_network_spec(beams, frames, lidar_pool=k)
    arrays = _policy_arrays(spec, (norm, policy, None))
    layout = PolicyLayout(beams, frames, 270.0, 0.06, 20.0, 0.6, 1.5, lidar_pool=k)
    obs = rng.uniform(0.1, 6.0, (32, obs_size)).astype(np.float32)
    params = nets.policy_network.apply(norm, policy, jnp.asarray(obs))
    want = np.tanh(np.asarray(params)[:, :2])
    got = NumpyPolicy(layout, {**arrays, "lidar_pool": np.asarray(k)}).act(obs)
    np.testing.assert_allclose(got, want, atol=2e-5, rtol=0)


@pytest.mark.parametrize("beams,frames,k", [(1081, 4, 8), (40, 2, 2)])
def test_onnx_front_end_matches_numpy(beams: int, frames: int, k: int):
    ort = pytest.importorskip("onnxruntime")
    from mjnav.interop.onnx import INPUT_NAME, OUTPUT_NAME, build_model

    rng = np.random.default_rng(beams)
    D = ObsLayout(beams, frames).size

    def w(*shape: int) -> np.ndarray:
        return (rng.standard_normal(shape) / np.sqrt(shape[0])).astype(np.float32)

    a: dict[str, np.ndarray] = {
        "obs_mean": rng.uniform(0, 3, D).astype(np.float32),
        "obs_std": rng.uniform(0.3, 2, D).astype(np.float32),
        "num_beams": np.asarray(beams),
        "frames": np.asarray(frames),
        "lidar_pool": np.asarray(k),
        "fov_deg": np.asarray(270.0),
        "range_min": np.asarray(0.06),
        "range_max": np.asarray(20.0),
        "v_max": np.asarray(0.6),
        "w_max": np.asarray(1.5),
    }
    length, channels = -(-beams // k), frames
    for name, (kk, stride, out) in {"conv1": (7, 3, 16), "conv2": (5, 2, 32)}.items():
        a[f"{name}/kernel"] = w(kk, channels, out) * np.float32(np.sqrt(kk))
        a[f"{name}/bias"] = w(out, 1)[:, 0] * np.float32(0.1)
        a[f"{name}/stride"] = np.asarray(stride)
        length, channels = (length - kk) // stride + 1, out
    for name, (n_in, n_out) in {
        "lidar_dense": (length * channels, 256),
        "goal_dir_dense": (2 * frames, 32),
        "goal_dist_dense": (frames, 16),
        "vel_dense": (2 * frames, 32),
        "merge_dense": (336, 384),
        "mean": (384, 2),
    }.items():
        a[f"{name}/kernel"] = w(n_in, n_out)
        a[f"{name}/bias"] = (rng.standard_normal(n_out) * 0.1).astype(np.float32)
    layout = PolicyLayout(beams, frames, 270.0, 0.06, 20.0, 0.6, 1.5, lidar_pool=k)
    want_policy = NumpyPolicy(layout, a)
    obs = (a["obs_mean"] + a["obs_std"] * rng.standard_normal((16, D))).astype(np.float32)
    sess = ort.InferenceSession(
        build_model(a).SerializeToString(), providers=["CPUExecutionProvider"]
    )
    np.testing.assert_allclose(
        sess.run([OUTPUT_NAME], {INPUT_NAME: obs})[0], want_policy.act(obs), atol=1e-5, rtol=0
    )
