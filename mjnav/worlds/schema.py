"""World descriptions: the first stage of the data flow.

A world is a flat 2D arena with static obstacles and the start/goal nodes of the paper (its orange nodes).
It is stored as one YAML (or JSON) file per world; the schema is documented in ``docs/worlds.md``.

Coordinates are metres, the arena spans ``[0, width] x [0, height]``, angles in files are degrees.
All obstacle kinds are lowered to two primitive kinds that both the ray caster and the MJX physics handle
cheaply: oriented boxes and vertical circles (a polyline becomes one thin box per segment).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from mjnav.errors import WorldError, plural
from mjnav.files import describe_file
from mjnav.worlds.geometry import box_clearance, box_extent, circle_clearance, plain, plain_point
from mjnav.worlds.grid import components, nearest_free_cell, occupancy_grid, world_to_cell

PAIRINGS = ("random", "groups")

# The robot every world is checked for when it is loaded: the Kobuki of the paper, the default of the
# environment's ``robot.radius``. ``NavEnv`` checks again with its own radius (``validate_for``).
ROBOT_RADIUS = 0.176

# Grid of the reachability check: the 5 cm grid that the renderer plans on, inflated by the robot
# radius as every planner here does.
CHECK_RESOLUTION = 0.05

# Worlds whose nodes passed the reachability check, by geometry and radius: tests and training load
# the same worlds many times, and the check is the costly part of loading a world.
_REACHABLE: set[tuple[Any, ...]] = set()


@dataclasses.dataclass(frozen=True)
class Box:
    """An oriented box obstacle: centre (m), full size (m), yaw angle (rad)."""

    center: tuple[float, float]
    size: tuple[float, float]
    angle: float = 0.0


@dataclasses.dataclass(frozen=True)
class Circle:
    """A round obstacle (a pillar): centre and radius in metres."""

    center: tuple[float, float]
    radius: float


@dataclasses.dataclass(frozen=True)
class Group:
    """Agents of one group start on ``starts`` and get goals from ``goals`` (e.g. the two sides of swap)."""

    starts: tuple[tuple[float, float], ...]
    goals: tuple[tuple[float, float], ...]


class _FlowMap(dict):
    """A mapping that YAML writes on one line, ``{type: box, center: [1.0, 2.0], ...}``."""


class _WorldDumper(yaml.SafeDumper):
    """The safe dumper, writing :class:`_FlowMap` in flow style."""


_WorldDumper.add_representer(
    _FlowMap, lambda dumper, data: dumper.represent_mapping("tag:yaml.org,2002:map", data, True)
)


@dataclasses.dataclass(frozen=True)
class World:
    """A validated world description.

    Attributes:
      name: identifier used by the registry and in file names.
      width, height: arena size in metres.
      boxes, circles: static obstacles, the arena boundary walls included when ``boundary`` is set.
      pairing: ``"random"`` (start and goal are distinct random nodes of ``nodes``) or ``"groups"``.
      nodes: node positions for ``random`` pairing.
      groups: start/goal sets for ``groups`` pairing; agent ``i`` belongs to group ``i % len(groups)``.
      agent_counts: the agent counts this world is meant for (the paper's rows); the first is the default.
      description: free text.
      wall_height: height of obstacles in the MJCF (the lidar plane must lie below it).
    """

    name: str
    width: float
    height: float
    boxes: tuple[Box, ...]
    circles: tuple[Circle, ...]
    pairing: str
    nodes: tuple[tuple[float, float], ...]
    groups: tuple[Group, ...]
    agent_counts: tuple[int, ...]
    description: str = ""
    wall_height: float = 0.5
    source: str = "<memory>"

    @property
    def default_agents(self) -> int:
        """The agent count used when none is given."""
        return self.agent_counts[0]

    def start_nodes(self) -> np.ndarray:
        """All nodes an agent may start from, shape ``[n, 2]``."""
        if self.pairing == "random":
            return np.asarray(self.nodes, np.float64).reshape(-1, 2)
        return np.concatenate(
            [np.asarray(g.starts, np.float64).reshape(-1, 2) for g in self.groups]
        )

    def all_nodes(self) -> np.ndarray:
        """Every start or goal node, shape ``[n, 2]``."""
        if self.pairing == "random":
            return self.start_nodes()
        pts = [np.asarray(g.starts, np.float64).reshape(-1, 2) for g in self.groups]
        pts += [np.asarray(g.goals, np.float64).reshape(-1, 2) for g in self.groups]
        return np.unique(np.concatenate(pts), axis=0)

    def box_array(self) -> np.ndarray:
        """Boxes as ``[nb, 5]``: centre x, centre y, half size x, half size y, yaw (rad)."""
        rows = [
            (b.center[0], b.center[1], b.size[0] / 2, b.size[1] / 2, b.angle) for b in self.boxes
        ]
        return np.asarray(rows, np.float64).reshape(-1, 5)

    def circle_array(self) -> np.ndarray:
        """Circles as ``[nc, 3]``: centre x, centre y, radius."""
        rows = [(c.center[0], c.center[1], c.radius) for c in self.circles]
        return np.asarray(rows, np.float64).reshape(-1, 3)

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Distance from each point to the nearest obstacle surface (negative inside), shape ``[n]``."""
        points = np.asarray(points, np.float64).reshape(-1, 2)
        best = np.full(len(points), np.inf)
        for box in self.box_array():
            best = np.minimum(best, box_clearance(points, *box))
        for circle in self.circle_array():
            best = np.minimum(best, circle_clearance(points, *circle))
        return best

    def validate_for(
        self, num_agents: int, robot_radius: float, *, check_reachable: bool = True
    ) -> None:
        """Check that ``num_agents`` robots of ``robot_radius`` fit this world's nodes.

        Args:
          num_agents: robots in one world instance.
          robot_radius: their radius in metres.
          check_reachable: also check that every start can reach every goal it may be given
            (:meth:`check_reachable`); a generator whose nodes are reachable by construction
            skips it.

        Raises:
          WorldError: a node lies inside (or within a radius of) an obstacle or off the arena, there
            are fewer start nodes (per group) than agents, starts overlap, or a start cannot reach
            one of its goals.
        """
        if num_agents < 1:
            raise WorldError(self.source, "agents", f"need at least one agent, got {num_agents}")
        if robot_radius <= 0:
            raise WorldError(
                self.source, "robot.radius", f"must be positive, got {plain(robot_radius)}"
            )
        self.check_nodes(robot_radius)
        if self.pairing == "random":
            if len(self.nodes) < num_agents + 1:
                raise WorldError(
                    self.source,
                    "nodes",
                    f"too few nodes for {plural(num_agents, 'agent')}: at least {num_agents + 1} "
                    f"are needed (one free to move to), the world has {len(self.nodes)}",
                )
        else:
            for g, group in enumerate(self.groups):
                members = len(range(g, num_agents, len(self.groups)))
                if len(group.starts) < members:
                    raise WorldError(
                        self.source,
                        f"groups[{g}].starts",
                        f"{plural(members, 'agent')} in this group but only "
                        f"{plural(len(group.starts), 'start node')}",
                    )
        starts = self.start_nodes()
        d = np.hypot(*(starts[:, None, :] - starts[None, :, :]).transpose(2, 0, 1))
        np.fill_diagonal(d, np.inf)
        if starts.shape[0] > 1 and d.min() < 2 * robot_radius:
            i, j = np.unravel_index(np.argmin(d), d.shape)
            raise WorldError(
                self.source,
                "nodes",
                f"start nodes {plain_point(starts[i])} and {plain_point(starts[j])} are closer than "
                f"one robot diameter ({2 * robot_radius:g} m): robots starting there would overlap",
            )
        if check_reachable:
            self.check_reachable(robot_radius)

    def _labelled_nodes(self) -> list[tuple[str, tuple[float, float]]]:
        """Every node with the field that holds it, e.g. ``("groups[1].goals[0]", (x, y))``."""
        if self.pairing == "random":
            return [(f"nodes[{i}]", p) for i, p in enumerate(self.nodes)]
        out = []
        for g, group in enumerate(self.groups):
            out += [(f"groups[{g}].starts[{i}]", p) for i, p in enumerate(group.starts)]
            out += [(f"groups[{g}].goals[{i}]", p) for i, p in enumerate(group.goals)]
        return out

    def check_nodes(self, robot_radius: float) -> None:
        """Every node lies inside the arena and keeps ``robot_radius`` from every obstacle.

        Raises:
          WorldError: naming the node's field (e.g. ``nodes[3]``) and position.
        """
        labelled = self._labelled_nodes()
        points = np.asarray([p for _, p in labelled], np.float64).reshape(-1, 2)
        clear = self.clearance(points)
        for (field, (x, y)), c in zip(labelled, clear, strict=True):
            where = f"node ({x:g}, {y:g})"
            if not (0 < x < self.width and 0 < y < self.height):
                raise WorldError(
                    self.source,
                    field,
                    f"{where} lies outside the arena [0, {self.width:g}] x [0, {self.height:g}]",
                )
            if c <= 0:
                raise WorldError(self.source, field, f"{where} lies inside an obstacle")
            if c < robot_radius:
                raise WorldError(
                    self.source,
                    field,
                    f"{where} is {c:.3f} m from an obstacle, less than the robot radius "
                    f"{robot_radius:g} m (a start or goal inside an obstacle)",
                )

    def check_reachable(self, robot_radius: float) -> None:
        """Every start can reach every goal it may be given, for a robot of ``robot_radius``.

        Random pairing may send an agent from any node to any other, so all nodes must lie in one
        region of free space; group pairing sends a group's agents from its starts to its goals, so
        each group's starts and goals must. Regions are the 4-connected free components of the
        world's 5 cm occupancy grid inflated by the radius (the grid the planners use); a node whose
        own cell is blocked counts in the nearest free cell within two cells. A world that passed is
        remembered, so loading it again costs nothing.

        Raises:
          WorldError: naming the first node outside the region of the others, e.g. a wall that cuts
            the arena in two.
        """
        key: tuple[Any, ...] | None = (
            self.width,
            self.height,
            self.boxes,
            self.circles,
            self.pairing,
            self.nodes,
            self.groups,
            float(robot_radius),
        )
        try:
            if key in _REACHABLE:
                return
        except TypeError:  # a hand-built World holding arrays: check it, just do not remember it
            key = None
        grid, origin, res = occupancy_grid(self, CHECK_RESOLUTION, inflate=robot_radius)
        labels = components(grid)
        labelled = self._labelled_nodes()

        def region(p: tuple[float, float]) -> int:
            cell = nearest_free_cell(grid, world_to_cell(p, origin, res))
            return -1 if cell is None else int(labels[cell])

        regions = {field: region(p) for field, p in labelled}
        if self.pairing == "random":
            sets = [[field for field, _ in labelled]]
        else:
            sets = [
                [field for field, _ in labelled if field.startswith(f"groups[{g}].")]
                for g in range(len(self.groups))
            ]
        points = dict(labelled)
        for fields in sets:
            for field in fields:
                if regions[field] < 0:
                    raise WorldError(
                        self.source,
                        field,
                        f"node {plain_point(points[field])} has no free space around it for a robot "
                        f"of radius {robot_radius:g} m",
                    )
            counts: dict[int, int] = {}
            for field in fields:
                counts[regions[field]] = counts.get(regions[field], 0) + 1
            if len(counts) < 2:
                continue
            # The region holding most nodes is the world as meant; report a node outside it.
            main = max(counts, key=lambda r: (counts[r], -fields.index(_first(fields, regions, r))))
            ref = _first(fields, regions, main)
            bad = next(f for f in fields if regions[f] != main)
            what = "nodes" if self.pairing == "random" else f"the nodes of {bad.split('.')[0]}"
            raise WorldError(
                self.source,
                bad,
                f"node {plain_point(points[bad])} cannot be reached from {ref} "
                f"{plain_point(points[ref])}: obstacles cut the free space, and {what} lie in "
                f"{len(counts)} separate regions for a robot of radius {robot_radius:g} m",
            )
        if key is not None:
            if len(_REACHABLE) > 1024:  # bounded: procedural worlds are endless
                _REACHABLE.clear()
            _REACHABLE.add(key)

    def to_dict(self) -> dict[str, Any]:
        """The world in the file schema (polylines already lowered to boxes, boundary included)."""
        d: dict[str, Any] = {
            "name": self.name,
            "description": self.description,
            "arena": {"width": self.width, "height": self.height, "boundary": False},
            "wall_height": self.wall_height,
            "agents": list(self.agent_counts),
            "obstacles": [
                {
                    "type": "box",
                    "center": list(b.center),
                    "size": list(b.size),
                    # Rounded so that 30 degrees read from a file is written back as 30.0.
                    "angle": round(math.degrees(b.angle), 9),
                }
                for b in self.boxes
            ]
            + [
                {"type": "circle", "center": list(c.center), "radius": c.radius}
                for c in self.circles
            ],
            "pairing": self.pairing,
        }
        if self.pairing == "random":
            d["nodes"] = [list(n) for n in self.nodes]
        else:
            d["groups"] = [
                {"starts": [list(p) for p in g.starts], "goals": [list(p) for p in g.goals]}
                for g in self.groups
            ]
        return d

    def to_yaml(self) -> str:
        """The world as YAML text in the file schema (loads back to an equal world)."""
        d = self.to_dict()
        d["obstacles"] = [_FlowMap(ob) for ob in d["obstacles"]]
        # Flow style for lists of numbers keeps a point on one line (``[1.0, 2.0]``) and an obstacle
        # is one line too: an imported map's hundreds of boxes stay readable and editable.
        return yaml.dump(
            d, Dumper=_WorldDumper, sort_keys=False, default_flow_style=None, width=120
        )

    def to_json(self) -> str:
        """The world as JSON text in the file schema."""
        return json.dumps(self.to_dict(), indent=1) + "\n"

    def save(self, path: str | Path) -> None:
        """Write the world in the file schema: JSON for a ``.json`` path, else YAML."""
        path = Path(path)
        path.write_text(self.to_json() if path.suffix == ".json" else self.to_yaml())


def _first(fields: list[str], regions: dict[str, int], region: int) -> str:
    """The first of ``fields`` whose node lies in ``region``."""
    return next(f for f in fields if regions[f] == region)


# ----------------------------------------------------------------------------------------------
# Parsing


def _num(
    src: str, field: str, value: Any, *, positive: bool = False, nonneg: bool = False
) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise WorldError(src, field, f"expected a finite number, got {plain(value)}")
    if positive and value <= 0:
        raise WorldError(src, field, f"must be positive, got {plain(value)}")
    if nonneg and value < 0:
        raise WorldError(src, field, f"must not be negative, got {plain(value)}")
    return float(value)


def _point(src: str, field: str, value: Any) -> tuple[float, float]:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise WorldError(src, field, f"expected a point [x, y], got {plain(value)}")
    return (_num(src, f"{field}[0]", value[0]), _num(src, f"{field}[1]", value[1]))


def _points(src: str, field: str, value: Any, min_len: int = 1) -> tuple[tuple[float, float], ...]:
    if not isinstance(value, list | tuple) or len(value) < min_len:
        raise WorldError(
            src, field, f"expected a list of at least {min_len} points [x, y], got {plain(value)}"
        )
    return tuple(_point(src, f"{field}[{i}]", p) for i, p in enumerate(value))


def _require(src: str, d: dict, key: str, where: str = "") -> Any:
    """``d[key]``, or a WorldError naming the field, and a misspelling of it the file has
    (``centre:`` for ``center``)."""
    if key not in d:
        import difflib

        near = [k for k in d if isinstance(k, str) and _is_name(k)]
        close = difflib.get_close_matches(key, near, n=1, cutoff=0.6)
        spelled = f" (the file has {where}{close[0]}: did you mean {key}?)" if close else ""
        raise WorldError(src, f"{where}{key}", f"required field is missing{spelled}")
    return d[key]


def _is_name(key: object) -> bool:
    """Whether ``key`` reads as a field name (short letters, digits, ``_``), so an error may repeat
    it; anything else in a file (a password line, a sentence) is never echoed."""
    import re

    return isinstance(key, str) and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,39}", key) is not None


