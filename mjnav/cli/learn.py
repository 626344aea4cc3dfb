"""``mjnav train``, ``ship-policy`` and ``bench-train``: training runs and shipping their policy."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from mjnav.cli import distributed
from mjnav.cli.args import TABLES_HELP, TRAIN_BAR_HELP, positive_float, positive_int
from mjnav.cli.outputs import add_force_option, check_output, check_output_dir


def _count(value: str) -> int:
    """An agent-step count as people write it (2048, 1e6, 2_000_000), or an argparse error."""
    from mjnav.learn.config import parse_count

    try:
        return parse_count(value)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _train_config(args: argparse.Namespace, **extra: Any):
    """The TrainConfig of ``train``/``bench-train`` options: preset, algo, worlds, ``--set``,
    ``--compute-dtype``, plus ``extra`` fields."""
    from mjnav.learn.config import make_config, parse_config_override

    settings = dict(parse_config_override(t) for t in args.set) if args.set else {}
    mix = getattr(args, "world_mix", None)
    if mix is not None:
        settings.setdefault("world_mix", mix)
    return make_config(
        args.preset or "smoke",
        algo=args.algo,
        worlds=tuple(args.worlds) if args.worlds else None,
        compute_dtype=args.compute_dtype,
        **extra,
        **settings,
    )


def cmd_bench_train(args: argparse.Namespace) -> None:
    """Measure training throughput with learning (agent-steps/s of the jitted update)."""
    from mjnav.eval.bench import format_train_report, run_train_bench
    from mjnav.files import atomic_write

    # Before the measurement, as for every command that writes a file.
    out = check_output("bench-train", args.json, force=args.force, option="--json")
    cfg = _train_config(args, out="")
    if os.environ.get("MJNAV_COMPILE_CACHE"):  # as `train` (the device matrix fills the cache)
        from mjnav.learn.increment import enable_compile_cache

        enable_compile_cache(os.environ["MJNAV_COMPILE_CACHE"])
    if args.cost:  # compiled, not run: XLA's cost analysis per agent-step (mjnav.eval.cost)
        from mjnav.eval.cost import format_cost_report, update_cost

        report = format_cost_report(update_cost(cfg, progress=print))
    else:
        result = run_train_bench(cfg, args.updates, args.seed, progress=print, split=args.split)
        report = format_train_report(result)
    print(report)
    if out is not None:
        atomic_write(out, report.splitlines()[-1] + "\n")


def _resume_config(args: argparse.Namespace, out: Path):
    """``--resume``: the run's own config.json, changed only where an option was given (the budget,
    the stopping rule; anything else is refused by name)."""
    from mjnav.learn.config import parse_config_override, parse_env_override, resumed_config
    from mjnav.learn.runs import load_config

    if not (out / "config.json").is_file():
        from mjnav.errors import ConfigError

        raise ConfigError("out", f"{out} holds no run to resume")
    settings = dict(parse_config_override(t) for t in args.set) if args.set else {}
    explicit = tuple(settings)
    if args.world_mix is not None:
        settings.setdefault("world_mix", args.world_mix)
    return resumed_config(
        load_config(out),
        explicit=explicit,
        preset=args.preset,
        algo=args.algo,
        worlds=tuple(args.worlds) if args.worlds else None,
        compute_dtype=args.compute_dtype,
        num_timesteps=args.timesteps,
        seed=args.seed,
        env_overrides=dict(parse_env_override(t) for t in args.env) if args.env else None,
        init_from=args.init_from,
        out=str(out),
        **settings,
    )


def _curve_update(out: Path) -> int:
    """The last update in a run's curve (0 without one)."""
    from mjnav.learn.runs import read_curve

    recs = read_curve(out / "progress.jsonl") if (out / "progress.jsonl").is_file() else []
    return int(recs[-1].get("update", 0)) if recs else 0


