"""Policy export: a trained PPO run as one ``.npz`` of plain arrays, run by pure numpy on a robot.

The robot computer needs neither JAX, flax, brax nor MuJoCo: :func:`export_numpy` (run on the
training machine, where JAX is installed) writes every weight of the *deterministic* continuous
policy into one ``.npz`` (no pickled objects, so ``np.load(..., allow_pickle=False)`` reads it),
and :class:`NumpyPolicy` re-implements the forward pass with numpy only:

1. observation normalisation exactly as brax's ``running_statistics.normalize`` applies it at
   inference, ``(obs - mean) / std`` with the stored ``std`` (brax folds ``std_eps`` into ``std``
   when it updates the statistics, and PPO passes no ``max_abs_value``, so there is no clipping),
2. the paper's torso (:class:`mjnav.learn.networks.LidarTorso`): two VALID, strided, channel-last
   Conv1D layers on the lidar frames, four Dense branches, the merge Dense; ReLU after each,
3. the Gaussian mean head, then ``tanh``: brax's ``make_inference_fn(deterministic=True)``
   returns ``NormalTanhDistribution.mode`` = ``TanhBijector.forward(loc)`` = ``tanh(mean)``; the
   standard deviation plays no part in the deterministic action, so it is not exported.

:class:`ObservationBuilder` turns what a robot computer has each control step (a LaserScan-like
scan, the goal in the robot frame, the measured velocity) into the environment's observation
(layout at the top of :mod:`mjnav.sim.env`), keeping the last ``frames`` frames.

This module imports only numpy and the standard library at import time. Imported as
``mjnav.export`` its errors are :class:`mjnav.errors.MjnavError`; but ``import mjnav``
imports JAX and MuJoCo (``mjnav/__init__.py``), so a robot that must not have them loads this
file on its own (see ``train/robot_step_example.py``) and then gets a local ``MjnavError``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol

import numpy as np

if __name__.startswith("mjnav."):
    from mjnav.errors import MjnavError
    from mjnav.sim.observation import ObsLayout
else:  # loaded as a standalone file on a robot computer, without the (JAX-importing) package

    class MjnavError(Exception):  # type: ignore[no-redef]
        """Stand-in for :class:`mjnav.errors.MjnavError` when this file runs on its own."""

    def _load_observation_layout() -> Any:
        # The one observation layout (stdlib only) lives beside this file: sim/observation.py.
        import importlib.util
        import sys

        path = Path(__file__).resolve().parent / "sim" / "observation.py"
        spec = importlib.util.spec_from_file_location("mjnav_observation_layout", path)
        if spec is None or spec.loader is None:
            raise ImportError(f"{path}: the observation layout must sit beside {__file__}")
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module  # dataclasses look their module up while it executes
        spec.loader.exec_module(module)
        return module.ObsLayout

    ObsLayout = _load_observation_layout()


FORMAT_NAME = "mjnav.numpy_policy"
# Bump when the set or meaning of the arrays changes; NumpyPolicy.load refuses other versions.
LAYOUT_VERSION = 1

# The env divides the goal vector by max(dist, this) (mjnav.sim.env.NavEnv._frame).
_GOAL_EPS = 1e-6

# (npz prefix, flax module path under params["params"]) of every layer of the policy network.
_CONVS = (("conv1", ("torso", "lidar_conv1")), ("conv2", ("torso", "lidar_conv2")))
_DENSES = (
    ("lidar_dense", ("torso", "lidar_dense")),
    ("goal_dir_dense", ("torso", "goal_dir_dense")),
    ("goal_dist_dense", ("torso", "goal_dist_dense")),
    ("vel_dense", ("torso", "vel_dense")),
    ("merge_dense", ("torso", "merge_dense")),
)
# Strides of the two convolutions in mjnav.learn.networks.LidarTorso (stored in the npz as well).
_CONV_STRIDES = {"conv1": 3, "conv2": 2}
_SCALARS = ("num_beams", "frames", "fov_deg", "range_min", "range_max", "v_max", "w_max")


# ----------------------------------------------------------------------------------------------
# Export (training machine; JAX imported lazily)


def _policy_arrays(spec: Mapping[str, Any], params: Any) -> dict[str, np.ndarray]:
    """The npz arrays of the normaliser and policy network in brax ``params``.

    Args:
        spec: the run's network spec (``network.json``).
        params: brax PPO params ``(normalizer state, policy params, value params)``.

    Raises:
        MjnavError: the spec is not a continuous policy or the params lack a layer.
    """
    if spec.get("action_space", "continuous") != "continuous":
        raise MjnavError(
            f"export supports continuous policies only, got action_space={spec['action_space']!r}"
        )
    normalizer, policy = params[0], params[1]
    tree = policy["params"]
    out: dict[str, np.ndarray] = {
        "obs_mean": np.asarray(normalizer.mean, np.float32),
        "obs_std": np.asarray(normalizer.std, np.float32),
    }

    def layer(path: tuple[str, ...]) -> Mapping[str, Any]:
        node = tree
        for key in path:
            if key not in node:
                raise MjnavError(f"policy params have no layer {'/'.join(path)}")
            node = node[key]
        return node

    for name, path in _CONVS:
        out[f"{name}/kernel"] = np.asarray(layer(path)["kernel"], np.float32)
        out[f"{name}/bias"] = np.asarray(layer(path)["bias"], np.float32)
        out[f"{name}/stride"] = np.asarray(_CONV_STRIDES[name], np.int64)
    for name, path in _DENSES:
        out[f"{name}/kernel"] = np.asarray(layer(path)["kernel"], np.float32)
        out[f"{name}/bias"] = np.asarray(layer(path)["bias"], np.float32)
    if spec.get("std_type", "param") == "head":
        # One Dense gives [mean | raw std]; only the mean half matters for the deterministic action.
        head = layer(("mean_std",))
        action_size = head["kernel"].shape[-1] // 2
        out["mean/kernel"] = np.asarray(head["kernel"], np.float32)[:, :action_size]
        out["mean/bias"] = np.asarray(head["bias"], np.float32)[:action_size]
    else:
        out["mean/kernel"] = np.asarray(layer(("mean",))["kernel"], np.float32)
        out["mean/bias"] = np.asarray(layer(("mean",))["bias"], np.float32)
    return out


def export_numpy(run_dir: str | Path | Any, out_path: str | Path, env_config: Any = None) -> Path:
    """Write the deterministic policy of a saved run as one pickle-free ``.npz``.

    Args:
        run_dir: a directory written by :func:`mjnav.learn.runs.save_run` (``RUN@best``,
            ``RUN@143`` choose a checkpoint), or its :class:`~mjnav.learn.runs.RunWeights`.
        out_path: the ``.npz`` to write (parent directories are created; written atomically).
        env_config: the environment config the policy was trained with, for the lidar
            (``fov_deg``, ``range_min``, ``range_max``) and robot (``v_max``, ``w_max``) fields;
            default :func:`mjnav.sim.env.default_config`, which is what training uses.

    Returns:
        The path written.

    Raises:
        MjnavError: the run is missing, corrupt, or not a continuous policy (names the file).
    """
    from mjnav.learn.runs import RunWeights, resolve_run
    from mjnav.sim.env import default_config

    run = run_dir if isinstance(run_dir, RunWeights) else resolve_run(run_dir)
    spec, params, run_dir = run.spec, run.params(), run.path
    cfg = env_config if env_config is not None else default_config()
    try:
        arrays = _policy_arrays(spec, params)
    except MjnavError as e:
        raise MjnavError(f"{run_dir}: {e}") from None
    num_beams, frames = int(spec["num_beams"]), int(spec["frames"])
    obs_size = ObsLayout(num_beams, frames).size
    if arrays["obs_mean"].shape != (obs_size,):
        raise MjnavError(
            f"{run_dir / 'params.msgpack'}: normalizer has shape {arrays['obs_mean'].shape}, "
            f"the network needs ({obs_size},)"
        )
    meta: dict[str, np.ndarray] = {
        "format": np.asarray(FORMAT_NAME),
        "layout_version": np.asarray(LAYOUT_VERSION, np.int64),
        "num_beams": np.asarray(num_beams, np.int64),
        "frames": np.asarray(frames, np.int64),
        "fov_deg": np.asarray(float(cfg.lidar.fov_deg)),
        "range_min": np.asarray(float(cfg.lidar.range_min)),
        "range_max": np.asarray(float(cfg.lidar.range_max)),
        "v_max": np.asarray(float(cfg.robot.v_max)),
        "w_max": np.asarray(float(cfg.robot.w_max)),
        # The lidar front end (min over windows of this many beams); files without it use 1.
        "lidar_pool": np.asarray(int(spec.get("lidar_pool", 1)), np.int64),
        # The full spec, for provenance; NumpyPolicy reads only the scalar fields above.
        "network_spec": np.asarray(json.dumps(dict(spec), sort_keys=True)),
    }
    out_path = Path(out_path)
    # np.savez appends ".npz" to a name without it; write to an explicit temp file then rename so
    # a robot never reads a half-written policy.
    tmp = out_path.with_name(out_path.name + ".tmp")
    try:
        out_path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as f:
            np.savez(f, **meta, **arrays)
        tmp.replace(out_path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise MjnavError(f"{out_path}: cannot write the policy file: {e}") from None
    return out_path


# ----------------------------------------------------------------------------------------------
# Numpy runtime (robot computer)


@dataclasses.dataclass(frozen=True)
class PolicyLayout:
    """What the exported policy expects of its inputs and how its actions map to commands.

    Attributes:
        num_beams: lidar beams per frame, ordered from -fov/2 (right) to +fov/2 (left).
        frames: stacked frames, oldest first.
        fov_deg: field of view of the scan, centred on the heading.
        range_min, range_max: the clip range of the ranges (m); no return reads ``range_max``.
        v_max: forward speed at action +1 (m/s); action -1 is standstill.
        w_max: yaw rate at action +-1 (rad/s).
        lidar_pool: the network's lidar front end: minimum over windows of this many adjacent
            beams (of the normalised scan) before the convolutions; 1 = the full scan.
    """

    num_beams: int
    frames: int
    fov_deg: float
    range_min: float
    range_max: float
    v_max: float
    w_max: float
    lidar_pool: int = 1

    @property
    def conv_beams(self) -> int:
        """Positions the convolutions see: ``ceil(num_beams / lidar_pool)``."""
        return -(-self.num_beams // self.lidar_pool)

    @property
    def observation_size(self) -> int:
        """Length of the flat observation: ``frames * (num_beams + 5)``."""
        return ObsLayout(self.num_beams, self.frames).size

    def beam_angles(self) -> np.ndarray:
        """Beam directions (rad) in the robot frame, as ``mjnav.sim.robot.LidarSpec.beam_angles``."""
        fov = math.radians(self.fov_deg)
        if self.num_beams == 1:
            return np.zeros(1)
        if self.fov_deg >= 360:
            return -math.pi + np.arange(self.num_beams) * (2 * math.pi / self.num_beams)
        return np.linspace(-fov / 2, fov / 2, self.num_beams)


def _conv1d_valid(x: np.ndarray, kernel: np.ndarray, bias: np.ndarray, stride: int) -> np.ndarray:
    """flax ``nn.Conv(features, (k,), (stride,), "VALID")`` on channel-last ``x [N, L, C_in]``.

    flax (``lax.conv_general_dilated``) computes a cross-correlation, no kernel flip:
    ``out[n, i, o] = sum_{j, c} x[n, i*stride + j, c] * kernel[j, c, o] + bias[o]`` for
    ``i < (L - k) // stride + 1``.
    """
    k, c_in, c_out = kernel.shape
    # [N, L-k+1, C_in, k] windows (a view), every stride-th one; then one matmul over (C_in, k).
    windows = np.lib.stride_tricks.sliding_window_view(x, k, axis=1)[:, ::stride]
    n, length = windows.shape[:2]
    flat_kernel = kernel.transpose(1, 0, 2).reshape(c_in * k, c_out)
    return (windows.reshape(n * length, c_in * k) @ flat_kernel).reshape(n, length, c_out) + bias


def _relu(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0)


def pool_lidar_min(scan: np.ndarray, lidar_pool: int) -> np.ndarray:
    """Minimum over windows of ``lidar_pool`` beams on the last axis, the last window padded with
    its last beam: ``mjnav.learn.networks.pool_lidar_min`` in numpy."""
    if lidar_pool == 1:
        return scan
    n = scan.shape[-1]
    windows = -(-n // lidar_pool)
    pad = windows * lidar_pool - n
    if pad:
        scan = np.concatenate([scan, np.repeat(scan[..., -1:], pad, axis=-1)], axis=-1)
    return scan.reshape(scan.shape[:-1] + (windows, lidar_pool)).min(axis=-1)


class NumpyPolicy:
    """The exported deterministic policy, in numpy: ``obs -> tanh(mean)`` in ``[-1, 1]``.

    Build with :meth:`load`. Weights are kept as ``float32`` (as trained) and the forward pass
    runs in ``dtype`` (default float32, what the JAX policy computes in).
    """

    def __init__(
        self, layout: PolicyLayout, arrays: Mapping[str, np.ndarray], dtype: Any = np.float32
    ) -> None:
        """Args: layout: the input/output layout; arrays: the npz arrays; dtype: compute dtype."""
        self.layout = layout
        self.dtype = np.dtype(dtype)
        self._w = {k: np.asarray(v, self.dtype) for k, v in arrays.items() if v.dtype.kind == "f"}
        self._strides = {name: int(arrays[f"{name}/stride"]) for name, _ in _CONVS}
        # Dividing by std is what brax does; keep it a division (not a multiply by 1/std) so the
        # float32 rounding matches.
        self._mean = self._w["obs_mean"]
        self._std = self._w["obs_std"]

    @classmethod
    def load(cls, path: str | Path, dtype: Any = np.float32) -> NumpyPolicy:
        """Read an ``.npz`` written by :func:`export_numpy` (no pickle).

        Raises:
            MjnavError: the file is missing, not an npz, not this format/version, or has
                arrays of the wrong shape (names the file).
        """
        path = Path(path)
        if not path.is_file():
            raise MjnavError(f"{path}: policy file not found")
        if not zipfile.is_zipfile(path):  # else np.load's answer is about pickles, of no use here
            raise MjnavError(f"{path}: {_not_an_npz(path)}")
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
            raise MjnavError(f"{path}: not a readable .npz policy file: {e}") from None
        fmt = str(arrays["format"]) if "format" in arrays else None
        if fmt != FORMAT_NAME:
            raise MjnavError(f"{path}: not an mjnav policy export (format {fmt!r})")
        try:
            version = int(arrays.get("layout_version", -1))
        except (TypeError, ValueError):
            version = -1
        if version != LAYOUT_VERSION:
            raise MjnavError(
                f"{path}: layout version {version}, this runtime reads version {LAYOUT_VERSION}"
            )
        missing = [k for k in _required_keys() if k not in arrays]
        if missing:
            raise MjnavError(f"{path}: missing arrays {', '.join(missing)}")
        try:
            # int()/float() of a non-scalar array raises TypeError: a hand-edited or foreign file.
            layout = PolicyLayout(
                num_beams=int(arrays["num_beams"]),
                frames=int(arrays["frames"]),
                fov_deg=float(arrays["fov_deg"]),
                range_min=float(arrays["range_min"]),
                range_max=float(arrays["range_max"]),
                v_max=float(arrays["v_max"]),
                w_max=float(arrays["w_max"]),
                lidar_pool=int(arrays["lidar_pool"]) if "lidar_pool" in arrays else 1,
            )
        except (TypeError, ValueError) as e:
            raise MjnavError(f"{path}: layout fields must be scalars: {e}") from None
        try:
            _check_shapes(layout, arrays)
        except MjnavError as e:
            raise MjnavError(f"{path}: {e}") from None
        return cls(layout, arrays, dtype)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions ``[A, 2]`` (or ``[2]`` for one ``[D]`` observation) in [-1, 1].

        Raises:
            MjnavError: the observation length is not ``layout.observation_size``.
        """
        x = np.asarray(obs, self.dtype)
        single = x.ndim == 1
        if single:
            x = x[None]
        D = self.layout.observation_size
        if x.ndim != 2 or x.shape[-1] != D:
            raise MjnavError(f"observation has shape {np.shape(obs)}, the policy needs [A, {D}]")
        w = self._w
        B, F = self.layout.num_beams, self.layout.frames
        x = (x - self._mean) / self._std
        parts = ObsLayout(B, F).split(x)
        lidar, goal_dir, goal_dist, vel = (
            parts[k] for k in ("lidar", "goal_dir", "goal_dist", "vel")
        )

        # Frames are the conv channels, channel-last as in LidarTorso: [A, F, B] -> [A, B, F].
        h = pool_lidar_min(lidar.reshape(-1, F, B), self.layout.lidar_pool).transpose(0, 2, 1)
        for name, _ in _CONVS:
            h = _relu(_conv1d_valid(h, w[f"{name}/kernel"], w[f"{name}/bias"], self._strides[name]))
        h = h.reshape(h.shape[0], -1)  # row-major over [length, channels], as flax's reshape

        def dense(name: str, v: np.ndarray) -> np.ndarray:
            return _relu(v @ w[f"{name}/kernel"] + w[f"{name}/bias"])

        merged = np.concatenate(
            [
                dense("lidar_dense", h),
                dense("goal_dir_dense", goal_dir),
                dense("goal_dist_dense", goal_dist),
                dense("vel_dense", vel),
            ],
            axis=-1,
        )
        feat = dense("merge_dense", merged)
        action = np.tanh(feat @ w["mean/kernel"] + w["mean/bias"])
        return action[0] if single else action

    def command(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(v, omega)`` in m/s and rad/s, mapped from :meth:`act` as ``NavEnv.action_to_command``.

        ``v = (a0 + 1) / 2 * v_max`` in ``[0, v_max]``, ``omega = a1 * w_max``; scalars (0-d
        arrays) for one ``[D]`` observation, ``[A]`` arrays for a batch.
        """
        a = np.clip(self.act(obs), -1.0, 1.0)
        return (a[..., 0] + 1.0) * 0.5 * self.layout.v_max, a[..., 1] * self.layout.w_max

    def observation_builder(self) -> ObservationBuilder:
        """A fresh :class:`ObservationBuilder` for this policy's layout."""
        return ObservationBuilder(self.layout)


def _not_an_npz(path: Path) -> str:
    """What a file that is no ``.npz`` is, and what to pass instead (this file stands alone on a
    robot computer, so it does not use the package's ``mjnav.files.describe_file``)."""
    with open(path, "rb") as f:
        head = f.read(8)
    if path.suffix.lower() == ".onnx":
        what = "an ONNX model (run it with onnxruntime: docs/interop.md)"
    elif head.startswith(b"\x89PNG"):
        what = "an image (PNG)"
    elif path.suffix.lower() == ".msgpack":
        what = "a run's weights (msgpack); export them with `mjnav export-policy RUN -o policy.npz`"
    else:
        what = "not an .npz archive"
    return f"is {what}; expected the .npz policy that `mjnav export-policy` writes"


def _required_keys() -> list[str]:
    keys = ["obs_mean", "obs_std", "mean/kernel", "mean/bias", *_SCALARS]
    for name, _ in _CONVS:
        keys += [f"{name}/kernel", f"{name}/bias", f"{name}/stride"]
    for name, _ in _DENSES:
        keys += [f"{name}/kernel", f"{name}/bias"]
    return keys


def _check_shapes(layout: PolicyLayout, a: Mapping[str, np.ndarray]) -> None:
    """Raises MjnavError unless the arrays chain into the paper's network for ``layout``."""
    F, D = layout.frames, layout.observation_size

    def want(key: str, shape: tuple[int, ...]) -> None:
        if a[key].shape != shape:
            raise MjnavError(f"array {key} has shape {a[key].shape}, expected {shape}")

    want("obs_mean", (D,))
    want("obs_std", (D,))
    if layout.lidar_pool < 1:
        raise MjnavError(f"lidar_pool must be >= 1, got {layout.lidar_pool}")
    length, channels = layout.conv_beams, F
    for name, _ in _CONVS:
        k, c_in, c_out = (a[f"{name}/kernel"].shape + (0, 0, 0))[:3]
        want(f"{name}/kernel", (k, channels, c_out))
        want(f"{name}/bias", (c_out,))
        stride = int(a[f"{name}/stride"])
        if stride < 1 or length < k:
            raise MjnavError(f"{name}: kernel {k} / stride {stride} do not fit {length} inputs")
        length, channels = (length - k) // stride + 1, c_out
        del c_in
    inputs = {
        "lidar_dense": length * channels,
        "goal_dir_dense": 2 * F,
        "goal_dist_dense": F,
        "vel_dense": 2 * F,
    }
    merged = 0
    for name, size in inputs.items():
        units = a[f"{name}/kernel"].shape[-1]
        want(f"{name}/kernel", (size, units))
        want(f"{name}/bias", (units,))
        merged += units
    units = a["merge_dense/kernel"].shape[-1]
    want("merge_dense/kernel", (merged, units))
    want("merge_dense/bias", (units,))
    want("mean/kernel", (units, 2))
    want("mean/bias", (2,))


class ScanLike(Protocol):
    """Anything shaped like a ROS ``sensor_msgs/LaserScan`` (only these fields are read)."""

    ranges: Any
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float


@dataclasses.dataclass
class LaserScan:
    """A minimal LaserScan: ``ranges[i]`` is the range along ``angle_min + i * angle_increment``.

    Angles are in the robot frame (rad, 0 = forward, positive = left); ranges in metres.
    """

    ranges: np.ndarray
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float


class ObservationBuilder:
    """Builds the policy's observation ``[D]`` from one robot's inputs, one control step at a time.

    Keeps the last ``frames`` frames (oldest first, as :mod:`mjnav.sim.env`); the first call after
    construction or :meth:`reset` repeats its frame ``frames`` times, as the env does at the start
    of an agent-episode. Call :meth:`step` once per control step (the env's ``ctrl_dt``, 0.25 s
    by default), since the policy was trained on frames that far apart.
    """

    def __init__(self, layout: PolicyLayout) -> None:
        """Args: layout: the policy's :class:`PolicyLayout` (``NumpyPolicy.layout``)."""
        self.layout = layout
        self._angles = layout.beam_angles()
        self._history: np.ndarray | None = None  # [frames, num_beams + 5]

    def reset(self) -> None:
        """Forget the history (a new goal or episode); the next :meth:`step` fills every frame."""
        self._history = None

    def ranges(self, scan: ScanLike) -> np.ndarray:
        """The scan's ranges in the policy's beam order and clip range, ``[num_beams]`` float32.

        NaN, +-inf and readings outside the scan's ``[range_min, range_max]`` (which LaserScan
        marks invalid, e.g. no return) become the policy's ``range_max``, as a missing return is
        in training; the rest is clipped to the policy's ``[range_min, range_max]``. A scan with
        a negative ``angle_increment`` (left to right) is reversed.

        Raises:
            MjnavError: the beam count or the angular layout differs from the policy's.
        """
        lay = self.layout
        r = np.asarray(scan.ranges, np.float64).reshape(-1)
        if r.size != lay.num_beams:
            raise MjnavError(
                f"scan has {r.size} beams but the policy was trained on {lay.num_beams} "
                f"(fov {lay.fov_deg:g} deg); resample the scan or export a matching policy"
            )
        inc, start = float(scan.angle_increment), float(scan.angle_min)
        if inc < 0:
            r, start, inc = r[::-1], start + inc * (r.size - 1), -inc
        if lay.num_beams > 1:
            want_start, want_inc = self._angles[0], self._angles[1] - self._angles[0]
            # Half a beam spacing: a scan offset by more would feed each beam its neighbour's range.
            tol = 0.5 * want_inc
            if abs(start - want_start) > tol or abs(inc - want_inc) * (r.size - 1) > tol:
                raise MjnavError(
                    f"scan angles start {start:.5f} step {inc:.6f} rad, the policy needs start "
                    f"{want_start:.5f} step {want_inc:.6f} rad ({lay.num_beams} beams over "
                    f"{lay.fov_deg:g} deg)"
                )
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(r) & (r >= scan.range_min) & (r <= scan.range_max)
        r = np.where(valid, r, lay.range_max)
        return np.clip(r, lay.range_min, lay.range_max).astype(np.float32)

    def frame(self, scan: ScanLike, goal_xy: Any, velocity: Any) -> np.ndarray:
        """One frame ``[num_beams + 5]``: ranges, goal direction, goal distance, (v, omega).

        Args:
            scan: the LaserScan-like scan of this step.
            goal_xy: the goal in the robot frame (x forward, y left), metres.
            velocity: the measured (v, omega), m/s and rad/s.
        """
        g = np.asarray(goal_xy, np.float64).reshape(-1)
        vel = np.asarray(velocity, np.float64).reshape(-1)
        if (
            g.size != 2
            or vel.size != 2
            or not (np.all(np.isfinite(g)) and np.all(np.isfinite(vel)))
        ):
            raise MjnavError(f"goal_xy and velocity must be 2 finite numbers, got {g} and {vel}")
        dist = math.hypot(g[0], g[1])
        safe = max(dist, _GOAL_EPS)
        tail = np.array([g[0] / safe, g[1] / safe, dist, vel[0], vel[1]], np.float32)
        return np.concatenate([self.ranges(scan), tail])

    def step(self, scan: ScanLike, goal_xy: Any, velocity: Any) -> np.ndarray:
        """Push this step's frame and return the observation ``[D]`` float32 (see :meth:`frame`)."""
        f = self.frame(scan, goal_xy, velocity)
        if self._history is None:
            self._history = np.repeat(f[None], self.layout.frames, axis=0)
        else:
            self._history = np.concatenate([self._history[1:], f[None]], axis=0)
        return self.observation()

    def observation(self) -> np.ndarray:
        """The current observation ``[D]`` in the env's layout (requires one :meth:`step`)."""
        if self._history is None:
            raise MjnavError("no frame yet: call step() first")
        lay, h = ObsLayout(self.layout.num_beams, self.layout.frames), self._history
        # Field-major, frame-minor: [lidar F*B | goal_dir F*2 | goal_dist F | vel F*2].
        parts = lay.split_frame(h)  # each field of every frame, [F, width], in storage order
        return np.concatenate([p.reshape(-1) for p in parts.values()]).astype(np.float32)


__all__ = [
    "FORMAT_NAME",
    "LAYOUT_VERSION",
    "LaserScan",
    "NumpyPolicy",
    "ObservationBuilder",
    "PolicyLayout",
    "export_numpy",
]
