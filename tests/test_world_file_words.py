"""World files in the user's words (issue 31 §2): a YAML syntax error points into the file, an
empty file or a folder named like a file says so, a misspelled field is named, and a file that is
no world is refused by its suffix, its content never echoed."""

from __future__ import annotations

from pathlib import Path

import pytest

from mjnav.errors import WorldError
from mjnav.worlds import get_world

TUBE = "arena: {width: 6, height: 2}\nnodes: [[1, 1], [5, 1]]\nagents: [1]\n"


def _message(world: str) -> str:
    with pytest.raises(WorldError) as e:
        get_world(world)
    return str(e.value)


def test_a_yaml_syntax_error_points_into_the_file(tmp_path: Path):
    f = tmp_path / "w.yaml"
    f.write_text("arena: {width: 6, height: 2}\nnodes: [[1, 1]\n  agents: x: y\n")
    msg = _message(str(f))
    assert msg.startswith(f"{f}: not valid YAML/JSON: line ") and "<unicode string>" not in msg


def test_an_empty_file_and_a_folder_say_so(tmp_path: Path):
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert "the file is empty; expected a world" in _message(str(empty))
    assert "NoneType" not in _message(str(empty))
    folder = tmp_path / "dir.yaml"
    folder.mkdir()
    assert _message(str(folder)) == f"{folder}: is a folder, not a world file"


def test_a_misspelled_field_is_named(tmp_path: Path):
    f = tmp_path / "w.yaml"
    f.write_text(TUBE + "obstacles:\n  - {type: circle, centre: [3, 1], radius: 0.2}\n")
    msg = _message(str(f))
    assert "obstacles[0].center: required field is missing" in msg
    assert "the file has obstacles[0].centre: did you mean center?" in msg
    f.write_text(TUBE.replace("nodes", "nodez"))
    assert "nodez: unknown field (did you mean nodes? known:" in _message(str(f))


def test_a_file_that_is_no_world_is_refused_unread(tmp_path: Path, capsys):
    from mjnav.cli.main import main

    secret = tmp_path / "shadow"
    secret.write_text("root:$6$secret-hash:19000:0:99999:7:::\n")
    msg = _message(str(secret))
    assert "is a file, not a world file (a world file ends in .yaml, .yml or .json" in msg
    assert main(["eval", "--policy", "scripted", "--world", str(secret)]) == 2
    err = capsys.readouterr().err
    assert "secret-hash" not in err and "19000" not in err and "not a world file" in err
    # A .yaml whose keys are no field names: said, never repeated.
    odd = tmp_path / "odd.yaml"
    odd.write_text("password hunter2 is here: 1\n")
    assert "hunter2" not in _message(str(odd)) and "is not a world file" in _message(str(odd))


@pytest.mark.parametrize(
    "option, says",
    [
        (["--nodes", "300"], "--nodes 300: only 48 nodes fit the largest connected free area"),
        (["--nodes", "300"], "pass --nodes 48 or fewer (at most 47 agents: --agents 47)"),
        (["--nodes", "1"], "--nodes 1: need at least 2 nodes, got 1"),
        (["--agents", "100"], "--agents 100: only 48 nodes fit"),
        (["--agents", "100"], "so at most 47 agents fit this map; pass --agents 47 or fewer"),
    ],
)
def test_import_map_speaks_of_its_options(capsys, tmp_path, option, says):
    from mjnav.cli.main import main
    from mjnav.paths import MAPS_DIR

    argv = ["import-map", str(MAPS_DIR / "example.yaml"), "-o", str(tmp_path / "w.yaml")]
    assert main([*argv, *option]) == 2
    err = capsys.readouterr().err
    assert says in err and "nodes=" not in err and "num_nodes" not in err and "150" not in err
