"""The ``mjnav`` command line. Every user error prints one line naming the problem and exits 2."""

from __future__ import annotations

import argparse
import logging
import os
import sys

from mjnav.errors import MjnavError


def _quiet_imports() -> None:
    # MJX logs an optional-backend import failure (warp) at import time; it is noise for CLI users.
    logging.getLogger().setLevel(logging.ERROR)
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
    import mjnav.sim._mjx  # noqa: F401  (first, quiet import of mujoco.mjx; brax imports it too)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every ``mjnav`` command."""
    p = argparse.ArgumentParser(
        prog="mjnav", description="Multi-robot lidar navigation on MuJoCo/MJX with deep RL."
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    from mjnav.cli import evaluation, learn, worlds

    for group in (worlds, learn, evaluation):
        group.register(sub)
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
