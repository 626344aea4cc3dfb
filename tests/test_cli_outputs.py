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


# --------------------------------------------------------------------------------------------------
# The same bad paths through every command that writes a file (each refused before any work)


def _writers(tmp: Path) -> dict[str, tuple[list[str], str, str]]:
    """Every writing command -> (argv before the output, the option, a good file name). The inputs
    are bad, so a path the rule let through would end in the input's error instead."""
    missing = str(tmp / "no_such_run")
    return {
        **_commands(tmp),
        "plot algos": (["plot", "algos", missing], "-o", "fig3.png"),
        "replay": (["replay", "--policy", "scripted", "--world", "no-such-world"], "-o", "r.html"),
        "eval --replay": (
            ["eval", "--policy", "scripted", "--world", "no-such-world"],
            "--replay",
            "r.html",
        ),
        "eval --bag": (
            ["eval", "--policy", "scripted", "--world", "no-such-world"],
            "--bag",
            "r.mcap",
        ),
        "replay --bag": (
            [
                "replay",
                "--policy",
                "scripted",
                "--world",
                "no-such-world",
                "-o",
                str(tmp / "r.html"),
            ],
            "--bag",
            "r.mcap",
        ),
        "drive-bag": (
            ["drive-bag", str(tmp / "no.bag"), "--policy", missing, "--goal", "1", "2"],
            "-o",
            "cmds.json",
        ),
        "drive-bag --plot": (
            ["drive-bag", str(tmp / "no.bag"), "--policy", missing, "--goal", "1", "2"],
            "--plot",
            "cmds.png",
        ),
        "bench-train": (["bench-train", "--preset", "no-such-preset"], "--json", "bt.json"),
        "pack-run": (["pack-run", missing], "-o", "run.tar.gz"),
    }


WRITERS = sorted(_writers(Path("/nonexistent")))


def _bad_path(case: str, tmp: Path, name: str) -> tuple[str, str]:
    """(the bad path of ``case``, what its message must say)."""
    if case == "suffix":
        return str(tmp / "out.foo"), "got .foo"
    if case == "folder":
        (tmp / "a_folder").mkdir()
        return str(tmp / "a_folder"), "is a folder; expected a file name"
    if case == "dot":
        return ".", "is a folder; expected a file name"
    if case == "slash":
        return f"{tmp / 'new_folder'}/", "names a folder; expected a file name"
    if case == "empty":
        return "", "an empty path; expected a file name"
    assert case == "missing parent"
    return str(tmp / "nowhere" / name), f"folder {tmp / 'nowhere'} does not exist; create it first"


BAD_CASES = ("suffix", "folder", "dot", "slash", "empty", "missing parent")


@pytest.mark.parametrize("case", BAD_CASES)
@pytest.mark.parametrize("command", WRITERS)
def test_every_writer_refuses_the_same_bad_paths(capsys, tmp_path, monkeypatch, command, case):
    argv, option, name = _writers(tmp_path)[command]
    monkeypatch.chdir(tmp_path)
    bad, says = _bad_path(case, tmp_path, name)
    before = sorted(tmp_path.rglob("*"))
    err = _err(capsys, [*argv, option, bad, "--force"])
    assert f"{option} " in err and says in err, err
    assert sorted(tmp_path.rglob("*")) == before  # nothing written, no folder made


@pytest.mark.parametrize("command", WRITERS)
def test_a_wrong_suffix_is_named_with_the_accepted_ones(capsys, tmp_path, command):
    from mjnav.cli.outputs import OUTPUTS

    argv, option, _ = _writers(tmp_path)[command]
    err = _err(capsys, [*argv, option, str(tmp_path / "out.foo")])
    accepted = OUTPUTS[f"{argv[0]} {option}"]
    assert all(s in err for s in accepted), err


def test_every_writing_option_follows_the_rule():
    """Each command option that names an output is in the rule's table, so a new one cannot skip it."""
    import argparse

    from mjnav.cli.main import build_parser
    from mjnav.cli.outputs import FOLDER_OUTPUTS, OUTPUTS

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    seen = set()
    for command, parser in sub.choices.items():
        for action in parser._actions:
            names = action.option_strings
            if set(names) & {"-o", "--output", "--out", "--json", "--replay", "--bag", "--plot"}:
                seen.add(f"{command} {'-o' if '-o' in names else names[0]}")
    assert seen == set(OUTPUTS) | set(FOLDER_OUTPUTS)


def test_pack_run_writes_only_tar_gz_and_replaces_with_force(capsys, tmp_path):
    import tarfile

    import numpy as np
    import orbax.checkpoint as ocp

    from mjnav.learn.runs import checkpoint_manager

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text("{}")
    manager = checkpoint_manager(run / "checkpoints")
    manager.save(1, args=ocp.args.StandardSave({"w": np.zeros(2, np.float32)}))
    manager.wait_until_finished()
    err = _err(capsys, ["pack-run", str(run), "-o", str(tmp_path / "run.zip")])
    assert "expected a .tar.gz or .tgz file, got .zip" in err
    archive = tmp_path / "run.tar.gz"
    archive.write_text("keep")
    assert "pass --force" in _err(capsys, ["pack-run", str(run), "-o", str(archive)])
    assert archive.read_text() == "keep"
    assert main(["pack-run", str(run), "-o", str(archive), "--force"]) == 0
    with tarfile.open(archive) as tar:
        assert "run/config.json" in tar.getnames()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "run.tar.gz"]  # no temp left


@pytest.mark.parametrize(
    "argv, says",
    [
        (["show", "tube", "--size", "100000"], "16 to 8192 pixels"),
        (["render", "--width", "100000"], "16 to 3840 pixels"),
        (["render", "--height", "0"], "16 to 3840 pixels"),
    ],
)
def test_image_sizes_have_a_named_limit(capsys, tmp_path, argv, says):
    with pytest.raises(SystemExit) as e:
        main([*argv, "-o", str(tmp_path / "x.png")])
    assert e.value.code == 2 and says in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("command", ["demo --out", "ship-policy -o"])
def test_folder_outputs_refuse_a_file(capsys, tmp_path, command):
    afile = tmp_path / "a_file"
    afile.write_text("keep")
    argv = (
        ["demo", "--world", "no-such-world", "--out"]
        if command.startswith("demo")
        else ["ship-policy", str(tmp_path / "no_such_run"), "-o"]
    )
    option = command.split()[1]
    assert f"{option} {afile}: is a file, expected a folder" in _err(capsys, [*argv, str(afile)])
    err = _err(capsys, [*argv, str(afile / "sub")])
    assert f"{option} {afile / 'sub'}: {afile} is a file, not a folder" in err
    assert afile.read_text() == "keep"
