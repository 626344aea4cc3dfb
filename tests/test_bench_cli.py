"""``mjnav bench --json PATH``: the report's last line (the result as JSON) also written to a file,
as ``bench-train --json`` does; the path follows the output rule of every command."""

from __future__ import annotations

import json

import pytest

import mjnav.eval.bench as bench
from mjnav.cli import main


def test_bench_json_writes_the_last_report_line(capsys, tmp_path, monkeypatch):
    calls = []

    def fake_run_bench(*args, **kwargs):
        calls.append((args, kwargs))
        kwargs["progress"]("bench: compile")  # the library's phase lines reach stderr
        return {"agent_steps_per_s": 123.0, "world_name": args[0]}

    monkeypatch.setattr(bench, "run_bench", fake_run_bench)
    monkeypatch.setattr(bench, "format_report", lambda r: f"a line\n{json.dumps(r)}")
    out = tmp_path / "sub" / "bench.json"
    out.parent.mkdir()  # an output's folder must exist (the CLI never makes one silently)
    assert main(["bench", "--world", "tube", "--worlds", "2", "--json", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.out.splitlines()[-1] == json.dumps(json.loads(out.read_text()))
    assert json.loads(out.read_text()) == {"agent_steps_per_s": 123.0, "world_name": "tube"}
    assert "bench: compile" in captured.err and f"wrote {out}" in captured.err
    assert calls[0][0][:3] == ("tube", None, 2)
    # A second run is refused before measuring anything; --force replaces the file.
    assert main(["bench", "--json", str(out)]) == 2
    assert "--json" in capsys.readouterr().err and len(calls) == 1
    assert main(["bench", "--world", "swap", "--json", str(out), "--force"]) == 0
    assert json.loads(out.read_text())["world_name"] == "swap"


def test_bench_help_names_json(capsys):
    with pytest.raises(SystemExit):
        main(["bench", "--help"])
    assert "--json" in capsys.readouterr().out


def test_bench_train_json_follows_the_output_rule(tmp_path, capsys):
    """bench-train --json: an existing file is refused before anything is built or compiled."""
    from mjnav.cli import main

    existing = tmp_path / "r.json"
    existing.write_text("keep")
    assert main(["bench-train", "--preset", "smoke", "--json", str(existing)]) == 2
    err = capsys.readouterr().err
    assert f"--json {existing}: already exists; pass --force" in err
    assert existing.read_text() == "keep"
