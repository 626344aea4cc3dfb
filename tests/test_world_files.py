"""The shipped worlds parse, fit their agent counts and are solvable; malformed files are reported."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mjnav.errors import WorldError
from mjnav.worlds import get_world, list_worlds
from mjnav.worlds.grid import occupancy_grid, reachable, world_to_cell
from mjnav.worlds.schema import load_world_file

RADIUS = 0.176
PAPER_WORLDS = {
    "tube": [2],
    "room": [5],
    "four_rooms": [12],
    "hall": [16, 1, 2, 4, 8],
    "roblab": [14, 1, 2, 4, 8],
    "swap": [16],
    "intersection": [8, 16],
    "bottleneck": [4, 8],
    "constriction": [8],
    "multi": [24],
}


def test_all_paper_worlds_are_shipped() -> None:
    assert set(PAPER_WORLDS) <= set(list_worlds())


@pytest.mark.parametrize("name", list_worlds())
def test_world_parses_and_fits_its_agent_counts(name: str) -> None:
    w = get_world(name)
    assert w.name == name and w.description
    if name in PAPER_WORLDS:
        assert list(w.agent_counts) == PAPER_WORLDS[name]
    for k in w.agent_counts:
        w.validate_for(k, RADIUS)
    # Stricter than validate_for: room to spare around nodes and between starts.
    assert w.clearance(w.all_nodes()).min() >= 0.35
    starts = w.start_nodes()
    d = np.hypot(*(starts[:, None, :] - starts[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    assert d.min() >= 0.7
    assert len(w.boxes) <= 64
    if w.pairing == "random":
        assert len(w.nodes) >= max(w.agent_counts) + 1
    else:
        for g, group in enumerate(w.groups):
            members = max(len(range(g, k, len(w.groups))) for k in w.agent_counts)
            assert len(group.starts) >= members and len(group.goals) >= members


@pytest.mark.parametrize("name", list_worlds())
def test_world_nodes_are_reachable(name: str) -> None:
    w = get_world(name)
    grid, origin, res = occupancy_grid(w, 0.05, inflate=RADIUS)

    def cells(points: object) -> np.ndarray:
        return world_to_cell(np.asarray(points, np.float64).reshape(-1, 2), origin, res)

    if w.pairing == "random":
        c = cells(w.nodes)
        mask = reachable(grid, c[0])
        assert mask[c[:, 0], c[:, 1]].all(), "some nodes cannot reach each other"
    else:
        for g, group in enumerate(w.groups):
            s, e = cells(group.starts), cells(group.goals)
            mask = reachable(grid, s[0])
            assert mask[s[:, 0], s[:, 1]].all(), f"group {g}: starts not connected"
            assert mask[e[:, 0], e[:, 1]].all(), f"group {g}: a goal is unreachable"


def test_world_files_round_trip(tmp_path: Path) -> None:
    w = get_world("four_rooms")
    w.save(tmp_path / "copy.yaml")
    w2 = load_world_file(tmp_path / "copy.yaml")
    np.testing.assert_allclose(w2.box_array(), w.box_array(), atol=1e-9)
    assert w2.nodes == w.nodes and w2.agent_counts == w.agent_counts


GOOD = """
arena: {width: 4.0, height: 3.0}
agents: [2]
obstacles:
  - {type: box, center: [2.0, 1.5], size: [0.4, 0.4]}
nodes: [[0.5, 0.5], [3.5, 0.5], [0.5, 2.5]]
"""


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    return path


def _error(path: Path, radius_agents: int | None = None) -> WorldError:
    with pytest.raises(WorldError) as info:
        w = load_world_file(path)
        w.validate_for(radius_agents or w.default_agents, RADIUS)
    assert info.value.source == str(path)
    assert str(path) in str(info.value)
    return info.value


def test_good_file_loads(tmp_path: Path) -> None:
    w = load_world_file(_write(tmp_path, GOOD))
    w.validate_for(2, RADIUS)
    assert w.name == "bad"  # defaults to the file stem


def test_unknown_obstacle_type(tmp_path: Path) -> None:
    e = _error(_write(tmp_path, GOOD.replace("type: box", "type: cone")))
    assert e.field == "obstacles[0].type" and "cone" in e.message


def test_missing_arena_width(tmp_path: Path) -> None:
    e = _error(_write(tmp_path, GOOD.replace("width: 4.0, ", "")))
    assert e.field == "arena.width"


def test_negative_radius(tmp_path: Path) -> None:
    text = GOOD.replace(
        "{type: box, center: [2.0, 1.5], size: [0.4, 0.4]}",
        "{type: circle, center: [2.0, 1.5], radius: -0.3}",
    )
    e = _error(_write(tmp_path, text))
    assert e.field == "obstacles[0].radius"


def test_start_node_inside_obstacle(tmp_path: Path) -> None:
    e = _error(_write(tmp_path, GOOD.replace("[0.5, 2.5]", "[2.0, 1.5]")))
    assert e.field == "nodes[2]" and "(2, 1.5) lies inside an obstacle" in e.message


def test_more_agents_than_nodes(tmp_path: Path) -> None:
    e = _error(_write(tmp_path, GOOD.replace("agents: [2]", "agents: [3]")))
    assert e.field == "nodes" and "3 agents" in e.message


def test_more_agents_than_group_starts(tmp_path: Path) -> None:
    text = """
arena: {width: 6.0, height: 3.0}
pairing: groups
agents: [4]
groups:
  - {starts: [[0.5, 0.5]], goals: [[5.5, 0.5], [5.5, 2.5]]}
  - {starts: [[5.5, 1.5], [5.5, 0.5]], goals: [[0.5, 1.5], [0.5, 2.5]]}
"""
    e = _error(_write(tmp_path, text))
    assert e.field == "groups[0].starts"


def test_missing_file_and_unknown_name(tmp_path: Path) -> None:
    with pytest.raises(WorldError) as info:
        load_world_file(tmp_path / "nope.yaml")
    assert info.value.field == "" and str(info.value) == f"{tmp_path / 'nope.yaml'}: no such file"
    with pytest.raises(WorldError) as info:
        get_world("no_such_world")
    assert str(info.value).startswith("no_such_world: unknown world (known: ")
