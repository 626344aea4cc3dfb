"""``mjnav replay``: evaluation rollouts as one self-contained, interactive HTML page.

Takes the options of ``mjnav eval`` (the same parsing and checks: :func:`add_rollout_arguments`,
:func:`rollout_env`) and checks the output page before any rollout; the recording and the page are
:mod:`mjnav.eval.replay`.
"""

from __future__ import annotations

import argparse
from typing import Any

from mjnav.cli.args import TABLES_HELP, nonneg_int, positive_int
from mjnav.cli.evaluation import (
    add_bag_option,
    add_rollout_arguments,
    bag_output,
    jax_key,
    progress_line,
    rollout_banner,
    rollout_env,
)
from mjnav.cli.outputs import add_force_option, check_output


def cmd_replay(args: argparse.Namespace) -> None:
    """Record evaluation rollouts into one HTML file that replays them in a browser (no network, no
    server): the world top-down, robots with trails, goals and outcome marks, a timeline, one
    robot's lidar rays, observation summaries, the agent-episode table and shortest paths. A
    recording whose page would pass 5 MB is said so (with the --steps that fits) before it starts."""
    from mjnav.eval.evaluate import check_policy_arg
    from mjnav.eval.replay import (
        check_rays,
        page_size_note,
        record_replay,
        replay_summary,
        write_replay,
    )

    check_policy_arg(args.policy)
    out = check_output("replay", args.output, force=args.force)
    bag = bag_output("replay", args)
    env, policy, beams = rollout_env(args)
    rays = None if args.no_rays else (args.rays_world, args.rays)
    check_rays(rays, args.worlds, env.num_agents)
    print(rollout_banner(args, env, beams), flush=True)
    note = page_size_note(
        args.worlds, env.num_agents, args.steps, None if rays is None else env.lidar.num_beams
    )
    if note is not None:  # before the rollout, which may take minutes
        progress_line(note)
    result, replay = record_replay(
        env,
        policy,
        jax_key(args.seed),
        args.worlds,
        args.steps,
        rays=rays,
        policy_name=args.policy,
        seed=args.seed,
        progress=progress_line,
        bag=bag is not None,
    )
    if result.episodes:
        print(result.markdown())
    print(replay_summary(write_replay(out, replay), replay))
    if bag is not None:
        from mjnav.interop.rosbag import bag_summary, write_bag

        print(bag_summary(write_bag(bag, env, result), result))


def register(sub: Any) -> None:
    """Add ``mjnav replay`` to the ``mjnav`` sub-parsers."""
    s = sub.add_parser(
        "replay",
        help="evaluation rollouts as an interactive HTML replay",
        description=cmd_replay.__doc__,
        epilog=TABLES_HELP,
    )
    add_rollout_arguments(s, worlds=8)
    s.add_argument("--steps", type=positive_int, default=500, help="control steps (0.25 s each)")
    s.add_argument(
        "--rays",
        type=nonneg_int,
        default=0,
        metavar="ROBOT",
        help="record this robot's lidar scans (of world --rays-world)",
    )
    s.add_argument(
        "--rays-world", type=nonneg_int, default=0, metavar="K", help="world of the --rays robot"
    )
    s.add_argument("--no-rays", action="store_true", help="record no lidar scans (a smaller file)")
    s.add_argument("-o", "--output", required=True, help="output .html path")
    add_bag_option(s)
    add_force_option(s)
    s.set_defaults(func=cmd_replay)
