"""Policy export: numpy vs JAX policy parity, observation builder vs the env, errors."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjnav.cli.export_policy import register
from mjnav.errors import MjnavError
from mjnav.export import (
    LaserScan,
    NumpyPolicy,
    ObservationBuilder,
    PolicyLayout,
    _conv1d_valid,
    export_numpy,
)

REPO = Path(__file__).resolve().parents[1]
PARITY_ATOL = 1e-5


def _random_params(num_beams: int, seed: int) -> tuple[dict[str, Any], Any]:
    """(spec, brax params) with a real random init and a non-trivial normaliser.

    The mean head's 0.01 init gain would keep every action near 0, where tanh is linear and a
    parity check learns little; scaling the head spreads the actions over (-1, 1).
    """
    from brax.training.acme import running_statistics

    from mjnav.learn.networks import default_network_spec, network_factory_from_spec
    from mjnav.learn.runs import param_template

    spec = default_network_spec(num_beams=num_beams, frames=4)
    factory = network_factory_from_spec(spec)
    D = 4 * (num_beams + 5)
    normalizer, _, _ = param_template(factory, D)
    nets = factory(D, 2, preprocess_observations_fn=running_statistics.normalize)
    k_pol, k_val, k_mean, k_std = jax.random.split(jax.random.PRNGKey(seed), 4)
    policy = nets.policy_network.init(k_pol)
    policy["params"]["mean"]["kernel"] = policy["params"]["mean"]["kernel"] * 40.0
    value = nets.value_network.init(k_val)
    normalizer = normalizer.replace(
        mean=jax.random.uniform(k_mean, (D,), minval=-1.0, maxval=3.0),
        std=jax.random.uniform(k_std, (D,), minval=0.2, maxval=2.0),
    )
    return spec, (normalizer, policy, value)


def _make_run(tmp: Path, num_beams: int, seed: int = 0) -> Path:
    from mjnav.learn.config import make_config
    from mjnav.learn.runs import save_run

    spec, params = _random_params(num_beams, seed)
    cfg = make_config("smoke", num_beams=num_beams, out=str(tmp))
    return save_run(tmp, cfg, params, spec, records=[])


def _random_obs(policy: NumpyPolicy, n: int, seed: int) -> np.ndarray:
    """Observations around the normaliser's statistics (lidar-like ranges included)."""
    rng = np.random.default_rng(seed)
    lay = policy.layout
    obs = rng.uniform(-1.0, 3.0, (n, lay.observation_size))
    obs[:, : lay.frames * lay.num_beams] = rng.uniform(0.06, 5.0, (n, lay.frames * lay.num_beams))
    return obs.astype(np.float32)


def _jax_actions(run: Path, obs: np.ndarray) -> np.ndarray:
    from mjnav.learn.runs import load_run, make_policy

    _, spec, params = load_run(run)
    policy = jax.jit(make_policy(spec, params, obs.shape[-1], deterministic=True))
    return np.asarray(policy(jnp.asarray(obs), jax.random.PRNGKey(0)))


