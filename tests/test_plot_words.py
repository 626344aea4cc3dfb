"""``mjnav plot`` in words (issue 31 §3): world curves labelled "tube, 2 robots", ``--smooth 0`` as
"no smoothing", and a ``--smooth`` longer than the curve said."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mjnav.cli.main import main
from mjnav.eval.plots import world_words


@pytest.mark.parametrize(
    "label, words",
    [
        ("tube_2", "tube, 2 robots"),
        ("tube_1", "tube, 1 robot"),
        ("procgen-3-2_2", "procgen seed 3, 2 robots"),
        ("procgen-3_4", "procgen seed 3, 4 robots"),
        ("example@nodes=8_2", "example.yaml, 8 nodes, 2 robots"),
        ("four_rooms_12", "four_rooms, 12 robots"),
    ],
)
def test_world_labels_in_words(label, words):
    assert world_words(label) == words


def _run(path: Path, updates: int) -> Path:
    path.mkdir()
    (path / "config.json").write_text(json.dumps({"algo": "ppo"}))
    recs = [
        {
            "update": u,
            "agent_steps": 64 * u,
            "episode/goal_rate": u / 10,
            "world/tube_2/goal_rate": u / 10,
        }
        for u in range(1, updates + 1)
    ]
    (path / "progress.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    return path


def test_smooth_zero_is_no_smoothing_and_too_long_is_said(tmp_path, capsys):
    run = _run(tmp_path / "r", 3)
    assert main(["plot", "algos", str(run), "--smooth", "0", "-o", str(tmp_path / "a.png")]) == 0
    assert "note" not in capsys.readouterr().err
    assert main(["plot", "worlds", str(run), "--smooth", "100", "-o", str(tmp_path / "w.png")]) == 0
    err = capsys.readouterr().err
    assert "note: --smooth 100 is longer than the curve (3 updates)" in err
    assert (tmp_path / "a.png").is_file() and (tmp_path / "w.png").is_file()
