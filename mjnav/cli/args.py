"""Argument types shared by every ``mjnav`` command (stdlib only, cheap to import)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any, TypeVar

T = TypeVar("T", int, float)

# Seeds are 32-bit: what ``jax.random.PRNGKey`` takes without overflowing on every platform, and far
# more runs than anyone will make.
SEED_LIMIT = 2**32


def _number(value: str, cast: Callable[[str], T], ok: Callable[[T], bool], expected: str) -> T:
    """``cast(value)`` if it parses and ``ok`` holds, else an argparse error naming the value."""
    try:
        x = cast(value)
    except (ValueError, OverflowError):
        raise argparse.ArgumentTypeError(f"expected {expected}, got {value!r}") from None
    if not ok(x):
        raise argparse.ArgumentTypeError(f"expected {expected}, got {value!r}")
    return x


def nonneg_int(value: str) -> int:
    """An integer >= 0, or an argparse error naming the value."""
    return _number(value, int, lambda n: n >= 0, "an integer >= 0")


def positive_int(value: str) -> int:
    """An integer >= 1, or an argparse error naming the value."""
    return _number(value, int, lambda n: n >= 1, "a positive integer")


def positive_float(value: str) -> float:
    """A finite number > 0, or an argparse error naming the value."""
    return _number(value, float, lambda x: 0 < x < float("inf"), "a positive number")


def seed(value: str) -> int:
    """A random seed: an integer ``0 <= seed < 2**32``, or an argparse error naming the value."""
    return _number(
        value, int, lambda n: 0 <= n < SEED_LIMIT, f"a seed, an integer from 0 to {SEED_LIMIT - 1}"
    )


class _RenamedOption(argparse.Action):
    """An option's old spelling: it still works, and says once on stderr what it is now called."""

    def __init__(self, *args: Any, new: str, why: str, **kwargs: Any) -> None:
        self.new, self.why = new, why
        super().__init__(*args, **kwargs)

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        print(
            f"{parser.prog}: note: {option_string} is now {self.new} ({self.why}); "
            f"the old spelling still works",
            file=sys.stderr,
        )
        setattr(namespace, self.dest, values)


def add_num_worlds(parser: argparse.ArgumentParser, default: int | None, help: str) -> None:
    """``--num-worlds N``, the parallel world instances of a command that rolls one world out.

    One meaning per option name across commands: ``--num-worlds`` counts instances everywhere
    (``eval``, ``replay``, ``paper``, ``demo``, ``bench``, ``transfer``), and ``--worlds`` names
    world entries (``train``, ``bench-train``, ``transfer``: ``NAME[:AGENTS[:INSTANCES]]``). The
    old ``--worlds N`` of the instance count still works, with a note. The value is ``args.worlds``.
    """
    parser.add_argument(
        "--num-worlds", dest="worlds", type=positive_int, default=default, metavar="N", help=help
    )
    parser.add_argument(
        "--worlds",
        dest="worlds",
        type=positive_int,
        default=argparse.SUPPRESS,
        metavar="N",
        help=argparse.SUPPRESS,
        action=_RenamedOption,
        new="--num-worlds",
        why="--worlds names world entries, as in train and transfer",
    )


# What the tables' cells mean, for the help of every command that prints one.
TABLES_HELP = (
    "In the tables, a rate is 'R % [low, high]': R over the finished agent-episodes with its 95 % "
    "Wilson interval; a mean is 'm ± h': h is the half-width of the mean's 95 % interval "
    "(normal approximation), which is [m - h, m + h]."
)

# What the training progress bar shows, for ``train --help``.
TRAIN_BAR_HELP = (
    "The progress bar: agent-steps trained of the budget, [time elapsed<time left, agent-steps per "
    "second, success = the share of the agent-episodes that ended in the last update and reached "
    "their goal, worlds = the mean over the trained worlds of each world's success over the last "
    "success_window updates (what the best checkpoint and success_target go by)]."
)
