"""``mjnav drive-bag``: a recorded robot's scans through the exported policy (docs/interop.md)."""

from __future__ import annotations

import argparse
import math
from typing import Any

from mjnav.cli.args import positive_float
from mjnav.cli.outputs import add_force_option, check_output
from mjnav.errors import MjnavError, plural


def parse_goal(values: list[str]) -> tuple[float, float]:
    """``--goal X Y`` as two finite numbers, or a one-line MjnavError."""
    try:
        goal = tuple(float(v) for v in values)
    except ValueError:
        goal = ()
    if len(goal) != 2 or not all(math.isfinite(g) for g in goal):
        raise MjnavError(f"--goal expects two numbers X Y (metres, odometry frame), got {values}")
    return goal[0], goal[1]


def cmd_drive_bag(args: argparse.Namespace) -> None:
    """Run a ROS 1 or ROS 2 bag's scans and odometry through an exported (.npz) policy and write the
    command it gives at every control step; --plot draws v, omega and the closest range over time
    beside the recorded cmd_vel."""
    from mjnav.export import NumpyPolicy
    from mjnav.interop.drive_bag import drive, plot_commands, read_bag, write_commands
    from mjnav.interop.rosbag import require_rosbags

    goal = parse_goal(args.goal)
    require_rosbags("drive-bag")
    out = check_output("drive-bag", args.output, force=args.force)
    plot = check_output("drive-bag", args.plot, force=args.force, option="--plot")
    policy = NumpyPolicy.load(args.policy)
    data = read_bag(args.bag, args.scan_topic, args.odom_topic, args.cmd_topic)
    result = drive(data, policy, goal, args.control_dt)
    n, diff = result["steps"], result["differentiated"]
    vel = (
        "velocity from the odometry twist"
        if diff == 0
        else f"velocity differentiated from poses in {diff} of {plural(n, 'step')} "
        "(twist zero or missing)"
    )
    print(f"{args.bag}: {plural(n, 'control step')} of {args.control_dt:g} s; {vel}")
    cols = result["columns"]
    if out is None:
        print("t_s,v,omega")
        for t, v, w in zip(cols["t_s"], cols["v"], cols["omega"], strict=True):
            print(f"{t:.3f},{v:.4f},{w:.4f}")
    else:
        meta = {
            "bag": str(args.bag),
            "policy": str(args.policy),
            "goal": list(goal),
            "control_dt": args.control_dt,
            "velocity_differentiated_steps": diff,
        }
        write_commands(out, result, meta)
        print(f"wrote {out}")
    if plot is not None:
        plot_commands(plot, result, f"{args.bag} through {args.policy}")
        print(f"wrote {plot}")


def register(sub: Any) -> None:
    """Add ``mjnav drive-bag`` to the ``mjnav`` sub-parsers."""
    s = sub.add_parser(
        "drive-bag",
        help="a recorded robot's scans (ROS 1/2 bag) through an exported policy",
        description=cmd_drive_bag.__doc__,
    )
    s.add_argument("bag", metavar="BAG", help="ROS 1 .bag, ROS 2 bag folder, .mcap or .db3")
    s.add_argument("--policy", required=True, help="the .npz that mjnav export-policy writes")
    s.add_argument("--scan-topic", default="/scan", help="sensor_msgs/LaserScan topic")
    s.add_argument("--odom-topic", default="/odom", help="nav_msgs/Odometry topic")
    s.add_argument(
        "--cmd-topic", default="/cmd_vel", help="recorded Twist commands (plotted when present)"
    )
    s.add_argument(
        "--goal", nargs="+", required=True, metavar="X Y", help="goal in the odometry frame (m)"
    )
    s.add_argument(
        "--control-dt", type=positive_float, default=0.25, help="the policy's control period (s)"
    )
    s.add_argument("-o", "--output", default=None, help="commands as .json or .csv")
    s.add_argument("--plot", default=None, metavar="CMDS.png", help="plot of the commands")
    add_force_option(s)
    s.set_defaults(func=cmd_drive_bag)
