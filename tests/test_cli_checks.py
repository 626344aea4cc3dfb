"""Checks every command makes before its work (issue 31 §1): ``demo --out`` by the output rule,
a batch too large for memory refused with its estimate, ``render --fps`` within what the format
plays, and a finished run's file list without the lock it no longer holds."""

from __future__ import annotations

from pathlib import Path

import pytest

from mjnav.cli.main import main


def _err(capsys, argv: list[str]) -> str:
    """The one-line error of ``argv`` (exit 2, no traceback), argparse's refusals included."""
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    assert code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    return err


DEMO = ["demo", "--world", "tube", "--policy", "scripted", "--episodes", "2", "--num-worlds", "1"]


@pytest.mark.parametrize(
    "out, says",
    [
        ("{tmp}/nonexistent_dir/x", "folder {tmp}/nonexistent_dir does not exist; create it first"),
        ("{tmp}/x.foo", "looks like a file name (.foo); expected a folder"),
        (".", "names the current or parent folder"),
    ],
)
def test_demo_out_follows_the_output_rule(capsys, tmp_path, out, says):
    err = _err(capsys, [*DEMO, "--out", out.format(tmp=tmp_path)])
    assert says.format(tmp=tmp_path) in err, err
    assert not (tmp_path / "nonexistent_dir").exists() and not (tmp_path / "x.foo").exists()


def test_demo_out_refuses_a_folder_holding_other_files(capsys, tmp_path):
    (tmp_path / "notes.txt").write_text("keep")
    err = _err(capsys, [*DEMO, "--out", str(tmp_path)])
    assert f"--out {tmp_path}: already holds other files (notes.txt)" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


@pytest.mark.parametrize(
    "argv",
    [
        ["eval", "--policy", "scripted", "--world", "tube"],
        ["replay", "--policy", "scripted", "--world", "tube", "-o", "{tmp}/r.html"],
        ["demo", "--policy", "scripted", "--world", "tube", "--out", ""],
    ],
)
def test_a_batch_too_large_for_memory_is_refused_at_once(capsys, tmp_path, argv):
    argv = [a.format(tmp=tmp_path) for a in argv]
    err = _err(capsys, [*argv, "--num-worlds", "100000000"])
    assert "100,000,000 worlds need about" in err and "or fewer" in err, err
    assert "use --num-worlds " in err and "--worlds" not in err.replace("--num-worlds", "")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    "fps, out, says",
    [
        ("0", "v.mp4", "expected a positive number, got '0'"),
        ("-5", "v.gif", "expected a positive number, got '-5'"),
        ("nan", "v.mp4", "expected a positive number, got 'nan'"),
        ("1000", "v.gif", "--fps 1000: a .gif plays at most 50 frames per second"),
        ("1000", "v.mp4", "--fps 1000: a .mp4 plays at most 240 frames per second"),
    ],
)
def test_render_fps_is_checked_before_the_rollout(capsys, tmp_path, fps, out, says):
    err = _err(capsys, ["render", "--world", "tube", "--fps", fps, "-o", str(tmp_path / out)])
    assert says in err, err
    assert not list(tmp_path.iterdir())


def test_saved_line_leaves_out_the_lock(tmp_path: Path):
    from mjnav.cli.learn import saved_line
    from mjnav.learn.distributed import LOCK_NAME

    for name in ("config.json", "network.json", LOCK_NAME):
        (tmp_path / name).write_text("{}")
    (tmp_path / "checkpoints").mkdir()
    assert saved_line(tmp_path) == f"saved {tmp_path}: checkpoints/ config.json network.json"
