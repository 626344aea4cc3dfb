"""Output paths checked before a command does its work, so a long evaluation is never lost to a
path that cannot be written (stdlib only)."""

from __future__ import annotations

import argparse
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

from mjnav.errors import MjnavError


def _first_existing(path: Path) -> Path:
    """``path`` or its nearest ancestor that exists."""
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _probe_writable(folder: Path, shown: str) -> None:
    """MjnavError unless a file can be created in ``folder`` (tried for real: permissions, read-only
    or virtual file systems such as /proc all answer the same way then)."""
    try:
        fd, name = tempfile.mkstemp(prefix=".mjnav-probe-", dir=folder)
    except OSError as e:
        raise MjnavError(f"{shown}: cannot write into {folder} ({e.strerror or e})") from None
    os.close(fd)
    os.unlink(name)


def _one_of(suffixes: Sequence[str]) -> str:
    """``(".yaml", ".yml", ".json")`` -> ``".yaml, .yml or .json"``."""
    return suffixes[0] if len(suffixes) == 1 else f"{', '.join(suffixes[:-1])} or {suffixes[-1]}"


def check_output_file(
    path: str | Path,
    *,
    force: bool,
    suffixes: Sequence[str] | None = None,
    option: str = "-o",
    inputs: Sequence[str | Path] = (),
) -> Path:
    """``path`` as a Path once it is known that a file can be written there; else an MjnavError.

    The one rule of every command that writes a file, applied before the command does any work
    (no rollout, no compilation): an existing file is refused unless ``--force``, and so is a path
    that cannot be written (a folder, a path under a file, a folder without write permission).

    Args:
      path: the file the command will write (its folders may not exist yet).
      force: whether an existing file may be replaced (the command's ``--force``).
      suffixes: accepted suffixes (lower case, with the dot), or None for any.
      option: the option that named the path, for the message.
      inputs: files the command reads, which the output must not be (even with ``--force``).
    """
    out = Path(path)
    if suffixes is not None and out.suffix.lower() not in suffixes:
        raise MjnavError(
            f"{option} {out}: expected a {_one_of(suffixes)} file, got {out.suffix or 'no suffix'}"
        )
    if any(out.resolve() == Path(p).resolve() for p in inputs):
        raise MjnavError(f"{option} {out}: is an input of this command; choose another path")
    if out.is_dir():
        raise MjnavError(f"{option} {out}: is a directory, expected a file name")
    if out.exists() and not force:
        raise MjnavError(f"{option} {out}: already exists; pass --force to replace it")
    base = _first_existing(out.parent)
    if not base.is_dir():
        raise MjnavError(f"{option} {out}: {base} is a file, not a folder")
    _probe_writable(base, f"{option} {out}")
    return out


def add_force_option(parser: argparse.ArgumentParser) -> None:
    """The ``--force`` option of a command that writes files (see :func:`check_output_file`)."""
    parser.add_argument(
        "--force", action="store_true", help="replace output files that already exist"
    )


def check_output_dir(path: str | Path, *, option: str = "--out") -> Path:
    """``path`` as a Path once it is known that the folder exists or can be made, and is writable."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise MjnavError(f"{option} {out}: is a file, expected a folder")
    base = _first_existing(out)
    if not base.is_dir():
        raise MjnavError(f"{option} {out}: {base} is a file, not a folder")
    _probe_writable(base, f"{option} {out}")
    return out


__all__ = ["add_force_option", "check_output_dir", "check_output_file"]
