"""Occupancy grids, reachability and A* on small grids with known answers."""

from __future__ import annotations

import collections
import math

import numpy as np
import pytest

from mjnav.worlds.grid import (
    astar,
    cell_to_world,
    components,
    distance_field,
    inflate_grid,
    nearest_free_cell,
    occupancy_grid,
    path_length,
    plan_path,
    reachable,
    world_to_cell,
)
from mjnav.worlds.schema import world_from_dict


def _grid(rows: list[str]) -> np.ndarray:
    """Grid from text, top line = highest row ('#' occupied)."""
    return np.array([[ch == "#" for ch in line] for line in rows[::-1]], bool)


def _cost(path: list[tuple[int, int]]) -> float:
    return sum(
        math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(path[:-1], path[1:], strict=True)
    )


def _check_moves(grid: np.ndarray, path: list[tuple[int, int]]) -> None:
    for (r, c), (r2, c2) in zip(path[:-1], path[1:], strict=True):
        dr, dc = r2 - r, c2 - c
        assert max(abs(dr), abs(dc)) == 1 and not grid[r2, c2]
        if dr and dc:  # no corner cutting
            assert not grid[r + dr, c] and not grid[r, c + dc]


def test_astar_open_grid_diagonal() -> None:
    g = np.zeros((5, 5), bool)
    path = astar(g, (0, 0), (4, 4))
    assert path is not None and path[0] == (0, 0) and path[-1] == (4, 4)
    assert _cost(path) == pytest.approx(4 * math.sqrt(2))
    path = astar(g, (0, 0), (1, 4))
    assert _cost(path) == pytest.approx(3 + math.sqrt(2))


def test_astar_start_equals_goal() -> None:
    assert astar(np.zeros((3, 3), bool), (1, 1), (1, 1)) == [(1, 1)]


def test_astar_blocked_returns_none() -> None:
    g = _grid(["..#..", "..#..", "..#.."])
    assert astar(g, (0, 0), (0, 4)) is None
    assert astar(g, (0, 0), (0, 2)) is None  # goal occupied
    assert astar(g, (0, 2), (0, 0)) is None  # start occupied
    assert astar(g, (0, 0), (5, 5)) is None  # off the grid


def test_astar_no_corner_cutting() -> None:
    # Two obstacles touching at a corner: the diagonal squeeze between them is forbidden.
    g = _grid([".#", "#."])
    assert astar(g, (0, 1), (1, 0)) is None
    g = _grid(["...", ".#.", "..."])
    path = astar(g, (0, 0), (2, 2))
    # Every diagonal around the blocked centre would cut its corner: four straight steps.
    assert _cost(path) == pytest.approx(4.0)
    _check_moves(g, path)


def test_astar_detour_known_length() -> None:
    g = _grid(
        [
            ".....",
            ".###.",
            "...#.",
            "...#.",
        ]
    )
    path = astar(g, (0, 0), (0, 4))
    assert path is not None
    _check_moves(g, path)
    # Up column 0, along row 3, down column 4: each diagonal shortcut would cut a '#' corner.
    assert _cost(path) == pytest.approx(10.0)


