"""ONNX export of the deterministic policy: observation in, action out, normaliser included.

The usual path of a trained network onto a robot computer is ONNX (onnxruntime from C++ or
Python, TensorRT, OpenVINO). :func:`export_onnx` writes the same deterministic policy that
:mod:`mjnav.export` writes as numpy arrays, built node by node with the ``onnx`` package's helper
API (no torch, no tracing), so the graph is exactly the network of
:class:`mjnav.learn.networks.LidarTorso`:

``obs [N, D]`` -> ``(obs - mean) / std`` -> split into lidar / goal_dir / goal_dist / vel ->
lidar ``[N, F, B]`` (frames are the channels: ONNX's ``Conv`` is channel-first, which is flax's
channel-last ``[N, B, F]`` transposed) -> Conv1D(16, 7, stride 3) -> ReLU -> Conv1D(32, 5,
stride 2) -> ReLU -> transpose to ``[N, L, C]`` and flatten (flax flattens length-major) ->
Dense 256 -> ReLU; goal_dir -> Dense 32, goal_dist -> Dense 16, vel -> Dense 32 (ReLU each) ->
concat -> Dense 384 -> ReLU -> mean head -> ``tanh`` -> ``action [N, 2]`` in ``[-1, 1]``.

``action`` maps to the robot's command as ``v = (a0 + 1) / 2 * v_max``, ``omega = a1 * w_max``
(the model's metadata holds ``v_max``, ``w_max`` and the lidar layout). The source of the weights is
the numpy export's array set (:func:`mjnav.export.export_numpy`, its documented ``.npz`` keys), so
the two exports can never disagree about which weights a run holds.

The lidar branch is one function, :func:`lidar_branch`, that takes the normalised scan
``[N, F, B]`` and returns the flat feature; a front end on the beams (for example a min over
windows of ``k`` beams: ``MaxPool`` of the negated scan, or ``ReduceMin`` over a reshaped axis)
is one more :class:`GraphBuilder` call at its top.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from mjnav.errors import MjnavError
from mjnav.sim.observation import ObsLayout

FORMAT_NAME = "mjnav.onnx_policy"
# ONNX operator set and IR version of the written model: opset 17 and IR 8 are read by every
# onnxruntime since 1.13 (2022), so an older robot computer can run the file.
OPSET = 17
IR_VERSION = 8
INPUT_NAME = "obs"
OUTPUT_NAME = "action"
# Largest action difference between the ONNX graph and the numpy policy export_onnx accepts
# (float32 sums in another order differ by ~1e-6).
VERIFY_ATOL = 1e-4
_CONVS = ("conv1", "conv2")
_BRANCHES = ("lidar_dense", "goal_dir_dense", "goal_dist_dense", "vel_dense")
_LAYOUT_KEYS = ("num_beams", "frames", "fov_deg", "range_min", "range_max", "v_max", "w_max")


def _onnx() -> Any:
    """The ``onnx`` module, or a clear error naming the missing package."""
    try:
        import onnx
    except ImportError:
        raise MjnavError(
            "ONNX export needs the onnx package: pip install onnx (it is in mjnav's dev extra)"
        ) from None
    return onnx


class GraphBuilder:
    """Collects ONNX nodes and initialisers with unique names (a thin layer over ``onnx.helper``)."""

    def __init__(self) -> None:
        """An empty graph."""
        self.onnx = _onnx()
        self.nodes: list[Any] = []
        self.initializers: list[Any] = []
        self._count = 0

    def _name(self, hint: str) -> str:
        self._count += 1
        return f"{hint}_{self._count}"

    def const(self, value: np.ndarray, hint: str = "const") -> str:
        """Add ``value`` as an initialiser (float32 stays float32, ints become int64)."""
        arr = np.asarray(value)
        arr = arr.astype(np.float32) if arr.dtype.kind == "f" else arr.astype(np.int64)
        name = self._name(hint)
        self.initializers.append(self.onnx.numpy_helper.from_array(arr, name))
        return name

    def op(self, op_type: str, inputs: list[str], hint: str | None = None, **attrs: Any) -> str:
        """Add one node with a single output; returns the output's name."""
        out = self._name(hint or op_type.lower())
        self.nodes.append(self.onnx.helper.make_node(op_type, inputs, [out], **attrs))
        return out

    def slice_last(self, x: str, start: int, stop: int, hint: str) -> str:
        """``x[..., start:stop]`` on a 2-D tensor."""
        starts = self.const(np.array([start]), f"{hint}_start")
        ends = self.const(np.array([stop]), f"{hint}_end")
        axes = self.const(np.array([1]), f"{hint}_axis")
        return self.op("Slice", [x, starts, ends, axes], hint)

    def dense(self, x: str, kernel: np.ndarray, bias: np.ndarray, hint: str, relu: bool) -> str:
        """``x @ kernel + bias`` (flax's Dense), optionally followed by ReLU."""
        y = self.op("MatMul", [x, self.const(kernel, f"{hint}_kernel")], f"{hint}_matmul")
        y = self.op("Add", [y, self.const(bias, f"{hint}_bias")], hint)
        return self.op("Relu", [y], f"{hint}_relu") if relu else y

    def conv1d(self, x: str, kernel: np.ndarray, bias: np.ndarray, stride: int, hint: str) -> str:
        """VALID 1-D convolution of ``x [N, C_in, L]`` with a flax kernel ``[k, C_in, C_out]``."""
        weight = np.ascontiguousarray(np.asarray(kernel).transpose(2, 1, 0))  # [C_out, C_in, k]
        return self.op(
            "Conv",
            [x, self.const(weight, f"{hint}_weight"), self.const(bias, f"{hint}_bias")],
            hint,
            kernel_shape=[int(weight.shape[-1])],
            strides=[int(stride)],
            pads=[0, 0],
        )


