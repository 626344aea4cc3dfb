"""ROS map_server map import: thresholds, rectangle cover, node sampling and errors."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from mjnav.errors import WorldError
from mjnav.paths import MAPS_DIR
from mjnav.worlds.grid import occupancy_grid, reachable, world_to_cell
from mjnav.worlds.ros_map import load_ros_map, occupied_rectangles, read_ros_occupancy

EXAMPLE = MAPS_DIR / "example.yaml"


def _raster(rects: list[tuple[int, int, int, int]], shape: tuple[int, int]) -> np.ndarray:
    """Count how many rectangles cover each cell."""
    count = np.zeros(shape, int)
    for r0, c0, r1, c1 in rects:
        assert r0 < r1 and c0 < c1
        count[r0:r1, c0:c1] += 1
    return count


def test_rectangles_exactly_cover_random_masks() -> None:
    rng = np.random.default_rng(0)
    for _ in range(40):
        shape = (int(rng.integers(1, 25)), int(rng.integers(1, 25)))
        occ = rng.random(shape) < rng.uniform(0, 1)
        count = _raster(occupied_rectangles(occ), shape)
        np.testing.assert_array_equal(count, occ.astype(int))  # covered once, nothing else


def test_rectangles_merge_blocks() -> None:
    occ = np.zeros((6, 8), bool)
    occ[1:5, 2:6] = True  # one block -> one rectangle
    occ[0, :] = True  # a full row
    assert occupied_rectangles(occ) == [(0, 0, 1, 8), (1, 2, 5, 6)]
    assert occupied_rectangles(np.zeros((3, 3), bool)) == []


def _write_map(tmp_path: Path, pixels: np.ndarray, **meta: object) -> Path:
    Image.fromarray(pixels.astype(np.uint8), "L").save(tmp_path / "m.pgm")
    fields = {"image": "m.pgm", "resolution": 0.1, "origin": [1.0, 2.0, 0.0], **meta}
    lines = [f"{k}: {v}" for k, v in fields.items()]
    path = tmp_path / "m.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_thresholds_unknown_and_negate(tmp_path: Path) -> None:
    # Row 0 of the image is the top of the map: free, occupied, unknown (p = 0.196 and 0.216).
    px = np.array([[254, 0, 205, 200], [254, 254, 254, 254]])
    free, meta = read_ros_occupancy(_write_map(tmp_path, px))
    assert meta["mode"] == "trinary" and meta["resolution"] == 0.1
    # World orientation: the image's bottom row becomes row 0.
    np.testing.assert_array_equal(free, [[1, 1, 1, 1], [1, 0, 0, 0]])
    free, _ = read_ros_occupancy(_write_map(tmp_path, px, negate=1))
    np.testing.assert_array_equal(free, [[0, 0, 0, 0], [0, 1, 0, 0]])
    free, _ = read_ros_occupancy(_write_map(tmp_path, px, free_thresh=0.25, occupied_thresh=0.5))
    np.testing.assert_array_equal(free[1], [1, 0, 1, 1])  # both greys are now below free_thresh
    free, _ = read_ros_occupancy(_write_map(tmp_path, px, mode="scale"))
    np.testing.assert_array_equal(free[1], [1, 0, 0, 0])


def test_synthetic_map_world(tmp_path: Path) -> None:
    px = np.full((30, 40), 254)
    px[:, 20] = 0  # a wall down the middle with a gap
    px[12:18, 20] = 254
    px[0, :] = 205  # unknown strip on top: an obstacle
    w = load_ros_map(_write_map(tmp_path, px), num_nodes=6, seed=3)
    assert (w.width, w.height) == pytest.approx((4.0, 3.0))
    assert w.pairing == "random" and len(w.nodes) == 6
    assert w.agent_counts == (5,)
    # The boxes (boundary walls aside) rasterise back to exactly the non-free pixels.
    grid, _, _ = occupancy_grid(w, 0.1)
    free, _ = read_ros_occupancy(tmp_path / "m.yaml")
    np.testing.assert_array_equal(grid, ~free)
    assert len(w.boxes) == 4 + 3  # unknown row + two wall pieces
    assert "x0=1" in w.description and "y0=2" in w.description


def test_given_nodes_that_cannot_reach_each_other(tmp_path: Path) -> None:
    px = np.full((30, 40), 254)
    px[:, 20] = 0  # a wall down the middle, no gap
    path = _write_map(tmp_path, px)  # origin (1, 2): world point p is map point p + (1, 2)
    with pytest.raises(WorldError) as info:
        load_ros_map(path, nodes=[(1.5, 3.0), (2.5, 4.0), (4.5, 3.5)])
    e = info.value
    assert e.field == "nodes[2]" and "cannot be reached from nodes[0] (0.5, 1)" in e.message
    assert e.message.endswith("(map frame (4.5, 3.5))")
    # Sampled nodes avoid the problem: they all lie on the larger side.
    w = load_ros_map(path, num_nodes=3)
    assert len({x < 2.0 for x, _ in w.nodes}) == 1


def test_example_map_imports() -> None:
    w = load_ros_map(EXAMPLE)
    assert w.name == "example" and (w.width, w.height) == pytest.approx((10.0, 8.0))
    assert len(w.nodes) == 16 and len(w.boxes) < 60
    w.validate_for(w.default_agents, 0.176)
    assert w.clearance(np.asarray(w.nodes)).min() >= 0.176 + 0.2
    grid, origin, res = occupancy_grid(w, 0.05, inflate=0.176)
    cells = world_to_cell(np.asarray(w.nodes), origin, res)
    mask = reachable(grid, cells[0])
    assert mask[cells[:, 0], cells[:, 1]].all()
    assert load_ros_map(EXAMPLE) == w  # deterministic from the seed
    assert load_ros_map(EXAMPLE, seed=1).nodes != w.nodes


def test_given_nodes_are_in_the_map_frame() -> None:
    # The example's origin is (-2, -1.5): map point (0, 0) is world point (2, 1.5).
    w = load_ros_map(EXAMPLE, nodes=[(0.0, 0.0), (1.0, 3.0), (5.0, 1.5)], agents=[1, 2])
    np.testing.assert_allclose(w.nodes, [(2.0, 1.5), (3.0, 4.5), (7.0, 3.0)])
    assert w.agent_counts == (1, 2)
    with pytest.raises(WorldError) as info:
        load_ros_map(EXAMPLE, nodes=[(0.0, 0.0), (0.8, 3.7)])  # inside the table
    assert info.value.field == "nodes[1]" and "inside an obstacle" in info.value.message


def test_rotated_origin(tmp_path: Path) -> None:
    px = np.full((30, 40), 254)
    path = _write_map(tmp_path, px, origin="[1.0, 2.0, 1.5707963267948966]")
    # World point p maps to R(90 deg) p + (1, 2): (0.5, 0.5) -> (0.5, 2.5), (3.5, 2.5) -> (-1.5, 5.5).
    w = load_ros_map(path, nodes=[(0.5, 2.5), (-1.5, 5.5)], agents=1)
    np.testing.assert_allclose(w.nodes, [(0.5, 0.5), (3.5, 2.5)], atol=1e-9)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"resolution": None}, "resolution"),
        ({"image": None}, "image"),
        ({"origin": None}, "origin"),
        ({"resolution": -0.05}, "resolution"),
        ({"origin": [0.0, 0.0]}, "origin"),
        ({"mode": "fancy"}, "mode"),
        ({"negate": 2}, "negate"),
        ({"occupied_thresh": 1.5}, "occupied_thresh"),
        ({"free_thresh": 0.9}, "free_thresh"),
        ({"image": "missing.pgm"}, "image"),
    ],
)
def test_bad_fields(tmp_path: Path, change: dict, field: str) -> None:
    Image.fromarray(np.full((10, 10), 254, np.uint8), "L").save(tmp_path / "m.pgm")
    fields = {"image": "m.pgm", "resolution": 0.1, "origin": [0.0, 0.0, 0.0]}
    fields.update(change)
    path = tmp_path / "m.yaml"
    path.write_text("".join(f"{k}: {v}\n" for k, v in fields.items() if v is not None))
    with pytest.raises(WorldError) as info:
        load_ros_map(path)
    assert info.value.field == field and info.value.source == str(path)


def test_missing_and_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(WorldError) as info:
        load_ros_map(tmp_path / "none.yaml")
    assert info.value.field == "" and "no such file" in str(info.value)
    (tmp_path / "m.pgm").write_bytes(b"this is not an image")
    path = tmp_path / "m.yaml"
    path.write_text("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    with pytest.raises(WorldError) as info:
        load_ros_map(path)
    assert info.value.field == "image" and "cannot read" in info.value.message
    path.write_text("- just\n- a list\n")
    with pytest.raises(WorldError) as info:
        load_ros_map(path)
    assert info.value.field == "" and str(info.value) == f"{path}: expected a mapping, got list"


def test_too_many_nodes_for_the_free_space(tmp_path: Path) -> None:
    px = np.full((12, 12), 254)  # 1.2 x 1.2 m
    with pytest.raises(WorldError) as info:
        load_ros_map(_write_map(tmp_path, px), num_nodes=10)
    assert info.value.field == "nodes"


def test_too_many_nodes_names_the_agents_that_fit() -> None:
    with pytest.raises(WorldError) as info:
        load_ros_map(EXAMPLE, num_nodes=1500)
    e = info.value
    m = re.search(r"only (\d+) of 1500 nodes .* at most (\d+) agents fit this map", e.message)
    assert m and int(m.group(2)) == int(m.group(1)) - 1, e.message
    fit = int(m.group(1))
    # What the message proposes does load.
    w = load_ros_map(EXAMPLE, num_nodes=fit, agents=fit - 1)
    assert len(w.nodes) == fit and w.agent_counts == (fit - 1,)
    assert f"(nodes={fit}, agents={fit - 1})" in e.message


def test_a_map_without_free_space_says_so(tmp_path: Path) -> None:
    with pytest.raises(WorldError) as info:
        load_ros_map(_write_map(tmp_path, np.full((20, 20), 0)))  # every pixel occupied
    assert info.value.field == "nodes" and "the map has no free cells" in info.value.message
    assert "only 0 of" not in info.value.message
    with pytest.raises(WorldError) as info:
        load_ros_map(_write_map(tmp_path, np.full((20, 20), 205)))  # every pixel unknown
    assert "no free cells" in info.value.message
    px = np.full((20, 20), 0)
    px[::2, ::2] = 254  # free cells, but none a robot fits in
    with pytest.raises(WorldError) as info:
        load_ros_map(_write_map(tmp_path, px))
    assert "no free area of the map is wide enough" in info.value.message


@pytest.mark.parametrize(
    ("shape", "resolution", "field", "size"),
    [
        ((60, 80), 10.0, "resolution", "800 x 600 m world (80 x 60 cells)"),  # 10 for 0.1
        ((20, 4000), 0.1, "image", "400 x 2 m world (4000 x 20 cells)"),
    ],
)
def test_implausible_map_sizes_are_refused(
    tmp_path: Path, shape: tuple[int, int], resolution: float, field: str, size: str
) -> None:
    path = _write_map(tmp_path, np.full(shape, 254), resolution=resolution)
    with pytest.raises(WorldError) as info:
        load_ros_map(path)
    e = info.value
    assert e.source == str(path) and e.field == field
    assert f"{resolution:g} m per cell makes a {size}" in e.message
