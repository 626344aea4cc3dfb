"""``mjnav paper``: --quick with an explicit --worlds/--steps, and -o written row by row (the
library's rows are replaced by a fake, so nothing compiles)."""

from __future__ import annotations

from typing import Any

import pytest

import mjnav.eval.evaluate as ev
from mjnav.cli import main


@pytest.fixture
def calls(monkeypatch: pytest.MonkeyPatch) -> list[dict[str, Any]]:
    seen: list[dict[str, Any]] = []

    def fake(kind: str, policy: str, **kw: Any) -> str:
        seen.append(kw)
        return "### table"

    monkeypatch.setattr(ev, "paper_tables", fake)
    return seen


@pytest.mark.parametrize(
    ("extra", "worlds", "steps"),
    [
        ([], ev.QUICK_WORLDS, ev.QUICK_STEPS),
        (["--worlds", "5"], 5, ev.QUICK_STEPS),  # an explicit value beside --quick is honoured
        (["--steps", "50"], ev.QUICK_WORLDS, 50),
        (["--worlds", "3", "--steps", "40"], 3, 40),
    ],
)
def test_quick_honours_explicit_worlds_and_steps(calls, capsys, extra, worlds, steps):
    assert main(["paper", "known", "--policy", "scripted", "--quick", *extra]) == 0
    kw = calls[-1]
    assert (kw["num_worlds"], kw["num_steps"]) == (worlds, steps)
    assert kw["rows"] == ev.quick_rows("known") and len(kw["rows"]) <= ev.QUICK_ROWS


def test_without_quick_every_row_and_the_full_defaults(calls, capsys):
    assert main(["paper", "unknown", "--policy", "scripted"]) == 0
    assert (calls[-1]["num_worlds"], calls[-1]["num_steps"], calls[-1]["rows"]) == (16, None, None)
    assert main(["paper", "unknown", "--policy", "scripted", "--steps", "70"]) == 0
    assert calls[-1]["num_steps"] == 70


def test_quick_help_says_what_it_runs_and_costs(capsys):
    with pytest.raises(SystemExit):
        main(["paper", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert f"at most {ev.QUICK_ROWS} rows" in out and "min on 2 CPU cores" in out
    assert f"{ev.QUICK_WORLDS} with --quick" in out and f"{ev.QUICK_STEPS} with --quick" in out


def test_rows_are_written_as_they_finish(monkeypatch, capsys, tmp_path):
    out = tmp_path / "table.md"
    header = "### Table 5\n\n| a | b |\n|---|---|"

    def two_rows_then_stopped(kind: str, policy: str, **kw: Any) -> str:
        kw["on_row"](header + "\n| multi | 1 |", 1, 3)
        assert "| multi | 1 |" in out.read_text()  # on disk before the next row starts
        kw["on_row"](header + "\n| multi | 1 |\n| multi | 2 |", 2, 3)
        raise KeyboardInterrupt  # the user stops it during the third row

    monkeypatch.setattr(ev, "paper_tables", two_rows_then_stopped)
    assert main(["paper", "multi", "--policy", "scripted", "-o", str(out)]) == 130
    text = out.read_text()
    assert "| multi | 1 |\n| multi | 2 |" in text and "2 of 3 rows so far" in text
    assert not list(tmp_path.glob("*.tmp"))

    def complete(kind: str, policy: str, **kw: Any) -> str:
        kw["on_row"](header + "\n| multi | 1 |", 1, 1)
        return header + "\n| multi | 1 |"

    monkeypatch.setattr(ev, "paper_tables", complete)
    assert main(["paper", "multi", "--policy", "scripted", "-o", str(out), "--force"]) == 0
    assert out.read_text() == header + "\n| multi | 1 |\n"  # the finished table, no note