def segment_box(a: tuple[float, float], b: tuple[float, float], thickness: float) -> Box:
    """The thin box covering the segment ``a``-``b`` with the given thickness (ends extended by half)."""
    (ax, ay), (bx, by) = a, b
    length = math.hypot(bx - ax, by - ay)
    return Box(
        center=((ax + bx) / 2, (ay + by) / 2),
        size=(length + thickness, thickness),
        angle=math.atan2(by - ay, bx - ax),
    )


def boundary_boxes(width: float, height: float, thickness: float) -> list[Box]:
    """Four walls just outside the arena ``[0, width] x [0, height]``."""
    t = thickness
    return [
        Box((width / 2, -t / 2), (width + 2 * t, t)),
        Box((width / 2, height + t / 2), (width + 2 * t, t)),
        Box((-t / 2, height / 2), (t, height)),
        Box((width + t / 2, height / 2), (t, height)),
    ]


def _check_inside_arena(
    src: str, field: str, kind: str, extent: tuple[float, ...], width: float, height: float
) -> None:
    """Refuse an obstacle that lies entirely outside the arena (touching its edge is fine)."""
    x0, y0, x1, y1 = extent
    tol = 1e-6  # the boundary walls touch the arena exactly; rounding must not push them off
    if x1 < -tol or y1 < -tol or x0 > width + tol or y0 > height + tol:
        raise WorldError(
            src,
            field,
            f"{kind} spans x {x0:g}..{x1:g}, y {y0:g}..{y1:g} m, entirely outside the arena "
            f"[0, {width:g}] x [0, {height:g}] m",
        )


