"""Seeded procedural worlds: rooms, corridors, dead ends and clutter (the paper's outlook, after procgen).

A world is built in four steps, all drawn from generators seeded by ``seed``:

1. Layout: the arena is split recursively (binary space partitioning) into rooms; some splits cut off
   a narrow corridor strip instead of halving. Every split wall gets one or two doors, so the rooms
   always form a connected tree (plus loops where a wall has two doors). A wall is never placed where
   it would meet a door of an existing wall.
2. Dead ends: some rooms get a stub wall or a U-shaped alcove growing from one of their walls.
3. Clutter: boxes (random size and yaw) and circles of varied radius, kept away from doors.
4. Nodes: start/goal nodes are sampled on free space with clearance, on the largest region reachable by
   a robot of the given radius (occupancy grid inflated by the radius plus half a cell).

Clutter may cut off pockets of free space; they are simply left without nodes. When too few nodes fit
(or the reachable region is a small part of the free space), the attempt is repeated with the next
attempt seed and less clutter, so the result is a pure function of the arguments.
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any

import numpy as np

from mjnav.errors import WorldError, plural
from mjnav.worlds.geometry import plain
from mjnav.worlds.grid import occupancy_grid, reachable, sample_nodes, world_to_cell
from mjnav.worlds.schema import Box, Circle, World, boundary_boxes

NAME_RE = re.compile(r"^procgen-(\d+)(?:-(\d+))?$")

# A stream id per purpose keeps, e.g., the arena size independent of how many layout attempts ran.
_SIZE_STREAM, _LAYOUT_STREAM = 0, 1


@dataclasses.dataclass(frozen=True)
class _Door:
    """A door on a wall line: ``vertical`` walls lie on ``x = coord``, horizontal on ``y = coord``."""

    vertical: bool
    coord: float
    lo: float
    hi: float

    def center(self) -> tuple[float, float]:
        mid = (self.lo + self.hi) / 2
        return (self.coord, mid) if self.vertical else (mid, self.coord)


@dataclasses.dataclass(frozen=True)
class _Rect:
    x0: float
    y0: float
    x1: float
    y1: float
    corridor: bool = False

    @property
    def w(self) -> float:
        return self.x1 - self.x0

    @property
    def h(self) -> float:
        return self.y1 - self.y0


class _Layout:
    """Mutable state of one generation attempt."""

    def __init__(self, rng: np.random.Generator, params: dict) -> None:
        self.rng = rng
        self.p = params
        self.leaves: list[_Rect] = []
        self.doors: list[_Door] = []
        self.walls: list[Box] = []

    # -- walls -------------------------------------------------------------------------------------

    def _wall(self, vertical: bool, coord: float, lo: float, hi: float) -> None:
        """Add an axis-aligned wall on a line between ``lo`` and ``hi``."""
        if hi - lo < 1e-6:
            return
        t = self.p["wall_thickness"]
        mid = (lo + hi) / 2
        if vertical:
            self.walls.append(Box((_r(coord), _r(mid)), (t, _r(hi - lo))))
        else:
            self.walls.append(Box((_r(mid), _r(coord)), (_r(hi - lo), t)))

    def _wall_with_doors(self, vertical: bool, coord: float, lo: float, hi: float) -> None:
        """A wall spanning ``[lo, hi]`` with one or two doors; pieces between doors become boxes."""
        rng, p = self.rng, self.p
        length = hi - lo
        n_doors = 2 if length > 6.0 and rng.random() < p["loop_prob"] else 1
        end_gap = 0.3  # keep a short wall piece at each end so doors never open onto a corner
        doors: list[tuple[float, float]] = []
        for _ in range(20):
            if len(doors) == n_doors:
                break
            width = float(rng.uniform(*p["door_width"]))
            if length - 2 * end_gap < width:
                width = length - 2 * end_gap
            a = float(rng.uniform(lo + end_gap, hi - end_gap - width))
            a = round(a, 2)
            if all(a + width + 0.5 < b0 or b1 + 0.5 < a for b0, b1 in doors):
                doors.append((a, a + width))
        doors.sort()
        cursor = lo
        for a, b in doors:
            self._wall(vertical, coord, cursor, a)
            self.doors.append(_Door(vertical, coord, a, b))
            cursor = b
        self._wall(vertical, coord, cursor, hi)

    def _blocks_door(self, vertical: bool, pos: float, rect: _Rect) -> bool:
        """Whether a wall on ``pos`` across ``rect`` would meet a door on the rect's boundary."""
        margin = 0.5 + self.p["wall_thickness"]
        for d in self.doors:
            if vertical and not d.vertical and d.coord in (rect.y0, rect.y1):
                if d.lo - margin < pos < d.hi + margin and rect.x0 <= d.lo <= rect.x1:
                    return True
            if not vertical and d.vertical and d.coord in (rect.x0, rect.x1):
                if d.lo - margin < pos < d.hi + margin and rect.y0 <= d.lo <= rect.y1:
                    return True
        return False

    # -- partition ---------------------------------------------------------------------------------

    def split(self, rect: _Rect, depth: int) -> None:
        """Recursively partition ``rect`` into rooms and corridors."""
        rng, p = self.rng, self.p
        m = p["min_room"]
        can_v, can_h = rect.w >= 2 * m, rect.h >= 2 * m
        if (
            rect.corridor
            or not (can_v or can_h)
            or depth >= p["max_depth"]
            or (depth >= 2 and rng.random() < 0.25)
        ):
            self.leaves.append(rect)
            return
        if can_v and can_h:
            # Mostly cut across the longer side so rooms stay roughly square.
            longer_is_w = rect.w >= rect.h
            vertical = longer_is_w if rng.random() < 0.8 else not longer_is_w
        else:
            vertical = can_v
        lo, hi = (rect.x0, rect.x1) if vertical else (rect.y0, rect.y1)
        corridor_w = float(rng.uniform(*p["corridor_width"]))
        make_corridor = rng.random() < p["corridor_prob"] and hi - lo >= m + corridor_w + 0.5
        for _ in range(12):
            if make_corridor:
                pos = lo + corridor_w if rng.random() < 0.5 else hi - corridor_w
            else:
                pos = float(rng.uniform(lo + m, hi - m))
            pos = round(pos, 1)
            if not self._blocks_door(vertical, pos, rect):
                break
        else:
            self.leaves.append(rect)
            return
        if vertical:
            self._wall_with_doors(True, pos, rect.y0, rect.y1)
            a = _Rect(rect.x0, rect.y0, pos, rect.y1, make_corridor and pos - lo < m)
            b = _Rect(pos, rect.y0, rect.x1, rect.y1, make_corridor and hi - pos < m)
        else:
            self._wall_with_doors(False, pos, rect.x0, rect.x1)
            a = _Rect(rect.x0, rect.y0, rect.x1, pos, make_corridor and pos - lo < m)
            b = _Rect(rect.x0, pos, rect.x1, rect.y1, make_corridor and hi - pos < m)
        self.split(a, depth + 1)
        self.split(b, depth + 1)

    # -- dead ends ---------------------------------------------------------------------------------

    def _near_door(self, x: float, y: float, dist: float) -> bool:
        return any(math.hypot(x - d.center()[0], y - d.center()[1]) < dist for d in self.doors)

    def dead_ends(self) -> None:
        """Stub walls and U-shaped alcoves growing into rooms from one of their walls."""
        rng, p = self.rng, self.p
        for leaf in self.leaves:
            if leaf.corridor or rng.random() >= p["dead_end_prob"]:
                continue
            # Side the stub grows from: 0 bottom, 1 top (stubs go vertical), 2 left, 3 right.
            side = int(rng.integers(4))
            vertical = side < 2
            along_lo, along_hi = (leaf.x0, leaf.x1) if vertical else (leaf.y0, leaf.y1)
            depth = leaf.h if vertical else leaf.w
            # Leave 1.2 m to the opposite wall and 1 m to the side walls so no stub closes a room.
            if depth < 3.0 or along_hi - along_lo < 3.2:
                continue
            length = round(float(rng.uniform(0.4, 0.7)) * depth, 2)
            length = min(length, depth - 1.2)
            alcove = rng.random() < 0.5 and along_hi - along_lo >= 4.5
            spacing = round(float(rng.uniform(1.2, 2.0)), 2) if alcove else 0.0
            pos = round(float(rng.uniform(along_lo + 1.0, along_hi - 1.0 - spacing)), 2)
            # The wall line the stub grows from, per side (bottom, top, left, right).
            base = (leaf.y0, leaf.y1, leaf.x0, leaf.x1)[side]
            for q in (pos, pos + spacing) if alcove else (pos,):
                tip = base + length if side in (0, 2) else base - length
                bx, by = (q, base) if vertical else (base, q)
                tx, ty = (q, tip) if vertical else (tip, q)
                if self._near_door(bx, by, 1.2) or self._near_door(tx, ty, 1.2):
                    break
                self._wall(vertical, q, min(base, tip), max(base, tip))

    # -- clutter -----------------------------------------------------------------------------------

    def clutter(
        self, amount: float, max_boxes: int, max_circles: int
    ) -> tuple[list[Box], list[Circle]]:
        """Boxes and circles of varied size inside rooms, away from doors."""
        rng = self.rng
        rooms = [leaf for leaf in self.leaves if not leaf.corridor]
        if not rooms or amount <= 0:
            return [], []
        area = np.array([r.w * r.h for r in rooms])
        n = int(round(amount * area.sum() / 6.0))
        boxes: list[Box] = []
        circles: list[Circle] = []
        for _ in range(n):
            room = rooms[int(rng.choice(len(rooms), p=area / area.sum()))]
            x = float(rng.uniform(room.x0 + 0.2, room.x1 - 0.2))
            y = float(rng.uniform(room.y0 + 0.2, room.y1 - 0.2))
            if self._near_door(x, y, 1.6):
                continue
            if rng.random() < 0.4:
                if len(circles) >= max_circles:
                    continue
                # Log-uniform radius: many small posts, some large pillars.
                radius = float(np.exp(rng.uniform(math.log(0.04), math.log(0.45))))
                circles.append(Circle((_r(x), _r(y)), _r(radius)))
            else:
                if len(boxes) >= max_boxes:
                    continue
                sx = float(np.exp(rng.uniform(math.log(0.08), math.log(1.4))))
                sy = float(np.exp(rng.uniform(math.log(0.08), math.log(1.0))))
                yaw = float(rng.uniform(0, math.pi)) if rng.random() < 0.6 else 0.0
                boxes.append(Box((_r(x), _r(y)), (_r(sx), _r(sy)), round(yaw, 4)))
        return boxes, circles


