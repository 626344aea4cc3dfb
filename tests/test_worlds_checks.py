"""Load-time checks of a world: obstacles in the arena, nodes clear of obstacles, starts reaching goals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mjnav.errors import WorldError
from mjnav.worlds.geometry import plain
from mjnav.worlds.grid import occupancy_grid
from mjnav.worlds.procgen import generate
from mjnav.worlds.schema import World, load_world_file, world_from_dict

RADIUS = 0.176


def _room(**changes: object) -> dict:
    """A 6 x 6 m room with four random-pairing nodes, one per quadrant."""
    d: dict = {
        "name": "room6",
        "arena": {"width": 6.0, "height": 6.0},
        "obstacles": [{"type": "circle", "center": [3.0, 3.0], "radius": 0.3}],
        "nodes": [[1.0, 1.0], [5.0, 1.0], [1.0, 5.0], [5.0, 5.0]],
        "agents": [2],
    }
    d.update(changes)
    return d


def _error(d: dict, source: str = "w.yaml") -> WorldError:
    with pytest.raises(WorldError) as info:
        world_from_dict(d, source=source)
    assert info.value.source == source
    return info.value


def test_the_room_is_valid() -> None:
    w = world_from_dict(_room())
    w.validate_for(2, RADIUS)


# -- obstacles outside the arena -------------------------------------------------------------------


def test_box_far_outside_the_arena_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "far.yaml"
    path.write_text(
        "arena: {width: 6, height: 6}\n"
        "obstacles:\n"
        "  - {type: circle, center: [3, 3], radius: 0.3}\n"
        "  - {type: box, center: [1, 3], size: [0.4, 0.4]}\n"
        "  - {type: box, center: [30, 30], size: [1, 1]}\n"
        "nodes: [[1, 1], [5, 1], [1, 5], [5, 5]]\n"
    )
    with pytest.raises(WorldError) as info:
        load_world_file(path)
    e = info.value
    assert e.source == str(path) and e.field == "obstacles[2]"
    assert e.message == (
        "box spans x 29.5..30.5, y 29.5..30.5 m, entirely outside the arena [0, 6] x [0, 6] m"
    )
    assert str(e).startswith(f"{path}: obstacles[2]: ")


@pytest.mark.parametrize(
    "obstacle",
    [
        {"type": "circle", "center": [-2.0, 3.0], "radius": 0.5},
        {"type": "polyline", "points": [[7.0, 1.0], [9.0, 4.0]]},
        # Rotated by 45 degrees its corners reach x = 7 - 0.283, still right of the arena.
        {"type": "box", "center": [7.0, 3.0], "size": [0.4, 0.4], "angle": 45},
    ],
)
def test_other_obstacles_outside_are_refused(obstacle: dict) -> None:
    e = _error(_room(obstacles=[obstacle]))
    assert e.field == "obstacles[0]" and "entirely outside the arena" in e.message


def test_obstacles_touching_or_poking_out_of_the_arena_are_fine() -> None:
    poking = [
        {"type": "box", "center": [0.0, 3.0], "size": [0.4, 1.0]},  # half outside
        {"type": "box", "center": [3.0, 6.05], "size": [6.2, 0.1]},  # a wall just outside, touching
    ]
    world_from_dict(_room(obstacles=poking))


# -- nodes inside obstacles ------------------------------------------------------------------------


def test_node_inside_an_obstacle_is_refused_at_load() -> None:
    e = _error(_room(nodes=[[1.0, 1.0], [5.0, 1.0], [3.0, 3.1], [5.0, 5.0]]))
    assert e.field == "nodes[2]" and "(3, 3.1) lies inside an obstacle" in e.message


def test_group_goal_inside_an_obstacle_names_its_field() -> None:
    d = _room(
        pairing="groups",
        groups=[
            {"starts": [[1.0, 1.0]], "goals": [[5.0, 5.0]]},
            {"starts": [[5.0, 1.0]], "goals": [[1.0, 5.0], [3.0, 3.0]]},
        ],
    )
    del d["nodes"]
    e = _error(d)
    assert e.field == "groups[1].goals[1]" and "inside an obstacle" in e.message


# -- reachability ----------------------------------------------------------------------------------

WALL = {"type": "box", "center": [3.0, 3.0], "size": [0.1, 6.0]}  # cuts the room into two halves


def test_wall_cutting_the_arena_is_refused_for_random_pairing() -> None:
    e = _error(_room(obstacles=[WALL]))
    # nodes 0 and 2 are left of the wall, 1 and 3 right: a tie, so the first node's side wins.
    assert e.field == "nodes[1]"
    assert "(5, 1) cannot be reached from nodes[0] (1, 1)" in e.message
    assert "2 separate regions" in e.message and "0.176 m" in e.message


def test_minority_side_is_reported() -> None:
    nodes = [[5.0, 1.0], [1.0, 1.0], [1.0, 5.0], [1.0, 3.0]]
    e = _error(_room(obstacles=[WALL], nodes=nodes))
    assert e.field == "nodes[0]" and "from nodes[1]" in e.message


def test_groups_need_only_their_own_starts_and_goals_connected() -> None:
    groups = [
        {"starts": [[1.0, 1.0]], "goals": [[1.0, 5.0]]},  # left half only
        {"starts": [[5.0, 1.0]], "goals": [[5.0, 5.0]]},  # right half only
    ]
    d = _room(obstacles=[WALL], pairing="groups", groups=groups)
    del d["nodes"]
    world_from_dict(d).validate_for(2, RADIUS)
    groups[1]["goals"] = [[5.0, 5.0], [1.0, 3.0]]  # the right group's second goal is on the left
    e = _error(d)
    assert e.field == "groups[1].goals[1]" and "from groups[1].starts[0] (5, 1)" in e.message


def _door_world(door: float) -> dict:
    """The room cut by a wall with one door of ``door`` metres centred at y = 3."""
    lo, hi = 3.0 - door / 2, 3.0 + door / 2
    walls = [
        {"type": "box", "center": [3.0, lo / 2], "size": [0.1, lo]},
        {"type": "box", "center": [3.0, (hi + 6.0) / 2], "size": [0.1, 6.0 - hi]},
    ]
    return _room(obstacles=walls)


def test_door_narrower_than_the_robot_is_refused_and_a_wide_one_accepted() -> None:
    world_from_dict(_door_world(0.6))  # 0.6 m > 0.352 m robot diameter
    e = _error(_door_world(0.3))
    assert e.field == "nodes[1]" and "cannot be reached" in e.message


def test_node_boxed_in_a_pocket_is_refused() -> None:
    # A 0.36 m square cell of thin walls around (1.5, 1.5): the node itself keeps the robot radius
    # from the walls, but no grid cell near it does, so no robot path starts there.
    h = 0.18 + 0.025  # half the inner side plus half a wall
    walls = [
        {"type": "box", "center": [1.5, 1.5 - h], "size": [0.46, 0.05]},
        {"type": "box", "center": [1.5, 1.5 + h], "size": [0.46, 0.05]},
        {"type": "box", "center": [1.5 - h, 1.5], "size": [0.05, 0.46]},
        {"type": "box", "center": [1.5 + h, 1.5], "size": [0.05, 0.46]},
    ]
    e = _error(_room(obstacles=walls, nodes=[[1.5, 1.5], [5.0, 1.0], [1.0, 5.0], [5.0, 5.0]]))
    assert e.field == "nodes[0]" and "no free space around it" in e.message


def test_validate_for_checks_with_the_environments_radius() -> None:
    w = world_from_dict(_door_world(0.6))
    w.validate_for(2, RADIUS)
    with pytest.raises(WorldError) as info:
        w.validate_for(2, 0.35)  # a 0.7 m robot does not fit through the 0.6 m door
    assert "cannot be reached" in info.value.message and "0.35 m" in info.value.message
    w.validate_for(2, 0.35, check_reachable=False)  # the generators' opt-out


def test_robot_radius_none_skips_the_robot_checks() -> None:
    w = world_from_dict(_room(obstacles=[WALL]), robot_radius=None)
    assert isinstance(w, World)


def test_procgen_worlds_pass_the_load_checks() -> None:
    for seed in (0, 1):
        w = generate(seed)
        world_from_dict(w.to_dict(), source=w.name)
        w.check_reachable(RADIUS)


# -- grids: the windowed rasteriser equals thresholding the world's clearance ----------------------


def test_occupancy_grid_equals_thresholded_clearance() -> None:
    rng = np.random.default_rng(1)
    for trial in range(12):
        width, height = rng.uniform(2.0, 7.0, 2).round(3)
        obstacles = []
        for _ in range(int(rng.integers(0, 8))):
            cx, cy = rng.uniform(0, width), rng.uniform(0, height)
            if rng.random() < 0.5:
                size = rng.uniform(0.05, 2.0, 2).tolist()
                angle = float(rng.uniform(0, 180))
                obstacles.append({"type": "box", "center": [cx, cy], "size": size, "angle": angle})
            else:
                r = float(rng.uniform(0.05, 0.8))
                obstacles.append({"type": "circle", "center": [cx, cy], "radius": r})
        d = {"arena": {"width": float(width), "height": float(height)}, "obstacles": obstacles}
        w = world_from_dict(d | {"nodes": [[0.1, 0.1], [0.2, 0.2]]}, robot_radius=None)
        for res, inflate in ((0.05, 0.0), (0.07, 0.176), (0.1, 0.3)):
            grid, origin, r = occupancy_grid(w, res, inflate)
            ny, nx = grid.shape
            xs, ys = (np.arange(nx) + 0.5) * r, (np.arange(ny) + 0.5) * r
            X, Y = np.meshgrid(xs, ys)
            clear = w.clearance(np.stack([X.ravel(), Y.ravel()], 1)).reshape(ny, nx)
            expect = (clear < inflate) | (clear <= 0) | (X > w.width) | (Y > w.height)
            np.testing.assert_array_equal(grid, expect, err_msg=f"trial {trial} res {res}")


# -- messages --------------------------------------------------------------------------------------


def test_numpy_numbers_print_plainly() -> None:
    assert plain(np.float64(1.0)) == "1.0" and plain(np.int64(3)) == "3"
    assert plain([np.float64(0.5), np.float32(2.0)]) == "[0.5, 2.0]"
    assert plain({"a": np.float64(1.5)}) == "{'a': 1.5}" and plain("x") == "'x'"
    e = _error(_room(arena={"width": np.float64(-1.0), "height": 6.0}))
    assert e.message == "must be positive, got -1.0"
    e = _error(_room(nodes=[[np.float64(1.0), np.float64(1.0)], [1.1, 1.0], [5.0, 5.0]]))
    assert "np.float64" not in e.message and "(1, 1) and (1.1, 1)" in e.message
    e = _error(_room(nodes=[[np.float64(1.0), "x"], [5.0, 5.0]]))
    assert "np." not in e.message and e.field == "nodes[0][1]"
