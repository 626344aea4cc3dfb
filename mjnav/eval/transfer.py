"""Sim-to-real transfer study: a policy trained with ``planar`` dynamics, evaluated elsewhere.

For every world the same policy runs under each setting and the outcome rates go into one table:

* ``planar / mjx``: the training dynamics (the reference row);
* ``wheeled / mjx``: the wheeled Kobuki (free chassis, wheel servos, contacts), batched in MJX;
* ``wheeled / c``: the same model stepped by MuJoCo's C engine (``mj_step``, one world at a time);
* ``wheeled + DR / mjx``: wheeled with domain randomization (mass, friction, motors, latency, lidar
  and localisation noise; :mod:`mjnav.sim.randomize`).

The drop is each setting's success minus the reference's, in percentage points.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax

from mjnav.errors import MjnavError

SETTINGS: dict[str, dict[str, Any]] = {
    "planar/mjx": dict(dynamics="planar", physics__engine="mjx"),
    "wheeled/mjx": dict(dynamics="wheeled", physics__engine="mjx"),
    "wheeled/c": dict(dynamics="wheeled", physics__engine="c"),
    "wheeled+dr/mjx": dict(dynamics="wheeled", physics__engine="mjx", randomize__enabled=True),
}


def transfer_study(
    policy_arg: str,
    worlds: Sequence[str],
    settings: Sequence[str] = tuple(SETTINGS),
    episodes: int = 200,
    num_worlds: int = 8,
    c_worlds: int = 2,
    max_steps: int = 500,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
    num_beams: int | None = None,
) -> list[dict[str, Any]]:
    """Evaluate ``policy_arg`` in every ``NAME[:AGENTS]`` of ``worlds`` under every setting.

    The C engine steps one world at a time on the CPU, so it runs ``c_worlds`` instances (and as
    many steps as the episodes need). Returns one record per (world, setting).
    """
    from mjnav.eval.evaluate import evaluate_episodes, policy_beams, policy_from_arg
    from mjnav.learn.training import parse_world_spec
    from mjnav.sim.env import make_env

    unknown = [s for s in settings if s not in SETTINGS]
    if unknown:
        raise MjnavError(f"unknown setting {unknown[0]!r} (one of {', '.join(SETTINGS)})")
    beams = num_beams or policy_beams(policy_arg) or 1081
    rows = []
    for w_i, spec in enumerate(worlds):
        name, agents, _ = parse_world_spec(spec, 1)
        for setting in settings:
            t0 = time.time()
            env = make_env(
                name, agents, lidar__num_beams=beams, max_steps=max_steps, **SETTINGS[setting]
            )
            policy = policy_from_arg(policy_arg, env)
            n = c_worlds if setting.endswith("/c") else num_worlds
            r = evaluate_episodes(env, policy, jax.random.PRNGKey(seed + w_i), n, episodes)
            rates, cis = r.rates(), r.rate_cis()
            rows.append(
                {
                    "world": env.world.name,
                    "agents": env.num_agents,
                    "setting": setting,
                    "episodes": r.episodes,
                    "rates": rates,
                    "cis": {k: list(v) for k, v in cis.items()},
                    "wall_s": time.time() - t0,
                }
            )
            if progress is not None:
                progress(
                    f"{env.world.name} x{env.num_agents} {setting}: {r.episodes} episodes, "
                    f"success {100 * rates['goal']:.1f} % ({time.time() - t0:.0f} s)"
                )
    return rows


def markdown(rows: list[dict[str, Any]], policy_arg: str) -> str:
    """The study as a Markdown table with the drop against ``planar/mjx`` per world."""
    from mjnav.eval.evaluate import _pct  # the rate-with-interval cell of every mjnav table

    ref = {
        (r["world"], r["agents"]): r["rates"]["goal"] for r in rows if r["setting"] == "planar/mjx"
    }
    lines = [
        f"Policy `{policy_arg}`; rates over finished agent-episodes with 95 % Wilson intervals.",
        "",
        "| World | Agents | Setting | Episodes | Reached goal | Drop (pp) | Collision | Timeout |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        rt, ci = r["rates"], r["cis"]
        base = ref.get((r["world"], r["agents"]))
        drop = (
            ""
            if base is None or r["setting"] == "planar/mjx"
            else f"{100 * (rt['goal'] - base):+.1f}"
        )

        cells = [r["world"], str(r["agents"]), r["setting"], str(r["episodes"])]
        cells += [_pct(rt["goal"], ci["goal"]), drop]
        cells += [_pct(rt["collision"], ci["collision"]), _pct(rt["timeout"], ci["timeout"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def cmd_transfer(args: argparse.Namespace) -> None:
    """Evaluate a planar-trained policy under wheeled dynamics (MJX and MuJoCo C), with and without
    domain randomization; print the table of success, collision and timeout per world."""
    rows = transfer_study(
        args.policy,
        args.worlds,
        settings=args.settings,
        episodes=args.episodes,
        num_worlds=args.num_worlds,
        c_worlds=args.c_worlds,
        max_steps=args.max_steps,
        seed=args.seed,
        progress=lambda s: print(s, flush=True),
    )
    text = markdown(rows, args.policy)
    print(text)
    if args.output:
        out = Path(args.output)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
        out.with_suffix(".json").write_text(json.dumps(rows, indent=1))
        print(f"wrote {out} and {out.with_suffix('.json')}")


def register(sub: Any) -> None:
    """Add ``mjnav transfer`` to the CLI's subparsers."""
    from mjnav.cli.args import positive_int

    s = sub.add_parser(
        "transfer",
        help="planar policy under wheeled dynamics (MJX, C, DR)",
        description=cmd_transfer.__doc__,
    )
    s.add_argument("--policy", required=True, help="run or policy directory")
    s.add_argument("--worlds", nargs="+", default=["swap:16"], help="NAME[:AGENTS] entries")
    s.add_argument("--settings", nargs="+", default=list(SETTINGS), help=", ".join(SETTINGS))
    s.add_argument("--episodes", type=positive_int, default=200, help="agent-episodes per row")
    s.add_argument("--num-worlds", type=positive_int, default=8, help="parallel worlds (MJX rows)")
    s.add_argument("--c-worlds", type=positive_int, default=2, help="worlds of the MuJoCo C rows")
    s.add_argument("--max-steps", type=positive_int, default=500)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("-o", "--output", default=None, help="write the Markdown (and .json) here")
    s.set_defaults(func=cmd_transfer)


__all__ = ["SETTINGS", "cmd_transfer", "markdown", "register", "transfer_study"]
