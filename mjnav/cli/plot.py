"""``mjnav plot``: learning curves of run directories as PNG."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from mjnav.cli.args import nonneg_int
from mjnav.cli.outputs import add_force_option, check_output


def cmd_plot(args: argparse.Namespace) -> None:
    """Learning curves as PNG: 'algos RUN [RUN ...]' compares algorithms over seeds (Figure 3: PPO
    vs A2C vs DDQN), 'worlds RUN' draws one run's success per world."""
    from mjnav.errors import MjnavError, plural
    from mjnav.eval.plots import plot_algorithms, plot_worlds

    out = check_output("plot", args.out, force=args.force)  # the path written: p7 -> p7.png
    if note := smooth_note(args.smooth, args.runs):
        print(note, file=sys.stderr)
    if args.kind == "worlds":
        if len(args.runs) != 1:
            raise MjnavError(
                f"plot worlds takes one run directory, got {len(args.runs)} "
                "(plot algos compares several)"
            )
        labels = plot_worlds(args.runs[0], out, smooth=args.smooth)
        print(f"wrote {out} ({plural(len(labels), 'world')})")
    else:
        groups = plot_algorithms(args.runs, out, key=args.metric, smooth=args.smooth)
        print(f"wrote {out}")
        for _, group in sorted(groups.items()):
            print(f"  {group.note()}")


def smooth_note(smooth: int, runs: list[str]) -> str | None:
    """A note when ``--smooth`` is longer than every curve (each point then averages all the
    updates before it), None otherwise or when no curve can be read (the plot says why)."""
    from mjnav.learn.runs import read_curve

    longest = max((len(read_curve(Path(r) / "progress.jsonl")) for r in runs), default=0)
    if longest == 0 or smooth <= longest:
        return None
    return (
        f"note: --smooth {smooth} is longer than the curve ({longest} updates); each point "
        f"averages all the updates before it (--smooth {longest} or less is a moving average)"
    )


def register(sub: Any) -> None:
    """Add this group's commands to the ``mjnav`` sub-parsers."""
    s = sub.add_parser(
        "plot", help="learning-curve PNGs from run directories", description=cmd_plot.__doc__
    )
    s.add_argument(
        "kind",
        choices=("algos", "worlds"),
        metavar="{algos,worlds}",
        help="algos: success per algorithm over seeds (Figure 3); worlds: one run's success per world",
    )
    s.add_argument(
        "runs",
        nargs="+",
        metavar="RUN",
        help="run directories (with progress.jsonl): one for worlds, one or more for algos",
    )
    s.add_argument(
        "-o", "--out", required=True, help="output .png, .pdf or .svg (.png added if no suffix)"
    )
    s.add_argument("--metric", default="episode/goal_rate", help="curve key for algos")
    s.add_argument(
        "--smooth",
        type=nonneg_int,
        default=5,
        help="moving average over this many updates; 0 or 1: none (each point is its own update)",
    )
    add_force_option(s)
    s.set_defaults(func=cmd_plot)
