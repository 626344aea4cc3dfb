"""Argument types shared by every ``mjnav`` command (stdlib only, cheap to import)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import TypeVar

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