def _r(v: float) -> float:
    """Round coordinates to millimetres, so worlds print and compare cleanly."""
    return round(float(v), 3)


def generate(
    seed: int,
    *,
    width: float | None = None,
    height: float | None = None,
    num_agents: int = 8,
    robot_radius: float = 0.176,
    clutter: float = 0.5,
    num_nodes: int | None = None,
    min_room: float = 2.6,
    max_depth: int = 4,
    door_width: tuple[float, float] = (1.0, 1.6),
    corridor_width: tuple[float, float] = (1.2, 1.8),
    corridor_prob: float = 0.25,
    dead_end_prob: float = 0.5,
    loop_prob: float = 0.35,
    wall_thickness: float = 0.1,
    max_boxes: int = 60,
    max_circles: int = 30,
    name: str | None = None,
    max_attempts: int = 10,
) -> World:
    """Generate a valid random world from ``seed``.

    Args:
      seed: non-negative integer; the same arguments always give the identical world.
      width, height: arena size in metres; drawn from [10, 20] m when None, enlarged so that there
        are at least 7 m^2 per agent.
      num_agents: agents the world must hold (its only agent count).
      robot_radius: radius the reachability and clearance checks use.
      clutter: clutter density, about ``clutter`` obstacles per 6 m^2 of room (0 = none).
      num_nodes: start/goal nodes; default ``max(num_agents + 2, ceil(1.5 * num_agents))``.
      min_room: smallest room side in metres the partition creates.
      max_depth: partition depth (up to ``2**max_depth`` rooms).
      door_width: range of door widths in metres.
      corridor_width: range of corridor strip widths in metres.
      corridor_prob, dead_end_prob, loop_prob: chance of a corridor strip per split, of a stub or
        alcove per room, and of a second door on a long wall.
      wall_thickness: thickness of inner walls in metres.
      max_boxes, max_circles: caps on all boxes (walls included) and on circles; the ray caster
        loops over every primitive.
      name: world name; default ``procgen-<seed>``.
      max_attempts: attempts (with decreasing clutter) before giving up.

    Raises:
      WorldError: bad arguments, or no valid world in ``max_attempts`` attempts (arena too small).
    """
    name = name or f"procgen-{seed}"
    _check_arguments(name, seed, num_agents, robot_radius, clutter)
    # Every argument by name (the layout's parameters among them), with the arena size and the
    # node count resolved: what each attempt reads.
    args = {**locals(), **_arena_and_nodes(name, seed, width, height, num_agents, num_nodes)}
    last_reason = ""
    for attempt in range(max_attempts):
        if isinstance(world := _attempt(args, attempt), World):
            return world
        last_reason = world
    raise WorldError(name, "arena", f"no valid world in {max_attempts} attempts ({last_reason})")


