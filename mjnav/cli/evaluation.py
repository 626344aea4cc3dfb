"""``mjnav demo`` and ``mjnav bench``, and the evaluation, render, plot, transfer and export-policy
commands registered by their modules."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from mjnav.cli.args import positive_int
from mjnav.paths import DEFAULT_POLICY


def cmd_demo(args: argparse.Namespace) -> None:
    """Run the shipped trained policy (and the scripted baseline) in a paper world, batched: the
    outcome table, the world map (PNG) and a video (MP4)."""
    import jax

    from mjnav.errors import MjnavError
    from mjnav.eval.evaluate import evaluate, markdown_table, policy_beams, policy_from_arg
    from mjnav.sim.env import make_env

    beams = policy_beams(args.policy) or 1081
    env = make_env(args.world, args.agents, lidar__num_beams=beams)
    print(
        f"world {args.world}: {env.num_agents} agents x {args.worlds} worlds, policy {args.policy} "
        f"({beams} lidar beams), backend {jax.default_backend()}",
        flush=True,
    )
    rows = []
    for label, arg in (
        (f"{env.world.name} (trained)", args.policy),
        (f"{env.world.name} (scripted)", "scripted"),
    ):
        t0 = time.time()
        policy = policy_from_arg(arg, env)
        r = evaluate(env, policy, jax.random.PRNGKey(args.seed), args.worlds, args.episodes)
        print(
            f"  {label}: {r.episodes} agent-episodes in {time.time() - t0:.1f} s (compile included)",
            flush=True,
        )
        rows.append((label, r))
    print(markdown_table(rows))
    if not args.out:
        return
    from mjnav.eval.render import render_rollout, show_world

    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    png = show_world(env.world, folder / f"{env.world.name}.png")
    print(f"world map: {png}")
    try:
        video = folder / f"{env.world.name}_{env.num_agents}.mp4"
        render_rollout(
            env,
            policy_from_arg(args.policy, env),
            jax.random.PRNGKey(args.seed),
            args.video_steps,
            video,
            show_lidar_of=0,
        )
        print(f"video: {video}")
    except MjnavError as e:  # no GL backend: the table and the map are still useful
        print(f"no video: {e}")


def cmd_bench(args: argparse.Namespace) -> None:
    """Measure environment throughput with random actions."""
    from mjnav.eval.bench import format_report, run_bench

    result = run_bench(
        args.world,
        args.agents,
        args.worlds,
        args.steps,
        num_beams=args.beams,
        lidar_backend=args.lidar_backend,
        peer=args.peer,
        repeats=args.repeats,
    )
    print(format_report(result))


def register(sub: Any) -> None:
    """Add this group's commands to the ``mjnav`` sub-parsers."""
    s = sub.add_parser(
        "demo",
        help="shipped policy in a paper world: table, map, video",
        description=cmd_demo.__doc__,
    )
    s.add_argument("--world", default="swap", help="world name or file (default: swap)")
    s.add_argument("--agents", type=positive_int, default=None)
    s.add_argument("--worlds", type=positive_int, default=8, help="parallel world instances")
    s.add_argument(
        "--policy", default=str(DEFAULT_POLICY), help="run/policy directory, scripted or random"
    )
    s.add_argument(
        "--episodes", type=positive_int, default=200, help="agent-episodes per table row"
    )
    s.add_argument("--seed", type=int, default=0)
    s.add_argument(
        "--out", default="out/demo", help="folder for the world map and video ('' for none)"
    )
    s.add_argument(
        "--video-steps", type=positive_int, default=120, help="control steps in the video"
    )
    s.set_defaults(func=cmd_demo)

    s = sub.add_parser(
        "bench", help="environment throughput benchmark", description=cmd_bench.__doc__
    )
    s.add_argument("--world", default="swap")
    s.add_argument("--agents", type=positive_int, default=None)
    s.add_argument("--worlds", type=positive_int, default=4096, help="parallel world instances")
    s.add_argument("--steps", type=positive_int, default=100, help="steps per timed run")
    s.add_argument("--beams", type=positive_int, default=1081)
    s.add_argument("--lidar-backend", choices=("caster", "mjx"), default="caster")
    s.add_argument(
        "--peer", choices=("jaxnav",), default=None, help="also measure a peer simulator"
    )
    s.add_argument("--repeats", type=positive_int, default=3)
    s.set_defaults(func=cmd_bench)

    from mjnav.eval.evaluate import register as register_eval  # eval, paper
    from mjnav.eval.plots import register as register_plot  # matplotlib imported on use
    from mjnav.eval.render import register as register_render  # render, show
    from mjnav.eval.transfer import register as register_transfer
    from mjnav.export import register as register_export_policy  # numpy-only import

    register_eval(sub)
    register_render(sub)
    register_export_policy(sub)
    register_plot(sub)
    register_transfer(sub)
