"""World descriptions: the first stage of the data flow.

A world is a flat 2D arena with static obstacles and the start/goal nodes of the paper (its orange nodes).
It is stored as one YAML (or JSON) file per world; the schema is documented in ``docs/worlds.md``.

Coordinates are metres, the arena spans ``[0, width] x [0, height]``, angles in files are degrees.
All obstacle kinds are lowered to two primitive kinds that both the ray caster and the MJX physics handle
cheaply: oriented boxes and vertical circles (a polyline becomes one thin box per segment).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from mjnav.errors import WorldError

PAIRINGS = ("random", "groups")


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
        for cx, cy, hx, hy, yaw in self.box_array():
            c, s = math.cos(yaw), math.sin(yaw)
            dx, dy = points[:, 0] - cx, points[:, 1] - cy
            lx, ly = c * dx + s * dy, -s * dx + c * dy
            qx, qy = np.abs(lx) - hx, np.abs(ly) - hy
            outside = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0))
            inside = np.minimum(np.maximum(qx, qy), 0)
            best = np.minimum(best, outside + inside)
        for cx, cy, r in self.circle_array():
            best = np.minimum(best, np.hypot(points[:, 0] - cx, points[:, 1] - cy) - r)
        return best

    def validate_for(self, num_agents: int, robot_radius: float) -> None:
        """Check that ``num_agents`` robots of ``robot_radius`` fit this world's nodes.

        Raises:
          WorldError: a node lies inside (or within a radius of) an obstacle or off the arena, or there
            are fewer start nodes (per group) than agents.
        """
        if num_agents < 1:
            raise WorldError(self.source, "agents", f"need at least one agent, got {num_agents}")
        if robot_radius <= 0:
            raise WorldError(self.source, "robot.radius", f"must be positive, got {robot_radius}")
        nodes = self.all_nodes()
        clear = self.clearance(nodes)
        for (x, y), c in zip(nodes, clear, strict=True):
            if not (0 < x < self.width and 0 < y < self.height):
                raise WorldError(
                    self.source, "nodes", f"node ({x:g}, {y:g}) lies outside the arena"
                )
            if c < robot_radius:
                raise WorldError(
                    self.source,
                    "nodes",
                    f"node ({x:g}, {y:g}) is {c:.3f} m from an obstacle, less than the robot radius "
                    f"{robot_radius:g} m (a start or goal inside an obstacle)",
                )
        if self.pairing == "random":
            if len(self.nodes) < num_agents + 1:
                raise WorldError(
                    self.source,
                    "nodes",
                    f"{num_agents} agents need at least {num_agents + 1} nodes (one free to move to), "
                    f"the world has {len(self.nodes)}",
                )
        else:
            for g, group in enumerate(self.groups):
                members = len(range(g, num_agents, len(self.groups)))
                if len(group.starts) < members:
                    raise WorldError(
                        self.source,
                        f"groups[{g}].starts",
                        f"{members} agents in this group but only {len(group.starts)} start nodes",
                    )
        starts = self.start_nodes()
        d = np.hypot(*(starts[:, None, :] - starts[None, :, :]).transpose(2, 0, 1))
        np.fill_diagonal(d, np.inf)
        if starts.shape[0] > 1 and d.min() < 2 * robot_radius:
            i, j = np.unravel_index(np.argmin(d), d.shape)
            raise WorldError(
                self.source,
                "nodes",
                f"start nodes {tuple(starts[i])} and {tuple(starts[j])} are closer than one robot "
                f"diameter ({2 * robot_radius:g} m): robots starting there would overlap",
            )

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
                    "angle": math.degrees(b.angle),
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

    def save(self, path: str | Path) -> None:
        """Write the world as YAML in the file schema."""
        Path(path).write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))


# ----------------------------------------------------------------------------------------------
# Parsing


def _num(
    src: str, field: str, value: Any, *, positive: bool = False, nonneg: bool = False
) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise WorldError(src, field, f"expected a finite number, got {value!r}")
    if positive and value <= 0:
        raise WorldError(src, field, f"must be positive, got {value!r}")
    if nonneg and value < 0:
        raise WorldError(src, field, f"must not be negative, got {value!r}")
    return float(value)


def _point(src: str, field: str, value: Any) -> tuple[float, float]:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise WorldError(src, field, f"expected a point [x, y], got {value!r}")
    return (_num(src, f"{field}[0]", value[0]), _num(src, f"{field}[1]", value[1]))


def _points(src: str, field: str, value: Any, min_len: int = 1) -> tuple[tuple[float, float], ...]:
    if not isinstance(value, list | tuple) or len(value) < min_len:
        raise WorldError(
            src, field, f"expected a list of at least {min_len} points [x, y], got {value!r}"
        )
    return tuple(_point(src, f"{field}[{i}]", p) for i, p in enumerate(value))


def _require(src: str, d: dict, key: str, where: str = "") -> Any:
    if key not in d:
        raise WorldError(src, f"{where}{key}", "required field is missing")
    return d[key]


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


def world_from_dict(d: Any, source: str = "<memory>") -> World:
    """Parse and check a world in the file schema; errors name ``source`` and the field."""
    src = source
    if not isinstance(d, dict):
        raise WorldError(src, "<root>", f"expected a mapping, got {type(d).__name__}")
    known = {
        "name",
        "description",
        "arena",
        "obstacles",
        "pairing",
        "nodes",
        "groups",
        "agents",
        "wall_height",
    }
    unknown = sorted(set(d) - known)
    if unknown:
        raise WorldError(src, unknown[0], f"unknown field (known: {', '.join(sorted(known))})")
    name = d.get("name") or Path(source).stem
    if not isinstance(name, str):
        raise WorldError(src, "name", f"expected a string, got {name!r}")
    arena = _require(src, d, "arena")
    if not isinstance(arena, dict):
        raise WorldError(src, "arena", f"expected a mapping with width and height, got {arena!r}")
    width = _num(src, "arena.width", _require(src, arena, "width", "arena."), positive=True)
    height = _num(src, "arena.height", _require(src, arena, "height", "arena."), positive=True)
    wall_t = _num(src, "arena.wall_thickness", arena.get("wall_thickness", 0.1), positive=True)
    wall_height = _num(src, "wall_height", d.get("wall_height", 0.5), positive=True)

    boxes: list[Box] = boundary_boxes(width, height, wall_t) if arena.get("boundary", True) else []
    circles: list[Circle] = []
    obstacles = d.get("obstacles", []) or []
    if not isinstance(obstacles, list):
        raise WorldError(src, "obstacles", f"expected a list, got {obstacles!r}")
    for i, ob in enumerate(obstacles):
        f = f"obstacles[{i}]"
        if not isinstance(ob, dict):
            raise WorldError(src, f, f"expected a mapping, got {ob!r}")
        kind = ob.get("type")
        if kind == "box":
            center = _point(src, f"{f}.center", _require(src, ob, "center", f"{f}."))
            size = _point(src, f"{f}.size", _require(src, ob, "size", f"{f}."))
            if size[0] <= 0 or size[1] <= 0:
                raise WorldError(src, f"{f}.size", f"sizes must be positive, got {list(size)}")
            angle = math.radians(_num(src, f"{f}.angle", ob.get("angle", 0.0)))
            boxes.append(Box(center, size, angle))
        elif kind == "circle":
            center = _point(src, f"{f}.center", _require(src, ob, "center", f"{f}."))
            radius = _num(src, f"{f}.radius", _require(src, ob, "radius", f"{f}."), positive=True)
            circles.append(Circle(center, radius))
        elif kind in ("polyline", "polygon"):
            pts = _points(src, f"{f}.points", _require(src, ob, "points", f"{f}."), min_len=2)
            thick = _num(src, f"{f}.thickness", ob.get("thickness", 0.1), positive=True)
            closed = kind == "polygon" or bool(ob.get("closed", False))
            seq = list(pts) + ([pts[0]] if closed else [])
            for a, b in zip(seq[:-1], seq[1:], strict=True):
                if a != b:
                    boxes.append(segment_box(a, b, thick))
        else:
            raise WorldError(
                src, f"{f}.type", f"unknown obstacle type {kind!r} (box, circle, polyline, polygon)"
            )

    pairing = d.get("pairing", "groups" if "groups" in d else "random")
    if pairing not in PAIRINGS:
        raise WorldError(
            src, "pairing", f"unknown pairing {pairing!r} (one of {', '.join(PAIRINGS)})"
        )
    nodes: tuple[tuple[float, float], ...] = ()
    groups: list[Group] = []
    if pairing == "random":
        nodes = _points(src, "nodes", _require(src, d, "nodes"), min_len=2)
    else:
        raw = _require(src, d, "groups")
        if not isinstance(raw, list) or not raw:
            raise WorldError(src, "groups", f"expected a non-empty list of groups, got {raw!r}")
        for g, gr in enumerate(raw):
            if not isinstance(gr, dict):
                raise WorldError(src, f"groups[{g}]", f"expected a mapping, got {gr!r}")
            starts = _points(
                src, f"groups[{g}].starts", _require(src, gr, "starts", f"groups[{g}].")
            )
            goals = _points(src, f"groups[{g}].goals", _require(src, gr, "goals", f"groups[{g}]."))
            groups.append(Group(starts, goals))

    agents = d.get("agents", None)
    if agents is None:
        counts = (min(len(nodes) - 1, 4) if pairing == "random" else len(groups),)
    else:
        agents = agents if isinstance(agents, list) else [agents]
        if not agents:
            raise WorldError(src, "agents", "expected an agent count or a list of counts")
        for i, a in enumerate(agents):
            if isinstance(a, bool) or not isinstance(a, int) or a < 1:
                raise WorldError(src, f"agents[{i}]", f"expected a positive integer, got {a!r}")
        counts = tuple(agents)
    return World(
        name=name,
        width=width,
        height=height,
        boxes=tuple(boxes),
        circles=tuple(circles),
        pairing=pairing,
        nodes=nodes,
        groups=tuple(groups),
        agent_counts=counts,
        description=str(d.get("description", "")),
        wall_height=wall_height,
        source=source,
    )


def load_world_file(path: str | Path) -> World:
    """Read a world file (YAML or JSON)."""
    path = Path(path)
    if not path.is_file():
        raise WorldError(str(path), "<file>", "no such file")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise WorldError(str(path), "<syntax>", f"not valid YAML/JSON: {e}") from None
    return world_from_dict(data, source=str(path))