def _bfs(grid: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    ny, nx = grid.shape
    seen = np.zeros_like(grid)
    if grid[start]:
        return seen
    seen[start] = True
    queue = collections.deque([start])
    while queue:
        r, c = queue.popleft()
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if (dr or dc) and 0 <= rr < ny and 0 <= cc < nx and not grid[rr, cc]:
                    if dr and dc and (grid[r + dr, c] or grid[r, c + dc]):
                        continue
                    if not seen[rr, cc]:
                        seen[rr, cc] = True
                        queue.append((rr, cc))
    return seen


def _dijkstra(grid: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> float | None:
    import heapq

    ny, nx = grid.shape
    dist = {start: 0.0}
    heap = [(0.0, start)]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if (r, c) == goal:
            return d
        if d > dist[(r, c)]:
            continue
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if (dr or dc) and 0 <= rr < ny and 0 <= cc < nx and not grid[rr, cc]:
                    if dr and dc and (grid[r + dr, c] or grid[r, c + dc]):
                        continue
                    nd = d + (math.sqrt(2) if dr and dc else 1.0)
                    if nd < dist.get((rr, cc), math.inf):
                        dist[(rr, cc)] = nd
                        heapq.heappush(heap, (nd, (rr, cc)))
    return None


def test_reachable_and_astar_match_brute_force() -> None:
    rng = np.random.default_rng(0)
    for _ in range(60):
        g = rng.random((int(rng.integers(1, 18)), int(rng.integers(1, 18)))) < rng.uniform(0, 0.45)
        s = (int(rng.integers(g.shape[0])), int(rng.integers(g.shape[1])))
        e = (int(rng.integers(g.shape[0])), int(rng.integers(g.shape[1])))
        np.testing.assert_array_equal(reachable(g, s), _bfs(g, s))
        path = astar(g, s, e)
        ref = None if g[s] or g[e] else _dijkstra(g, s, e)
        field = distance_field(g, e)
        assert field[s] == pytest.approx(ref if ref is not None else np.inf)
        np.testing.assert_array_equal(np.isfinite(field), reachable(g, e))
        if ref is None:
            assert path is None
        else:
            assert path is not None and path[0] == s and path[-1] == e
            _check_moves(g, path)
            assert _cost(path) == pytest.approx(ref)


def test_reachable_components() -> None:
    g = _grid(
        [
            "..#..",
            "..#..",
            "#.#.#",
            "..#..",
        ]
    )
    m = reachable(g, (0, 0))
    assert m[:, :2].sum() == 7 and not m[:, 3:].any()
    assert not reachable(g, (0, 2)).any()
    # Diagonal-only connections do not count (they would cut a corner).
    assert reachable(_grid([".#", "#."]), (0, 1)).sum() == 1


def test_components_match_brute_force() -> None:
    rng = np.random.default_rng(3)
    for _ in range(60):
        g = rng.random((int(rng.integers(1, 20)), int(rng.integers(1, 20)))) < rng.uniform(0, 0.6)
        labels = components(g)
        assert (labels[g] == -1).all()
        seen: list[int] = []
        left = ~g
        while left.any():
            cell = tuple(int(v) for v in np.argwhere(left)[0])
            mask = _bfs(g, cell)
            # One label per component, the same on all its cells and on no other cell.
            np.testing.assert_array_equal(labels == labels[cell], mask)
            seen.append(int(labels[cell]))
            left &= ~mask
        assert seen == list(range(len(seen)))  # numbered 0 .. k - 1 in row-major first appearance
    assert (components(np.ones((3, 4), bool)) == -1).all()


def test_nearest_free_cell() -> None:
    g = _grid(
        [
            "#####",
            "##.##",
            "#####",
        ]
    )
    assert nearest_free_cell(g, (1, 2)) == (1, 2)
    assert nearest_free_cell(g, (0, 0)) == (1, 2)  # sqrt(5) cells away, within two rows/cols
    assert nearest_free_cell(g, (0, 0), max_cells=1) is None
    assert nearest_free_cell(np.ones((2, 2), bool), (0, 0)) is None


def test_occupancy_grid_and_cell_conversions() -> None:
    w = world_from_dict(
        {
            "arena": {"width": 2.0, "height": 1.0},
            "obstacles": [{"type": "box", "center": [1.0, 0.5], "size": [0.2, 0.2]}],
            "nodes": [[0.3, 0.5], [1.7, 0.5]],
        },
        robot_radius=None,  # too cramped for a robot: this checks the grid only
    )
    g, origin, res = occupancy_grid(w, 0.1)
    assert g.shape == (10, 20) and origin == (0.0, 0.0) and res == 0.1
    assert g.sum() == 4  # cells whose centres lie in the 0.2 m box
    assert g[4:6, 9:11].all()
    gi, _, _ = occupancy_grid(w, 0.1, inflate=0.2)
    # Inflation grows the box by 0.2 m (rounded corners): cells x in [0.7, 1.3] at the box's rows.
    assert gi[5, 7:13].all() and not gi[5, 6] and not gi[5, 13]
    cell = world_to_cell([0.31, 0.52], origin, res)
    assert tuple(cell) == (5, 3)
    np.testing.assert_allclose(cell_to_world(cell, origin, res), [0.35, 0.55])
    cells = world_to_cell(np.array([[0.05, 0.05], [1.95, 0.95]]), origin, res)
    np.testing.assert_array_equal(cells, [[0, 0], [9, 19]])


def test_plan_path_and_length() -> None:
    w = world_from_dict(
        {
            "arena": {"width": 4.0, "height": 2.0},
            "obstacles": [{"type": "box", "center": [2.0, 0.75], "size": [0.2, 1.5]}],
            "nodes": [[0.5, 0.5], [3.5, 0.5]],
        }
    )
    g, origin, res = occupancy_grid(w, 0.05, inflate=0.176)
    pts = plan_path(g, origin, res, (0.5, 0.5), (3.5, 0.5))
    assert pts is not None
    np.testing.assert_allclose(pts[0], [0.5, 0.5])
    np.testing.assert_allclose(pts[-1], [3.5, 0.5])
    length = path_length(pts)
    # Must climb over the wall's end (y >= 1.5 + radius); the straight-line distance is 3 m.
    detour = 2 * math.hypot(1.5, 1.5 + 0.176 - 0.5)
    assert detour - 0.2 < length < detour + 0.4
    assert path_length([[0, 0], [3, 4], [3, 5]]) == pytest.approx(6.0)
    assert path_length([[1, 1]]) == 0.0


def test_inflate_grid_disk() -> None:
    g = np.zeros((9, 9), bool)
    g[4, 4] = True
    out = inflate_grid(g, 2.0)
    assert out.sum() == 13  # lattice points within distance 2
    assert out[4, 2] and out[2, 4] and not out[2, 2]


def test_line_of_sight_and_any_angle_path() -> None:
    from mjnav.worlds.grid import any_angle_path, line_of_sight

    g = np.zeros((10, 10), bool)
    g[2:8, 5] = True  # a wall, column 5, rows 2..7 (x 0.5..0.6, y 0.2..0.8)
    o, res = (0.0, 0.0), 0.1
    assert line_of_sight(g, o, res, (0.05, 0.05), (0.95, 0.15))  # below the wall
    assert not line_of_sight(g, o, res, (0.05, 0.5), (0.95, 0.5))  # through it
    # Clipping the corner of cell (2, 5) is blocked; running along its lower edge is not.
    assert not line_of_sight(g, o, res, (0.45, 0.15), (0.65, 0.25))
    assert line_of_sight(g, o, res, (0.3, 0.2), (0.9, 0.2))
    p = any_angle_path(g, o, res, (0.25, 0.5), (0.85, 0.5))
    assert p is not None and p[0].tolist() == [0.25, 0.5] and p[-1].tolist() == [0.85, 0.5]
    # Around the wall's end over its corners (0.5, 0.8) and (0.6, 0.8): the geodesic of the cells.
    best = math.hypot(0.25, 0.3) + 0.1 + math.hypot(0.25, 0.3)
    assert path_length(p) == pytest.approx(best, abs=1e-9)
    # Open floor: the straight segment.
    q = any_angle_path(np.zeros((10, 10), bool), o, res, (0.12, 0.07), (0.93, 0.71))
    assert len(q) == 2 and path_length(q) == pytest.approx(math.hypot(0.81, 0.64))
