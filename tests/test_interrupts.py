"""Interrupts and faults lose nothing: Ctrl-C and SIGTERM save a checkpoint and say how to resume,
a run without final weights is read from its newest checkpoint that reads back, and a training
killed with SIGKILL during the compilation, between updates and while a checkpoint is written goes
on from its newest good checkpoint to the same budget, with one curve record per update."""

from __future__ import annotations

import os
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from mjnav.learn import runs
from mjnav.learn.config import make_config
from mjnav.learn.loop import FAULT_ENV, StopSignals, TrainingInterrupted, _budget_updates

# The small A2C run of test_learn_runs, test_increment and test_ppo (8 agents, unroll 8: 64
# agent-steps per update); its compiled update comes from the suite's compile cache, which the
# subprocesses share through $JAX_COMPILATION_CACHE_DIR (tests/conftest.py).
# No warm-up on resume (warmup_steps=0; tests/test_world_mix.py tests it): what is checked here
# is which checkpoint each session goes on from.
TINY = ["--algo", "a2c", "--worlds", "tube:2:4", "--set", "unroll_length=8", "--no-eval"]
TINY += ["--set", "warmup_steps=0"]
PER_UPDATE = 64
MJNAV = [sys.executable, "-m", "mjnav"]


def test_a_budget_that_is_no_whole_update_is_rounded_up_and_said() -> None:
    msgs: list[str] = []
    assert _budget_updates(make_config("smoke", num_timesteps=10, out=""), 320, msgs.append) == 1
    assert msgs == [
        "--timesteps 10 rounded up to 1 whole update of 320 agent-steps: 320 agent-steps"
    ]
    assert _budget_updates(make_config("smoke", num_timesteps=640, out=""), 320, msgs.append) == 2
    assert len(msgs) == 1  # a whole number of updates: nothing to say


def test_a_second_signal_during_the_save_is_said_and_ignored() -> None:
    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signals reach only the main thread")
    msgs: list[str] = []
    before = signal.getsignal(signal.SIGINT)
    with StopSignals(msgs.append) as signals:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # Python runs the handler at the next instruction
        assert signals.received == signal.SIGINT and signals.name == "SIGINT"
        os.kill(os.getpid(), signal.SIGINT)  # a second Ctrl-C: no KeyboardInterrupt
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)
        assert signals.received == signal.SIGINT  # the first one decides
    assert "SIGINT: stopping after the update in progress, with a checkpoint" in msgs[0]
    assert len(msgs) == 3 and all("already stopping" in m for m in msgs[1:])
    assert signal.getsignal(signal.SIGINT) is before  # the previous handlers are back


def _start(argv: list[str], log: Path, fault: str | None = None) -> subprocess.Popen:
    """``mjnav ARGV`` in a subprocess, its output in ``log`` (a pipe could fill and block it)."""
    env = dict(os.environ)
    env.pop(FAULT_ENV, None)
    if fault:
        env[FAULT_ENV] = fault
    with log.open("w") as f:
        return subprocess.Popen([*MJNAV, *argv], stdout=f, stderr=subprocess.STDOUT, env=env)


def _finish(proc: subprocess.Popen, log: Path, timeout: float = 300) -> str:
    proc.wait(timeout=timeout)
    return log.read_text().replace("\r", "\n")


def _wait_for_updates(run: Path, n: int, proc: subprocess.Popen, log: Path) -> None:
    deadline = time.time() + 300
    while len(runs.read_curve(run / "progress.jsonl")) < n:
        assert proc.poll() is None, log.read_text()[-3000:]
        assert time.time() < deadline, "no progress"
        time.sleep(0.2)


def _wait_for_text(log: Path, text: str, proc: subprocess.Popen) -> None:
    deadline = time.time() + 300
    while text not in log.read_text():
        assert proc.poll() is None, log.read_text()[-3000:]
        assert time.time() < deadline, f"no {text!r}"
        time.sleep(0.2)


def _curve(run: Path) -> list[tuple[int, int]]:
    return [(r["update"], r["agent_steps"]) for r in runs.read_curve(run / "progress.jsonl")]


def _whole(upto: int) -> list[tuple[int, int]]:
    """The curve of ``upto`` updates: each once, in order, with its agent-step count."""
    return [(u, u * PER_UPDATE) for u in range(1, upto + 1)]


def _steps(run: Path) -> list[int]:
    return sorted(int(p.name) for p in (run / "checkpoints").iterdir() if p.name.isdigit())


SAVED = re.compile(
    r"mjnav train: (SIGINT|SIGTERM): saved update (\d+) \(([\d,]+) agent-steps\): .*; "
    r"resume with: (.*)"
)