_WORLD_FIELDS = (
    "name",
    "description",
    "arena",
    "obstacles",
    "pairing",
    "nodes",
    "groups",
    "agents",
    "wall_height",
)


def world_from_dict(
    d: Any, source: str = "<memory>", *, robot_radius: float | None = ROBOT_RADIUS
) -> World:
    """Parse and check a world in the file schema; errors name ``source`` and the field.

    Besides the schema, the world must make sense: no obstacle entirely outside the arena, and,
    unless ``robot_radius`` is None, :meth:`World.validate_for` each of its agent counts with that
    radius (nodes inside the arena and clear of obstacles, enough starts, every start able to
    reach its goals).
    """
    src = source
    if d is None:
        raise WorldError(src, "", "the file is empty; expected a world (arena, nodes, ...; "
                         "docs/worlds.md)")  # fmt: skip
    if not isinstance(d, dict):
        what = {list: "a list", str: "plain text"}.get(type(d), "a single value")
        raise WorldError(src, "", f"holds {what}, not a world (fields arena, nodes, ...; "
                         "docs/worlds.md)")  # fmt: skip
    unknown = sorted((k for k in d if k not in _WORLD_FIELDS), key=str)
    if unknown:
        import difflib

        known = ", ".join(sorted(_WORLD_FIELDS))
        if not _is_name(unknown[0]):  # never echo what may be any file's content
            raise WorldError(
                src, "", f"is not a world file (its keys are no world fields: {known})"
            )
        close = difflib.get_close_matches(unknown[0], list(_WORLD_FIELDS), n=1, cutoff=0.6)
        hint = f"did you mean {close[0]}? " if close else ""
        raise WorldError(src, unknown[0], f"unknown field ({hint}known: {known})")
    name = d.get("name") or Path(source).stem
    if not isinstance(name, str):
        raise WorldError(src, "name", f"expected a string, got {plain(name)}")
    width, height, walls = _parse_arena(src, d)
    wall_height = _num(src, "wall_height", d.get("wall_height", 0.5), positive=True)
    boxes, circles = _parse_obstacles(src, d.get("obstacles", []) or [], width, height)
    pairing, nodes, groups = _parse_pairing(src, d)
    world = World(
        name=name,
        width=width,
        height=height,
        boxes=tuple(walls + boxes),
        circles=tuple(circles),
        pairing=pairing,
        nodes=nodes,
        groups=tuple(groups),
        agent_counts=_parse_agents(src, d.get("agents", None), pairing, nodes, groups),
        description=str(d.get("description", "")),
        wall_height=wall_height,
        source=source,
    )
    if robot_radius is not None:
        for k in world.agent_counts:
            world.validate_for(k, robot_radius)
    return world