def lidar_branch(g: GraphBuilder, scan: str, arrays: Mapping[str, np.ndarray]) -> str:
    """The lidar torso on the normalised scan ``[N, F, B]``: two convs, flatten, Dense 256.

    The beam front end goes first: with ``lidar_pool = k > 1`` the scan is padded with its last
    beam to a multiple of ``k``, reshaped to ``[N, F, W, k]`` and reduced by its minimum over the
    window (as ``mjnav.learn.networks.pool_lidar_min``).
    """
    h = scan
    k = int(arrays["lidar_pool"]) if "lidar_pool" in arrays else 1
    if k > 1:
        frames, beams = int(arrays["frames"]), int(arrays["num_beams"])
        windows = -(-beams // k)
        pad = windows * k - beams
        if pad:
            # Edge padding repeats the last beam: the last window's minimum is unchanged.
            pads = g.const(np.array([0, 0, 0, 0, 0, pad]), "pool_pads")
            h = g.op("Pad", [h, pads], "pool_padded", mode="edge")
        h = g.op("Reshape", [h, g.const(np.array([-1, frames, windows, k]), "pool_shape")], "pool")
        h = g.op("ReduceMin", [h], "pool_min", axes=[3], keepdims=0)
    for name in _CONVS:
        h = g.conv1d(
            h, arrays[f"{name}/kernel"], arrays[f"{name}/bias"], int(arrays[f"{name}/stride"]), name
        )
        h = g.op("Relu", [h], f"{name}_relu")
    # flax flattens its channel-last [N, L, C] row-major: transpose ONNX's [N, C, L] to match.
    h = g.op("Transpose", [h], "lidar_nlc", perm=[0, 2, 1])
    h = g.op("Flatten", [h], "lidar_flat", axis=1)
    return g.dense(h, arrays["lidar_dense/kernel"], arrays["lidar_dense/bias"], "lidar_dense", True)


def _layout(arrays: Mapping[str, np.ndarray]) -> dict[str, float | int]:
    missing = [k for k in (*_LAYOUT_KEYS, "obs_mean", "obs_std") if k not in arrays]
    if missing:
        raise MjnavError(f"policy arrays lack {', '.join(missing)}")
    return {
        k: (int(arrays[k]) if k in ("num_beams", "frames") else float(arrays[k]))
        for k in _LAYOUT_KEYS
    }


def build_model(arrays: Mapping[str, np.ndarray], *, producer: str = "mjnav") -> Any:
    """The ONNX ``ModelProto`` of the policy in ``arrays`` (the numpy export's array set).

    Args:
        arrays: the arrays of a :func:`mjnav.export.export_numpy` ``.npz`` (by their keys).
        producer: the model's ``producer_name``.

    Raises:
        MjnavError: an array is missing or the model fails ONNX's checker.
    """
    onnx = _onnx()
    lay = _layout(arrays)
    B, F = int(lay["num_beams"]), int(lay["frames"])
    D = ObsLayout(B, F).size
    g = GraphBuilder()
    try:
        # Division, not a multiply by 1/std: the float32 rounding matches brax's normaliser.
        x = g.op("Sub", [INPUT_NAME, g.const(arrays["obs_mean"], "obs_mean")], "centred")
        x = g.op("Div", [x, g.const(arrays["obs_std"], "obs_std")], "normalised")
        lidar = g.slice_last(x, 0, F * B, "lidar")
        parts = {
            "goal_dir_dense": g.slice_last(x, F * B, F * B + 2 * F, "goal_dir"),
            "goal_dist_dense": g.slice_last(x, F * B + 2 * F, F * B + 3 * F, "goal_dist"),
            "vel_dense": g.slice_last(x, F * B + 3 * F, F * B + 5 * F, "vel"),
        }
        # The observation is frame-major ([F, B] per agent): frames become the conv channels.
        scan = g.op("Reshape", [lidar, g.const(np.array([-1, F, B]), "scan_shape")], "scan")
        feats = [lidar_branch(g, scan, arrays)]
        for name, inp in parts.items():
            feats.append(g.dense(inp, arrays[f"{name}/kernel"], arrays[f"{name}/bias"], name, True))
        merged = g.op("Concat", feats, "merged", axis=1)
        feat = g.dense(
            merged, arrays["merge_dense/kernel"], arrays["merge_dense/bias"], "merge_dense", True
        )
        mean = g.dense(feat, arrays["mean/kernel"], arrays["mean/bias"], "mean", False)
    except KeyError as e:
        raise MjnavError(f"policy arrays lack {e.args[0]}") from None
    g.nodes.append(onnx.helper.make_node("Tanh", [mean], [OUTPUT_NAME]))
    graph = onnx.helper.make_graph(
        g.nodes,
        "mjnav_policy",
        [onnx.helper.make_tensor_value_info(INPUT_NAME, onnx.TensorProto.FLOAT, ["batch", D])],
        [onnx.helper.make_tensor_value_info(OUTPUT_NAME, onnx.TensorProto.FLOAT, ["batch", 2])],
        g.initializers,
    )
    model = onnx.helper.make_model(
        graph,
        producer_name=producer,
        opset_imports=[onnx.helper.make_opsetid("", OPSET)],
        doc_string=(
            "mjnav deterministic lidar navigation policy: obs [N, frames*(num_beams+5)] -> "
            "action [N, 2] in [-1, 1]; v = (a0 + 1) / 2 * v_max, omega = a1 * w_max"
        ),
    )
    model.ir_version = IR_VERSION
    meta = {"format": FORMAT_NAME, **{k: str(v) for k, v in lay.items()}}
    if "network_spec" in arrays:
        meta["network_spec"] = str(arrays["network_spec"])
    onnx.helper.set_model_props(model, meta)
    try:
        onnx.checker.check_model(model, full_check=True)
    except Exception as e:  # onnx raises ValidationError / InferenceError
        raise MjnavError(f"the built ONNX model is invalid: {e}") from None
    return model


def check_output_path(path: str | Path, force: bool = False) -> Path:
    """Refuse an output path that exists (unless ``force``) or cannot be created, before any work.

    Raises:
        MjnavError: the path exists (and not ``force``), is a directory, or lies under a file or
            in a directory that cannot be written.
    """
    p = Path(path)
    if p.is_dir():
        raise MjnavError(f"{p}: is a directory (give a file name, e.g. {p / 'policy.onnx'})")
    if p.exists() and not force:
        raise MjnavError(f"{p}: already exists (pass --force to overwrite it)")
    parent = p.parent
    for anc in (parent, *parent.parents):
        if anc.exists():
            if not anc.is_dir():
                raise MjnavError(f"{p}: {anc} is a file, not a directory")
            if not os.access(anc, os.W_OK | os.X_OK):
                raise MjnavError(f"{p}: cannot write in {anc}")
            break
    return p


def max_deviation(model: Any, reference: Any, n: int = 32, seed: int = 0) -> float | None:
    """Largest ``|onnx - reference|`` action over ``n`` random observations (None: no onnxruntime).

    Args:
        model: an ONNX ``ModelProto`` from :func:`build_model`.
        reference: a policy with ``act(obs [N, D]) -> [N, 2]`` and a ``layout``
            (:class:`mjnav.export.NumpyPolicy`).
    """
    try:
        import onnxruntime as ort
    except ImportError:
        return None
    lay = reference.layout
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1.0, 3.0, (n, lay.observation_size)).astype(np.float32)
    obs[:, : lay.frames * lay.num_beams] = rng.uniform(
        lay.range_min, min(lay.range_max, 6.0), (n, lay.frames * lay.num_beams)
    )
    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    got = sess.run([OUTPUT_NAME], {INPUT_NAME: obs})[0]
    return float(np.abs(got - reference.act(obs)).max())


