"""``mjnav render`` and ``mjnav show``: a rollout video and a world map."""

from __future__ import annotations

import argparse
from typing import Any

from mjnav.cli.args import nonneg_int, positive_float, positive_int, seed
from mjnav.cli.outputs import MAX_VIDEO_SIDE, add_force_option, check_output, image_side
from mjnav.errors import MjnavError, plural


def cmd_render(args: argparse.Namespace) -> None:
    """Render a rollout of one world as an MP4 or GIF (trails, goals, outcome marks, lidar, A*)."""
    import jax

    from mjnav.cli.evaluation import loaded_policy, progress_line
    from mjnav.eval.evaluate import check_policy_arg
    from mjnav.eval.render import gl_backend, render_rollout
    from mjnav.sim.env import make_env

    out = check_output("render", args.output, force=args.force)
    check_fps(args.fps, out.suffix.lower())
    check_policy_arg(args.policy)
    resolved = loaded_policy(args.policy)
    beams = resolved.beams_or(args.beams)
    env = make_env(
        args.world,
        args.agents,
        lidar__num_beams=beams,
        max_steps=args.max_steps,
        action_space=resolved.action_space,
    )
    check_robot_options(args, env.num_agents)
    backend = gl_backend()  # no GL (or a bad MUJOCO_GL) is said before the rollout, not after
    policy = resolved.make(env, deterministic=not args.stochastic)
    frames = render_rollout(
        env,
        policy,
        jax.random.PRNGKey(args.seed),
        args.steps,
        out,
        width=args.width,
        height=args.height,
        show_lidar_of=args.lidar,
        astar_of=args.astar,
        fps=args.fps,
        progress=progress_line,
    )
    h, w = frames[0].shape[:2]
    print(f"wrote {out} ({plural(len(frames), 'frame')} {w}x{h}, GL {backend})")


# The highest frame rate each format plays: a GIF counts frame times in 10 ms and players show
# frames under 20 ms at 10 fps (so 50 fps); an MP4 here is for people, at most 240 fps.
MAX_FPS = {".gif": 50.0, ".mp4": 240.0}


def check_fps(fps: float | None, suffix: str) -> None:
    """``--fps`` within what the output format plays (:data:`MAX_FPS`), said before any work."""
    limit = MAX_FPS.get(suffix)
    if fps is not None and limit is not None and fps > limit:
        raise MjnavError(
            f"--fps {fps:g}: a {suffix} plays at most {limit:g} frames per second; pass "
            f"--fps {limit:g} or less (the default is real time, 4 fps)"
        )


def check_robot_options(args: argparse.Namespace, num_agents: int) -> None:
    """``--lidar ROBOT`` and ``--astar ROBOT`` name a robot of the world, in the options' words."""
    for option, robot in (("--lidar", args.lidar), ("--astar", args.astar)):
        if robot is not None and robot >= num_agents:
            robots = "robot 0" if num_agents == 1 else f"robots 0 to {num_agents - 1}"
            raise MjnavError(
                f"{option} {robot}: no such robot; the world has {plural(num_agents, 'robot')} "
                f"({robots})"
            )


def cmd_show(args: argparse.Namespace) -> None:
    """Draw a world's map with its start and goal nodes as a PNG (the paper's Figure 2)."""
    from mjnav.eval.render import show_world

    # The path written (map -> map.png), checked before the world is even read.
    out = check_output("show", args.output, force=args.force)
    out = show_world(args.world, out, size=args.size)
    print(f"wrote {out}")


def register(sub: Any) -> None:
    """Add this group's commands to the ``mjnav`` sub-parsers."""
    s = sub.add_parser(
        "render", help="render a rollout video (MP4 or GIF)", description=cmd_render.__doc__
    )
    s.add_argument("--policy", default="scripted", help="run directory, 'scripted' or 'random'")
    s.add_argument("--world", default="swap", help="world name or file (default: swap)")
    s.add_argument(
        "--agents", type=positive_int, default=None, help="robots (default: the world's)"
    )
    s.add_argument("-o", "--output", required=True, help="output .mp4 or .gif path")
    s.add_argument("--steps", type=positive_int, default=200, help="control steps (0.25 s each)")
    s.add_argument("--max-steps", type=positive_int, default=500, help="steps before a timeout")
    s.add_argument("--lidar", type=nonneg_int, default=None, metavar="ROBOT", help="draw its rays")
    s.add_argument(
        "--astar",
        type=nonneg_int,
        default=None,
        metavar="ROBOT",
        help="draw its shortest path (the evaluation's reference)",
    )
    s.add_argument(
        "--beams", type=positive_int, default=None, help="lidar beams (default: policy's)"
    )
    s.add_argument(
        "--width",
        type=image_side(MAX_VIDEO_SIDE),
        default=None,
        help="pixels (default: from the world's aspect)",
    )
    s.add_argument(
        "--height",
        type=image_side(MAX_VIDEO_SIDE),
        default=None,
        help="pixels (default: 640 on the longer side)",
    )
    s.add_argument(
        "--fps",
        type=positive_float,
        default=None,
        help="frame rate, above 0 and at most 50 for .gif, 240 for .mp4 (default: real time, "
        "1 / the control step)",
    )
    s.add_argument("--stochastic", action="store_true", help="sample actions (default: mean)")
    s.add_argument("--seed", type=seed, default=0, help="random seed")
    add_force_option(s)
    s.set_defaults(func=cmd_render)

    s = sub.add_parser(
        "show", help="draw a world map with its nodes (PNG)", description=cmd_show.__doc__
    )
    s.add_argument("world", help="world name or world file")
    s.add_argument("-o", "--output", required=True, help="output .png path")
    s.add_argument(
        "--size", type=image_side(), default=800, help="pixels on the longer side (16 to 8192)"
    )
    add_force_option(s)
    s.set_defaults(func=cmd_show)