def _parse_arena(src: str, d: dict) -> tuple[float, float, list[Box]]:
    """``(width, height, boundary walls)`` of the ``arena`` field."""
    arena = _require(src, d, "arena")
    if not isinstance(arena, dict):
        raise WorldError(
            src, "arena", f"expected a mapping with width and height, got {plain(arena)}"
        )
    width = _num(src, "arena.width", _require(src, arena, "width", "arena."), positive=True)
    height = _num(src, "arena.height", _require(src, arena, "height", "arena."), positive=True)
    wall_t = _num(src, "arena.wall_thickness", arena.get("wall_thickness", 0.1), positive=True)
    walls = boundary_boxes(width, height, wall_t) if arena.get("boundary", True) else []
    return width, height, walls


def _parse_obstacles(
    src: str, obstacles: Any, width: float, height: float
) -> tuple[list[Box], list[Circle]]:
    """The ``obstacles`` list as boxes (polylines and polygons cut into one box per segment) and
    circles, each checked to lie (at least partly) inside the arena."""
    if not isinstance(obstacles, list):
        raise WorldError(src, "obstacles", f"expected a list, got {plain(obstacles)}")
    boxes: list[Box] = []
    circles: list[Circle] = []
    for i, ob in enumerate(obstacles):
        f = f"obstacles[{i}]"
        if not isinstance(ob, dict):
            raise WorldError(src, f, f"expected a mapping, got {plain(ob)}")
        kind = ob.get("type")
        if kind == "box":
            boxes.append(_parse_box(src, f, ob, width, height))
        elif kind == "circle":
            center = _point(src, f"{f}.center", _require(src, ob, "center", f"{f}."))
            radius = _num(src, f"{f}.radius", _require(src, ob, "radius", f"{f}."), positive=True)
            ext = (center[0] - radius, center[1] - radius, center[0] + radius, center[1] + radius)
            _check_inside_arena(src, f, "circle", ext, width, height)
            circles.append(Circle(center, radius))
        elif kind in ("polyline", "polygon"):
            boxes += _parse_polyline(src, f, ob, kind, width, height)
        else:
            raise WorldError(
                src,
                f"{f}.type",
                f"unknown obstacle type {plain(kind)} (box, circle, polyline, polygon)",
            )
    return boxes, circles


