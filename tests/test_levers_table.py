"""train/levers_table.py: the learning comparison's table (mean over seeds) and figure."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _module():
    spec = importlib.util.spec_from_file_location("levers_table", REPO / "train/levers_table.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _run(root: Path, name: str, rates: list[float], per_update: int = 10_000) -> None:
    run = root / name
    run.mkdir(parents=True)
    lines = []
    for i, r in enumerate(rates, 1):
        rec = {"update": i, "agent_steps": i * per_update, "success/mean_over_worlds": r}
        rec |= {"world/tube_2/goal_rate": r + 0.1, "world/room_5/goal_rate": r - 0.1}
        lines.append(json.dumps(rec))
    (run / "progress.jsonl").write_text("\n".join(lines) + "\n")


def test_table_means_the_seeds_at_each_milestone_and_draws_the_figure(tmp_path, capsys):
    mod = _module()
    _run(tmp_path, "paper-s0", [0.2, 0.4, 0.6, 0.8])
    _run(tmp_path, "paper-s1", [0.2, 0.2, 0.4, 0.6])
    _run(tmp_path, "pool4-s0", [0.3, 0.5])  # stopped at 20 k: no row past it
    fig = tmp_path / "img" / "levers.png"
    assert mod.main([str(tmp_path), "--every", "20000", "--plot", str(fig)]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| p")]
    assert rows == [
        "| paper | 20,000 | 0, 1 | 0.30 [0.40, 0.20] | 0.40 [0.50, 0.30] | 0.20 [0.30, 0.10] |",
        "| paper | 40,000 | 0, 1 | 0.70 [0.80, 0.60] | 0.80 [0.90, 0.70] | 0.60 [0.70, 0.50] |",
        "| pool4 | 20,000 | 0 | 0.50 [0.50] | 0.60 [0.60] | 0.40 [0.40] |",
    ]
    assert fig.stat().st_size > 0


def test_bad_input_is_one_line(tmp_path, capsys):
    mod = _module()
    assert mod.main([str(tmp_path / "none")]) == 2
    assert "no runs with a progress.jsonl under" in capsys.readouterr().err
    _run(tmp_path, "paper-s0", [0.1])
    assert mod.main([str(tmp_path), "--every", "0"]) == 2
    assert "--every must be positive, got 0" in capsys.readouterr().err