def export_onnx(
    run_dir: str | Path | Any, out_path: str | Path, *, force: bool = False, verify: bool = True
) -> Path:
    """Write the deterministic policy of a run (or shipped policy directory) as ONNX.

    Args:
        run_dir: a training run or a shipped policy directory (``config.json``, ``network.json``,
            ``params.msgpack`` or ``policy.msgpack``; ``RUN@best`` ... a checkpoint), or its
            :class:`~mjnav.learn.runs.RunWeights`.
        out_path: the ``.onnx`` file (parents are created; written atomically).
        force: overwrite an existing file.
        verify: run the graph with onnxruntime (when installed) against the numpy policy on
            random observations and refuse to write a file that deviates by more than
            :data:`VERIFY_ATOL`.

    Returns:
        The path written.

    Raises:
        MjnavError: the output path is refused, the run cannot be read or is not a continuous
            policy, or the file cannot be written.
    """
    from mjnav.export import NumpyPolicy, export_numpy

    out = check_output_path(out_path, force)
    onnx = _onnx()
    with tempfile.TemporaryDirectory(prefix="mjnav-onnx-") as tmp:
        npz = export_numpy(run_dir, Path(tmp) / "policy.npz")
        with np.load(npz, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        reference = NumpyPolicy.load(npz)
    model = build_model(arrays)
    if verify:
        deviation = max_deviation(model, reference)
        if deviation is not None and deviation > VERIFY_ATOL:
            raise MjnavError(
                f"{run_dir}: the ONNX graph deviates from the numpy policy by {deviation:.2e} "
                f"(> {VERIFY_ATOL:g}); nothing written"
            )
    from mjnav.files import atomic_path

    with atomic_path(out) as tmp_out:
        onnx.save_model(model, str(tmp_out))
    return out


def model_layout(path: str | Path) -> dict[str, Any]:
    """The layout metadata (beams, frames, fov, ranges, v_max, w_max) of an exported ``.onnx``.

    Raises:
        MjnavError: the file is missing, not ONNX, or not an mjnav policy export.
    """
    onnx = _onnx()
    p = Path(path)
    if not p.is_file():
        raise MjnavError(f"{p}: ONNX file not found")
    try:
        model = onnx.load_model(str(p), load_external_data=False)
    except Exception as e:  # protobuf DecodeError and friends
        raise MjnavError(f"{p}: not a readable ONNX model: {e}") from None
    props = {m.key: m.value for m in model.metadata_props}
    if props.get("format") != FORMAT_NAME:
        raise MjnavError(f"{p}: not an mjnav policy export (format {props.get('format')!r})")
    out: dict[str, Any] = {
        k: (int(props[k]) if k in ("num_beams", "frames") else float(props[k]))
        for k in _LAYOUT_KEYS
    }
    if "network_spec" in props:
        out["network_spec"] = json.loads(props["network_spec"])
    return out


__all__ = [
    "FORMAT_NAME",
    "INPUT_NAME",
    "OPSET",
    "OUTPUT_NAME",
    "GraphBuilder",
    "build_model",
    "check_output_path",
    "export_onnx",
    "lidar_branch",
    "max_deviation",
    "model_layout",
]
