"""One control step of an exported policy on a robot computer: numpy only, no JAX.

Usage::

    mjnav export-policy runs/smoke -o policy.npz      # on the training machine
    python train/robot_step_example.py policy.npz     # on the robot (numpy only)

The scan is fabricated: the robot stands in the middle of a straight corridor (walls parallel
to its heading), so each beam's range follows from the corridor's half width; beams that run
along the corridor see nothing and read ``inf``, which the builder treats as no return. On a
real robot, feed the lidar driver's LaserScan, the goal transformed into the robot frame and
the odometry's (v, omega) to :meth:`ObservationBuilder.step` every control step (0.25 s).

``mjnav/export.py`` is loaded as a standalone file: ``import mjnav`` would import JAX
and MuJoCo (the package's ``__init__``), which a robot computer need not have.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType

import numpy as np

RUNTIME = Path(__file__).resolve().parents[1] / "mjnav" / "export.py"


def load_runtime(path: Path = RUNTIME) -> ModuleType:
    """Import ``mjnav/export.py`` (with ``mjnav/sim/observation.py`` beside it) from its file, without the ``mjnav`` package."""
    spec = importlib.util.spec_from_file_location("mjnav_policy_runtime", path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"cannot load the policy runtime {path}")
    module = importlib.util.module_from_spec(spec)
    # dataclasses look their module up in sys.modules while the file executes.
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def corridor_scan(
    runtime: ModuleType, layout: object, half_width: float, scan_range_max: float = 30.0
) -> object:
    """A LaserScan of a robot centred in a corridor of walls at ``y = +-half_width``.

    Args:
        runtime: the loaded ``export`` module.
        layout: the policy's ``PolicyLayout`` (beam count and field of view to match).
        half_width: distance from the robot to either wall (m).
        scan_range_max: the sensor's reported maximum; farther walls read ``inf``.
    """
    angles = layout.beam_angles()  # type: ignore[attr-defined]
    with np.errstate(divide="ignore"):
        ranges = half_width / np.abs(np.sin(angles))
    ranges[ranges > scan_range_max] = np.inf  # what a driver reports for "no return"
    increment = float(angles[1] - angles[0]) if len(angles) > 1 else 0.0
    return runtime.LaserScan(
        ranges=ranges.astype(np.float32),
        angle_min=float(angles[0]),
        angle_increment=increment,
        range_min=0.02,
        range_max=scan_range_max,
    )


def finite(value: str) -> float:
    """A finite number (``nan`` and ``inf`` are no goal or velocity), or an argparse error."""
    try:
        x = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {value!r}") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {value!r}")
    return x


def positive(value: str) -> float:
    """A finite number > 0, or an argparse error."""
    x = finite(value)
    if x <= 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {value!r}")
    return x


def main(argv: list[str] | None = None) -> int:
    """Print the (v, omega) command for one fabricated control step."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("policy", help="an .npz written by `mjnav export-policy`")
    p.add_argument("--half-width", type=positive, default=1.0, help="corridor half width (m)")
    p.add_argument(
        "--goal",
        type=finite,
        nargs=2,
        default=(4.0, 1.0),
        metavar=("X", "Y"),
        help="the goal in the robot frame (m)",
    )
    p.add_argument(
        "--vel",
        type=finite,
        nargs=2,
        default=(0.3, 0.0),
        metavar=("V", "W"),
        help="the odometry's (v m/s, omega rad/s)",
    )
    args = p.parse_args(argv)

    runtime = load_runtime()
    try:  # a bad file or input is one line, as the mjnav commands print it
        policy = runtime.NumpyPolicy.load(args.policy)
        builder = policy.observation_builder()
        scan = corridor_scan(runtime, policy.layout, args.half_width)
        obs = builder.step(scan, args.goal, args.vel)
        v, w = policy.command(obs)
    except runtime.MjnavError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    lay = policy.layout
    print(
        f"policy: {lay.num_beams} beams x {lay.frames} frames, obs {obs.shape[0]}; "
        f"goal ({args.goal[0]:g}, {args.goal[1]:g}) m, "
        f"heading to goal {math.degrees(math.atan2(args.goal[1], args.goal[0])):.1f} deg"
    )
    print(f"command: v={float(v):.4f} m/s omega={float(w):.4f} rad/s")
    # The point of the export: the robot side never imports JAX.
    assert "jax" not in sys.modules, "jax was imported"
    return 0


if __name__ == "__main__":
    sys.exit(main())