def _parse_box(src: str, f: str, ob: dict, width: float, height: float) -> Box:
    """A ``type: box`` obstacle (``center``, ``size``, ``angle`` in degrees)."""
    center = _point(src, f"{f}.center", _require(src, ob, "center", f"{f}."))
    size = _point(src, f"{f}.size", _require(src, ob, "size", f"{f}."))
    if size[0] <= 0 or size[1] <= 0:
        raise WorldError(src, f"{f}.size", f"sizes must be positive, got {plain(size)}")
    angle = math.radians(_num(src, f"{f}.angle", ob.get("angle", 0.0)))
    ext = box_extent(*center, size[0] / 2, size[1] / 2, angle)
    _check_inside_arena(src, f, "box", ext, width, height)
    return Box(center, size, angle)


def _parse_polyline(
    src: str, f: str, ob: dict, kind: str, width: float, height: float
) -> list[Box]:
    """A ``polyline``/``polygon`` obstacle as one box per (non-degenerate) segment."""
    pts = _points(src, f"{f}.points", _require(src, ob, "points", f"{f}."), min_len=2)
    thick = _num(src, f"{f}.thickness", ob.get("thickness", 0.1), positive=True)
    closed = kind == "polygon" or bool(ob.get("closed", False))
    seq = list(pts) + ([pts[0]] if closed else [])
    pieces = [segment_box(a, b, thick) for a, b in zip(seq[:-1], seq[1:], strict=True) if a != b]
    if pieces:
        exts = np.asarray(
            [box_extent(*b.center, b.size[0] / 2, b.size[1] / 2, b.angle) for b in pieces]
        )
        ext = (*exts[:, :2].min(0).tolist(), *exts[:, 2:].max(0).tolist())
        _check_inside_arena(src, f, kind, ext, width, height)
    return pieces


