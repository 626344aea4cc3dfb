"""The ``mjnav`` command line. Every user error prints one line naming the problem and exits 2."""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from pathlib import Path
from typing import Any

from mjnav.cliargs import positive_float, positive_int
from mjnav.errors import MjnavError


def _quiet_imports() -> None:
    # MJX logs an optional-backend import failure (warp) at import time; it is noise for CLI users.
    logging.getLogger().setLevel(logging.ERROR)
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
    import mjnav._mjx  # noqa: F401  (first, quiet import of mujoco.mjx; brax imports it too)


def cmd_worlds(args: argparse.Namespace) -> None:
    """List the shipped worlds."""
    from mjnav.world import get_world, list_worlds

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

    from mjnav.env import make_env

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


# The policy the demo runs: shipped in assets/policies (see its card.json for where it came from).
DEFAULT_POLICY = Path(__file__).resolve().parent.parent / "assets" / "policies" / "default"


def cmd_demo(args: argparse.Namespace) -> None:
    """Run the shipped trained policy (and the scripted baseline) in a paper world, batched: the
    outcome table, the world map (PNG) and a video (MP4)."""
    import jax

    from mjnav.env import make_env
    from mjnav.errors import MjnavError
    from mjnav.evaluate import evaluate, markdown_table, policy_beams, policy_from_arg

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
    from mjnav.render import render_rollout, show_world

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


def cmd_ship_policy(args: argparse.Namespace) -> None:
    """Copy a trained run's policy (no value network, no checkpoints) into a folder to ship."""
    from mjnav.training import ship_policy

    card = {"note": args.note} if args.note else None
    dest = ship_policy(args.run, args.out, card)
    size = sum(f.stat().st_size for f in dest.iterdir())
    print(f"shipped {args.run} -> {dest} ({size / 1e6:.1f} MB)")


def cmd_bench(args: argparse.Namespace) -> None:
    """Measure environment throughput with random actions."""
    from mjnav.bench import format_report, run_bench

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


def _train_config(args: argparse.Namespace, **extra: Any):
    """The TrainConfig of ``train``/``bench-train`` options: preset, algo, worlds, ``--set``,
    ``--compute-dtype``, plus ``extra`` fields."""
    from mjnav.training import make_config, parse_config_override

    settings = dict(parse_config_override(t) for t in args.set) if args.set else {}
    return make_config(
        args.preset,
        algo=args.algo,
        worlds=tuple(args.worlds) if args.worlds else None,
        compute_dtype=args.compute_dtype,
        **extra,
        **settings,
    )


def cmd_bench_train(args: argparse.Namespace) -> None:
    """Measure training throughput with learning (agent-steps/s of the jitted update)."""
    from mjnav.bench import format_train_report, run_train_bench

    cfg = _train_config(args, out="")
    report = format_train_report(run_train_bench(cfg, args.updates, args.seed))
    print(report)
    if args.json:
        Path(args.json).write_text(report.splitlines()[-1] + "\n")


