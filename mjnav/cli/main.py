"""The ``mjnav`` command line. Every user error prints one line naming the problem and exits 2."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from typing import Any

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


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``mjnav`` console script."""
    from mjnav.eval.render import gl_env_error  # a bad MUJOCO_GL makes `import mujoco` raise

    if bad_gl := gl_env_error():
        print(f"mjnav: error: {bad_gl}", file=sys.stderr)
        return 2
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