def _parse_pairing(src: str, d: dict) -> tuple[str, tuple[tuple[float, float], ...], list[Group]]:
    """``(pairing, nodes, groups)``: random pairing over ``nodes``, or ``groups`` of starts and
    goals."""
    pairing = d.get("pairing", "groups" if "groups" in d else "random")
    if pairing not in PAIRINGS:
        raise WorldError(
            src, "pairing", f"unknown pairing {plain(pairing)} (one of {', '.join(PAIRINGS)})"
        )
    if pairing == "random":
        return pairing, _points(src, "nodes", _require(src, d, "nodes"), min_len=2), []
    raw = _require(src, d, "groups")
    if not isinstance(raw, list) or not raw:
        raise WorldError(src, "groups", f"expected a non-empty list of groups, got {plain(raw)}")
    groups: list[Group] = []
    for g, gr in enumerate(raw):
        if not isinstance(gr, dict):
            raise WorldError(src, f"groups[{g}]", f"expected a mapping, got {plain(gr)}")
        starts = _points(src, f"groups[{g}].starts", _require(src, gr, "starts", f"groups[{g}]."))
        goals = _points(src, f"groups[{g}].goals", _require(src, gr, "goals", f"groups[{g}]."))
        groups.append(Group(starts, goals))
    return pairing, (), groups


