"""``mjnav export-policy``: a trained run's policy as a JAX-free numpy ``.npz``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from mjnav.cli.outputs import add_force_option, check_output


def cmd_export_policy(args: argparse.Namespace) -> None:
    """Export a trained run's deterministic policy as a numpy .npz file for a robot computer."""
    from mjnav.export import NumpyPolicy, export_numpy
    from mjnav.learn.runs import check_policy_dir, resolve_run, split_checkpoint

    head, _ = split_checkpoint(args.run_dir)
    if not Path(head).is_dir():  # a missing folder or a file (pol.npz): said first
        check_policy_dir(head)
    out = check_output("export-policy", args.output, force=args.force)  # before the run is read
    run = resolve_run(args.run_dir)
    print(run.loaded_line(), flush=True)
    out = export_numpy(run, out)
    policy = NumpyPolicy.load(out)  # read back, so a bad export fails here and not on the robot
    lay = policy.layout
    print(
        f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB): {lay.num_beams} beams x {lay.frames} "
        f"frames, fov {lay.fov_deg:g} deg, v in [0, {lay.v_max:g}] m/s, "
        f"omega in [-{lay.w_max:g}, {lay.w_max:g}] rad/s"
    )


def register(sub: Any) -> None:
    """Add this group's commands to the ``mjnav`` sub-parsers."""
    s = sub.add_parser(
        "export-policy",
        help="export a trained policy as a numpy .npz",
        description=cmd_export_policy.__doc__,
    )
    s.add_argument(
        "run_dir",
        metavar="RUN_DIR",
        help="a training run or shipped policy directory; RUN@best, RUN@latest or RUN@UPDATE "
        "choose a checkpoint",
    )
    s.add_argument("-o", "--output", required=True, help="output .npz path")
    add_force_option(s)
    s.set_defaults(func=cmd_export_policy)
