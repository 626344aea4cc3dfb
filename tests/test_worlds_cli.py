"""World commands: ``import-map``, ``worlds``, ``show`` on bad worlds, and the shared ``seed`` type."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import pytest

from mjnav.cli import main
from mjnav.cli.args import seed
from mjnav.paths import MAPS_DIR, WORLDS_DIR
from mjnav.worlds import get_world
from mjnav.worlds.ros_map import load_ros_map
from mjnav.worlds.schema import load_world_file

EXAMPLE = MAPS_DIR / "example.yaml"


def _fails(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    """Run ``mjnav argv``; it must exit 2 with one error line and no traceback. Returns the line."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"mjnav {argv[0]}: error: ")
    return err


# -- import-map ------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_import_map_writes_a_world_that_loads_back(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], suffix: str
) -> None:
    out = tmp_path / "sub" / f"lab{suffix}"
    out.parent.mkdir()  # an output's folder must exist (the CLI never makes one silently)
    argv = ["import-map", str(EXAMPLE), "-o", str(out), "--agents", "6", "--nodes", "12"]
    assert main([*argv, "--seed", "2"]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    expect = load_ros_map(EXAMPLE, agents=6, num_nodes=12, seed=2)
    back = load_world_file(out)
    assert dataclasses.replace(back, source=expect.source) == expect
    assert get_world(str(out)).nodes == expect.nodes  # usable as --world
    if suffix == ".yaml":
        text = out.read_text()
        assert text.startswith("# World imported by `mjnav import-map example.yaml` (seed 2)")
        assert "- {type: box, center: [" in text  # one obstacle per line, easy to edit


def test_import_map_refuses_to_overwrite(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "w.yaml"
    out.write_text("keep me")
    err = _fails(capsys, ["import-map", str(EXAMPLE), "-o", str(out)])
    assert "already exists; pass --force" in err and out.read_text() == "keep me"
    assert main(["import-map", str(EXAMPLE), "-o", str(out), "--force"]) == 0
    assert load_world_file(out).nodes == load_ros_map(EXAMPLE).nodes
    assert not list(tmp_path.glob(".*.tmp"))


def test_import_map_checks_the_output_before_the_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    existing = tmp_path / "w.yaml"
    existing.write_text("keep me")
    # The output is refused before the (missing) map is even read.
    err = _fails(capsys, ["import-map", str(tmp_path / "nope.yaml"), "-o", str(existing)])
    assert "already exists" in err
    blocker = tmp_path / "file"
    blocker.write_text("")
    err = _fails(capsys, ["import-map", str(EXAMPLE), "-o", str(blocker / "w.yaml")])
    assert "is a file, not a folder" in err
    err = _fails(capsys, ["import-map", str(EXAMPLE), "-o", str(tmp_path / "w.xml")])
    assert ".yaml, .yml or .json" in err
    err = _fails(capsys, ["import-map", str(EXAMPLE), "-o", str(EXAMPLE), "--force"])
    assert "is an input of this command" in err
    assert not (tmp_path / "w.xml").exists()


def test_import_map_refuses_a_world_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    err = _fails(
        capsys, ["import-map", str(WORLDS_DIR / "tube.yaml"), "-o", str(tmp_path / "w.yaml")]
    )
    assert "not a ROS map_server map" in err and not (tmp_path / "w.yaml").exists()


# -- worlds and show -------------------------------------------------------------------------------


def test_worlds_mentions_the_other_world_specs(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["worlds"]) == 0
    out = capsys.readouterr().out
    assert "procgen-<seed>[-<agents>]" in out
    assert "world file" in out and "ROS map_server map" in out and "import-map" in out


BAD_WORLDS = {
    "wall": (
        "arena: {width: 6, height: 6}\n"
        "obstacles: [{type: box, center: [3, 3], size: [0.1, 6]}]\n"
        "nodes: [[1, 1], [5, 1], [1, 5], [5, 5]]\n",
        "nodes[1]: node (5, 1) cannot be reached from nodes[0] (1, 1)",
    ),
    "outside": (
        "arena: {width: 6, height: 6}\n"
        "obstacles: [{type: box, center: [30, 30], size: [1, 1]}]\n"
        "nodes: [[1, 1], [5, 1], [1, 5], [5, 5]]\n",
        "obstacles[0]: box spans x 29.5..30.5",
    ),
    "node_in_wall": (
        "arena: {width: 6, height: 6}\n"
        "obstacles: [{type: box, center: [3, 3], size: [1, 1]}]\n"
        "nodes: [[1, 1], [5, 1], [3, 3]]\n",
        "nodes[2]: node (3, 3) lies inside an obstacle",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_WORLDS))
def test_show_refuses_a_bad_world(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    text, needle = BAD_WORLDS[case]
    path = tmp_path / f"{case}.yaml"
    path.write_text(text)
    png = tmp_path / "map.png"
    err = _fails(capsys, ["show", str(path), "-o", str(png)])
    assert f"{path}: {needle}" in err
    assert not png.exists()


@pytest.mark.parametrize("options", ["garbage", "agents=2,,nodes=8"])
def test_show_names_bad_map_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], options: str
) -> None:
    err = _fails(capsys, ["show", f"{EXAMPLE}@{options}", "-o", str(tmp_path / "m.png")])
    assert f"{EXAMPLE}@{options}: bad map options '{options}'" in err
    assert "unknown world" not in err


def test_show_draws_a_ros_map(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    png = tmp_path / "map.png"
    assert main(["show", f"{EXAMPLE}@nodes=10", "-o", str(png)]) == 0
    assert png.stat().st_size > 0


# -- the seed type ---------------------------------------------------------------------------------


def test_seed_type() -> None:
    assert seed("0") == 0 and seed("4294967295") == 2**32 - 1
    for bad in ("99999999999999999999999", "4294967296", "-1", "1.5", "x"):
        with pytest.raises(argparse.ArgumentTypeError, match="a seed, an integer from 0 to"):
            seed(bad)


def test_seed_type_in_a_parser(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["import-map", str(EXAMPLE), "-o", "x.yaml", "--seed", "99999999999999999999999"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "--seed: expected a seed, an integer from 0 to 4294967295" in err
    assert "Traceback" not in err