def _parse_agents(
    src: str, agents: Any, pairing: str, nodes: tuple, groups: list[Group]
) -> tuple[int, ...]:
    """The ``agents`` field (a count or a list of counts); by default ``min(nodes - 1, 4)`` for
    random pairing, the number of groups otherwise."""
    if agents is None:
        return (min(len(nodes) - 1, 4) if pairing == "random" else len(groups),)
    agents = agents if isinstance(agents, list) else [agents]
    if not agents:
        raise WorldError(src, "agents", "expected an agent count or a list of counts")
    for i, a in enumerate(agents):
        if isinstance(a, bool) or not isinstance(a, int) or a < 1:
            raise WorldError(src, f"agents[{i}]", f"expected a positive integer, got {plain(a)}")
    return tuple(agents)


# libyaml's parser when PyYAML was built with it: the same documents, several times faster than the
# pure-Python one, which was most of the cost of loading a world.
_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


# What to pass instead of a file that is no YAML/JSON text: [an image?] -> the hint.
_EXPECTED_TEXT = {
    True: "pass the map's .yaml (the ROS map_server file that names this image)",
    False: "expected a world file (.yaml or .json) or a ROS map's .yaml",
}


def _yaml_problem(e: yaml.YAMLError) -> str:
    """A YAML syntax error as ``line 2, column 5: mapping values are not allowed here``: where in
    the file (never PyYAML's ``"<unicode string>"``) and what, without the file's text."""
    mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
    what = getattr(e, "problem", None) or getattr(e, "context", None) or "cannot be parsed"
    return f"line {mark.line + 1}, column {mark.column + 1}: {what}" if mark else str(what)


def read_yaml(path: str | Path) -> Any:
    """The parsed content of a YAML (or JSON) file; a missing file or bad syntax is a WorldError."""
    path = Path(path)
    if path.is_dir():
        raise WorldError(str(path), "", "is a folder, not a world file")
    if not path.is_file():
        raise WorldError(str(path), "", "no such file")
    if kind := describe_file(path):  # an image or a model where text is expected
        raise WorldError(str(path), "", f"is {kind}; {_EXPECTED_TEXT[kind.startswith('an image')]}")
    try:
        return yaml.load(path.read_text(), Loader=_SAFE_LOADER)  # noqa: S506 (a safe loader)
    except yaml.YAMLError as e:
        raise WorldError(str(path), "", f"not valid YAML/JSON: {_yaml_problem(e)}") from None
    except UnicodeDecodeError:
        raise WorldError(
            str(path), "", f"is a binary file, not YAML/JSON text; {_EXPECTED_TEXT[False]}"
        ) from None
    except OSError as e:
        raise WorldError(str(path), "", f"cannot read: {e.strerror or e}") from None


def load_world_file(path: str | Path, *, robot_radius: float | None = ROBOT_RADIUS) -> World:
    """Read a world file (YAML or JSON) and check it as :func:`world_from_dict` does."""
    return world_from_dict(read_yaml(path), source=str(path), robot_radius=robot_radius)