def test_sigterm_exits_143_and_sigint_130() -> None:
    for signum, code in ((signal.SIGINT, 130), (signal.SIGTERM, 143)):
        assert TrainingInterrupted("saved", signum, 3, 192).exit_code == code


@pytest.mark.slow
def test_kills_and_ctrl_c_lose_nothing_of_the_newest_checkpoint(
    tmp_path, capsys, monkeypatch
) -> None:
    """``make test``'s fault injection, one run through five sessions: SIGKILL between updates,
    during the compilation and while a checkpoint is written (subprocesses), then Ctrl-C twice
    and the printed resume command (in this process); each resume goes on from the newest
    complete checkpoint (a save cut off mid-write is never taken, by the resume nor by
    export-policy), the best checkpoint reads after every kill, Ctrl-C saves and says how to
    resume, and the run ends at its budget with one curve record per update."""
    from mjnav.cli import main

    run, log = tmp_path / "run", tmp_path / "train.log"
    every = ["--checkpoint-every", "2"]
    resume = ["train", "--out", str(run), "--resume", "--no-eval", *every]

    def killed(argv: list[str], fault: str) -> str:
        proc = _start(argv, log, fault)
        text = _finish(proc, log)
        assert proc.returncode == -signal.SIGKILL, f"{fault}: {text[-3000:]}"
        best = runs.read_best(run)
        if best is not None:  # the best checkpoint survives every kill
            params = runs.params_from_checkpoint(run, int(best["update"]), folder="best")
            assert len(params) == 3
        return text

    # Between updates: update 3's curve line is written, checkpoint 2 is the newest.
    budget = ["--timesteps", str(40 * PER_UPDATE), "--out", str(run)]
    killed(["train", *TINY, *budget, *every], "between:3")
    assert _curve(run) == _whole(3) and _steps(run) == [2]
    # During the compilation of the resumed session's first update: nothing new is kept.
    text = killed(resume, "compile")
    assert "resumed from update 2 at 128 agent-steps" in text
    assert _curve(run) == _whole(2) and _steps(run) == [2]
    # While checkpoint 6 is written: its save is left cut off, checkpoint 4 is the newest.
    text = killed(resume, "checkpoint:6")
    assert "resumed from update 2 at 128 agent-steps" in text
    assert _steps(run) == [2, 4] and list((run / "checkpoints").glob("6.orbax-checkpoint-tmp*"))
    # A run without params.msgpack is read from its newest checkpoint that reads back, said so.
    capsys.readouterr()
    assert main(["export-policy", str(run), "-o", str(tmp_path / "pol.npz")]) == 0
    assert "using its newest checkpoint that reads back, update 4, 256 agent-steps" in (
        capsys.readouterr().err
    )

    # Ctrl-C after update 7 and again during the save it causes (in this process: no compile):
    # checkpoint 7 and params.msgpack, one line with the resume command, exit 130.
    capsys.readouterr()
    monkeypatch.setenv(FAULT_ENV, "sigint:7")
    with pytest.raises(SystemExit) as stopped:
        main(resume)
    monkeypatch.delenv(FAULT_ENV)
    assert stopped.value.code == 130
    captured = capsys.readouterr()
    assert "(a checkpoint save cut off by a kill)" in captured.out
    assert "resumed from update 4 at 256 agent-steps" in captured.out
    assert "SIGINT: already stopping" in captured.out  # the second Ctrl-C, during the save
    said = SAVED.search(captured.err)
    assert said and said.group(1, 2, 3) == ("SIGINT", "7", "448"), captured.err
    assert said[4] == shlex.join(["mjnav", "train", "--out", str(run), "--resume"])
    assert _curve(run) == _whole(7) and _steps(run)[-1] == 7
    assert (run / "params.msgpack").is_file()

    # The printed command goes on from there to the same budget.
    assert main([*shlex.split(said[4])[1:], "--no-eval"]) == 0
    text = capsys.readouterr().out
    assert "resumed from update 7 at 448 agent-steps" in text
    assert "stopped after 2,560 agent-steps: --timesteps budget reached" in text
    assert "num_timesteps" not in text
    assert _curve(run) == _whole(40) and 40 in _steps(run)

    # Final weights gone and the newest checkpoint damaged: the older one is read, both said.
    (run / "params.msgpack").unlink()
    for f in (run / "checkpoints" / "40").rglob("*"):
        if f.is_file() and f.stat().st_size > 0:
            f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    older = _steps(run)[-2]
    notes: list[str] = []
    _, _, params = runs.load_run(run, note=notes.append)
    assert len(params) == 3 and "checkpoints/40: cannot be read as this network" in notes[0]
    assert f"using its newest checkpoint that reads back, update {older}," in notes[1]