def _run_config(args: argparse.Namespace, out: Path):
    """The config ``train`` runs: the run's own on ``--resume`` (None when it has already trained
    its budget: nothing to do), else the options' (preset, worlds, overrides)."""
    from mjnav.learn.config import parse_env_override
    from mjnav.learn.runs import read_curve

    if not args.resume:
        return _train_config(
            args,
            num_timesteps=args.timesteps,
            seed=args.seed,
            out=str(out),
            env_overrides=dict(parse_env_override(t) for t in args.env) if args.env else None,
            init_from=args.init_from,
        )
    cfg = _resume_config(args, out)
    if cfg.algo == "ddqn":
        from mjnav.errors import MjnavError

        raise MjnavError(
            f"--resume {out}: a DDQN run cannot be continued (it keeps no replay buffer); start a "
            f"new one with --algo ddqn --out OTHER_FOLDER, or use this one's policy as it is "
            f"(mjnav eval --policy {out})"
        )
    done = read_curve(out / "progress.jsonl")
    trained = int(done[-1].get("agent_steps", 0)) if done else 0
    updates = int(done[-1].get("update", 0)) if done else 0
    # The loop trains whole updates, so a budget is reached at ceil(budget / per update).
    needed = -(-cfg.num_timesteps // (trained // updates)) if updates else 1
    if needed < updates:
        from mjnav.errors import ConfigError

        raise ConfigError(  # keyed "out": the line starts with the run, not a config field
            "out",
            f"{out}: already trained {trained:,} agent-steps, more than --timesteps "
            f"{cfg.num_timesteps:,}; give a larger --timesteps",
        )
    if needed == updates and cfg.algo != "ddqn":
        print(
            f"{out}: already trained its {trained:,} agent-steps; nothing to do "
            "(--timesteps N continues it)"
        )
        return None
    return cfg


def _evaluation_table(cfg: Any, out: Path) -> str:
    """Every trained world at its trained agent count, the trained policy beside the random one
    (4 parallel instances each, a quick look; ``mjnav eval``/``paper`` give the tables with
    intervals)."""
    import jax

    from mjnav.eval.policies import random_policy
    from mjnav.eval.rollout import evaluate, markdown_table
    from mjnav.learn.config import parse_world_spec
    from mjnav.learn.runs import load_run, make_policy
    from mjnav.sim.env import make_env

    _, spec, params = load_run(out)
    rows, key = [], jax.random.PRNGKey(cfg.seed + 1)
    seen = []
    for entry in cfg.worlds:
        name, agents, _ = parse_world_spec(entry, cfg.worlds_per_entry)
        if (name, agents) in seen:
            continue
        seen.append((name, agents))
        env = make_env(
            name,
            agents,
            config_overrides=dict(cfg.env_overrides),
            lidar__num_beams=cfg.num_beams,
            max_steps=cfg.max_steps,
            action_space=spec.get("action_space", "continuous"),
        )
        policy = make_policy(spec, params, env.observation_size)
        label = f"{name} x{env.num_agents}"
        rows.append((f"{label} ({cfg.algo})", evaluate(env, policy, key, 4, cfg.max_steps)))
        rows.append((f"{label} (random)", evaluate(env, random_policy(env), key, 4, cfg.max_steps)))
    return markdown_table(rows)


def _start_from_state(args: argparse.Namespace, out: Path) -> None:
    """``--state DIR`` holding a compact state: a fresh machine (or an older run folder) gets the
    state's run files, and the run resumes."""
    from mjnav.learn import increment

    meta = increment.read_compact_meta(args.state)
    if not (out / "config.json").is_file() or _curve_update(out) < meta["update"]:
        names = increment.unpack_run_files(args.state, out)
        print(f"run files of update {meta['update']} from {args.state}: {' '.join(names)}")
    args.resume = True


def check_init_beams(source: str, spec: dict[str, Any], cfg: Any) -> None:
    """``--init-from`` a policy of another beam count, refused before the worlds are built, with
    how to match it: ``--set num_beams=N``, or the presets that have N."""
    from mjnav.errors import MjnavError
    from mjnav.learn.config import PRESETS, TrainConfig

    theirs = int(spec.get("num_beams", cfg.num_beams))
    if theirs == cfg.num_beams:
        return
    default = TrainConfig().num_beams
    presets = [n for n, p in PRESETS.items() if p.get("num_beams", default) == theirs]
    also = f", or a preset with {theirs} beams ({', '.join(presets)})" if presets else ""
    raise MjnavError(
        f"--init-from {source}: its policy reads {theirs} lidar beams, this run {cfg.num_beams} "
        f"(--preset {cfg.preset}); pass --set num_beams={theirs} to match it{also}"
    )


def cmd_train(args: argparse.Namespace) -> None:
    """Train a shared policy with PPO, A2C or DDQN (resumable PPO/A2C, Orbax checkpoints, TensorBoard).

    Ctrl-C (SIGINT) or SIGTERM stops PPO/A2C after the update in progress with a checkpoint and
    says how to resume (exit code 130 or 143)."""
    with distributed.session(args) as session:
        _train(args, session)


def _train(args: argparse.Namespace, session: Any) -> None:
    """``cmd_train`` inside its (possibly one-process) distributed session."""
    from mjnav.learn import increment
    from mjnav.learn.loop import TrainingInterrupted, check_init_from, train, train_ddqn
    from mjnav.learn.runs import check_output_dir

    out = Path(args.out or f"runs/{args.preset or 'smoke'}")
    check_output_dir(out)  # an unwritable --out is refused before anything is built or printed
    session.lock_out(out)  # one run per folder
    init_spec = None
    if args.init_from:  # a missing or wrong folder is named now, not after building the worlds
        init_spec = check_init_from(args.init_from)
    if args.state:  # a file given as the state folder (a packed run?) is refused as early
        increment.check_state_dir(args.state, must_exist=False)
    clock = increment.PhaseClock(lambda s: print(s, flush=True))
    clock.mark("imports")
    cache = args.compile_cache or os.environ.get("MJNAV_COMPILE_CACHE") or None
    if cache:
        increment.enable_compile_cache(cache)
    if args.state and increment.has_compact_state(args.state):
        _start_from_state(args, out)
    cfg = _run_config(args, out)
    if cfg is None:
        return
    if init_spec is not None:
        check_init_beams(args.init_from, init_spec, cfg)
    cfg = session.for_process(cfg, args.resume)  # processes other than 0 write a scratch copy
    log = lambda s: print(s, flush=True)  # noqa: E731
    if cfg.algo == "ddqn":
        train_ddqn(cfg, resume=args.resume, log=log)
    else:
        try:
            train(
                cfg,
                resume=args.resume,
                checkpoint_every=args.checkpoint_every,
                time_limit_s=None if args.max_minutes is None else 60.0 * args.max_minutes,
                log=log,
                state_dir=args.state,
                compile_cache=cache,
                clock=clock,
                progress_bar=session.primary,
            )
        except TrainingInterrupted as e:  # saved what it had: say so, exit as the signal does
            print(f"mjnav train: {session.public(str(e))}", file=sys.stderr, flush=True)
            raise SystemExit(e.exit_code) from None
    session.trained()
    if args.no_eval or not session.primary:
        return
    print(_evaluation_table(cfg, out))
    print(saved_line(out))


def saved_line(out: Path) -> str:
    """``saved runs/R: best/ checkpoints/ config.json ...``: what the finished run keeps, without
    the lock (``train.lock`` is held while this prints, and gone once the command ends)."""
    from mjnav.learn.distributed import LOCK_NAME

    kept = sorted(
        p.name + ("/" if p.is_dir() else "") for p in out.iterdir() if p.name != LOCK_NAME
    )
    return f"saved {out}: {' '.join(kept)}"


def cmd_ship_policy(args: argparse.Namespace) -> None:
    """Copy a trained run's policy (no value network, no checkpoints) into a folder to ship."""
    from mjnav.learn.runs import ship_policy

    check_output_dir(args.out, option="-o")  # a file or an unwritable folder, before any work
    card = {"note": args.note} if args.note else None
    dest = ship_policy(args.run, args.out, card, force=args.force, best=args.best)
    size = sum(f.stat().st_size for f in dest.iterdir())
    which = "best checkpoint of " if args.best else ""
    print(f"shipped {which}{args.run} -> {dest} ({size / 1e6:.1f} MB)")


def cmd_pack_run(args: argparse.Namespace) -> None:
    """Pack a run to continue elsewhere: its settings, curve, latest and best checkpoints."""
    from mjnav.learn.runs import pack_run

    dest = check_output("pack-run", args.out, force=args.force)
    dest, members = pack_run(args.run, dest) if not dest.exists() else _repack(args.run, dest)
    size = dest.stat().st_size
    print(f"packed {args.run} -> {dest} ({size / 1e6:.1f} MB): {' '.join(members)}")
    print(
        f"continue it with: tar xzf {dest.name} -C DIR && "
        f"mjnav train --out DIR/{Path(args.run).resolve().name} --resume"
    )


def _repack(run: str, dest: Path) -> tuple[Path, list[str]]:
    """``pack-run --force`` onto an existing archive: packed beside it, then renamed over it, so a
    failed pack keeps the old one."""
    import tempfile

    from mjnav.learn.runs import pack_run

    with tempfile.TemporaryDirectory(prefix=".mjnav-pack-", dir=dest.parent) as tmp:
        packed, members = pack_run(run, Path(tmp) / dest.name)
        os.replace(packed, dest)
    return dest, members


def cmd_unpack_state(args: argparse.Namespace) -> None:
    """Make a run folder of a compact state (train --state DIR): its settings, curve and final
    weights, for eval, paper, ship-policy and --init-from."""
    from mjnav.learn.increment import read_compact_meta, state_to_run
    from mjnav.learn.runs import check_output_dir

    out = check_output_dir(args.out)
    if out.is_dir() and any(out.iterdir()) and not args.force:
        from mjnav.errors import ConfigError

        raise ConfigError("out", f"{out}: not empty; choose another folder or pass --force")
    meta = read_compact_meta(args.state)
    state_to_run(args.state, out)
    print(
        f"{args.state} (update {meta['update']}, {meta['agent_steps']:,} agent-steps, "
        f"card {meta['card']}) -> {out}"
    )


def _add_train(sub: Any) -> None:
    """``mjnav train``: what to train (``_train_what``), where and how to run it (``_train_run``)."""
    s = sub.add_parser(
        "train",
        help="train a policy (PPO / A2C / DDQN)",
        description=cmd_train.__doc__,
        epilog=f"{TRAIN_BAR_HELP} {TABLES_HELP}",
    )
    _train_what(s)
    _train_run(s)
    distributed.add_options(s)
    s.set_defaults(func=cmd_train)


def _train_what(s: argparse.ArgumentParser) -> None:
    """The options that say what is trained: preset, algorithm, worlds, budget, overrides, seed."""
    s.add_argument("--preset", default=None, help="smoke (default), compare, generalize or known")
    s.add_argument("--algo", default=None, help="ppo (default), a2c or ddqn")
    s.add_argument("--worlds", nargs="+", default=None, help="NAME[:AGENTS[:INSTANCES]] entries")
    s.add_argument(
        "--timesteps",
        type=_count,
        default=None,
        help="agent-steps to train, rounded up to whole updates (2048, 1e6, 2_000_000; default: "
        "the preset's, or the run's on --resume)",
    )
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
    s.add_argument("--seed", type=int, default=None, help="the run's seed (default 0)")
    s.add_argument(
        "--world-mix",
        default=None,
        metavar="MIX",
        help="fixed (default: every world keeps its instances) or adaptive (instances move to "
        "the worlds that fail most; docs/training.md). On --resume a different mix is refused "
        "unless --set world_mix=MIX says so",
    )


def _train_run(s: argparse.ArgumentParser) -> None:
    """The options that say where the run lives and how it runs: output, resume, checkpoints,
    time limit, the compact state and the compile cache."""
    s.add_argument("--out", default=None, help="output directory (default runs/PRESET)")
    s.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its latest checkpoint (Ctrl-C or SIGTERM writes one "
        "before it stops), with its own settings",
    )
    s.add_argument(
        "--checkpoint-every", type=positive_int, default=10, help="updates between checkpoints"
    )
    s.add_argument(
        "--max-minutes",
        type=positive_float,
        default=None,
        help="stop (with a checkpoint) after this many minutes of training, counted from the end "
        "of the first update (start-up and compilation are not counted); --resume continues",
    )
    s.add_argument(
        "--state",
        default=None,
        metavar="DIR",
        help="keep the compact run state here (weights, Adam moments in bfloat16, run files, the "
        "compile cache: 4 files, under 48 MiB), rewritten at every checkpoint; if DIR already "
        "holds one, the run continues from it (GPU increments, see docs/training.md)",
    )
    s.add_argument(
        "--compile-cache",
        default=None,
        metavar="DIR",
        help="JAX's persistent compilation cache folder (default: $MJNAV_COMPILE_CACHE, else none); "
        "a second start on the same card loads the compiled update instead of compiling it",
    )
    s.add_argument(
        "--no-eval", action="store_true", help="skip the evaluation table after training"
    )


def _add_ship_policy(sub: Any) -> None:
    """``mjnav ship-policy``."""
    s = sub.add_parser(
        "ship-policy", help="copy a run's policy into a folder", description=cmd_ship_policy.__doc__
    )
    s.add_argument("run", help="training run directory (RUN@best or RUN@UPDATE: that checkpoint)")
    s.add_argument("-o", "--out", required=True, help="destination folder (e.g. assets/policies/X)")
    s.add_argument("--note", default=None, help="provenance note stored in card.json")
    s.add_argument(
        "--best", action="store_true", help="ship the best-by-success checkpoint (RUN/best/)"
    )
    s.add_argument(
        "--force", action="store_true", help="replace the files of an existing destination"
    )
    s.set_defaults(func=cmd_ship_policy)


def _add_pack_run(sub: Any) -> None:
    """``mjnav pack-run``."""
    s = sub.add_parser(
        "pack-run",
        help="pack a run (settings, curve, latest + best checkpoint) to resume elsewhere",
        description=cmd_pack_run.__doc__,
    )
    s.add_argument("run", help="training run directory")
    s.add_argument("-o", "--out", required=True, help="the .tar.gz (or .tgz) to write")
    add_force_option(s)
    s.set_defaults(func=cmd_pack_run)


def _add_unpack_state(sub: Any) -> None:
    """``mjnav unpack-state``."""
    s = sub.add_parser(
        "unpack-state",
        help="a run folder of a compact state (train --state DIR)",
        description=cmd_unpack_state.__doc__,
    )
    s.add_argument("state", help="the compact state folder")
    s.add_argument("-o", "--out", required=True, help="the run folder to write")
    s.add_argument("--force", action="store_true", help="write into a folder that is not empty")
    s.set_defaults(func=cmd_unpack_state)


def _add_bench_train(sub: Any) -> None:
    """``mjnav bench-train``."""
    s = sub.add_parser(
        "bench-train",
        help="training throughput benchmark (agent-steps/s with learning)",
        description=cmd_bench_train.__doc__,
    )
    s.add_argument("--preset", default="known", help="smoke, compare, generalize or known")
    s.add_argument("--algo", default="ppo", help="ppo or a2c")
    s.add_argument("--worlds", nargs="+", default=None, help="NAME[:AGENTS[:INSTANCES]] entries")
    s.add_argument(
        "--set",
        action="append",
        default=None,
        metavar="FIELD=VALUE",
        help="training hyperparameter override, repeatable (as for train)",
    )
    s.add_argument("--compute-dtype", default=None, help="float32 (default) or bfloat16")
    s.add_argument("--updates", type=positive_int, default=10, help="timed updates after compile")
    s.add_argument("--seed", type=int, default=0, help="random seed")
    s.add_argument("--json", default=None, help="also write the result as one JSON line here")
    s.add_argument(
        "--split",
        action="store_true",
        help="also time the rollout (environment alone and with the policy) and the learning half "
        "of an update apart (compiles three more programs)",
    )
    s.add_argument(
        "--cost",
        action="store_true",
        help="compile, do not run: XLA's FLOPs and bytes accessed per agent-step of the rollout "
        "and the learning half, piece by piece (device-independent; docs/benchmarks.md)",
    )
    add_force_option(s)
    s.set_defaults(func=cmd_bench_train)


def register(sub: Any) -> None:
    """Add this group's commands to the ``mjnav`` sub-parsers."""
    for add in (_add_train, _add_ship_policy, _add_pack_run, _add_unpack_state, _add_bench_train):
        add(sub)
