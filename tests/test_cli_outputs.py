"""One rule for every command that writes a file: an existing output is refused unless ``--force``,
and an output that cannot be written is refused, both before any work (the inputs below are bad
too, so an output check that came after the work would show the input's error instead)."""

from __future__ import annotations

from pathlib import Path

import pytest

from mjnav.cli import main
from mjnav.paths import MAPS_DIR


def _err(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    """The one error line of ``mjnav argv``, which must exit 2 without a traceback."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert err.startswith(f"mjnav {argv[0]}: error: "), err
    return err


def _commands(tmp: Path) -> dict[str, tuple[list[str], str, str]]:
    """command -> (argv before the output, the output option, the output's file name)."""
    missing = str(tmp / "no_such_run")
    empty = tmp / "empty_run"
    if tmp.is_dir():
        empty.mkdir(exist_ok=True)
    return {
        "show": (["show", "no-such-world"], "-o", "map.png"),
        "render": (["render", "--world", "no-such-world"], "-o", "v.mp4"),
        "plot": (["plot", "worlds", missing], "-o", "curve.png"),
        "eval": (["eval", "--policy", "scripted", "--world", "no-such-world"], "--json", "r.json"),
        "paper": (["paper", "known", "--policy", missing], "-o", "table.md"),
        "transfer": (["transfer", "--policy", missing], "-o", "transfer.md"),
        "export": (["export", "no-such-world"], "-o", "world.xml"),
        "import-map": (["import-map", str(tmp / "no_such_map.yaml")], "-o", "w.yaml"),
        "export-policy": (["export-policy", str(empty)], "-o", "p.npz"),
        "export-onnx": (["export-onnx", missing], "-o", "p.onnx"),
        "bench": (["bench", "--world", "no-such-world"], "--json", "bench.json"),
    }


COMMANDS = sorted(_commands(Path("/nonexistent")))


@pytest.mark.parametrize("command", COMMANDS)
def test_an_existing_output_is_refused_without_force(capsys, tmp_path, command):
    argv, option, name = _commands(tmp_path)[command]
    out = tmp_path / name
    out.write_text("keep")
    err = _err(capsys, [*argv, option, str(out)])
    assert f"{option} {out}: already exists; pass --force to replace it" in err
    assert out.read_text() == "keep"
    # With --force the output passes and the bad input is what fails (nothing written either).
    err = _err(capsys, [*argv, option, str(out), "--force"])
    assert "already exists" not in err and str(out) not in err, err
    assert out.read_text() == "keep"


@pytest.mark.parametrize("command", COMMANDS)
def test_an_output_that_cannot_be_written_is_refused_first(capsys, tmp_path, command):
    argv, option, name = _commands(tmp_path)[command]
    afile = tmp_path / "a_file"
    afile.write_text("keep")
    out = afile / name
    err = _err(capsys, [*argv, option, str(out), "--force"])
    assert f"{option} {out}: {afile} is a file, not a folder" in err
    if Path("/proc").is_dir():  # a folder nobody can create a file in
        err = _err(capsys, [*argv, option, f"/proc/{name}", "--force"])
        assert f"{option} /proc/{name}: cannot write into /proc" in err
    assert afile.read_text() == "keep"


def test_transfer_refuses_its_json_beside_the_markdown(capsys, tmp_path):
    (tmp_path / "t.json").write_text("keep")
    err = _err(capsys, ["transfer", "--policy", "x", "-o", str(tmp_path / "t.md")])
    assert f"{tmp_path / 't.json'}: already exists; pass --force" in err


def test_show_adds_png_and_checks_that_path(capsys, tmp_path):
    (tmp_path / "map.png").write_text("keep")
    err = _err(capsys, ["show", "tube", "-o", str(tmp_path / "map")])
    assert f"-o {tmp_path / 'map.png'}: already exists" in err


def test_demo_refuses_existing_map_or_video_before_the_rollouts(capsys, tmp_path):
    png = tmp_path / "tube.png"
    png.write_text("keep")
    err = _err(capsys, ["demo", "--world", "tube", "--policy", "scripted", "--out", str(tmp_path)])
    assert f"--out {png}: already exists; pass --force to replace it" in err
    png.unlink()
    video = tmp_path / "tube_2.mp4"
    video.write_text("keep")
    err = _err(capsys, ["demo", "--world", "tube", "--policy", "scripted", "--out", str(tmp_path)])
    assert f"--out {video}: already exists" in err and video.read_text() == "keep"


def test_import_map_refuses_its_input_even_with_force(capsys):
    example = MAPS_DIR / "example.yaml"
    err = _err(capsys, ["import-map", str(example), "-o", str(example), "--force"])
    assert "is an input of this command" in err
