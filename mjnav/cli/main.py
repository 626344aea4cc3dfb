"""The ``mjnav`` command line. Every user error prints one line naming the problem and exits 2."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from typing import Any

from mjnav.cli import compile_log
from mjnav.errors import MjnavError


def _quiet_imports() -> None:
    # MJX logs an optional-backend import failure (warp) at import time; it is noise for CLI users.
    logging.getLogger().setLevel(logging.ERROR)
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
    import mjnav.sim._mjx  # noqa: F401  (first, quiet import of mujoco.mjx; brax imports it too)


class _DefaultsFormatter(argparse.HelpFormatter):
    """Adds ``(default: X)`` to an option's help where X says something (not None/False/empty) and
    the help does not already name its default."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (
            "default" in text
            or default is None
            or default is False
            or default in ("", argparse.SUPPRESS)
            or action.option_strings == []
        ):
            return text
        return f"{text} (default: {default})"


class _Parser(argparse.ArgumentParser):
    """Every command's parser shows its options' defaults in ``--help``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _DefaultsFormatter)
        super().__init__(*args, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every ``mjnav`` command."""
    p = argparse.ArgumentParser(
        prog="mjnav", description="Multi-robot lidar navigation on MuJoCo/MJX with deep RL."
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)

    from mjnav.cli import (
        bench,
        drive_bag,
        evaluation,
        export_policy,
        interop,
        learn,
        plot,
        render,
        replay,
        worlds,
    )

    for group in (worlds, learn, evaluation, render, replay, plot, bench, export_policy, interop):
        group.register(sub)
    for group in (drive_bag,):  # issue 29: robot tools
        group.register(sub)
    return p


def _commands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """Every command's own parser, by name."""
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _long_options(parser: argparse.ArgumentParser) -> list[str]:
    """The options a command shows in its help (the renamed spellings left out)."""
    return [
        o
        for a in parser._actions
        if a.help != argparse.SUPPRESS
        for o in a.option_strings
        if o.startswith("--")
    ]


def _refuse_unknown(parser: argparse.ArgumentParser, command: str, extra: list[str]) -> None:
    """An option the command does not take: its own usage and error, the nearest of its options,
    and the commands the option belongs to (``transfer --json``: eval, bench, bench-train)."""
    import difflib

    commands = _commands(parser)
    own = commands[command]
    notes = []
    for word in extra:
        name = word.split("=", 1)[0]
        if not name.startswith("-"):
            continue
        close = difflib.get_close_matches(name, _long_options(own), n=1, cutoff=0.7)
        others = sorted(c for c, p in commands.items() if c != command and name in _long_options(p))
        if close:
            notes.append(f"did you mean {close[0]}?")
        if others:
            notes.append(f"{name} is an option of mjnav {', '.join(others)}.")
    note = f" ({' '.join(notes)})" if notes else ""
    own.error(f"unrecognized arguments: {' '.join(extra)}{note}")


def _option_of(parser: argparse.ArgumentParser, args: argparse.Namespace, key: str) -> str:
    """The option a user typed for a config ``key``: ``preset`` -> ``--preset``, ``set.lr`` ->
    ``--set lr``, ``physics.engine`` -> ``--engine``; a training field without an option of its
    own -> ``--set FIELD``."""
    head, _, rest = key.partition(".")
    if head in ("set", "env"):
        return f"--{head} {rest}".rstrip()
    dest = ENV_OPTIONS.get(key, key.replace(".", "_"))
    own = _commands(parser).get(getattr(args, "command", ""), None)
    for action in own._actions if own is not None else ():
        if action.dest == dest and action.help != argparse.SUPPRESS and action.option_strings:
            return max(action.option_strings, key=len)
    if hasattr(args, "set"):  # train and bench-train: the field is set with --set
        return f"--set {key}"
    return key


# Environment settings a rollout command sets with an option of its own (the option's dest).
ENV_OPTIONS = {
    "physics.engine": "engine",
    "lidar.num_beams": "beams",
    "randomize.enabled": "randomize",
}


def user_message(parser: argparse.ArgumentParser, args: argparse.Namespace, e: Exception) -> str:
    """An error as the user should read it: a config error begins with the option they typed
    (``--preset: unknown preset 'smok' ...``), not the config's internal key."""
    from mjnav.errors import PATH_KEYS, ConfigError

    if isinstance(e, ConfigError) and e.key not in PATH_KEYS:
        return f"{_option_of(parser, args, e.key)}: {e.message}"
    return str(e)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``mjnav`` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    from mjnav.cli import supervise  # no JAX, no MuJoCo

    if supervise.is_supervised():
        # The trainer of a supervising parent: first of all, end with the parent, before the
        # slow imports.
        supervise.die_with_parent()
    elif (cluster := supervise.distributed_train(argv)) is not None:
        # JAX aborts a process whose cluster fails below Python: a parent says how it ended.
        # It starts the trainer at once, without the slow imports the trainer makes anyway.
        return supervise.supervise(argv, *supervise.cluster_of(cluster))
    from mjnav.eval.gl import gl_env_error  # a bad MUJOCO_GL makes `import mujoco` raise

    if bad_gl := gl_env_error():
        print(f"mjnav: error: {bad_gl}", file=sys.stderr)
        return 2
    parser = build_parser()  # imports neither JAX nor MuJoCo: --help and usage errors are quick
    args, extra = parser.parse_known_args(argv)
    if extra:
        _refuse_unknown(parser, args.command, extra)
    # After parsing: the compile log hooks into JAX (imports it), and a usage error compiles nothing.
    compile_log.install_from_env()
    _quiet_imports()
    if getattr(args, "distributed", False) and not supervise.is_supervised():
        # --distributed abbreviated (--distrib), which distributed_train does not read.
        return supervise.supervise(argv, *supervise.cluster_of(args))
    try:
        args.func(args)
    except MjnavError as e:
        print(f"mjnav {args.command}: error: {user_message(parser, args, e)}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into `head` and the like
        return 0
    except KeyboardInterrupt:
        print(f"mjnav {args.command}: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
