"""``mjnav worlds`` and ``mjnav export``: the shipped worlds and a world as MJCF."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from mjnav.cli.args import positive_int


def cmd_worlds(args: argparse.Namespace) -> None:
    """List the shipped worlds."""
    from mjnav.worlds import get_world, list_worlds

    print(
        f"{'world':<14} {'agents':<16} {'size (m)':<12} {'boxes':>5} {'circles':>7} {'nodes':>5}  pairing"
    )
    for name in list_worlds():
        w = get_world(name)
        counts = ",".join(str(c) for c in w.agent_counts)
        print(
            f"{name:<14} {counts:<16} {w.width:g} x {w.height:<6g} {len(w.boxes):>5} "
            f"{len(w.circles):>7} {len(w.all_nodes()):>5}  {w.pairing}"
        )


def cmd_export(args: argparse.Namespace) -> None:
    """Write a standalone MJCF of a world with N robots and their rangefinders."""
    import jax
    import numpy as np

    from mjnav.sim.env import make_env

    env = make_env(args.world, args.agents, lidar__num_beams=args.beams)
    state = jax.jit(env.reset)(jax.random.PRNGKey(args.seed))
    poses = np.asarray(env.poses(state.pipeline_state))
    spec = env.export_spec(poses)
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(spec.to_xml())
    print(
        f"wrote {out} ({env.num_agents} robots x {env.lidar.num_beams} rangefinders, keyframe 'start')"
    )


def register(sub: Any) -> None:
    """Add this group's commands to the ``mjnav`` sub-parsers."""
    s = sub.add_parser("worlds", help="list the shipped worlds", description=cmd_worlds.__doc__)
    s.set_defaults(func=cmd_worlds)

    s = sub.add_parser(
        "export", help="write a standalone MJCF of a world", description=cmd_export.__doc__
    )
    s.add_argument("world", help="world name or world file")
    s.add_argument(
        "--agents", type=positive_int, default=None, help="robots (default: the world's)"
    )
    s.add_argument("--beams", type=positive_int, default=1081, help="lidar beams per robot")
    s.add_argument(
        "--seed", type=int, default=0, help="seed of the start layout (keyframe 'start')"
    )
    s.add_argument("-o", "--output", required=True, help="output .xml path")
    s.set_defaults(func=cmd_export)
