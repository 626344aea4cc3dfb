"""The one rule of every command that writes: its output paths are checked before any work, so a
long evaluation is never lost to a path that cannot be written, and no bad path ends in a traceback
or a half-written file (stdlib only, cheap to import).

:data:`OUTPUTS` lists what each command writes (the suffixes it accepts); :func:`check_output`
checks a path against that list and :func:`check_output_file`'s rules: the name is a file name
(not ``.``, not a folder, not ``dir/``), the suffix is one the command writes, an existing file is
refused without ``--force``, the folder it goes into exists (it is never created silently) and can
be written. :func:`check_output_dir` is the same for a command that writes a folder, and
:func:`image_side` bounds image sizes.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import overload

from mjnav.errors import MjnavError

# What each writing command writes: "command option" -> the suffixes it accepts (lower case). The
# first one is what `show` and `plot` add to a name without a suffix.
OUTPUTS: dict[str, tuple[str, ...]] = {
    "show -o": (".png",),
    "plot -o": (".png", ".pdf", ".svg"),
    "render -o": (".mp4", ".gif"),
    "replay -o": (".html", ".htm"),
    "eval --json": (".json",),
    "eval --replay": (".html", ".htm"),
    "eval --bag": (".mcap",),
    "replay --bag": (".mcap",),
    "drive-bag -o": (".json", ".csv"),
    "drive-bag --plot": (".png",),
    "paper -o": (".md",),
    "transfer -o": (".md",),  # and the .json beside it
    "bench --json": (".json", ".jsonl"),
    "bench-train --json": (".json", ".jsonl"),
    "export -o": (".xml",),
    "export-policy -o": (".npz",),
    "export-onnx -o": (".onnx",),
    "import-map -o": (".yaml", ".yml", ".json"),
    "pack-run -o": (".tar.gz", ".tgz"),
}
# Commands whose output is a folder (check_output_folder for demo --out, check_output_dir for the
# others; a training run's folder is checked by mjnav.learn.runs as the Python API's is).
FOLDER_OUTPUTS = ("demo --out", "ship-policy -o", "train --out", "unpack-state -o")

# The largest image side a command draws: a PNG of 8192 x 8192 is 67 M pixels, under Pillow's
# decompression-bomb limit (89 M), so the file also reads back; video frames are kept in memory,
# so they stop at 4K (3840).
MAX_IMAGE_SIDE = 8192
MAX_VIDEO_SIDE = 3840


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


def _suffix_of(path: Path, suffixes: Sequence[str] | None) -> str:
    """The suffix of ``path`` as the command sees it: the accepted one it ends with (multi-part
    ones such as ``.tar.gz`` included), else its last suffix ("" for none)."""
    name = path.name.lower()
    for s in suffixes or ():
        if name.endswith(s) and len(name) > len(s):
            return s
    return path.suffix.lower()


def _check_file_name(text: str, option: str, suffixes: Sequence[str] | None) -> Path:
    """``text`` as a Path if it names a file (not a folder, not ``.``, not ``dir/``)."""
    example = f"e.g. {option} out{suffixes[0]}" if suffixes else "a file name"
    if not text.strip():
        raise MjnavError(f"{option} {text!r}: an empty path; expected a file name ({example})")
    out = Path(text)
    if out.is_dir():
        inside = f"{out / 'name'}{suffixes[0] if suffixes else ''}"
        raise MjnavError(f"{option} {text}: is a folder; expected a file name (such as {inside})")
    if text.endswith(("/", os.sep)) or out.name in ("", ".", ".."):
        raise MjnavError(f"{option} {text}: names a folder; expected a file name ({example})")
    return out


def _check_parent(out: Path, shown: str) -> None:
    """The folder ``out`` goes into exists (it is not made) and a file can be created in it."""
    parent = out.parent
    base = _first_existing(parent)
    if not base.is_dir():
        raise MjnavError(f"{shown}: {base} is a file, not a folder")
    if base != parent and not parent.exists():
        raise MjnavError(f"{shown}: folder {parent} does not exist; create it first")
    _probe_writable(parent, shown)


def check_output_file(
    path: str | Path,
    *,
    force: bool,
    suffixes: Sequence[str] | None = None,
    option: str = "-o",
    inputs: Sequence[str | Path] = (),
    add_suffix: bool = False,
) -> Path:
    """``path`` as a Path once it is known that the file can be written there; else an MjnavError
    (one line, naming the option, the path and what is wrong).

    Applied before the command does any work (no rollout, no compilation): the path must name a
    file (not a folder, ``.`` or ``dir/``), end in one of ``suffixes``, not exist unless ``force``,
    not be one of the command's ``inputs`` (even with ``force``), and go into a folder that exists
    and can be written (a missing folder is refused, not made).

    Args:
      path: the file the command will write.
      force: whether an existing file may be replaced (the command's ``--force``).
      suffixes: accepted suffixes (lower case, with the dot), or None for any.
      option: the option that named the path, for the message.
      inputs: files the command reads, which the output must not be.
      add_suffix: a name without a suffix gets ``suffixes[0]`` (``map`` -> ``map.png``), and the
        path returned is the one written.
    """
    try:
        return _checked_file(str(path), force, suffixes, option, inputs, add_suffix)
    except OSError as e:  # a name the file system refuses (too long, ...)
        raise MjnavError(f"{option} {path}: not a usable file name ({e.strerror or e})") from None


def _checked_file(
    text: str,
    force: bool,
    suffixes: Sequence[str] | None,
    option: str,
    inputs: Sequence[str | Path],
    add_suffix: bool,
) -> Path:
    """The checks of :func:`check_output_file`, in order."""
    out = _check_file_name(text, option, suffixes)
    if add_suffix and suffixes and not out.suffix:
        out = out.with_name(out.name + suffixes[0])
        if out.is_dir():
            raise MjnavError(f"{option} {out}: is a folder; expected a file name")
    if suffixes is not None and _suffix_of(out, suffixes) not in suffixes:
        got = _suffix_of(out, suffixes) or "no suffix"
        raise MjnavError(f"{option} {out}: expected a {_one_of(suffixes)} file, got {got}")
    if any(out.resolve() == Path(p).resolve() for p in inputs):
        raise MjnavError(f"{option} {out}: is an input of this command; choose another path")
    if out.exists() and not force:
        raise MjnavError(f"{option} {out}: already exists; pass --force to replace it")
    _check_parent(out, f"{option} {out}")
    return out


@overload
def check_output(
    command: str, path: str | Path, *, force: bool, option: str = ..., inputs: Sequence = ...
) -> Path: ...
@overload
def check_output(
    command: str, path: None, *, force: bool, option: str = ..., inputs: Sequence = ...
) -> None: ...
def check_output(
    command: str,
    path: str | Path | None,
    *,
    force: bool,
    option: str = "-o",
    inputs: Sequence[str | Path] = (),
) -> Path | None:
    """:func:`check_output_file` of ``command``'s ``option`` with the suffixes :data:`OUTPUTS`
    lists for it (``show`` and ``plot`` add theirs to a name without one). ``path`` None (an
    optional output not asked for) is None; an empty one is refused like any bad name."""
    if path is None:
        return None
    suffixes = OUTPUTS[f"{command} {option}"]
    return check_output_file(
        path,
        force=force,
        suffixes=suffixes,
        option=option,
        inputs=inputs,
        add_suffix=command in ("show", "plot"),
    )


def add_force_option(parser: argparse.ArgumentParser) -> None:
    """The ``--force`` option of a command that writes files (see :func:`check_output_file`)."""
    parser.add_argument(
        "--force", action="store_true", help="replace output files that already exist"
    )


def check_output_dir(path: str | Path, *, option: str = "--out") -> Path:
    """``path`` as a Path once it is known that the folder exists or can be made, and is writable
    (a folder output may be new, its parents too: ``demo --out out/demo`` on a fresh clone)."""
    text = str(path)
    if not text.strip():
        raise MjnavError(f"{option} {text!r}: an empty path; expected a folder")
    out = Path(text)
    if out.exists() and not out.is_dir():
        raise MjnavError(f"{option} {out}: is a file, expected a folder")
    base = _first_existing(out)
    if not base.is_dir():
        raise MjnavError(f"{option} {out}: {base} is a file, not a folder")
    _probe_writable(base, f"{option} {out}")
    return out


def check_output_folder(
    path: str | Path,
    *,
    force: bool,
    writes: Sequence[str] | None = None,
    option: str = "--out",
    make_parents: bool = False,
) -> Path:
    """``path`` as the folder a command writes its files into (``demo --out``), by the rule of
    :func:`check_output_file`: a folder name (not ``.``, ``..`` or a name with a file suffix such as
    ``x.foo``), whose parent exists (it is not made, unless ``make_parents``: the command's
    documented default such as ``out/demo``) and can be written; an existing folder is refused
    unless it is empty or ``force`` is given, and a file the command ``writes`` there that exists
    is named (``--out out/demo/swap.png: already exists``). ``writes`` None skips the checks of
    what the folder holds (a command that learns its file names later calls again with them).
    """
    text = str(path)
    out = Path(text)
    example = f"e.g. {option} out/demo"
    if not text.strip():
        raise MjnavError(f"{option} {text!r}: an empty path; expected a folder ({example})")
    if out.name in ("", ".", "..") or text.rstrip("/") in (".", ".."):
        raise MjnavError(f"{option} {text}: names the current or parent folder; expected a new "
                         f"folder of its own ({example})")  # fmt: skip
    if out.exists() and not out.is_dir():
        raise MjnavError(f"{option} {out}: is a file, expected a folder")
    if not out.exists() and out.suffix:
        raise MjnavError(
            f"{option} {out}: looks like a file name ({out.suffix}); expected a folder ({example})"
        )
    base = _first_existing(out)
    if not base.is_dir():
        raise MjnavError(f"{option} {out}: {base} is a file, not a folder")
    if not make_parents and base != out and base != out.parent:
        raise MjnavError(f"{option} {out}: folder {out.parent} does not exist; create it first")
    if out.is_dir() and writes is not None:
        for name in writes:
            if (out / name).exists() and not force:
                raise MjnavError(
                    f"{option} {out / name}: already exists; pass --force to replace it"
                )
        others = sorted(p.name for p in out.iterdir() if p.name not in writes)
        if others and not force:
            shown = ", ".join(others[:3]) + (", ..." if len(others) > 3 else "")
            raise MjnavError(
                f"{option} {out}: already holds other files ({shown}); choose a new or empty "
                "folder, or pass --force to write beside them"
            )
    _probe_writable(base, f"{option} {out}")
    return out


def image_side(limit: int = MAX_IMAGE_SIDE):
    """An argparse type: an image side in pixels, from 16 to ``limit`` (a size past it would take
    minutes and gigabytes, and a PNG past Pillow's limit does not read back)."""

    def parse(value: str) -> int:
        try:
            n = int(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a pixel count, got {value!r}") from None
        if not 16 <= n <= limit:
            raise argparse.ArgumentTypeError(
                f"expected 16 to {limit} pixels (the limit of an image side), got {value}"
            )
        return n

    parse.__name__ = "pixels"  # argparse names the type in its messages
    return parse


__all__ = [
    "FOLDER_OUTPUTS",
    "MAX_IMAGE_SIDE",
    "MAX_VIDEO_SIDE",
    "OUTPUTS",
    "add_force_option",
    "check_output",
    "check_output_dir",
    "check_output_file",
    "check_output_folder",
    "image_side",
]
