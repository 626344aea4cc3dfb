"""Writing files so that a crash never leaves half of one: the one atomic write of the package.

Every stage writes through here (run files, evaluation JSON, imported worlds, videos, ONNX models).
``mjnav/export.py`` keeps its own five lines of the same, because it must also run as a standalone
file on a robot computer without the package.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
from collections.abc import Iterator
from pathlib import Path

from mjnav.errors import MjnavError


def atomic_write(path: str | Path, data: bytes | str) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename: readers see the old file or
    the whole new one, never half of it (a crash leaves at most ``<name>.tmp``).

    Creates the parent directories. Raises MjnavError naming ``path`` if it cannot be written.
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(data, str):
            tmp.write_text(data)
        else:
            tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError as e:
        if tmp.parent.is_dir():
            tmp.unlink(missing_ok=True)
        raise MjnavError(f"{path}: cannot be written ({e.strerror or e})") from None
    return path


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` for a writer that wants a file name (ffmpeg, onnx,
    ``np.savez``); renamed to ``path`` when the block ends without an error, removed otherwise.

    The temporary name keeps the suffix (``.swap.partial.mp4``: some writers pick the format by it).
    A writer that produced nothing (no file, or 0 bytes) is an error, so no empty file is left.

    Raises:
        MjnavError: the folder cannot be made, the writer wrote nothing, or the rename failed.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.partial{path.suffix}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise MjnavError(f"{path}: cannot be written ({e.strerror or e})") from None
    try:
        yield tmp
        if not tmp.is_file() or tmp.stat().st_size == 0:
            raise MjnavError(f"{path}: the writer produced no data")
        os.replace(tmp, path)
    except OSError as e:
        raise MjnavError(f"{path}: cannot be written ({e.strerror or e})") from None
    finally:
        if tmp.exists():
            tmp.unlink()


# The first bytes of the files people pass by mistake where a text file is expected, and what the
# file is in their words.
_MAGIC: tuple[tuple[bytes, str], ...] = (
    (b"\x89PNG\r\n\x1a\n", "an image (PNG)"),
    (b"\xff\xd8\xff", "an image (JPEG)"),
    (b"GIF8", "an image (GIF)"),
    (b"II*\x00", "an image (TIFF)"),
    (b"MM\x00*", "an image (TIFF)"),
    (b"PK\x03\x04", "a zip archive (an exported .npz policy?)"),
    (b"\x1f\x8b", "a gzip archive (a packed run?)"),
    (b"%PDF", "a PDF document"),
)
_NETPBM = re.compile(rb"P([1-6])\s")  # PBM/PGM/PPM, the images of ROS map_server maps
_NETPBM_KIND = {b"1": "PBM", b"2": "PGM", b"3": "PPM", b"4": "PBM", b"5": "PGM", b"6": "PPM"}
# Files recognised by their suffix (no magic number of their own).
_BY_SUFFIX = {
    ".onnx": "an ONNX model",
    ".npz": "a numpy archive (an exported policy?)",
    ".msgpack": "a weights file (msgpack)",
    ".mp4": "a video (MP4)",
    ".html": "a web page",
}


def describe_file(path: str | Path) -> str | None:
    """What ``path`` is when it is a kind of file people pass by mistake for a text one (``"an image
    (PNG)"``, ``"an ONNX model"``), from its first bytes or suffix; None for anything else (text, or a
    file that cannot be read, which its reader reports).
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(16)
    except OSError:
        return None
    for magic, kind in _MAGIC:
        if head.startswith(magic):
            return kind
    if m := _NETPBM.match(head):
        return f"an image ({_NETPBM_KIND[m.group(1)]})"
    if head[4:8] == b"ftyp":
        return "a video (MP4)"
    return _BY_SUFFIX.get(path.suffix.lower())


def _tidy(x: object, digits: int) -> object:
    """``x`` with every float rounded to ``digits`` significant digits (see :func:`tidy_json`)."""
    if isinstance(x, float):
        if not math.isfinite(x) or x == 0:
            return x
        return float(f"{x:.{digits}g}")
    if isinstance(x, dict):
        return {k: _tidy(v, digits) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_tidy(v, digits) for v in x]
    return x


def tidy_json(data: object, *, digits: int = 7, indent: int | None = 1) -> str:
    """``data`` as JSON for people to read, each float to ``digits`` significant digits: float32
    values shown as float64 lose their noise (``0.6000000238418579`` -> ``0.6``, float32 holds
    about 7 digits) and so do sums such as ``19.999999999999996`` -> ``20.0``.
    """
    return json.dumps(_tidy(data, digits), indent=indent)


__all__ = ["atomic_path", "atomic_write", "describe_file", "tidy_json"]
