"""``mjnav worlds``, ``mjnav import-map`` and ``mjnav export``: list worlds, import ROS maps, MJCF."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from mjnav.cli.args import positive_int, seed
from mjnav.cli.outputs import add_force_option, check_output
from mjnav.errors import WorldError, plural
from mjnav.files import atomic_write


class _RawWithDefaults(
    argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter
):
    """Option defaults in ``--help`` (as every command) and the epilog's line breaks kept."""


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
    print()
    print(WORLD_SPECS_HELP)


WORLD_SPECS_HELP = """\
Wherever a command takes a world, it also accepts:
  procgen-<seed>[-<agents>]   a procedural world (8 agents by default), e.g. procgen-42-16
  PATH.yaml / PATH.json       a world file (schema: docs/worlds.md)
  MAP.yaml[@nodes=N,agents=K,seed=S]
                              a ROS map_server map, e.g. assets/maps/example.yaml@nodes=24;
                              'mjnav import-map MAP.yaml -o world.yaml' turns one into a world file"""


def import_map_words(e: Any, args: argparse.Namespace) -> str:
    """A map's node error in ``import-map``'s options (``--nodes 300``, ``--agents 100``), not the
    ``@nodes=`` form of ``--world`` nor a count the user never gave."""
    from mjnav.worlds.ros_map import TooFewNodesError

    if e.field != "nodes":
        return str(e)
    if not isinstance(e, TooFewNodesError):  # fewer than 2 asked for
        return f"--nodes {args.nodes}: {e.message}"
    if e.fit < 2:
        asked = f"--nodes {args.nodes}" if args.nodes else f"--agents {args.agents}"
        return f"{asked}: {e.source}: {e.message.split(' (')[0]}"
    room = f"only {e.fit} nodes fit the largest connected free area of {e.source}"
    if args.nodes is not None:
        return (
            f"--nodes {args.nodes}: {room}; pass --nodes {e.fit} or fewer (at most "
            f"{e.fit - 1} agents: --agents {e.fit - 1})"
        )
    agents = args.agents if args.agents is not None else "the default"
    return (
        f"--agents {agents}: {room}, so at most {e.fit - 1} agents fit this map; pass "
        f"--agents {e.fit - 1} or fewer"
    )


def cmd_import_map(args: argparse.Namespace) -> None:
    """Import a ROS map_server map (YAML + image) as a world file you can edit and use as --world.

    Occupied and unknown cells become boxes, and --nodes start/goal nodes are sampled (from --seed)
    on the largest free region a robot can reach. The file loads back to the same world.
    """
    from mjnav.errors import MjnavError
    from mjnav.worlds.ros_map import is_ros_map, load_ros_map
    from mjnav.worlds.schema import load_world_file, read_yaml

    src = Path(args.map)
    # Before the map is even read; the input map itself is refused, --force or not.
    out = check_output("import-map", args.output, force=args.force, inputs=(src,))
    if not is_ros_map(read_yaml(src)):
        raise MjnavError(f"{src}: not a ROS map_server map (no image/resolution/origin fields)")
    try:
        world = load_ros_map(src, agents=args.agents, num_nodes=args.nodes, seed=args.seed)
    except WorldError as e:
        raise MjnavError(import_map_words(e, args)) from None
    text = world.to_yaml() if out.suffix != ".json" else world.to_json()
    header = (
        ""
        if out.suffix == ".json"
        else (
            f"# World imported by `mjnav import-map {src.name}` (seed {args.seed}); edit freely.\n"
            "# Obstacles are the map's occupied and unknown cells merged into boxes.\n"
        )
    )
    # Written beside the target and renamed, so an interrupted run leaves no half-written world.
    atomic_write(out, header + text)
    back = load_world_file(out)
    print(
        f"wrote {out}: {world.width:g} x {world.height:g} m, "
        f"{plural(len(back.boxes), 'box', 'boxes')}, "
        f"{plural(len(back.nodes), 'node')}, agents {','.join(map(str, back.agent_counts))} "
        f"(use it as --world {out})"
    )


def cmd_export(args: argparse.Namespace) -> None:
    """Write a standalone MJCF of a world with N robots and their rangefinders.

    --dynamics wheeled writes the robot a MuJoCo viewer user expects: gravity, wheel-floor and hull
    contacts, and two wheel motors per robot; planar (the default) has velocity actuators on x, y
    and yaw and no contacts. Either way the keyframe 'start' holds a valid start layout.
    """
    from mjnav.sim.env import make_env

    # Before the work, not after it.
    out = check_output("export", args.output, force=args.force)
    env = make_env(args.world, args.agents, lidar__num_beams=args.beams, dynamics=args.dynamics)
    spec = env.export_spec(seed=args.seed)
    atomic_write(out, spec.to_xml())
    print(
        f"wrote {out} ({plural(env.num_agents, 'robot')} x "
        f"{plural(env.lidar.num_beams, 'rangefinder')}, "
        f"{args.dynamics} dynamics, keyframe 'start')"
    )


def register(sub: Any) -> None:
    """Add this group's commands to the ``mjnav`` sub-parsers."""
    s = sub.add_parser(
        "worlds",
        help="list the shipped worlds",
        description=cmd_worlds.__doc__,
        epilog=WORLD_SPECS_HELP,
        formatter_class=_RawWithDefaults,
    )
    s.set_defaults(func=cmd_worlds)

    s = sub.add_parser(
        "import-map",
        help="turn a ROS map_server map into a world file",
        description=cmd_import_map.__doc__,
    )
    s.add_argument("map", help="the map's YAML (image, resolution, origin, thresholds)")
    s.add_argument("-o", "--output", required=True, help="world file to write (.yaml or .json)")
    s.add_argument(
        "--agents", type=positive_int, default=None, help="agent count (default: min(8, nodes - 1))"
    )
    s.add_argument(
        "--nodes",
        type=positive_int,
        default=None,
        help="nodes to sample (default: 16, more for many agents)",
    )
    s.add_argument("--seed", type=seed, default=0, help="seed of the node sampling")
    add_force_option(s)
    s.set_defaults(func=cmd_import_map)

    s = sub.add_parser(
        "export", help="write a standalone MJCF of a world", description=cmd_export.__doc__
    )
    s.add_argument("world", help="world name or world file")
    s.add_argument(
        "--agents", type=positive_int, default=None, help="robots (default: the world's)"
    )
    s.add_argument("--beams", type=positive_int, default=1081, help="lidar beams per robot")
    s.add_argument(
        "--seed", type=seed, default=0, help="seed of the start layout (keyframe 'start')"
    )
    s.add_argument(
        "--dynamics",
        choices=("planar", "wheeled"),
        default="planar",
        help="robot model: planar (x/y/yaw velocity actuators, no contacts) or wheeled "
        "(gravity, contacts, wheel motors)",
    )
    s.add_argument("-o", "--output", required=True, help="output .xml path")
    add_force_option(s)
    s.set_defaults(func=cmd_export)
