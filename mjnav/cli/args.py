"""Argument types shared by every ``mjnav`` command (stdlib only, cheap to import)."""

from __future__ import annotations

import argparse


def _number(value: str, cast, ok, expected: str):
    """``cast(value)`` if it parses and ``ok`` holds, else an argparse error naming the value."""
    try:
        x = cast(value)
    except ValueError:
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
