"""``mjnav export-onnx``: the interfaces of neighbouring tools on the command line (docs/interop.md)."""

from __future__ import annotations

import argparse
from typing import Any

from mjnav.cli.outputs import add_force_option, check_output


def cmd_export_onnx(args: argparse.Namespace) -> None:
    """Export a trained run's (or shipped policy's) deterministic policy as ONNX for onnxruntime."""
    from mjnav.interop.onnx import export_onnx, model_layout
    from mjnav.learn.runs import resolve_run
    from mjnav.sim.observation import ObsLayout

    check_output("export-onnx", args.output, force=args.force)  # before reading the run: fail fast
    run = resolve_run(args.run_dir)
    print(run.loaded_line(), flush=True)
    out = export_onnx(run, args.output, force=args.force)
    lay = model_layout(out)
    print(
        f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB): input 'obs' [N, "
        f"{ObsLayout(lay['num_beams'], lay['frames']).size}] ({lay['num_beams']} beams x "
        f"{lay['frames']} "
        f"frames, fov {lay['fov_deg']:g} deg), output 'action' [N, 2] in [-1, 1]: "
        f"v = (a0 + 1) / 2 * {lay['v_max']:g} m/s, omega = a1 * {lay['w_max']:g} rad/s"
    )


def register(sub: Any) -> None:
    """Add this group's commands to the ``mjnav`` sub-parsers."""
    s = sub.add_parser(
        "export-onnx",
        help="export a trained policy as ONNX (observation in, action out)",
        description=cmd_export_onnx.__doc__,
    )
    s.add_argument(
        "run_dir",
        metavar="RUN",
        help="a training run or shipped policy directory; RUN@best, RUN@latest or RUN@UPDATE "
        "choose a checkpoint",
    )
    s.add_argument("-o", "--output", required=True, help="output .onnx path")
    add_force_option(s)
    s.set_defaults(func=cmd_export_onnx)
