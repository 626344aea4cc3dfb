"""ONNX export: onnxruntime runs the shipped policy like the JAX policy; paths are checked first."""

from __future__ import annotations

import argparse
import functools
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjnav.errors import MjnavError
from mjnav.paths import POLICIES_DIR

ort = pytest.importorskip("onnxruntime")
onnx = pytest.importorskip("onnx")

from mjnav.export import NumpyPolicy, PolicyLayout  # noqa: E402
from mjnav.interop.onnx import (  # noqa: E402
    FORMAT_NAME,
    INPUT_NAME,
    OUTPUT_NAME,
    build_model,
    export_onnx,
    model_layout,
)

DEFAULT = POLICIES_DIR / "default"  # the shipped policy, at its own beam count
BEAMS = json.loads((DEFAULT / "network.json").read_text())["num_beams"]
PARITY_ATOL = 1e-5


@pytest.fixture(scope="module")
def onnx_default(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export_onnx(DEFAULT, tmp_path_factory.mktemp("onnx") / "policy.onnx")


@functools.lru_cache(maxsize=1)
def _normaliser() -> tuple[np.ndarray, np.ndarray]:
    from mjnav.learn.runs import load_run

    _, _, params = load_run(DEFAULT)
    return np.asarray(params[0].mean), np.asarray(params[0].std)


def _observations(n: int, seed: int) -> np.ndarray:
    """Observations spread like the policy's training data (its normaliser's mean and std).

    Uniform random ranges would drive most actions into tanh's saturation, where a wrong
    normaliser or layer could hide; these keep most actions inside (-0.99, 0.99).
    """
    mean, std = _normaliser()
    rng = np.random.default_rng(seed)
    return (mean + std * rng.standard_normal((n, mean.size))).astype(np.float32)


def _jax_actions(obs: np.ndarray) -> np.ndarray:
    from mjnav.learn.runs import load_run, make_policy

    _, spec, params = load_run(DEFAULT)
    policy = jax.jit(make_policy(spec, params, obs.shape[-1], deterministic=True))
    return np.asarray(policy(jnp.asarray(obs), jax.random.PRNGKey(0)))


def _run(path: Path, obs: np.ndarray) -> np.ndarray:
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return sess.run([OUTPUT_NAME], {INPUT_NAME: obs})[0]


def test_onnx_matches_jax_policy(onnx_default: Path) -> None:
    lay = model_layout(onnx_default)
    assert (lay["num_beams"], lay["frames"]) == (BEAMS, 4)
    obs = _observations(256, seed=0)
    want = _jax_actions(obs)
    got = _run(onnx_default, obs)
    assert got.shape == (256, 2) and got.dtype == np.float32
    # The actions must spread over (-1, 1), or a wrong normaliser could hide in tanh's saturation.
    assert want.std() > 0.3 and (np.abs(want) < 0.99).mean() > 0.5
    np.testing.assert_allclose(got, want, atol=PARITY_ATOL, rtol=0)


def test_onnx_batch_is_dynamic_and_rows_independent(onnx_default: Path) -> None:
    obs = _observations(7, seed=1)
    full = _run(onnx_default, obs)
    one = _run(onnx_default, obs[3:4])
    np.testing.assert_allclose(one[0], full[3], atol=1e-6)


def test_onnx_model_is_valid_and_self_describing(onnx_default: Path) -> None:
    model = onnx.load_model(str(onnx_default))
    onnx.checker.check_model(model, full_check=True)
    props = {p.key: p.value for p in model.metadata_props}
    assert props["format"] == FORMAT_NAME
    assert float(props["v_max"]) == 0.6 and float(props["w_max"]) == 1.5
    # The numpy export's layout is the single source of both files' metadata.
    assert model_layout(onnx_default)["network_spec"]["num_beams"] == BEAMS


def test_export_refuses_existing_and_bad_paths(tmp_path: Path, onnx_default: Path) -> None:
    out = tmp_path / "p.onnx"
    out.write_bytes(b"keep me")
    with pytest.raises(MjnavError, match="already exists"):
        export_onnx(DEFAULT, out)
    assert out.read_bytes() == b"keep me"
    export_onnx(DEFAULT, out, force=True)
    assert model_layout(out)["num_beams"] == BEAMS

    blocker = tmp_path / "afile"
    blocker.write_text("x")
    with pytest.raises(MjnavError, match="is a file"):
        export_onnx(DEFAULT, blocker / "sub" / "p.onnx")
    with pytest.raises(MjnavError, match="is a directory"):
        export_onnx(DEFAULT, tmp_path)
    missing = tmp_path / "new" / "p.onnx"
    with pytest.raises(MjnavError, match="not found"):
        export_onnx(tmp_path / "no_such_run", missing)
    assert not missing.exists() and not list(tmp_path.rglob("*.tmp"))
    with pytest.raises(MjnavError, match="not a readable ONNX"):
        model_layout(blocker)
    foreign = tmp_path / "foreign.onnx"
    x = onnx.helper.make_tensor_value_info("x", onnx.TensorProto.FLOAT, [1])
    y = onnx.helper.make_tensor_value_info("y", onnx.TensorProto.FLOAT, [1])
    graph = onnx.helper.make_graph([onnx.helper.make_node("Relu", ["x"], ["y"])], "g", [x], [y])
    onnx.save_model(onnx.helper.make_model(graph), str(foreign))
    with pytest.raises(MjnavError, match="not an mjnav policy"):
        model_layout(foreign)


def test_cli_export_onnx(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from mjnav.cli.interop import register

    parser = argparse.ArgumentParser()
    register(parser.add_subparsers(dest="command"))
    out = tmp_path / "cli.onnx"
    args = parser.parse_args(["export-onnx", str(DEFAULT), "-o", str(out)])
    args.func(args)
    text = capsys.readouterr().out
    assert f"wrote {out}" in text and f"[N, {4 * (BEAMS + 5)}]" in text
    obs = _observations(5, seed=2)
    np.testing.assert_allclose(_run(out, obs), _jax_actions(obs), atol=PARITY_ATOL, rtol=0)
    # A second run without --force is refused and leaves the file as it was.
    before = out.read_bytes()
    args = parser.parse_args(["export-onnx", str(DEFAULT), "-o", str(out)])
    with pytest.raises(MjnavError, match="--force"):
        args.func(args)
    assert out.read_bytes() == before


def _random_arrays(num_beams: int, frames: int, seed: int) -> dict[str, np.ndarray]:
    """A policy in the numpy export's array set with random weights (the paper's layer sizes)."""
    rng = np.random.default_rng(seed)
    D = frames * (num_beams + 5)

    def w(*shape: int) -> np.ndarray:
        return (rng.standard_normal(shape) / np.sqrt(shape[0])).astype(np.float32)

    a: dict[str, np.ndarray] = {
        "obs_mean": rng.uniform(-1, 2, D).astype(np.float32),
        "obs_std": rng.uniform(0.3, 2, D).astype(np.float32),
        "num_beams": np.asarray(num_beams),
        "frames": np.asarray(frames),
        "fov_deg": np.asarray(270.0),
        "range_min": np.asarray(0.06),
        "range_max": np.asarray(20.0),
        "v_max": np.asarray(0.6),
        "w_max": np.asarray(1.5),
    }
    length, channels = num_beams, frames
    for name, (k, stride, out) in {"conv1": (7, 3, 16), "conv2": (5, 2, 32)}.items():
        a[f"{name}/kernel"] = w(k, channels, out) * np.float32(np.sqrt(k))
        a[f"{name}/bias"] = w(out, 1)[:, 0] * np.float32(0.1)
        a[f"{name}/stride"] = np.asarray(stride)
        length, channels = (length - k) // stride + 1, out
    sizes = {
        "lidar_dense": (length * channels, 256),
        "goal_dir_dense": (2 * frames, 32),
        "goal_dist_dense": (frames, 16),
        "vel_dense": (2 * frames, 32),
        "merge_dense": (336, 384),
        "mean": (384, 2),
    }
    for name, (n_in, n_out) in sizes.items():
        a[f"{name}/kernel"] = w(n_in, n_out)
        a[f"{name}/bias"] = (rng.standard_normal(n_out) * 0.1).astype(np.float32)
    return a


@pytest.mark.parametrize("num_beams,frames", [(1081, 4), (40, 2)])
def test_onnx_matches_numpy_policy_for_other_layouts(num_beams: int, frames: int) -> None:
    """The builder follows the layout (the paper's 1081 beams, other frame counts), not 64x4."""
    arrays = _random_arrays(num_beams, frames, seed=num_beams)
    layout = PolicyLayout(num_beams, frames, 270.0, 0.06, 20.0, 0.6, 1.5)
    reference = NumpyPolicy(layout, arrays)
    sess = ort.InferenceSession(
        build_model(arrays).SerializeToString(), providers=["CPUExecutionProvider"]
    )
    rng = np.random.default_rng(0)
    obs = arrays["obs_mean"] + arrays["obs_std"] * rng.standard_normal(
        (64, layout.observation_size)
    )
    obs = obs.astype(np.float32)
    want = reference.act(obs)
    assert want.std() > 0.2
    np.testing.assert_allclose(
        sess.run([OUTPUT_NAME], {INPUT_NAME: obs})[0], want, atol=PARITY_ATOL, rtol=0
    )
