"""Import of ROS ``map_server`` occupancy maps (a YAML file plus a PGM/PNG image) as worlds.

The map is thresholded as ``map_server`` does, every non-free cell becomes part of an obstacle, and
the occupied cells are merged into a small set of axis-aligned rectangles (boxes) so the ray caster
and the physics handle the map like any hand-written world.

Frames: the world's arena is the image extent, ``[0, columns * resolution] x [0, rows *
resolution]``, with ``x`` along image columns and ``y`` up (image rows are flipped, row 0 of the
image being the top). ROS puts the image's lower-left corner at the map-frame pose ``origin = [x0,
y0, yaw]``, so a world point ``p`` is the map-frame point ``R(yaw) p + (x0, y0)``; the description of
the world records that transform.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, UnidentifiedImageError

from mjnav.errors import WorldError
from mjnav.worlds.geometry import plain, plain_point
from mjnav.worlds.grid import inflate_grid, sample_nodes
from mjnav.worlds.schema import ROBOT_RADIUS, Box, World, boundary_boxes, read_yaml

MODES = ("trinary", "scale", "raw")

# Plausible maps: a cell of at most MAX_RESOLUTION m (ROS maps are typically 0.05 m per cell; a
# coarser cell is wider than the robot) and at most MAX_SIDE m a side (beyond that the planning
# grids, distance fields and drawings of a world take gigabytes: a 10 m/cell typo for 0.1 made an
# 800 x 600 m world that took 21 s and 4.4 GB to draw).
MAX_RESOLUTION = 1.0
MAX_SIDE = 300.0

# The fields of a map_server map YAML; a YAML with none of a world file's ``arena`` and some of
# these is read as a map.
MAP_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode")


def is_ros_map(data: Any) -> bool:
    """Whether parsed YAML ``data`` is a ROS ``map_server`` map rather than a world file."""
    return isinstance(data, dict) and "arena" not in data and any(k in data for k in MAP_KEYS)


def occupied_rectangles(occupied: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Cover the True cells of a boolean grid exactly with disjoint axis-aligned rectangles.

    Greedy merge in two passes: each row is cut into maximal runs of occupied cells, then a run
    that repeats with exactly the same column span in the next row extends the rectangle started
    above it (vertical stacking); a run that does not continue closes its rectangle. Every occupied
    cell lies in exactly one rectangle. The result is not the minimum cover (that is NP-hard in
    general) but walls, furniture and the unknown outside of a building map compress to few
    rectangles, in O(cells) time.

    Args:
      occupied: ``bool[rows, cols]``.

    Returns:
      Rectangles ``(row0, col0, row1, col1)`` covering rows ``row0 .. row1 - 1`` and columns
      ``col0 .. col1 - 1``, sorted.
    """
    occ = np.asarray(occupied, bool)
    rows, cols = occ.shape
    rects: list[tuple[int, int, int, int]] = []
    open_rects: dict[tuple[int, int], int] = {}  # (col0, col1) of a run -> row its rectangle began
    padded = np.zeros(cols + 2, np.int8)
    for r in range(rows + 1):
        if r < rows:
            padded[1:-1] = occ[r]
            edges = np.flatnonzero(np.diff(padded))
            runs = set(zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True))
        else:
            runs = set()
        for key in [k for k in open_rects if k not in runs]:
            rects.append((open_rects.pop(key), key[0], r, key[1]))
        for key in runs:
            open_rects.setdefault(key, r)
    return sorted(rects)


def _field(src: str, meta: dict, key: str) -> Any:
    if key not in meta:
        raise WorldError(src, key, "required field is missing")
    return meta[key]


