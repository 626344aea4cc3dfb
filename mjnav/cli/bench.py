"""``mjnav bench``: environment throughput with random actions (optionally against a peer)."""

from __future__ import annotations

import argparse
from typing import Any

from mjnav.cli.args import add_num_worlds, positive_int
from mjnav.cli.evaluation import progress_line, write_text
from mjnav.cli.outputs import add_force_option, check_output


def cmd_bench(args: argparse.Namespace) -> None:
    """Measure environment throughput with random actions; the report ends with the result as one
    JSON line (--json also writes that line to a file)."""
    from mjnav.eval.bench import format_report, run_bench

    # Before the measurement, as for every command that writes a file.
    out = check_output("bench", args.json, force=args.force, option="--json")
    result = run_bench(
        args.world,
        args.agents,
        args.worlds,
        args.steps,
        num_beams=args.beams,
        lidar_backend=args.lidar_backend,
        peer=args.peer,
        repeats=args.repeats,
        progress=progress_line,
    )
    report = format_report(result)
    print(report)
    if out is not None:  # the report's last line, as `bench-train --json` writes it
        write_text(out, report.splitlines()[-1] + "\n")
        progress_line(f"wrote {out}")  # stderr: stdout still ends with the JSON line


def register(sub: Any) -> None:
    """Add this group's commands to the ``mjnav`` sub-parsers."""
    s = sub.add_parser(
        "bench", help="environment throughput benchmark", description=cmd_bench.__doc__
    )
    s.add_argument("--world", default="swap", help="world name or file")
    s.add_argument(
        "--agents", type=positive_int, default=None, help="robots per world (default: the world's)"
    )
    add_num_worlds(s, 4096, "parallel world instances")
    s.add_argument("--steps", type=positive_int, default=100, help="steps per timed run")
    s.add_argument("--beams", type=positive_int, default=1081, help="lidar beams per robot")
    s.add_argument(
        "--lidar-backend",
        choices=("caster", "mjx"),
        default="caster",
        help="lidar: the fused 2D ray caster, or MuJoCo's rangefinder sensors in MJX",
    )
    s.add_argument(
        "--peer", choices=("jaxnav",), default=None, help="also measure a peer simulator"
    )
    s.add_argument(
        "--repeats",
        type=positive_int,
        default=3,
        help="timed runs after the compile (the report gives their median)",
    )
    s.add_argument("--json", default=None, help="also write the result as one JSON line here")
    add_force_option(s)
    s.set_defaults(func=cmd_bench)
