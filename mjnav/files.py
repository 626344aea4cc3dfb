"""Writing files so that a crash never leaves half of one: the one atomic write of the package.

Every stage writes through here (run files, evaluation JSON, imported worlds, videos, ONNX models).
``mjnav/export.py`` keeps its own five lines of the same, because it must also run as a standalone
file on a robot computer without the package.
"""

from __future__ import annotations

import contextlib
import os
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


__all__ = ["atomic_path", "atomic_write"]
