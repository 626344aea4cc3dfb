"""Run files without training: atomic writes, output checks, shipping refuses to overwrite,
half-made runs, packing refusals, and the CLI validating before it announces a run."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from mjnav.errors import ConfigError, MjnavError
from mjnav.learn import runs

DEFAULT = Path(__file__).resolve().parents[1] / "assets" / "policies" / "default"


def test_atomic_write_and_output_checks(tmp_path: Path) -> None:
    f = runs.atomic_write(tmp_path / "a" / "b.json", "{}")
    assert f.read_text() == "{}" and not (tmp_path / "a" / "b.json.tmp").exists()
    runs.atomic_write(f, b"[]")
    assert f.read_text() == "[]"
    with pytest.raises(ConfigError, match="is a file"):
        runs.check_output_dir(f / "run")
    with pytest.raises(MjnavError, match="cannot be written"):
        runs.atomic_write(f / "x.json", "{}")


def test_ship_policy_refuses_an_existing_policy_unless_forced(tmp_path: Path) -> None:
    dest = runs.ship_policy(DEFAULT, tmp_path / "p", {"note": "one"})
    before = (dest / "card.json").read_text()
    with pytest.raises(ConfigError, match="--force"):
        runs.ship_policy(DEFAULT, dest, {"note": "two"})
    assert (dest / "card.json").read_text() == before  # nothing overwritten
    runs.ship_policy(DEFAULT, dest, {"note": "two"}, force=True)
    assert json.loads((dest / "card.json").read_text())["note"] == "two"
    _, spec, params = runs.load_run(dest)
    assert spec["num_beams"] > 0 and len(params) == 2
    with pytest.raises(MjnavError, match="no best checkpoint"):
        runs.ship_policy(DEFAULT, tmp_path / "q", best=True)


def test_cli_ship_policy_without_force_exits_2(tmp_path: Path, capsys) -> None:
    from mjnav.cli import main

    dest = tmp_path / "p"
    assert main(["ship-policy", str(DEFAULT), "-o", str(dest)]) == 0
    assert main(["ship-policy", str(DEFAULT), "-o", str(dest)]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["ship-policy", str(DEFAULT), "-o", str(dest), "--force"]) == 0


def test_half_made_runs_are_recognised_and_never_a_run_with_checkpoints(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text("{}")  # not a run's config: left alone
    assert not runs.is_half_made(run)
    shutil.copy(DEFAULT / "config.json", run / "config.json")
    shutil.copy(DEFAULT / "network.json", run / "network.json")
    (run / "checkpoints").mkdir()
    (run / "notes.txt").write_text("mine")
    assert runs.is_half_made(run)
    assert set(runs.clear_half_made(run)) == {"config.json", "network.json", "checkpoints/"}
    assert (run / "notes.txt").read_text() == "mine"  # only a run's files are removed
    (run / "checkpoints" / "3").mkdir(parents=True)
    (run / "config.json").write_text("{}")
    assert not runs.is_half_made(run)
    with pytest.raises(MjnavError, match="holds checkpoints"):
        runs.clear_half_made(run)


def test_pack_run_refuses_what_it_cannot_pack(tmp_path: Path) -> None:
    existing = tmp_path / "x.tar.gz"
    existing.write_text("keep")
    with pytest.raises(ConfigError, match="already exists"):
        runs.pack_run(DEFAULT, existing)
    assert existing.read_text() == "keep"
    with pytest.raises(MjnavError, match="no checkpoint"):
        runs.pack_run(DEFAULT, tmp_path / "y.tar.gz")
    assert not (tmp_path / "y.tar.gz").exists()


def test_train_validates_worlds_before_announcing_the_run(tmp_path: Path, capsys) -> None:
    from mjnav.cli import main

    out = tmp_path / "run"
    code = main(["train", "--worlds", "nowhere:2:4", "--timesteps", "1e6", "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 2 and "nowhere" in captured.err
    assert "training" not in captured.out  # nothing announced for a run that cannot start
    assert not out.exists() or not any(out.iterdir())  # and nothing written


def test_resume_of_a_missing_run_and_a_bad_count(tmp_path: Path, capsys) -> None:
    from mjnav.cli import main

    assert main(["train", "--out", str(tmp_path / "none"), "--resume"]) == 2
    assert "no run to resume" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train", "--timesteps", "1.5e0"])
    assert "positive whole number" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_resume_alone_continues_the_runs_own_settings(tmp_path: Path, capsys) -> None:
    """``mjnav train --out RUN --resume`` with no other option keeps the run's algorithm, worlds
    and budget; ``--timesteps`` extends it, said in one line; ``pack-run`` refuses to overwrite."""
    from mjnav.cli import main

    run = tmp_path / "run"
    first = [
        "train",
        "--algo",
        "a2c",
        "--worlds",
        "tube:2:4",
        "--timesteps",
        "64",
        "--out",
        str(run),
    ]
    # The small A2C run of test_increment and test_ppo; its evaluation table (4 worlds, the smoke
    # preset's 200-step timeout) compiles the programs of test_training's smoke evaluation.
    assert main([*first, "--set", "unroll_length=8"]) == 0
    saved = json.loads((run / "config.json").read_text())
    assert saved["algo"] == "a2c" and saved["num_timesteps"] == 64
    table = capsys.readouterr().out  # every trained world at its trained agent count
    assert "| tube x2 (a2c) | 2 |" in table and "| tube x2 (random) | 2 |" in table
    assert main(["train", "--out", str(run), "--resume"]) == 0  # at its budget: nothing to do
    assert json.loads((run / "config.json").read_text()) == saved  # nothing fell back to a preset
    assert main(["train", "--out", str(run), "--resume", "--timesteps", "128", "--no-eval"]) == 0
    out = capsys.readouterr().out
    assert "budget: 64 -> 128 agent-steps" in out
    assert json.loads((run / "config.json").read_text())["num_timesteps"] == 128
    assert [r["update"] for r in runs.read_curve(run / "progress.jsonl")] == [1, 2]
    assert main(["train", "--out", str(run), "--resume", "--algo", "ppo"]) == 2
    assert "algo: 'a2c' there, 'ppo' now" in capsys.readouterr().err
    archive = tmp_path / "run.tar.gz"
    assert main(["pack-run", str(run), "-o", str(archive)]) == 0 and archive.stat().st_size > 0
    assert main(["pack-run", str(run), "-o", str(archive)]) == 2


def _error_line(capsys) -> str:
    """The message of the one error line a command printed (after ``mjnav CMD: error: ``)."""
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0].split(": error: ", 1)[1]


def test_a_policy_file_gets_one_wording_from_every_command(tmp_path: Path, capsys) -> None:
    """``pol.npz`` given where a run or policy folder belongs: the same line from eval,
    export-policy, export-onnx, replay and train --init-from, and train refuses it before
    building any world."""
    from mjnav.cli import main

    pol = tmp_path / "pol.npz"
    pol.write_bytes(b"PK\x03\x04")
    commands = [
        ["eval", "--policy", str(pol)],
        ["export-policy", str(pol), "-o", str(tmp_path / "x.npz")],
        ["export-onnx", str(pol), "-o", str(tmp_path / "x.onnx")],
        ["replay", "--policy", str(pol), "-o", str(tmp_path / "r.html")],
        ["train", "--init-from", str(pol), "--out", str(tmp_path / "run")],
    ]
    lines = set()
    for argv in commands:
        assert main(argv) == 2, argv
        lines.add(_error_line(capsys))
    assert lines == {runs.policy_dir_problem(pol)}, lines
    assert "a .npz file, not a run or policy folder" in lines.pop()
    assert not (tmp_path / "run").exists()


def test_train_checks_init_from_with_the_other_arguments(tmp_path: Path, capsys) -> None:
    """A missing --init-from folder, or one that is no run or policy, is refused before any world
    is built (nothing announced, nothing written)."""
    from mjnav.cli import main

    (tmp_path / "notes").mkdir()
    for source, said in (
        (tmp_path / "gone", "gone: run or policy folder not found"),
        (tmp_path / "notes", "notes: not a run or policy folder (no config.json, network.json"),
    ):
        out = tmp_path / "run"
        assert main(["train", "--init-from", str(source), "--out", str(out)]) == 2
        captured = capsys.readouterr()
        assert said in captured.err
        assert "worlds built" not in captured.out and "training" not in captured.out
        assert not out.exists()
    assert runs.policy_dir_problem(DEFAULT) is None


def test_unpack_state_and_pack_run_say_what_is_wrong(tmp_path: Path, capsys) -> None:
    """unpack-state on a missing folder or a .tar.gz, pack-run on a DDQN run: a line in the
    user's terms, no ``[Errno ...]``."""
    from mjnav.cli import main

    packed = tmp_path / "run.tar.gz"
    packed.write_bytes(b"\x1f\x8b")
    (tmp_path / "notes").mkdir()
    for state, said in (
        (tmp_path / "none", "none: no such folder"),
        (packed, "run.tar.gz: a .tar.gz file, not a compact-state folder"),
        (tmp_path / "notes", "notes: no run.tar.gz, so not a compact state"),
    ):
        assert main(["unpack-state", str(state), "-o", str(tmp_path / "o")]) == 2
        line = _error_line(capsys)
        assert said in line and "Errno" not in line, line
    ddqn = tmp_path / "ddqn_run"
    ddqn.mkdir()
    cfg = json.loads((DEFAULT / "config.json").read_text())
    (ddqn / "config.json").write_text(json.dumps({**cfg, "algo": "ddqn"}))
    assert main(["pack-run", str(ddqn), "-o", str(tmp_path / "d.tar.gz")]) == 2
    line = _error_line(capsys)
    assert "a DDQN run, which cannot be continued" in line and "reads back" not in line