def cmd_train(args: argparse.Namespace) -> None:
    """Train a shared policy with PPO or A2C (resumable, Orbax checkpoints, TensorBoard)."""
    import jax

    from mjnav.env import make_env
    from mjnav.errors import ConfigError
    from mjnav.policies import random_policy
    from mjnav.rollout import outcome_table, rollout
    from mjnav.training import load_run, make_policy, parse_env_override, train_ppo

    env_overrides = dict(parse_env_override(t) for t in args.env) if args.env else None
    cfg = _train_config(
        args,
        num_timesteps=args.timesteps,
        seed=args.seed,
        out=args.out,
        env_overrides=env_overrides,
        init_from=args.init_from,
    )
    out = Path(cfg.out)
    if cfg.algo == "ddqn":
        _train_ddqn(cfg, out)
        return
    print(
        f"training {cfg.algo} preset {cfg.preset} on {', '.join(cfg.worlds)} for "
        f"{cfg.num_timesteps:,} agent-steps ({jax.default_backend()}) -> {out}",
        flush=True,
    )
    if args.engine == "brax":
        if (out / "config.json").exists():
            raise ConfigError(
                "out", f"{out} already holds a run (config.json); choose another --out"
            )
        from mjnav.training import save_run

        params, spec, records, batch_env = train_ppo(cfg)
        save_run(out, cfg, params, spec, records, batch_env)
    else:
        from mjnav.ppo import train

        train(
            cfg,
            resume=args.resume,
            checkpoint_every=args.checkpoint_every,
            time_limit_s=None if args.max_minutes is None else 60.0 * args.max_minutes,
        )
    _, spec, params = load_run(out)
    name = cfg.worlds[0].split(":")[0]
    env = make_env(
        name,
        None,
        config_overrides=dict(cfg.env_overrides),
        lidar__num_beams=cfg.num_beams,
        max_steps=cfg.max_steps,
    )
    key = jax.random.PRNGKey(cfg.seed + 1)
    trained = rollout(env, make_policy(spec, params, env.observation_size), key, 16, cfg.max_steps)
    rand = rollout(env, random_policy(env), key, 16, cfg.max_steps)
    print(
        outcome_table(
            [
                (f"{name} (trained)", env.num_agents, trained),
                (f"{name} (random)", env.num_agents, rand),
            ]
        )
    )
    print(f"saved {out}: params.msgpack network.json config.json progress.jsonl checkpoints/ tb/")


