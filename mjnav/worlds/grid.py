"""Occupancy grids of a world, reachability and A* shortest paths.

Used to check that worlds are solvable (every node reachable by a robot of a given radius), to sample
start/goal nodes on free space (procedural and imported worlds), and to compute the A* path length that
the evaluation compares the driven distance with (path-length ratio, SPL).

Conventions: a grid is a boolean array ``grid[row, col]`` with ``True`` = occupied; row ``0`` is the
bottom of the world (smallest ``y``) and column ``0`` its left (smallest ``x``). A cell is addressed as
``(row, col)``. ``origin`` is the world position of the grid's lower-left corner and ``resolution`` the
side of a cell in metres, so cell ``(r, c)`` has its centre at
``(origin[0] + (c + 0.5) * resolution, origin[1] + (r + 0.5) * resolution)``.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from mjnav.worlds.geometry import box_clearance, box_extent, circle_clearance

SQRT2 = math.sqrt(2.0)

Cell = tuple[int, int]


class Arena(Protocol):
    """What the grids need of a world (``mjnav.worlds.schema.World`` is one).

    A protocol rather than ``World`` itself because the schema validates worlds with these grids:
    importing it here would make the two modules import each other.
    """

    @property
    def width(self) -> float: ...

    @property
    def height(self) -> float: ...

    def box_array(self) -> np.ndarray: ...

    def circle_array(self) -> np.ndarray: ...

    def clearance(self, points: np.ndarray) -> np.ndarray: ...


def occupancy_grid(
    world: Arena, resolution: float = 0.05, inflate: float = 0.0
) -> tuple[np.ndarray, tuple[float, float], float]:
    """Rasterise a world's obstacles into an occupancy grid covering its arena.

    A cell is occupied when its centre lies inside an obstacle, closer than ``inflate`` metres to an
    obstacle surface, or outside the arena. Inflating by a robot's radius turns the robot into a point:
    a point path through free cell centres is a collision-free path of the robot's centre (up to half a
    cell; inflate by ``radius + resolution / 2`` for a guarantee, clearance being 1-Lipschitz).

    Args:
      world: the world to rasterise.
      resolution: cell side in metres.
      inflate: obstacle inflation in metres (e.g. the robot radius).

    Returns:
      ``(grid, origin, resolution)``: ``grid`` is ``bool[ny, nx]`` (True = occupied), ``origin`` the
      lower-left corner ``(0.0, 0.0)`` of the arena.
    """
    if resolution <= 0:
        raise ValueError(f"resolution must be positive, got {resolution}")
    nx = max(1, math.ceil(world.width / resolution - 1e-9))
    ny = max(1, math.ceil(world.height / resolution - 1e-9))
    xs = (np.arange(nx) + 0.5) * resolution
    ys = (np.arange(ny) + 0.5) * resolution
    grid = np.zeros((ny, nx), bool)
    reach = max(float(inflate), 0.0)

    def window(x0: float, y0: float, x1: float, y1: float) -> tuple[slice, slice, np.ndarray]:
        # Cells whose centres lie within ``reach`` of the bounds (plus a cell of slack): outside it
        # a primitive's clearance exceeds ``reach``, so it cannot occupy them.
        c0 = max(0, math.floor((x0 - reach) / resolution) - 1)
        c1 = min(nx, math.ceil((x1 + reach) / resolution) + 1)
        r0 = max(0, math.floor((y0 - reach) / resolution) - 1)
        r1 = min(ny, math.ceil((y1 + reach) / resolution) + 1)
        X, Y = np.meshgrid(xs[c0:c1], ys[r0:r1])
        return slice(r0, r1), slice(c0, c1), np.stack([X.ravel(), Y.ravel()], axis=1)

    # One primitive at a time over its own window: the same cells as thresholding the world's
    # clearance (a minimum over primitives) everywhere, at a fraction of the cost on large arenas.
    prims = [(box_extent(*b), box_clearance, tuple(b)) for b in world.box_array()]
    prims += [
        ((cx - r, cy - r, cx + r, cy + r), circle_clearance, (cx, cy, r))
        for cx, cy, r in world.circle_array()
    ]
    for bounds, sdf, params in prims:
        rows, cols, pts = window(*bounds)
        if pts.size == 0:
            continue
        clear = sdf(pts, *params).reshape(rows.stop - rows.start, cols.stop - cols.start)
        # ``clear <= 0`` keeps cells whose centre is inside an obstacle occupied even when inflate == 0.
        grid[rows, cols] |= (clear < inflate) | (clear <= 0.0)
    # When the arena is not a whole number of cells the last row/column pokes out of it.
    grid |= (xs > world.width)[None, :] | (ys > world.height)[:, None]
    return grid, (0.0, 0.0), float(resolution)


def world_to_cell(
    points: np.ndarray | Sequence[float], origin: tuple[float, float], resolution: float
) -> np.ndarray:
    """Cells ``(row, col)`` containing world points ``(x, y)``; shape ``[..., 2]`` of int64."""
    p = np.asarray(points, np.float64)
    col = np.floor((p[..., 0] - origin[0]) / resolution).astype(np.int64)
    row = np.floor((p[..., 1] - origin[1]) / resolution).astype(np.int64)
    return np.stack([row, col], axis=-1)


def cell_to_world(
    cells: np.ndarray | Sequence[int], origin: tuple[float, float], resolution: float
) -> np.ndarray:
    """World positions ``(x, y)`` of the centres of cells ``(row, col)``; shape ``[..., 2]``."""
    c = np.asarray(cells, np.float64)
    x = origin[0] + (c[..., 1] + 0.5) * resolution
    y = origin[1] + (c[..., 0] + 0.5) * resolution
    return np.stack([x, y], axis=-1)


def in_bounds(grid: np.ndarray, cell: Sequence[int]) -> bool:
    """Whether ``cell`` indexes ``grid``."""
    return 0 <= int(cell[0]) < grid.shape[0] and 0 <= int(cell[1]) < grid.shape[1]


def components(grid: np.ndarray) -> np.ndarray:
    """Label the 4-connected components of the free cells of ``grid``.

    Each row is cut into maximal runs of free cells, runs that touch in vertically neighbouring rows
    are merged by union-find, and every cell gets its run's root. The cost is one vectorised pass
    over the cells plus a Python loop over the pairs of touching runs (a few thousand even on a
    600 x 600 grid), independent of how winding the free space is.

    Returns:
      ``int64`` array shaped like ``grid``: ``-1`` for occupied cells, otherwise a component id in
      ``0 .. k - 1``, numbered in order of first appearance (row by row from row 0).
    """
    free = ~np.asarray(grid, bool)
    ny, nx = free.shape
    if not free.any():
        return np.full((ny, nx), -1, np.int64)
    # A run starts at every free cell whose left neighbour is blocked or off the row.
    starts = free.copy()
    starts[:, 1:] &= ~free[:, :-1]
    flat, starts = free.ravel(), starts.ravel()
    run_id = np.cumsum(starts, dtype=np.int64) - 1
    n_runs = int(run_id[-1]) + 1
    # Free cells with a free cell above. Along a stretch of such columns the (run below, run above)
    # pair only changes where a run starts or the stretch begins, so only those cells are kept.
    touch = flat[:-nx] & flat[nx:]
    new_pair = starts[:-nx] | starts[nx:]
    new_pair[1:] |= ~touch[:-1]
    sel = np.flatnonzero(touch & new_pair)
    pairs = np.unique(run_id[sel] * n_runs + run_id[sel + nx])
    parent = list(range(n_runs))

    def find(v: int) -> int:
        while parent[v] != v:
            parent[v] = parent[parent[v]]  # path halving keeps the trees flat
            v = parent[v]
        return v

    for a, b in zip((pairs // n_runs).tolist(), (pairs % n_runs).tolist(), strict=True):
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    # Pointer jumping to the roots; a root is the smallest run of its component, so numbering the
    # distinct roots in order numbers the components by first appearance.
    roots = np.asarray(parent, np.int64)
    while True:
        nxt = roots[roots]
        if np.array_equal(nxt, roots):
            break
        roots = nxt
    _, compact = np.unique(roots, return_inverse=True)
    labels = compact.astype(np.int64)[run_id]
    labels[~flat] = -1
    return labels.reshape(ny, nx)


def reachable(grid: np.ndarray, start_cell: Sequence[int]) -> np.ndarray:
    """Cells reachable from ``start_cell`` by 8-connected moves without corner cutting.

    Without corner cutting a diagonal step is only allowed when both orthogonal cells beside it are
    free, so it can always be replaced by two orthogonal steps: the reachable set equals the
    4-connected component of the start (see :func:`components`).

    Returns:
      ``bool`` mask shaped like ``grid``; all False when the start is occupied or off the grid.
    """
    grid = np.asarray(grid, bool)
    if not in_bounds(grid, start_cell) or grid[int(start_cell[0]), int(start_cell[1])]:
        return np.zeros(grid.shape, bool)
    labels = components(grid)
    return labels == labels[int(start_cell[0]), int(start_cell[1])]


def nearest_free_cell(
    grid: np.ndarray, cell: Sequence[int], max_cells: int = 2
) -> tuple[int, int] | None:
    """The free cell nearest to ``cell`` (itself when free) within ``max_cells`` rows and columns.

    A node that keeps a robot radius from every obstacle can still have its cell blocked on a grid
    inflated by that radius (the cell centre is up to half a diagonal closer to the wall); its
    neighbouring free cell is where the robot's grid paths start. Ties go to the lowest row, then
    column. None when every cell of the window is occupied or off the grid.
    """
    grid = np.asarray(grid, bool)
    ny, nx = grid.shape
    r0, c0 = int(cell[0]), int(cell[1])
    best, best_d = None, math.inf
    for dr in range(-max_cells, max_cells + 1):
        for dc in range(-max_cells, max_cells + 1):
            r, c = r0 + dr, c0 + dc
            if 0 <= r < ny and 0 <= c < nx and not grid[r, c] and dr * dr + dc * dc < best_d:
                best, best_d = (r, c), dr * dr + dc * dc
    return best


def astar(
    grid: np.ndarray, start_cell: Sequence[int], goal_cell: Sequence[int]
) -> list[Cell] | None:
    """Shortest 8-connected path between two free cells (A*, octile heuristic, no corner cutting).

    Orthogonal steps cost 1 and diagonal steps sqrt(2) (in cells); a diagonal step needs both
    orthogonal cells beside it free, so a path never squeezes between two obstacles touching at a
    corner. The octile distance is consistent for these costs, so the first expansion of the goal is
    optimal.

    Returns:
      The cells ``(row, col)`` from start to goal (both included), or None when the goal cannot be
      reached or either end is occupied or off the grid.
    """
    grid = np.asarray(grid, bool)
    if not (in_bounds(grid, start_cell) and in_bounds(grid, goal_cell)):
        return None
    sr, sc = int(start_cell[0]), int(start_cell[1])
    gr, gc = int(goal_cell[0]), int(goal_cell[1])
    if grid[sr, sc] or grid[gr, gc]:
        return None
    if (sr, sc) == (gr, gc):
        return [(sr, sc)]
    ny, nx = grid.shape
    # Pad with a blocked border so neighbour lookups need no bounds checks; work on flat indices and
    # Python lists, which are much faster than numpy scalars inside the loop.
    W = nx + 2
    free = np.pad(~grid, 1, constant_values=False).ravel().tolist()
    n = len(free)
    start, goal = (sr + 1) * W + sc + 1, (gr + 1) * W + gc + 1
    gr1, gc1 = gr + 1, gc + 1
    orth = (-W, W, -1, 1)
    # (step, side cell a, side cell b): both side cells must be free for the diagonal move.
    diag = ((-W - 1, -W, -1), (-W + 1, -W, 1), (W - 1, W, -1), (W + 1, W, 1))
    g = [math.inf] * n
    parent = [-1] * n
    closed = bytearray(n)
    k = SQRT2 - 2.0

    def h(v: int) -> float:
        dr, dc = abs(v // W - gr1), abs(v % W - gc1)
        return dr + dc + k * (dr if dr < dc else dc)

    g[start] = 0.0
    # Ties in f are broken towards larger g (deeper nodes), which expands far fewer cells on open grids.
    heap: list[tuple[float, float, int]] = [(h(start), 0.0, start)]
    push, pop = heapq.heappush, heapq.heappop
    while heap:
        _, neg_g, u = pop(heap)
        if closed[u]:
            continue
        if u == goal:
            path = []
            while u != -1:
                path.append((u // W - 1, u % W - 1))
                u = parent[u]
            return path[::-1]
        closed[u] = 1
        gu = -neg_g
        for d in orth:
            v = u + d
            if free[v] and not closed[v]:
                nv = gu + 1.0
                if nv < g[v]:
                    g[v] = nv
                    parent[v] = u
                    push(heap, (nv + h(v), -nv, v))
        for d, a, b in diag:
            v = u + d
            if free[v] and free[u + a] and free[u + b] and not closed[v]:
                nv = gu + SQRT2
                if nv < g[v]:
                    g[v] = nv
                    parent[v] = u
                    push(heap, (nv + h(v), -nv, v))
    return None


def grid_moves(reach: int = 1) -> list[tuple[int, int, float, tuple[Cell, ...]]]:
    """The moves between cell centres up to ``reach`` cells in each axis: ``(dr, dc, length,
    cells)``, ``cells`` the other cells the segment touches (all must be free to take the move).

    ``reach=1`` is the 8-connected neighbourhood (a diagonal needs both cells beside it free: no
    corner cutting); ``reach=2`` adds the knight moves (16 directions, at most 2.7 % longer than
    the straight line), ``reach=3`` 32 directions (at most 1.3 %). Only moves whose ``(dr, dc)``
    have no common divisor: the others are repeats of a shorter one.
    """
    moves = []
    for dr in range(-reach, reach + 1):
        for dc in range(-reach, reach + 1):
            if (dr or dc) and math.gcd(dr, dc) == 1:
                moves.append((dr, dc, math.hypot(dr, dc), _touched(dr, dc)))
    return moves


def _touched(dr: int, dc: int) -> tuple[Cell, ...]:
    """Cells (relative) whose closed squares the segment between the centres of cell (0, 0) and
    cell (dr, dc) touches, the two ends excluded: a piece's cell, and all four around a corner the
    segment passes exactly through."""
    ts = sorted(
        {0.0, 1.0}
        | {(k - 0.5) / dc for k in range(min(0, dc) + 1, max(0, dc) + 1) if dc}
        | {(k - 0.5) / dr for k in range(min(0, dr) + 1, max(0, dr) + 1) if dr}
    )
    cells: set[Cell] = set()
    for t0, t1 in zip(ts[:-1], ts[1:], strict=True):
        t = (t0 + t1) / 2
        cells.add((math.floor(0.5 + t * dr), math.floor(0.5 + t * dc)))
    for t in ts[1:-1]:
        y, x = 0.5 + t * dr, 0.5 + t * dc
        if abs(y - round(y)) < 1e-9 and abs(x - round(x)) < 1e-9:
            ry, rx = round(y), round(x)
            cells |= {(ry - 1, rx - 1), (ry - 1, rx), (ry, rx - 1), (ry, rx)}
    return tuple(sorted(cells - {(0, 0), (dr, dc)}))


def distance_field(grid: np.ndarray, goal_cell: Sequence[int], reach: int = 1) -> np.ndarray:
    """Shortest path cost (in cells) from every cell to ``goal_cell`` (Dijkstra).

    With ``reach=1`` the moves and costs of :func:`astar` (which they are symmetric under), so
    ``distance_field(grid, g)[s] * resolution`` equals the A* path length from ``s`` to ``g``. A
    larger ``reach`` uses :func:`grid_moves` of it: longer moves in more directions, so the cost is
    closer to the Euclidean length and the route goes round an obstacle on the side that really is
    shorter. Worth it when many starts share a goal (the fixed nodes of a world): one field
    answers all of them.

    Returns:
      ``float64`` array shaped like ``grid``; ``inf`` for occupied or unreachable cells (all ``inf``
      when the goal is occupied or off the grid).
    """
    grid = np.asarray(grid, bool)
    ny, nx = grid.shape
    out = np.full((ny, nx), np.inf)
    if not in_bounds(grid, goal_cell) or grid[int(goal_cell[0]), int(goal_cell[1])]:
        return out
    k = int(reach)
    W = nx + 2 * k
    # Padded by the reach, blocked, so no move leaves the grid or wraps round a row.
    free = np.pad(~grid, k, constant_values=False).ravel().tolist()
    dist = [math.inf] * len(free)
    goal = (int(goal_cell[0]) + k) * W + int(goal_cell[1]) + k
    dist[goal] = 0.0
    steps = [
        (dr * W + dc, cost, tuple(r * W + c for r, c in cells))
        for dr, dc, cost, cells in grid_moves(k)
    ]
    heap: list[tuple[float, int]] = [(0.0, goal)]
    push, pop = heapq.heappush, heapq.heappop
    while heap:
        du, u = pop(heap)
        if du > dist[u]:
            continue
        for d, cost, cells in steps:
            v = u + d
            if free[v] and du + cost < dist[v] and all(free[u + o] for o in cells):
                dist[v] = du + cost
                push(heap, (du + cost, v))
    full = np.asarray(dist).reshape(ny + 2 * k, W)
    out[:] = full[k:-k, k:-k]
    return out


def path_length(world_points: np.ndarray | Sequence[Sequence[float]]) -> float:
    """Length in metres of the polyline through ``world_points`` (``[n, 2]``); 0 for fewer than 2."""
    p = np.asarray(world_points, np.float64).reshape(-1, 2)
    if len(p) < 2:
        return 0.0
    return float(np.hypot(*np.diff(p, axis=0).T).sum())


def plan_path(
    grid: np.ndarray,
    origin: tuple[float, float],
    resolution: float,
    start_xy: Sequence[float],
    goal_xy: Sequence[float],
) -> np.ndarray | None:
    """A* between two world points on ``grid``; returns world points ``[n, 2]`` or None.

    The polyline starts at ``start_xy``, passes through the centres of the inner path cells and ends
    at ``goal_xy``, so its :func:`path_length` is the grid shortest-path length in metres.
    """
    sc = world_to_cell(start_xy, origin, resolution)
    gc = world_to_cell(goal_xy, origin, resolution)
    cells = astar(grid, sc, gc)
    if cells is None:
        return None
    pts = cell_to_world(np.asarray(cells), origin, resolution)
    pts[0] = np.asarray(start_xy, np.float64)
    if len(pts) > 1:
        pts[-1] = np.asarray(goal_xy, np.float64)
    else:
        pts = np.stack([pts[0], np.asarray(goal_xy, np.float64)])
    return pts


def inflate_grid(grid: np.ndarray, radius_cells: float) -> np.ndarray:
    """Grow occupied cells by a disk of ``radius_cells`` (cells whose centres are that close)."""
    grid = np.asarray(grid, bool)
    k = int(math.floor(radius_cells))
    if k <= 0:
        return grid.copy()
    ny, nx = grid.shape
    padded = np.pad(grid, k, constant_values=False)
    out = grid.copy()
    for dr in range(-k, k + 1):
        for dc in range(-k, k + 1):
            if (dr or dc) and dr * dr + dc * dc <= radius_cells * radius_cells:
                out |= padded[k + dr : k + dr + ny, k + dc : k + dc + nx]
    return out


def sample_nodes(
    world: Arena,
    count: int,
    *,
    rng: np.random.Generator,
    min_clearance: float,
    min_spacing: float,
    blocked: np.ndarray,
    origin: tuple[float, float] = (0.0, 0.0),
    resolution: float = 0.05,
    candidates: int = 3000,
) -> list[tuple[float, float]]:
    """Sample up to ``count`` mutually reachable nodes on free space.

    Candidates are drawn uniformly over the arena and kept when their exact clearance is at least
    ``min_clearance`` and their cell is free in ``blocked`` (an occupancy grid inflated by the robot
    radius, True = occupied). They are grouped by reachable component and only the component holding
    the most candidates (about the largest free area) is used, so every returned node reaches every
    other. Nodes are then taken greedily in draw order, at least ``min_spacing`` apart.

    Returns:
      Node positions (possibly fewer than ``count`` when the free space is too small); deterministic
      for a given ``rng`` state.
    """
    pts = np.stack(
        [rng.uniform(0.0, world.width, candidates), rng.uniform(0.0, world.height, candidates)], 1
    )
    pts = pts[world.clearance(pts) >= min_clearance]
    cells = world_to_cell(pts, origin, resolution)
    inside = (
        (cells[:, 0] >= 0)
        & (cells[:, 0] < blocked.shape[0])
        & (cells[:, 1] >= 0)
        & (cells[:, 1] < blocked.shape[1])
    )
    pts, cells = pts[inside], cells[inside]
    ok = ~blocked[cells[:, 0], cells[:, 1]]
    pts, cells = pts[ok], cells[ok]
    if len(pts) == 0:
        return []
    component = components(blocked)[cells[:, 0], cells[:, 1]]
    labels, first, counts = np.unique(component, return_index=True, return_counts=True)
    # The component with the most candidates; a tie goes to the one drawn first.
    best = labels[np.lexsort((first, -counts))[0]]
    chosen: list[tuple[float, float]] = []
    for p in pts[component == best]:
        if len(chosen) == count:
            break
        if all(math.hypot(p[0] - q[0], p[1] - q[1]) >= min_spacing for q in chosen):
            chosen.append((float(p[0]), float(p[1])))
    return chosen


# --------------------------------------------------------------------------------------------------
# Any-angle shortest paths: the reference the evaluation measures driven paths against


def reference_inflation(radius: float, resolution: float) -> float:
    """The inflation of the grid that reference paths are measured on: ``radius - resolution / sqrt 2``.

    Clearance is 1-Lipschitz and a cell's points lie within half a diagonal of its centre, so a cell
    whose centre is closer than this to an obstacle holds no point a robot centre of ``radius`` can
    reach. Only such cells are blocked: every path the robot can drive lies in the free cells, and
    the shortest path through them is never longer than the robot's (a lower bound; inflating by the
    full radius would block cells the robot may cross and make the reference too long).
    """
    return max(float(radius) - float(resolution) / SQRT2, 0.0)


_PADDED: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _padded(grid: np.ndarray) -> np.ndarray:
    """``grid`` with a blocked border of one cell, cached per grid object (line of sight asks
    thousands of times per path set; the grid itself is held so its id is not reused)."""
    hit = _PADDED.get(id(grid))
    if hit is None or hit[0] is not grid:
        if len(_PADDED) > 64:
            _PADDED.clear()
        hit = (grid, np.pad(np.asarray(grid, bool), 1, constant_values=True))
        _PADDED[id(grid)] = hit
    return hit[1]


def line_of_sight(
    grid: np.ndarray,
    origin: tuple[float, float],
    resolution: float,
    p: Sequence[float],
    q: Sequence[float],
) -> bool:
    """Whether the segment ``p -> q`` (world points) crosses only free cells of ``grid``.

    Exact: the segment is cut where it crosses grid lines and the cell of each piece's midpoint is
    tested, so a segment that clips a blocked cell's corner is blocked, one that runs along the edge
    of a free cell or through a corner between two diagonal blocked cells is not (a zero-width
    touch). Off the grid counts as blocked.
    """
    ny, nx = grid.shape
    ax, ay = (p[0] - origin[0]) / resolution, (p[1] - origin[1]) / resolution
    bx, by = (q[0] - origin[0]) / resolution, (q[1] - origin[1]) / resolution
    if not (0 <= ax <= nx and 0 <= bx <= nx and 0 <= ay <= ny and 0 <= by <= ny):
        return False
    dx, dy = bx - ax, by - ay
    ts = [np.array([0.0, 1.0])]
    for a0, b0, d in ((ax, bx, dx), (ay, by, dy)):
        if abs(d) > 1e-12:
            lo, hi = (a0, b0) if a0 < b0 else (b0, a0)
            ts.append((np.arange(math.ceil(lo), math.floor(hi) + 1, dtype=np.float64) - a0) / d)
    t = np.sort(np.concatenate(ts))
    tm = (t[:-1] + t[1:])[np.diff(t) > 1e-12] / 2
    if len(tm) == 0:
        tm = np.zeros(1)
    mx, my = ax + tm * dx, ay + tm * dy
    padded = _padded(grid)
    # A piece on a grid line (running along a cell edge) has a cell on each side: blocked only if
    # both are. Elsewhere both floors agree and this is the piece's one cell. The +1 is the border.
    eps = 1e-9
    r0, r1 = (np.floor(my - eps) + 1).astype(np.intp), (np.floor(my + eps) + 1).astype(np.intp)
    c0, c1 = (np.floor(mx - eps) + 1).astype(np.intp), (np.floor(mx + eps) + 1).astype(np.intp)
    blocked = padded[r0, c0] & padded[r0, c1] & padded[r1, c0] & padded[r1, c1]
    return not bool(blocked.any())


def field_path(field: np.ndarray, start_cell: Sequence[int], reach: int = 1) -> list[Cell] | None:
    """The cells of a shortest path from ``start_cell`` down a :func:`distance_field` of ``reach``.

    Each step takes the move of :func:`grid_moves` that minimises its length plus the remaining
    distance, among those whose touched cells are finite (free, as the field was built), so the
    path has the field's length. None when the start's distance is infinite.
    """
    ny, nx = field.shape
    r, c = int(start_cell[0]), int(start_cell[1])
    if not (0 <= r < ny and 0 <= c < nx) or not math.isfinite(field[r, c]):
        return None
    moves = grid_moves(reach)

    def ok(rr: int, cc: int) -> bool:
        return 0 <= rr < ny and 0 <= cc < nx and math.isfinite(field[rr, cc])

    path = [(r, c)]
    while field[r, c] > 0:
        best, best_v = None, field[r, c]
        for dr, dc, cost, cells in moves:
            rr, cc = r + dr, c + dc
            if not ok(rr, cc) or not all(ok(r + a, c + b) for a, b in cells):
                continue
            v = field[rr, cc] + cost
            if v < best_v + 1e-9 and (best is None or v < best_v):
                best, best_v = (rr, cc), v
        if best is None:  # float ties only; the field always has a descending neighbour
            return None
        r, c = best
        path.append(best)
    return path


def string_pull(
    grid: np.ndarray, origin: tuple[float, float], resolution: float, points: np.ndarray
) -> np.ndarray:
    """Shorten a polyline by line of sight: from each kept point, jump to the last point it sees.

    The kept points are a subset of ``points`` (first and last always kept), consecutive kept points
    see each other (or were neighbours already), so the result is no longer than the input and is
    free wherever the input was.
    """
    pts = np.asarray(points, np.float64).reshape(-1, 2)
    if len(pts) <= 2:
        return pts
    keep = [0]
    i = 0
    while i < len(pts) - 1:
        j = i + 1
        # Advance while the next point is visible from the anchor; at least one step is always taken.
        while j + 1 < len(pts) and line_of_sight(grid, origin, resolution, pts[i], pts[j + 1]):
            j += 1
        keep.append(j)
        i = j
    return pts[keep]


def tighten_corners(
    grid: np.ndarray,
    origin: tuple[float, float],
    resolution: float,
    points: np.ndarray,
    reach: int = 1,
) -> np.ndarray:
    """Move the inner corners of a string-pulled path onto nearby cell corners where that is shorter.

    String pulling leaves bends at the centres of cells beside an obstacle, up to half a cell
    diagonal outside it; the shortest path through the free cells bends at the corners of blocked
    cells instead. Each inner point may move to a grid point within ``reach + 1/2`` cells of it (or
    stay); the best choice of all of them together, with line of sight between consecutive points,
    is a shortest path through a small layered graph (one layer per inner point), so the result is
    never longer than the input and stays free.
    """
    pts = np.asarray(points, np.float64).reshape(-1, 2)
    if len(pts) <= 2:
        return pts
    h = resolution / 2
    steps = [(2 * i + 1) * h for i in range(-reach - 1, reach + 1)]
    offsets = np.array([[0.0, 0.0]] + [[dx, dy] for dx in steps for dy in steps])
    layers = [pts[:1]] + [p + offsets for p in pts[1:-1]] + [pts[-1:]]
    cost = [np.zeros(1)]
    back: list[np.ndarray] = []
    for prev, cur in zip(layers[:-1], layers[1:], strict=True):
        c = np.full(len(cur), np.inf)
        arg = np.zeros(len(cur), np.int64)
        for j, q in enumerate(cur):
            for i in np.argsort(cost[-1] + np.hypot(*(prev - q).T)):
                step = cost[-1][i] + math.hypot(*(prev[i] - q))
                if not math.isfinite(step) or step >= c[j]:
                    break
                # The candidates are tried from the cheapest; the first one in sight is the best.
                if line_of_sight(grid, origin, resolution, prev[i], q):
                    c[j], arg[j] = step, i
                    break
        cost.append(c)
        back.append(arg)
    if not math.isfinite(cost[-1][0]):
        return pts
    out, j = [pts[-1]], 0
    for layer, arg in zip(reversed(layers[:-1]), reversed(back), strict=True):
        j = int(arg[j])
        out.append(layer[j])
    return np.asarray(out[::-1])


def any_angle_path(
    grid: np.ndarray,
    origin: tuple[float, float],
    resolution: float,
    start_xy: Sequence[float],
    goal_xy: Sequence[float],
    field: np.ndarray | None = None,
    start_cell: Sequence[int] | None = None,
    reach: int = 1,
) -> np.ndarray | None:
    """A shortest any-angle path between two world points: A* on the grid, then string pulling.

    When the start sees the goal, that segment is the path. Otherwise the 8-connected grid path
    (down ``field``, the goal's :func:`distance_field`, when given, else :func:`astar`) gives the
    route around obstacles; its points are the start, the centres of its inner cells and the goal,
    and :func:`string_pull` replaces every run of them that a straight line joins by that line;
    :func:`tighten_corners` then moves its bends onto the blocked cells' corners. On open floor the
    result is the straight segment; around an obstacle it bends at the obstacle's corners on the
    grid. ``start_cell`` overrides the start's own cell (a start whose cell is blocked plans from a
    free one nearby); ``reach`` is the one ``field`` was built with.

    Returns:
      World points ``[n, 2]`` from ``start_xy`` to ``goal_xy``, or None when the goal is unreachable.
    """
    s = np.asarray(start_xy, np.float64)
    g = np.asarray(goal_xy, np.float64)
    if line_of_sight(grid, origin, resolution, s, g):
        return np.stack([s, g])  # nothing in between: the straight line is the shortest path
    sc = world_to_cell(s, origin, resolution) if start_cell is None else start_cell
    if field is not None:
        cells = field_path(field, sc, reach)
    else:
        cells = astar(grid, sc, world_to_cell(g, origin, resolution))
    if cells is None:
        return None
    inner = cell_to_world(np.asarray(cells, np.float64).reshape(-1, 2), origin, resolution)[1:-1]
    pts = string_pull(grid, origin, resolution, np.concatenate([s[None], inner, g[None]]))
    return string_pull(grid, origin, resolution, tighten_corners(grid, origin, resolution, pts))
