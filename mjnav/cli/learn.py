"""``mjnav train``, ``ship-policy`` and ``bench-train``: training runs and shipping their policy."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from mjnav.cli.args import positive_float, positive_int


def _train_config(args: argparse.Namespace, **extra: Any):
    """The TrainConfig of ``train``/``bench-train`` options: preset, algo, worlds, ``--set``,
    ``--compute-dtype``, plus ``extra`` fields."""
    from mjnav.learn.training import make_config, parse_config_override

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
    from mjnav.eval.bench import format_train_report, run_train_bench

    cfg = _train_config(args, out="")
    report = format_train_report(run_train_bench(cfg, args.updates, args.seed))
    print(report)
    if args.json:
        Path(args.json).write_text(report.splitlines()[-1] + "\n")


def cmd_train(args: argparse.Namespace) -> None:
    """Train a shared policy with PPO or A2C (resumable, Orbax checkpoints, TensorBoard)."""
    import jax

    from mjnav.errors import ConfigError
    from mjnav.eval.policies import random_policy
    from mjnav.eval.rollout import outcome_table, rollout
    from mjnav.learn.training import load_run, make_policy, parse_env_override, train_ppo
    from mjnav.sim.env import make_env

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
        from mjnav.learn.training import save_run

        params, spec, records, batch_env = train_ppo(cfg)
        save_run(out, cfg, params, spec, records, batch_env)
    else:
        from mjnav.learn.ppo import train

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

    from mjnav.errors import ConfigError
    from mjnav.eval.policies import random_policy
    from mjnav.eval.rollout import outcome_table, rollout
    from mjnav.learn import ddqn
    from mjnav.learn.training import build_batch_env
    from mjnav.sim.env import make_env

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


def cmd_ship_policy(args: argparse.Namespace) -> None:
    """Copy a trained run's policy (no value network, no checkpoints) into a folder to ship."""
    from mjnav.learn.training import ship_policy

    card = {"note": args.note} if args.note else None
    dest = ship_policy(args.run, args.out, card)
    size = sum(f.stat().st_size for f in dest.iterdir())
    print(f"shipped {args.run} -> {dest} ({size / 1e6:.1f} MB)")


def register(sub: Any) -> None:
    """Add this group's commands to the ``mjnav`` sub-parsers."""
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