def _train_ddqn(cfg, out: Path) -> None:
    """DDQN on the discrete actions (Table 1: Adam 5e-5, gamma 0.95, batch 64, target every 250)."""
    import dataclasses
    import json

    import jax
    from flax import serialization

    from mjnav import ddqn
    from mjnav.env import make_env
    from mjnav.errors import ConfigError
    from mjnav.policies import random_policy
    from mjnav.rollout import outcome_table, rollout
    from mjnav.training import build_batch_env

    if (out / "config.json").exists():
        raise ConfigError("out", f"{out} already holds a run (config.json); choose another --out")
    env = build_batch_env(cfg, action_space="discrete")
    dcfg = ddqn.DDQNConfig(num_beams=cfg.num_beams, num_timesteps=cfg.num_timesteps)
    print(
        f"training ddqn on {', '.join(cfg.worlds)} for {cfg.num_timesteps:,} agent-steps",
        flush=True,
    )

    out.mkdir(parents=True, exist_ok=True)
    curve = (out / "progress.jsonl").open("w")

    def progress(steps: int, m: dict) -> None:
        print(
            f"  {steps:>12,} agent-steps  loss {m['loss']:.4f}  epsilon {m['epsilon']:.2f}  "
            f"episodes {m['episodes']:.0f}  success {m['goal_rate']:.3f}",
            flush=True,
        )
        # The same curve keys as the PPO/A2C loop, so `mjnav plot` compares the three.
        rec = {
            "agent_steps": steps,
            "episode/goal_rate": m["goal_rate"],
            "loss/total_loss": m["loss"],
        }
        rec.update({f"ddqn/{k}": v for k, v in m.items()})
        curve.write(json.dumps(rec) + "\n")
        curve.flush()

    state, _ = ddqn.train(env, dcfg, jax.random.PRNGKey(cfg.seed), progress)
    curve.close()
    params = (state.normalizer_params, state.params)
    tmp = out / "ddqn_params.msgpack.tmp"
    tmp.write_bytes(serialization.to_bytes(jax.device_get(params)))
    tmp.replace(out / "ddqn_params.msgpack")
    (out / "ddqn.json").write_text(json.dumps(dataclasses.asdict(dcfg), indent=1))
    (out / "config.json").write_text(cfg.to_json())
    name = cfg.worlds[0].split(":")[0]
    ev = make_env(
        name, None, lidar__num_beams=cfg.num_beams, max_steps=cfg.max_steps, action_space="discrete"
    )
    greedy = ddqn.make_policy(dcfg)(params, deterministic=True)
    key = jax.random.PRNGKey(cfg.seed + 1)
    trained = rollout(ev, lambda o, k: greedy(o, k)[0], key, 16, cfg.max_steps)
    rand = rollout(ev, random_policy(ev), key, 16, cfg.max_steps)
    print(
        outcome_table(
            [(f"{name} (ddqn)", ev.num_agents, trained), (f"{name} (random)", ev.num_agents, rand)]
        )
    )
    print(f"saved {out}: ddqn_params.msgpack ddqn.json config.json")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every ``mjnav`` command."""
    p = argparse.ArgumentParser(
        prog="mjnav", description="Multi-robot lidar navigation on MuJoCo/MJX with deep RL."
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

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

    s = sub.add_parser("train", help="train a policy (PPO / A2C)", description=cmd_train.__doc__)
    s.add_argument("--preset", default="smoke", help="smoke, compare, generalize or known")
    s.add_argument("--algo", default="ppo", help="ppo, a2c or ddqn")
    s.add_argument("--worlds", nargs="+", default=None, help="NAME[:AGENTS[:INSTANCES]] entries")
    s.add_argument("--timesteps", type=positive_int, default=None, help="agent-steps to train")
    s.add_argument(
        "--env",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        help="environment override for every world, repeatable (dynamics=wheeled, "
        "randomize.enabled=true, lidar.noise=0.02)",
    )
    s.add_argument(
        "--set",
        action="append",
        default=None,
        metavar="FIELD=VALUE",
        help="training hyperparameter override, repeatable (learning_rate=1e-4, minibatch_size=1024)",
    )
    s.add_argument(
        "--init-from",
        default=None,
        metavar="DIR",
        help="start from this run's or shipped policy's weights (fine-tuning)",
    )
    s.add_argument(
        "--compute-dtype",
        default=None,
        help="float32 (default, the paper) or bfloat16 arithmetic in the networks' torsos",
    )
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", default=None, help="output directory (default runs/PRESET)")
    s.add_argument(
        "--resume", action="store_true", help="continue the run in --out from its latest checkpoint"
    )
    s.add_argument(
        "--checkpoint-every", type=positive_int, default=10, help="updates between checkpoints"
    )
    s.add_argument(
        "--max-minutes",
        type=positive_float,
        default=None,
        help="stop (with a checkpoint) after this many minutes; --resume continues",
    )
    s.add_argument(
        "--engine",
        choices=("mjnav", "brax"),
        default="mjnav",
        help="mjnav: resumable loop on Brax's PPO parts (default); brax: brax ppo.train",
    )
    s.set_defaults(func=cmd_train)

    s = sub.add_parser(
        "ship-policy", help="copy a run's policy into a folder", description=cmd_ship_policy.__doc__
    )
    s.add_argument("run", help="training run directory")
    s.add_argument("-o", "--out", required=True, help="destination folder (e.g. assets/policies/X)")
    s.add_argument("--note", default=None, help="provenance note stored in card.json")
    s.set_defaults(func=cmd_ship_policy)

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

    s = sub.add_parser(
        "bench-train",
        help="training throughput benchmark (agent-steps/s with learning)",
        description=cmd_bench_train.__doc__,
    )
    s.add_argument("--preset", default="known", help="smoke, compare, generalize or known")
    s.add_argument("--algo", default="ppo", help="ppo or a2c")
    s.add_argument("--worlds", nargs="+", default=None, help="NAME[:AGENTS[:INSTANCES]] entries")
    s.add_argument("--set", action="append", default=None, metavar="FIELD=VALUE")
    s.add_argument("--compute-dtype", default=None, help="float32 (default) or bfloat16")
    s.add_argument("--updates", type=positive_int, default=10, help="timed updates after compile")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--json", default=None, help="also write the result as one JSON line here")
    s.set_defaults(func=cmd_bench_train)

    from mjnav.evaluate import register as register_eval  # eval, paper
    from mjnav.plots import register as register_plot  # matplotlib imported on use
    from mjnav.policy_export import register as register_export_policy  # numpy-only import
    from mjnav.render import register as register_render  # render, show
    from mjnav.transfer import register as register_transfer

    register_eval(sub)
    register_render(sub)
    register_export_policy(sub)
    register_plot(sub)
    register_transfer(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``mjnav`` console script."""
    _quiet_imports()
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except MjnavError as e:
        print(f"mjnav {args.command}: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into `head` and the like
        return 0
    except KeyboardInterrupt:
        print(f"mjnav {args.command}: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
