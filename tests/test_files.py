"""The one atomic write: a failure leaves the old file (or none), never a partial or empty one."""

from __future__ import annotations

import pytest

from mjnav.errors import MjnavError
from mjnav.files import atomic_path, atomic_write


def test_atomic_write_replaces_whole_and_names_the_path(tmp_path):
    f = atomic_write(tmp_path / "a" / "x.json", "{}")
    assert f.read_text() == "{}"
    atomic_write(f, b"[1]")
    assert f.read_bytes() == b"[1]"
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(MjnavError, match="file/y.json"):
        atomic_write(blocker / "y.json", "{}")


def test_atomic_path_keeps_the_old_file_on_failure(tmp_path):
    out = tmp_path / "v.mp4"
    out.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_path(out) as tmp:
        assert tmp.suffix == ".mp4" and tmp.parent == tmp_path
        tmp.write_bytes(b"half")
        raise RuntimeError("writer crashed")
    assert out.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4"]


def test_atomic_path_refuses_an_empty_result(tmp_path):
    out = tmp_path / "m.onnx"
    with pytest.raises(MjnavError, match="produced no data"), atomic_path(out) as tmp:
        tmp.write_bytes(b"")
    assert not out.exists() and not list(tmp_path.iterdir())
    with atomic_path(out) as tmp:
        tmp.write_bytes(b"model")
    assert out.read_bytes() == b"model"
