"""get_world: ROS map_server maps wherever a world is named, with ``@key=value`` import options."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from mjnav.errors import WorldError
from mjnav.paths import MAPS_DIR
from mjnav.worlds import get_world
from mjnav.worlds.resolve import split_options
from mjnav.worlds.ros_map import is_ros_map, load_ros_map

EXAMPLE = MAPS_DIR / "example.yaml"


def test_a_map_yaml_is_a_world() -> None:
    w = get_world(str(EXAMPLE))
    assert w == load_ros_map(EXAMPLE)  # detected by its fields, imported with the defaults
    assert w.name == "example" and (w.width, w.height) == (10.0, 8.0) and len(w.nodes) == 16


def test_map_options() -> None:
    w = get_world(f"{EXAMPLE}@nodes=12,agents=5,seed=3")
    assert w.name == "example@nodes=12,agents=5,seed=3"
    assert len(w.nodes) == 12 and w.agent_counts == (5,)
    assert w.nodes == load_ros_map(EXAMPLE, num_nodes=12, agents=5, seed=3).nodes
    assert w.nodes != get_world(f"{EXAMPLE}@nodes=12,agents=5").nodes  # seed 0 differs
    # Many agents raise the default node count with them (at least 1.5 nodes per agent).
    assert len(get_world(f"{EXAMPLE}@agents=12").nodes) == 18


@pytest.mark.parametrize(
    ("suffix", "field", "needle"),
    [
        ("@colour=red", "", "unknown map option 'colour'"),
        ("@nodes=many", "nodes", "expected an integer >= 2, got 'many'"),
        ("@nodes=1", "nodes", "integer >= 2"),
        ("@agents=0", "agents", "integer >= 1"),
        ("@seed=4294967296", "seed", "< 2**32"),
        ("@nodes=200", "nodes", "of 200 nodes"),  # more than the free space holds
        ("@nodes=4,nodes=5", "", "map option 'nodes' is given twice"),
        # Not key=value pairs after an existing map: the options are at fault, not the world name.
        ("@garbage", "", "bad map options 'garbage': option 'garbage' has no value"),
        ("@agents=2,,nodes=8", "", "bad map options 'agents=2,,nodes=8': an empty option"),
        ("@agents=2,", "", "an empty option"),
        ("@", "", "nothing follows the @"),
        ("@a=b=c", "", "option 'a=b=c' is not key=value"),
    ],
)
def test_bad_map_options(suffix: str, field: str, needle: str) -> None:
    with pytest.raises(WorldError) as info:
        get_world(f"{EXAMPLE}{suffix}")
    assert info.value.field == field and needle in info.value.message
    text = str(info.value)
    assert str(EXAMPLE) in text and "<options>" not in text and "unknown world" not in text


def test_options_after_a_missing_map_say_the_file_is_missing() -> None:
    with pytest.raises(WorldError, match=r"^no_such_map.yaml: no such file$"):
        get_world("no_such_map.yaml@garbage")


def test_options_on_a_world_are_refused() -> None:
    with pytest.raises(WorldError, match="options are for ROS map_server maps"):
        get_world(str(MAPS_DIR.parent / "worlds" / "tube.yaml") + "@nodes=4")
    with pytest.raises(WorldError, match="follow a ROS map's .yaml path"):
        get_world("tube@nodes=4")


def test_paths_with_an_at_sign(tmp_path: Path) -> None:
    folder = tmp_path / "user@host"
    folder.mkdir()
    for name in ("example.yaml", "example.pgm"):
        shutil.copy(MAPS_DIR / name, folder / name)
    assert split_options(str(folder / "example.yaml")) == (str(folder / "example.yaml"), {})
    assert get_world(str(folder / "example.yaml")).nodes == get_world(str(EXAMPLE)).nodes
    assert len(get_world(f"{folder / 'example.yaml'}@nodes=10").nodes) == 10
    assert split_options("a@b") == ("a@b", {})  # not key=value: part of the name


def test_detection_by_fields() -> None:
    assert is_ros_map({"image": "m.pgm", "resolution": 0.05, "origin": [0, 0, 0]})
    assert is_ros_map({"free_thresh": 0.2})  # a map missing fields: reported as a map
    assert not is_ros_map({"arena": {"width": 1, "height": 1}, "image": "x"})
    assert not is_ros_map([1, 2])


def test_a_map_missing_fields_says_so(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    path.write_text("image: m.pgm\nfree_thresh: 0.2\n")
    with pytest.raises(WorldError) as info:
        get_world(str(path))
    assert info.value.field == "resolution" and "required field is missing" in info.value.message


def test_composes_with_train_world_specs() -> None:
    from mjnav.learn.config import parse_world_spec

    name, agents, instances = parse_world_spec(f"{EXAMPLE}@nodes=12,seed=1:4:16", 1)
    assert (agents, instances) == (4, 16)
    w = get_world(name)
    assert len(w.nodes) == 12
    w.validate_for(agents, 0.176)