# The arguments of generate that parameterise the room layout (_Layout's ``p``).
_LAYOUT_PARAMS = (
    "min_room",
    "max_depth",
    "door_width",
    "corridor_width",
    "corridor_prob",
    "dead_end_prob",
    "loop_prob",
    "wall_thickness",
)
# Grid of the reachability check: inflating by radius + half a cell makes a free 4-connected
# cell path a truly collision-free path (clearance is 1-Lipschitz between cell centres).
_GRID_RES = 0.1


def _check_arguments(
    name: str, seed: int, num_agents: int, robot_radius: float, clutter: float
) -> None:
    """Refuse a bad seed, agent count, robot radius or clutter, naming the argument."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise WorldError(name, "seed", f"expected a non-negative integer, got {plain(seed)}")
    if num_agents < 1:
        raise WorldError(name, "agents", f"need at least one agent, got {num_agents}")
    if robot_radius <= 0:
        raise WorldError(name, "robot.radius", f"must be positive, got {robot_radius}")
    if clutter < 0:
        raise WorldError(name, "clutter", f"must not be negative, got {clutter}")


def _arena_and_nodes(
    name: str,
    seed: int,
    width: float | None,
    height: float | None,
    num_agents: int,
    num_nodes: int | None,
) -> dict[str, float | int]:
    """``{"width", "height", "num_nodes"}``: the arena (drawn from the seed's size stream where not
    given, at least 7 m^2 per agent) and the node count."""
    size_rng = np.random.default_rng([int(seed), _SIZE_STREAM])
    w = float(width) if width is not None else round(float(size_rng.uniform(10, 20)) * 2) / 2
    h = float(height) if height is not None else round(float(size_rng.uniform(10, 20)) * 2) / 2
    if width is None and height is None and w * h < 7.0 * num_agents:
        scale = math.sqrt(7.0 * num_agents / (w * h))
        w, h = math.ceil(w * scale * 2) / 2, math.ceil(h * scale * 2) / 2
    if w < 3 or h < 3:
        raise WorldError(name, "arena", f"arena {w} x {h} m is too small (at least 3 x 3 m)")
    n_nodes = num_nodes or max(num_agents + 2, math.ceil(1.5 * num_agents))
    if n_nodes < num_agents + 1:
        raise WorldError(
            name,
            "nodes",
            f"too few nodes for {plural(num_agents, 'agent')}: at least {num_agents + 1} are needed",
        )
    return {"width": w, "height": h, "num_nodes": n_nodes}


def _attempt(args: dict[str, Any], attempt: int) -> World | str:
    """Attempt ``attempt`` of :func:`generate` with its ``args``: the valid world, or why this
    layout was rejected."""
    rng = np.random.default_rng([int(args["seed"]), _LAYOUT_STREAM, attempt])
    # Later attempts thin the clutter; the last has none, leaving the always-connected layout.
    amount = args["clutter"] * (1 - attempt / max(1, args["max_attempts"] - 1))
    w, h, name = args["width"], args["height"], args["name"]
    layout = _Layout(rng, {k: args[k] for k in _LAYOUT_PARAMS})
    layout.split(_Rect(0.0, 0.0, w, h), 0)
    layout.dead_ends()
    # max_boxes caps the whole world (the ray caster's cost), so clutter gets what walls leave.
    box_room = max(0, args["max_boxes"] - 4 - len(layout.walls))
    c_boxes, c_circles = layout.clutter(amount, box_room, args["max_circles"])
    world = World(
        name=name,
        width=w,
        height=h,
        boxes=tuple(boundary_boxes(w, h, 0.1) + layout.walls + c_boxes),
        circles=tuple(c_circles),
        pairing="random",
        nodes=(),
        groups=(),
        agent_counts=(args["num_agents"],),
        description="",
        source=name,
    )
    nodes = _reachable_nodes(world, args, rng)
    if isinstance(nodes, str):
        return nodes
    n_nodes, num_agents = args["num_nodes"], args["num_agents"]
    desc = (
        f"Procedural world (seed {args['seed']}, attempt {attempt}): {len(layout.leaves)} rooms "
        f"and corridors, {len(layout.doors)} doors, {len(c_boxes)} clutter boxes and "
        f"{len(c_circles)} circles, {n_nodes} nodes for {num_agents} agents."
    )
    world = dataclasses.replace(world, nodes=tuple(nodes), description=desc)
    # The nodes were sampled on one reachable region of a grid inflated by more than the radius,
    # so the loader's reachability check would only repeat that work.
    world.validate_for(num_agents, args["robot_radius"], check_reachable=False)
    return world


def _reachable_nodes(
    world: World, args: dict[str, Any], rng: np.random.Generator
) -> list[tuple[float, float]] | str:
    """The start/goal nodes of a layout (rounded to millimetres), or why it has none: too few fit,
    or its clutter sealed off too much of the free space."""
    radius, n_nodes, res = args["robot_radius"], args["num_nodes"], _GRID_RES
    grid, origin, _ = occupancy_grid(world, res, radius + res / 2)
    nodes = sample_nodes(
        world,
        n_nodes,
        rng=rng,
        min_clearance=radius + 0.3,
        min_spacing=max(0.8, 2 * radius + 0.3),
        blocked=grid,
        origin=origin,
        resolution=res,
    )
    if len(nodes) < n_nodes:
        return f"only {len(nodes)} of {n_nodes} nodes fit"
    # Reject layouts whose clutter sealed off much of the free space: the world would be smaller
    # than it looks and the sealed rooms would be pure lidar decoration.
    cell = world_to_cell(nodes[0], origin, res)
    region = reachable(grid, cell).sum()
    if region < 0.75 * (~grid).sum():
        return "clutter sealed off more than a quarter of the free space"
    return [(_r(x), _r(y)) for x, y in nodes]


def generate_from_name(name: str) -> World:
    """The world named ``procgen-<seed>`` or ``procgen-<seed>-<agents>`` (default 8 agents).

    Raises:
      WorldError: the name does not follow that syntax or the agent count is 0.
    """
    m = NAME_RE.match(name)
    if m is None:
        raise WorldError(
            name, "", "procedural world names are procgen-<seed> or procgen-<seed>-<agents>"
        )
    seed = int(m.group(1))
    agents = int(m.group(2)) if m.group(2) is not None else 8
    if agents < 1:
        raise WorldError(name, "", f"agent count must be at least 1, got {agents}")
    return generate(seed, num_agents=agents, name=name)
