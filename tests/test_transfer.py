"""The transfer study: every setting runs, the table has every row and the drop column."""

from __future__ import annotations

import pytest

from mjnav.errors import MjnavError
from mjnav.eval.transfer import markdown, transfer_study


@pytest.mark.slow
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
    assert text.count("| tube | 2 |") == 2 and "Change (pp)" in text
    # The change is the setting's success minus the reference's (negative: worse), signed.
    ref, other = (r["rates"]["goal"] for r in rows)
    row = next(line for line in text.splitlines() if "wheeled/c" in line)
    assert f"| {100 * (other - ref):+.1f} |" in row
    assert "success minus that of planar/mjx" in text


def test_markdown_change_sign():
    def row(setting: str, goal: float) -> dict:
        rates = {"goal": goal, "collision": 1 - goal, "timeout": 0.0}
        cis = {k: [0.0, 1.0] for k in rates}
        return {
            "world": "w",
            "agents": 1,
            "setting": setting,
            "episodes": 10,
            "rates": rates,
            "cis": cis,
        }

    text = markdown([row("planar/mjx", 0.9), row("wheeled/mjx", 0.6)], "p")
    assert "| -30.0 |" in next(line for line in text.splitlines() if "wheeled/mjx" in line)


def test_unknown_setting():
    with pytest.raises(MjnavError, match="unknown setting 'wheeled/gpu'"):
        transfer_study("scripted", ["tube"], settings=("wheeled/gpu",), num_beams=16)
