"""The command line: help on every command, clear errors without tracebacks, the demo."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from mjnav.cli import build_parser, main


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mjnav", *args], capture_output=True, text=True, timeout=600
    )


def cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """``mjnav args`` in this process (no interpreter start, and the programs it compiles stay
    for the other tests): exit status, stdout, stderr. ``test_train_unknown_preset`` runs the
    command as a process, to check its exit status and that no traceback reaches the terminal."""
    try:
        code = main(list(args))
    except SystemExit as e:  # argparse refuses an option
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err


def test_help_on_every_command(capsys):
    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices  # noqa: SLF001
    for name in commands:
        with pytest.raises(SystemExit) as e:
            main([name, "--help"])
        assert e.value.code == 0
        assert "usage" in capsys.readouterr().out


def test_worlds_lists_paper_worlds(capsys):
    assert main(["worlds"]) == 0
    out = capsys.readouterr().out
    for name in ("tube", "swap", "multi"):
        assert name in out


@pytest.mark.parametrize(
    "args, needle",
    [
        (["export", "atlantis", "-o", "x.xml"], "unknown world"),
        (["export", "tube", "--agents", "9", "-o", "x.xml"], "nodes"),
        (["export", "tube", "--beams", "0", "-o", "x.xml"], "positive integer"),
    ],
)
def test_bad_input_exits_nonzero_without_traceback(args, needle, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code, _, err = cli(capsys, *args)
    assert code == 2, err
    assert needle in err
    assert "Traceback" not in err
    assert not (tmp_path / "x.xml").exists()


def test_malformed_world_file_names_file_and_field(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("arena: {width: 5}\nnodes: [[1, 1], [2, 2]]\n")
    code, _, err = cli(capsys, "export", str(bad), "-o", str(tmp_path / "x.xml"))
    assert code == 2
    assert "bad.yaml" in err and "arena.height" in err
    assert "Traceback" not in err


def test_export_writes_loadable_mjcf(tmp_path):
    import mujoco

    out = tmp_path / "tube.xml"
    assert main(["export", "tube", "--beams", "9", "-o", str(out)]) == 0
    model = mujoco.MjModel.from_xml_path(str(out))
    assert model.nsensor == 2 * 9


def test_train_refuses_a_directory_holding_a_run(tmp_path, capsys):
    (tmp_path / "config.json").write_text("{}")
    code, _, err = cli(capsys, "train", "--preset", "smoke", "--out", str(tmp_path))
    assert code == 2 and "already holds a run" in err
    assert "Traceback" not in err
    assert (tmp_path / "config.json").read_text() == "{}"  # nothing overwritten


def test_train_unknown_preset():
    # As a process (python -m mjnav): its exit status, the message, and no traceback.
    p = run_cli("train", "--preset", "everything")
    assert p.returncode == 2 and "unknown preset" in p.stderr
    assert "Traceback" not in p.stderr


@pytest.mark.slow
def test_demo_small(tmp_path, capsys):
    """The README's main command, small: the shipped policy and the scripted baseline in tube."""
    code, out, err = cli(
        capsys,
        "demo",
        "--world",
        "tube",
        "--worlds",
        "2",
        "--episodes",
        "4",  # one chunk of steps: 2 worlds x 2 robots end 4 episodes in the first 100 steps
        "--video-steps",
        "4",
        "--out",
        str(tmp_path),
    )
    assert code == 0, err
    assert "| tube (trained) | 2 |" in out and "| tube (scripted) | 2 |" in out
    # --episodes is the number of agent-episodes per row (it was once passed as the step count).
    rows = [line.split("|") for line in out.splitlines() if line.startswith("| tube (")]
    assert len(rows) == 2 and all(int(cells[3]) >= 4 for cells in rows), out
    assert (tmp_path / "tube.png").stat().st_size > 0
    assert "video:" in out or "no video:" in out


def test_help_and_usage_errors_import_neither_jax_nor_mujoco():
    """``mjnav --help``, every command's ``--help`` and a usage error answer from the parser alone
    (they took about 5 s of CPU when building the parser imported the evaluation modules)."""
    probe = (
        "import sys\n"
        "from mjnav.cli import main\n"
        'for argv in (["--help"], ["paper", "--help"], ["transfer", "--help"],\n'
        '             ["eval", "--help"], ["train", "--num-worlds", "4"]):\n'
        "    try:\n"
        "        main(argv)\n"
        "    except SystemExit:\n"
        "        pass\n"
        "print(sorted({'jax', 'mujoco', 'brax'} & set(sys.modules)), file=sys.stderr)\n"
    )
    # With the compile log on too (MJNAV_COMPILE_LOG, which hooks into JAX once a command runs).
    env = dict(os.environ, MJNAV_COMPILE_LOG=os.devnull)
    p = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, env=env
    )
    assert p.stderr.strip().splitlines()[-1] == "[]", p.stderr[-2000:]
    assert (
        "known" in p.stdout and "wheeled+dr/mjx" in p.stdout
    )  # paper's tables, transfer's settings
