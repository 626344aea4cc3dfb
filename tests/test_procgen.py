"""Procedural worlds: deterministic, valid and solvable; name syntax."""

from __future__ import annotations

import numpy as np
import pytest

from mjnav.errors import WorldError
from mjnav.worlds import get_world
from mjnav.worlds.grid import occupancy_grid, reachable, world_to_cell
from mjnav.worlds.procgen import generate, generate_from_name
from mjnav.worlds.schema import world_from_dict

RADIUS = 0.176


def test_same_seed_same_world() -> None:
    a, b = generate(7), generate(7)
    assert a == b
    assert generate(7, num_agents=4) != a
    assert generate(8) != a


@pytest.mark.parametrize(("seed", "agents"), [(0, 8), (1, 16), (2, 24), (3, 4), (11, 1)])
def test_generated_world_is_valid(seed: int, agents: int) -> None:
    w = generate(seed, num_agents=agents)
    w.validate_for(agents, RADIUS)
    assert w.pairing == "random" and w.agent_counts == (agents,)
    assert len(w.nodes) >= max(agents + 2, int(np.ceil(1.5 * agents)))
    assert len(w.boxes) <= 60
    assert w.clearance(w.all_nodes()).min() >= RADIUS + 0.3 - 1e-3
    # Every node reaches every other for a robot of the radius (finer grid than the generator's).
    grid, origin, res = occupancy_grid(w, 0.05, inflate=RADIUS)
    cells = world_to_cell(np.asarray(w.nodes), origin, res)
    mask = reachable(grid, cells[0])
    assert mask[cells[:, 0], cells[:, 1]].all()
    # It has inner structure: walls beyond the four boundary boxes.
    assert len(w.boxes) > 6


def test_generated_world_round_trips_through_the_schema() -> None:
    w = generate(5, num_agents=6)
    w2 = world_from_dict(w.to_dict(), source=w.name)
    np.testing.assert_allclose(w2.box_array(), w.box_array(), atol=1e-9)
    np.testing.assert_allclose(w2.circle_array(), w.circle_array())
    assert w2.nodes == w.nodes


def test_explicit_size_and_no_clutter() -> None:
    w = generate(3, width=12.0, height=9.0, clutter=0.0, num_agents=5)
    assert (w.width, w.height) == (12.0, 9.0)
    w.validate_for(5, RADIUS)


def test_name_parsing() -> None:
    w = generate_from_name("procgen-12")
    assert w.name == "procgen-12" and w.agent_counts == (8,)
    assert w == generate_from_name("procgen-12")
    w = generate_from_name("procgen-12-3")
    assert w.name == "procgen-12-3" and w.agent_counts == (3,)
    assert get_world("procgen-4-2").agent_counts == (2,)


@pytest.mark.parametrize(
    "name",
    [
        "procgen",
        "procgen-",
        "procgen-x",
        "procgen--1",
        "procgen-1-",
        "procgen-1-2-3",
        "procgen-1-0",
    ],
)
def test_malformed_names(name: str) -> None:
    with pytest.raises(WorldError) as info:
        generate_from_name(name)
    assert info.value.source == name and info.value.field == ""
    assert str(info.value).startswith(f"{name}: ") and "<name>" not in str(info.value)


def test_bad_arguments() -> None:
    with pytest.raises(WorldError):
        generate(-1)
    with pytest.raises(WorldError):
        generate(1, num_agents=0)
    with pytest.raises(WorldError):
        generate(1, num_agents=40, width=3.0, height=3.0)
