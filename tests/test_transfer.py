"""The transfer study: every setting runs, the table has every row and the drop column."""

from __future__ import annotations

import pytest

from mjnav.errors import MjnavError
from mjnav.eval.transfer import markdown, transfer_study


def test_transfer_study_tiny():
    rows = transfer_study(
        "scripted",
        ["tube:2"],
        settings=("planar/mjx", "wheeled/c"),
        episodes=2,
        num_worlds=2,
        c_worlds=1,
        max_steps=40,
        num_beams=16,
    )
    assert [r["setting"] for r in rows] == ["planar/mjx", "wheeled/c"]
    for r in rows:
        assert r["episodes"] >= 2
        assert sum(r["rates"][k] for k in ("goal", "timeout", "collision")) == pytest.approx(1.0)
    text = markdown(rows, "scripted")
    assert text.count("| tube | 2 |") == 2 and "Drop (pp)" in text


def test_unknown_setting():
    with pytest.raises(MjnavError, match="unknown setting 'wheeled/gpu'"):
        transfer_study("scripted", ["tube"], settings=("wheeled/gpu",), num_beams=16)
