"""Files people read and edit carry numbers to the precision that means something, not float noise
(issue 24 §5): ``import-map``'s world file (``2.8`` not ``2.8000000000000003``) and ``ship-policy``'s
card.json (``0.6`` not ``0.6000000238418579``)."""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest

from mjnav.cli import main
from mjnav.files import tidy_json
from mjnav.paths import DEFAULT_POLICY, MAPS_DIR
from mjnav.worlds.ros_map import load_ros_map, map_digits

NUMBER = re.compile(r"-?\d+\.\d+(?:e-?\d+)?")


def _noisy(text: str, digits: int = 8) -> list[str]:
    """The numbers of ``text`` written with more than ``digits`` significant digits."""
    return [
        n
        for n in NUMBER.findall(text)
        if len(n.split("e")[0].strip("-").replace(".", "").strip("0")) > digits
    ]


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_import_map_writes_coordinates_to_the_map_resolution(capsys, tmp_path, suffix):
    out = tmp_path / f"w{suffix}"
    assert main(["import-map", str(MAPS_DIR / "example.yaml"), "-o", str(out)]) == 0
    text = out.read_text()
    assert not _noisy(text), _noisy(text)[:5]
    assert "5.575" in text and "2.8," in text  # a box centre at 0.05 m per cell, as it is


def test_map_coordinates_are_multiples_of_half_a_cell(tmp_path):
    """The rounding drops noise only: every box corner stays on the map's grid."""
    world = load_ros_map(MAPS_DIR / "example.yaml")
    assert map_digits(0.05) == 5
    for b in world.boxes[4:]:  # the map's boxes (the first four are the arena walls)
        for v in (*b.center, *b.size):
            assert abs(v / 0.025 - round(v / 0.025)) < 1e-9 and round(v, 5) == v


def test_ship_policy_card_has_no_float_noise(capsys, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(DEFAULT_POLICY, run)
    rec = {
        "update": 3,
        "agent_steps": 3072,
        "episode/goal_rate": float(np.float32(0.6)),  # 0.6000000238418579, as the curve has it
        "time/wall_s": 19.999999999999996,
        "world/tube/goal_rate": float(np.float32(0.8160919547080994)),
    }
    (run / "progress.jsonl").write_text(json.dumps(rec) + "\n")
    assert main(["ship-policy", str(run), "-o", str(tmp_path / "shipped")]) == 0
    text = (tmp_path / "shipped" / "card.json").read_text()
    assert not _noisy(text), text
    from mjnav.learn.runs import ship_policy  # the Python API writes the same tidy card

    api = ship_policy(run, tmp_path / "api")
    assert (api / "card.json").read_text() == text
    card = json.loads(text)["last_update"]
    assert card["episode/goal_rate"] == 0.6 and card["time/wall_s"] == 20.0
    assert card["world/tube/goal_rate"] == 0.816092 and card["agent_steps"] == 3072


def test_tidy_json_keeps_what_is_meant():
    data = {"a": [1.0e-7 * 3, 123456.7, float("inf"), 0.0, -2.5], "b": {"c": 3}, "d": "x"}
    assert json.loads(tidy_json(data)) == {
        "a": [3e-7, 123456.7, float("inf"), 0.0, -2.5],
        "b": {"c": 3},
        "d": "x",
    }