def _number(src: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise WorldError(src, key, f"expected a finite number, got {plain(value)}")
    return float(value)


def _parse_meta(path: Path) -> dict[str, Any]:
    """Read and check the map YAML; returns the normalised fields."""
    src = str(path)
    meta = read_yaml(path)
    if not isinstance(meta, dict):
        raise WorldError(src, "", f"expected a mapping, got {type(meta).__name__}")
    image = _field(src, meta, "image")
    if not isinstance(image, str) or not image:
        raise WorldError(src, "image", f"expected an image file name, got {plain(image)}")
    resolution = _number(src, "resolution", _field(src, meta, "resolution"))
    if resolution <= 0:
        raise WorldError(src, "resolution", f"must be positive, got {resolution:g}")
    origin = _field(src, meta, "origin")
    if not isinstance(origin, list | tuple) or len(origin) != 3:
        raise WorldError(src, "origin", f"expected [x, y, yaw], got {plain(origin)}")
    origin = [_number(src, f"origin[{i}]", v) for i, v in enumerate(origin)]
    negate = meta.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise WorldError(src, "negate", f"expected 0 or 1, got {plain(negate)}")
    occ_th = _number(src, "occupied_thresh", meta.get("occupied_thresh", 0.65))
    free_th = _number(src, "free_thresh", meta.get("free_thresh", 0.196))
    if not 0.0 <= occ_th <= 1.0:
        raise WorldError(src, "occupied_thresh", f"must lie in [0, 1], got {occ_th:g}")
    if not 0.0 <= free_th <= occ_th:
        raise WorldError(
            src, "free_thresh", f"must lie in [0, occupied_thresh={occ_th:g}], got {free_th:g}"
        )
    mode = meta.get("mode", "trinary")
    if mode not in MODES:
        raise WorldError(src, "mode", f"unknown mode {plain(mode)} (one of {', '.join(MODES)})")
    image_path = Path(image) if Path(image).is_absolute() else path.parent / image
    return {
        "image": image_path,
        "resolution": resolution,
        "origin": origin,
        "negate": bool(negate),
        "occupied_thresh": occ_th,
        "free_thresh": free_th,
        "mode": mode,
    }


def _read_image(src: str, image_path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Pixel values in [0, 255] (channel mean, as ``map_server``) and alpha (None if opaque)."""
    if not image_path.is_file():
        raise WorldError(src, "image", f"image file {image_path} not found")
    try:
        with Image.open(image_path) as img:
            img.load()
            if img.mode == "P":
                img = img.convert("RGBA")
            if img.mode.startswith("I;16"):
                # 16-bit PGM: rescale to the 8-bit range the thresholds are defined on.
                values = np.asarray(img, np.float64) / 257.0
                return values, None
            if img.mode in ("1", "I", "F"):
                img = img.convert("L")
            arr = np.asarray(img, np.float64)
    except (UnidentifiedImageError, OSError, ValueError) as e:
        raise WorldError(src, "image", f"cannot read image {image_path}: {e}") from None
    if arr.ndim == 2:
        return arr, None
    bands = img.getbands()
    alpha = arr[..., bands.index("A")] if "A" in bands else None
    color = [i for i, b in enumerate(bands) if b != "A"]
    return arr[..., color].mean(axis=-1), alpha


def _check_size(src: str, meta: dict[str, Any], cols: int, rows: int) -> None:
    """Refuse an implausible map (:data:`MAX_RESOLUTION`, :data:`MAX_SIDE`), naming the file, the
    resolution and the world it would make."""
    res = meta["resolution"]
    width, height = cols * res, rows * res
    made = f"{res:g} m per cell makes a {width:g} x {height:g} m world ({cols} x {rows} cells)"
    if res > MAX_RESOLUTION:
        raise WorldError(
            src,
            "resolution",
            f"{made}: a cell is at most {MAX_RESOLUTION:g} m for a robot world (ROS maps are "
            "typically 0.05 m per cell; is the resolution in metres per cell?)",
        )
    if max(width, height) > MAX_SIDE:
        raise WorldError(
            src,
            "image",
            f"{made}: at most {MAX_SIDE:g} m a side is supported (crop the map to the area the "
            "robots drive in)",
        )


def _too_few_nodes(
    meta: dict[str, Any], free: np.ndarray, fit: int, wanted: int, robot_radius: float
) -> str:
    """Why fewer than ``wanted`` nodes fit, and how many agents do (``fit`` nodes were found when
    asked for that many)."""
    clearance = f"{robot_radius + 0.2:g} m clearance"
    if not free.any():
        return (
            f"the map has no free cells (every pixel is occupied or unknown at free_thresh "
            f"{meta['free_thresh']:g}{' with negate' if meta['negate'] else ''}), so no node fits"
        )
    if fit == 0:
        return (
            f"no free area of the map is wide enough for a node ({clearance} for a robot of "
            f"radius {robot_radius:g} m), so no node fits"
        )
    if fit < 2:
        return (
            f"only 1 of {wanted} nodes with {clearance} fits the largest connected free area; "
            "a world needs at least 2 (one agent and a node to move to)"
        )
    return (
        f"only {fit} of {wanted} nodes with {clearance} fit the largest connected free area: "
        f"at most {fit - 1} agents fit this map (nodes={fit}, agents={fit - 1})"
    )


def read_ros_occupancy(yaml_path: str | Path) -> tuple[np.ndarray, dict[str, Any]]:
    """The free-space mask of a ROS map and its parsed metadata.

    Thresholding follows ``map_server``: with ``p = (255 - v) / 255`` (``v / 255`` when ``negate``),
    a cell is occupied if ``p > occupied_thresh``, free if ``p < free_thresh`` and unknown otherwise
    (also unknown in ``scale`` mode: a pixel that is not fully opaque). In ``raw`` mode the pixel
    value is the occupancy in percent (0..100, anything else unknown) and ``p = v / 100``. Unknown
    cells are treated as obstacles, as are occupied ones.

    Returns:
      ``(free, meta)``: ``free`` is ``bool[rows, cols]`` in world orientation (row 0 = bottom of the
      map, i.e. the image flipped vertically).
    """
    path = Path(yaml_path)
    meta = _parse_meta(path)
    values, alpha = _read_image(str(path), meta["image"])
    if meta["mode"] == "raw":
        v = np.round(values)
        known = (v >= 0) & (v <= 100)
        free = known & (v / 100.0 < meta["free_thresh"])
    else:
        p = values / 255.0 if meta["negate"] else (255.0 - values) / 255.0
        free = p < meta["free_thresh"]
        if meta["mode"] == "scale" and alpha is not None:
            free &= alpha >= 255
    return free[::-1].copy(), meta


def map_digits(resolution: float) -> int:
    """Decimals that keep a map's coordinates to a thousandth of a cell: every box corner and centre
    is a multiple of half a cell, so rounding to these only drops float noise (``2.8000000000000003``
    -> ``2.8`` at 0.05 m per cell, 5 decimals)."""
    return max(0, math.ceil(-math.log10(resolution))) + 3


def load_ros_map(
    yaml_path: str | Path,
    *,
    name: str | None = None,
    nodes: list[tuple[float, float]] | None = None,
    agents: int | list[int] | None = None,
    num_nodes: int | None = None,
    seed: int = 0,
    robot_radius: float = ROBOT_RADIUS,
) -> World:
    """Import a ROS ``map_server`` map as a world with random pairing.

    Coordinates are rounded to :func:`map_digits` of the resolution (the file a user edits shows
    ``2.8``, not ``2.8000000000000003``).

    Args:
      yaml_path: the map YAML (``image``, ``resolution``, ``origin`` required; ``negate``,
        ``occupied_thresh``, ``free_thresh``, ``mode`` default to 0, 0.65, 0.196, trinary).
      name: world name; default the YAML file's stem.
      nodes: start/goal nodes in the ROS map frame (as read off RViz); sampled when None.
      agents: agent count(s) the world is meant for; default ``min(8, nodes - 1)``.
      num_nodes: number of nodes to sample when ``nodes`` is None; default 16, or
        ``max(agents + 2, ceil(1.5 * agents))`` when that is more (for the largest agent count).
      seed: seed of the node sampling (same seed, same nodes).
      robot_radius: the nodes must be usable by robots of this radius; sampled nodes keep a
        clearance of ``robot_radius + 0.2`` m and are mutually reachable.

    Raises:
      WorldError: missing/unreadable YAML or image, missing or bad field, nodes that do not fit.
    """
    path = Path(yaml_path)
    free, meta = read_ros_occupancy(path)
    rows, cols = free.shape
    _check_size(str(path), meta, cols, rows)
    world = _obstacle_world(path, free, meta, name)
    if nodes is not None:
        pts = _map_frame_nodes(str(path), nodes, meta)
    else:
        pts = _sample_map_nodes(world, free, meta, agents, num_nodes, seed, robot_radius)
    counts = _agent_counts(str(path), agents, len(pts))
    world = dataclasses.replace(world, nodes=tuple(pts), agent_counts=counts)
    _validate_map_world(world, counts, nodes, robot_radius)
    return world


def _obstacle_world(path: Path, free: np.ndarray, meta: dict[str, Any], name: str | None) -> World:
    """The world of the map's arena and obstacles (every non-free cell, merged into boxes), without
    nodes yet: what node sampling runs on."""
    res = meta["resolution"]
    digits = map_digits(res)

    def r(x: float) -> float:
        return round(x, digits)

    rows, cols = free.shape
    width, height = r(cols * res), r(rows * res)
    boxes = [
        Box(
            center=(r((c0 + c1) * res / 2), r((r0 + r1) * res / 2)),
            size=(r((c1 - c0) * res), r((r1 - r0) * res)),
        )
        for r0, c0, r1, c1 in occupied_rectangles(~free)
    ]
    walls = [
        Box((r(b.center[0]), r(b.center[1])), (r(b.size[0]), r(b.size[1])))
        for b in boundary_boxes(width, height, max(res, 0.1))
    ]
    x0, y0, yaw = meta["origin"]
    desc = (
        f"Imported from ROS map {path.name} (image {meta['image'].name}, {cols} x {rows} px at "
        f"{res:g} m, mode {meta['mode']}). Map frame of a world point p: R(yaw) p + (x0, y0) with "
        f"x0={x0:g}, y0={y0:g}, yaw={yaw:g} rad."
    )
    return World(
        name=name or path.stem,
        width=width,
        height=height,
        boxes=tuple(walls + boxes),
        circles=(),
        pairing="random",
        nodes=(),
        groups=(),
        agent_counts=(1,),
        description=desc,
        source=str(path),
    )


def _map_frame_nodes(
    src: str, nodes: list[tuple[float, float]], meta: dict[str, Any]
) -> list[tuple[float, float]]:
    """Nodes given in the ROS map frame, as world points (the inverse of ``R(yaw) p + origin``)."""
    x0, y0, yaw = meta["origin"]
    c, s = math.cos(yaw), math.sin(yaw)
    digits = map_digits(meta["resolution"])
    pts = []
    for i, p in enumerate(nodes):
        if not isinstance(p, list | tuple) or len(p) != 2:
            raise WorldError(src, f"nodes[{i}]", f"expected a point [x, y], got {plain(p)}")
        dx, dy = float(p[0]) - x0, float(p[1]) - y0
        pts.append((round(c * dx + s * dy, digits), round(-s * dx + c * dy, digits)))
    if len(pts) < 2:
        raise WorldError(src, "nodes", f"need at least 2 nodes, got {len(pts)}")
    return pts


class TooFewNodesError(WorldError):
    """Fewer start/goal nodes fit a map than were asked for: ``fit`` of ``wanted`` (a command
    says it in its own options: ``import-map --nodes``, ``--world MAP.yaml@nodes=N``)."""

    def __init__(self, source: str, message: str, fit: int, wanted: int) -> None:
        super().__init__(source, "nodes", message)
        self.fit, self.wanted = fit, wanted


def _sample_map_nodes(
    world: World,
    free: np.ndarray,
    meta: dict[str, Any],
    agents: int | list[int] | None,
    num_nodes: int | None,
    seed: int,
    robot_radius: float,
) -> list[tuple[float, float]]:
    """``num_nodes`` start/goal nodes sampled (from ``seed``) on the largest free region of the
    map, or a WorldError saying how many fit."""
    src, res = world.source, meta["resolution"]
    if num_nodes is None:
        most = max(agents) if isinstance(agents, list | tuple) and agents else agents
        most = most if isinstance(most, int) and not isinstance(most, bool) else 0
        num_nodes = max(16, most + 2, math.ceil(1.5 * most))
    if num_nodes < 2:
        raise WorldError(src, "nodes", f"need at least 2 nodes, got {num_nodes}")
    # Inflating the map's own cells (not world.clearance over every rectangle) keeps this fast
    # on large maps. A free cell centre then keeps radius + margin from every occupied cell
    # (whose corner is up to sqrt(2)/2 cells from its centre), and a margin of half a cell makes
    # the straight steps between free cell centres collision-free too.
    margin = max(0.05, res / 2)
    blocked = inflate_grid(~free, (robot_radius + margin) / res + math.sqrt(0.5))

    def sample(count: int) -> list[tuple[float, float]]:
        return sample_nodes(
            world,
            count,
            rng=np.random.default_rng(seed),
            min_clearance=robot_radius + 0.2,
            min_spacing=max(0.8, 2 * robot_radius + 0.3),
            blocked=blocked,
            resolution=res,
            candidates=max(3000, 40 * count),
        )

    pts = sample(num_nodes)
    if len(pts) < num_nodes:
        # The most nodes that do fit (asked for that many, with the same seed): fewer
        # candidates are drawn for fewer nodes, so it is tried rather than assumed.
        fit = len(pts)
        while fit >= 2 and (got := len(sample(fit))) < fit:
            fit = got
        raise TooFewNodesError(
            src, _too_few_nodes(meta, free, fit, num_nodes, robot_radius), fit, num_nodes
        )
    return [(round(x, 3), round(y, 3)) for x, y in pts]


def _agent_counts(src: str, agents: int | list[int] | None, num_nodes: int) -> tuple[int, ...]:
    """The world's agent counts: ``agents`` checked, or ``min(8, nodes - 1)``."""
    if agents is None:
        return (max(1, min(8, num_nodes - 1)),)
    counts = tuple(agents) if isinstance(agents, list | tuple) else (agents,)
    for i, a in enumerate(counts):
        if isinstance(a, bool) or not isinstance(a, int) or a < 1:
            raise WorldError(src, f"agents[{i}]", f"expected a positive integer, got {plain(a)}")
    return counts


def _validate_map_world(
    world: World,
    counts: tuple[int, ...],
    nodes: list[tuple[float, float]] | None,
    robot_radius: float,
) -> None:
    """The world's checks for each agent count; a node given in the map frame is named in it."""
    try:
        for k in counts:
            # Sampled nodes lie on one reachable region of the map's own inflated grid already.
            world.validate_for(k, robot_radius, check_reachable=nodes is not None)
    except WorldError as e:
        if nodes is None or not e.field.startswith("nodes["):
            raise
        # Messages give world positions; name the map-frame point the user wrote as well.
        i = int(e.field[len("nodes[") : e.field.index("]")])
        raise WorldError(
            e.source, e.field, f"{e.message} (map frame {plain_point(nodes[i])})"
        ) from None