@pytest.fixture(scope="module")
def run64(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _make_run(tmp_path_factory.mktemp("run64"), 64)


@pytest.fixture(scope="module")
def npz64(run64: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export_numpy(run64, tmp_path_factory.mktemp("export") / "policy.npz")


def test_parity_64_beams(run64: Path, npz64: Path) -> None:
    policy = NumpyPolicy.load(npz64)
    obs = _random_obs(policy, 512, seed=1)
    a_jax = _jax_actions(run64, obs)
    a_np = policy.act(obs)
    assert a_np.shape == (512, 2) and a_np.dtype == np.float32
    err = np.abs(a_np - a_jax).max()
    assert err < PARITY_ATOL, err
    # The actions are spread out, so the check covers the whole tanh, not just its linear part.
    assert a_jax.std() > 0.2 and np.abs(a_jax).max() > 0.8
    # One observation gives one action; float64 compute agrees as well.
    np.testing.assert_allclose(policy.act(obs[3]), a_jax[3], atol=PARITY_ATOL)
    np.testing.assert_allclose(
        NumpyPolicy.load(npz64, dtype=np.float64).act(obs), a_jax, atol=PARITY_ATOL
    )


def test_parity_1081_beams(tmp_path: Path) -> None:
    run = _make_run(tmp_path / "run", 1081, seed=3)
    policy = NumpyPolicy.load(export_numpy(run, tmp_path / "p.npz"))
    obs = _random_obs(policy, 64, seed=2)
    err = np.abs(policy.act(obs) - _jax_actions(run, obs)).max()
    assert err < PARITY_ATOL, err


def test_command_maps_like_env(npz64: Path) -> None:
    from mjnav.sim.env import NavEnv

    policy = NumpyPolicy.load(npz64)
    obs = _random_obs(policy, 32, seed=4)
    v, w = policy.command(obs)
    cmd = np.stack([v, w], -1)
    # action_to_command is a method only for its config; the continuous map needs just the limits.
    fake = type("E", (), {})()
    fake.config = NavEnv.default_config()
    expected = np.asarray(NavEnv.action_to_command(fake, jnp.asarray(policy.act(obs))))
    np.testing.assert_allclose(cmd, expected, atol=1e-6)
    assert (v >= 0).all() and (v <= 0.6).all() and (np.abs(w) <= 1.5).all()


def test_npz_is_pickle_free_and_complete(npz64: Path) -> None:
    with np.load(npz64, allow_pickle=False) as z:
        files = set(z.files)
        assert str(z["format"]) == "mjnav.numpy_policy"
        assert int(z["layout_version"]) == 1
        assert int(z["num_beams"]) == 64 and int(z["frames"]) == 4
        assert float(z["fov_deg"]) == 270.0
        assert float(z["v_max"]) == 0.6 and float(z["w_max"]) == 1.5
        assert all(z[k].dtype != object for k in z.files)
    for key in ("obs_mean", "obs_std", "conv1/kernel", "conv2/kernel", "merge_dense/kernel"):
        assert key in files


@pytest.mark.parametrize(
    ("length", "k", "stride", "c_in", "c_out"),
    [(64, 7, 3, 4, 16), (20, 5, 2, 3, 8), (9, 9, 1, 2, 5)],
)
def test_conv1d_matches_flax(length: int, k: int, stride: int, c_in: int, c_out: int) -> None:
    from flax import linen as nn

    conv = nn.Conv(c_out, (k,), (stride,), "VALID")
    x = np.random.default_rng(0).normal(size=(3, length, c_in)).astype(np.float32)
    params = conv.init(jax.random.PRNGKey(1), x)
    p = params["params"]
    bias = np.random.default_rng(1).normal(size=c_out).astype(np.float32)
    params = {"params": {"kernel": p["kernel"], "bias": jnp.asarray(bias)}}
    expected = np.asarray(conv.apply(params, x))
    got = _conv1d_valid(x, np.asarray(p["kernel"]), bias, stride)
    assert got.shape == expected.shape
    np.testing.assert_allclose(got, expected, atol=1e-5)


def _env_inputs(env: Any, state: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The raw quantities a robot computer would have: scan, goal in robot frame, velocity."""
    data = state.pipeline_state
    poses = env.poses(data)
    raw = np.asarray(env.scan(data, poses))
    p = np.asarray(poses, np.float64)
    g = np.asarray(state.info["goal"], np.float64) - p[:, :2]
    c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
    goal_robot = np.stack([c * g[:, 0] + s * g[:, 1], -s * g[:, 0] + c * g[:, 1]], -1)
    vel = np.asarray(env.velocities(data, poses[:, 2]))
    return raw, goal_robot, vel


def test_observation_builder_matches_env(tiny_env) -> None:
    # The tiny room (conftest; noise-free lidar): its reset and step are compiled once.
    env = tiny_env
    lid = env.config.lidar
    layout = PolicyLayout(
        num_beams=16,
        frames=env.config.frames,
        fov_deg=lid.fov_deg,
        range_min=lid.range_min,
        range_max=lid.range_max,
        v_max=env.config.robot.v_max,
        w_max=env.config.robot.w_max,
    )
    angles = layout.beam_angles()
    np.testing.assert_allclose(angles, env.lidar.beam_angles())

    def scan_of(raw: np.ndarray) -> LaserScan:
        # The env's raw scan has MuJoCo semantics (-1 = no return), which the builder's
        # out-of-range rule maps to range_max as the env does.
        return LaserScan(raw, angles[0], angles[1] - angles[0], 0.0, lid.range_max)

    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    raw, goal, _ = _env_inputs(env, state)
    builders = [ObservationBuilder(layout) for _ in range(env.num_agents)]
    obs0 = np.asarray(state.obs)
    for a, b in enumerate(builders):
        # The env's fresh episode has zero velocity in its first frame.
        got = b.step(scan_of(raw[a]), goal[a], (0.0, 0.0))
        assert got.shape == (env.observation_size,)
        np.testing.assert_allclose(got, obs0[a], atol=1e-5)

    action = jnp.asarray([[0.5, 0.3], [0.0, -0.4]], jnp.float32)
    state = jax.jit(env.step)(state, action)
    assert (np.asarray(state.info["outcome"]) == 0).all()  # no restart: frames were pushed
    raw, goal, vel = _env_inputs(env, state)
    obs1 = np.asarray(state.obs)
    for a, b in enumerate(builders):
        got = b.step(scan_of(raw[a]), goal[a], vel[a])
        np.testing.assert_allclose(got, obs1[a], atol=1e-5)
        assert not np.allclose(got, obs0[a])  # the step changed the newest frame


def _layout(num_beams: int = 8) -> PolicyLayout:
    return PolicyLayout(num_beams, 4, 270.0, 0.06, 20.0, 0.6, 1.5)


def test_builder_sanitises_and_stacks() -> None:
    lay = _layout()
    b = ObservationBuilder(lay)
    ang = lay.beam_angles()
    ranges = np.array([1.0, np.nan, np.inf, -np.inf, 50.0, 0.01, 0.03, 2.0])
    scan = LaserScan(ranges, ang[0], ang[1] - ang[0], 0.02, 30.0)
    r = b.ranges(scan)
    # NaN, +-inf, > scan max, < scan min -> range_max; valid but below the policy's min is clipped.
    np.testing.assert_allclose(r, [1.0, 20.0, 20.0, 20.0, 20.0, 20.0, 0.06, 2.0], rtol=1e-6)
    # A right-to-left scan is reversed into the policy's order.
    rev = LaserScan(ranges[::-1], ang[-1], -(ang[1] - ang[0]), 0.02, 30.0)
    np.testing.assert_allclose(b.ranges(rev), r)

    o1 = b.step(scan, (3.0, 4.0), (0.1, 0.2))
    B, F = lay.num_beams, lay.frames
    np.testing.assert_allclose(o1[: F * B].reshape(F, B), np.tile(r, (F, 1)))
    np.testing.assert_allclose(o1[F * B : F * B + 2 * F], np.tile([0.6, 0.8], F), rtol=1e-6)
    np.testing.assert_allclose(o1[F * B + 2 * F : F * B + 3 * F], 5.0)
    o2 = b.step(scan, (0.0, -2.0), (0.3, -0.1))
    np.testing.assert_allclose(o2[F * B + 2 * F : F * B + 3 * F], [5.0, 5.0, 5.0, 2.0])
    np.testing.assert_allclose(o2[F * B + 3 * F :], [0.1, 0.2] * 3 + [0.3, -0.1], rtol=1e-6)
    b.reset()
    o3 = b.step(scan, (0.0, -2.0), (0.3, -0.1))
    np.testing.assert_allclose(o3[F * B + 2 * F : F * B + 3 * F], 2.0)


def test_builder_rejects_mismatched_scans() -> None:
    lay = _layout()
    b = ObservationBuilder(lay)
    ang = lay.beam_angles()
    with pytest.raises(MjnavError, match="9 beams but the policy was trained on 8"):
        b.step(LaserScan(np.ones(9), ang[0], ang[1] - ang[0], 0.0, 30.0), (1, 0), (0, 0))
    with pytest.raises(MjnavError, match="scan angles"):
        b.step(LaserScan(np.ones(8), -1.0, 2.0 / 7, 0.0, 30.0), (1, 0), (0, 0))
    with pytest.raises(MjnavError, match="finite"):
        b.step(LaserScan(np.ones(8), ang[0], ang[1] - ang[0], 0.0, 30.0), (np.nan, 0), (0, 0))
    with pytest.raises(MjnavError, match="call step"):
        b.observation()


def test_example_script_runs_without_jax(npz64: Path) -> None:
    script = REPO / "train" / "robot_step_example.py"
    out = subprocess.run(
        [sys.executable, str(script), str(npz64)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    assert "command: v=" in out.stdout and "omega=" in out.stdout


def test_export_errors(tmp_path: Path, run64: Path) -> None:
    with pytest.raises(MjnavError, match="not found"):
        export_numpy(tmp_path / "nope", tmp_path / "p.npz")
    bad = tmp_path / "bad_run"
    bad.mkdir()
    for name in ("config.json", "network.json"):
        (bad / name).write_bytes((run64 / name).read_bytes())
    with pytest.raises(MjnavError, match="params.msgpack"):
        export_numpy(bad, tmp_path / "p.npz")  # missing
    (bad / "params.msgpack").write_bytes(b"\x93garbage")
    with pytest.raises(MjnavError, match="params.msgpack"):
        export_numpy(bad, tmp_path / "p.npz")  # corrupt
    assert not (tmp_path / "p.npz").exists()
    (tmp_path / "a_dir").mkdir()
    with pytest.raises(MjnavError, match="a_dir: cannot write"):
        export_numpy(run64, tmp_path / "a_dir")


def test_load_errors(tmp_path: Path, npz64: Path) -> None:
    with pytest.raises(MjnavError, match="missing.npz: policy file not found"):
        NumpyPolicy.load(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file at all")
    with pytest.raises(MjnavError, match="junk.npz"):
        NumpyPolicy.load(junk)
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(npz64.read_bytes()[:5000])
    with pytest.raises(MjnavError, match="truncated.npz"):
        NumpyPolicy.load(truncated)
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(MjnavError, match="other.npz: not an mjnav policy export"):
        NumpyPolicy.load(other)

    with np.load(npz64, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    old = tmp_path / "old.npz"
    np.savez(old, **{**arrays, "layout_version": np.asarray(99)})
    with pytest.raises(MjnavError, match="old.npz: layout version 99"):
        NumpyPolicy.load(old)
    shape = tmp_path / "shape.npz"
    np.savez(shape, **{**arrays, "num_beams": np.asarray(32)})
    with pytest.raises(MjnavError, match="shape.npz: array obs_mean has shape"):
        NumpyPolicy.load(shape)
    gone = tmp_path / "gone.npz"
    np.savez(gone, **{k: v for k, v in arrays.items() if k != "conv2/kernel"})
    with pytest.raises(MjnavError, match="gone.npz: missing arrays conv2/kernel"):
        NumpyPolicy.load(gone)

    policy = NumpyPolicy.load(npz64)
    with pytest.raises(MjnavError, match="the policy needs"):
        policy.act(np.zeros((2, 10), np.float32))


def test_cli_registration(tmp_path: Path, run64: Path, capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers(dest="command"))
    out = tmp_path / "sub" / "cli.npz"
    out.parent.mkdir()  # an output's folder must exist (the CLI never makes one silently)
    args = parser.parse_args(["export-policy", str(run64), "-o", str(out)])
    args.func(args)
    assert out.is_file() and "64 beams x 4 frames" in capsys.readouterr().out
    args = parser.parse_args(["export-policy", str(tmp_path / "none"), "-o", str(out)])
    with pytest.raises(MjnavError, match="none"):
        args.func(args)
