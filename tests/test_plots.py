"""Learning-curve plots: grouping by algorithm, seed bands, per-world curves, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from mjnav.errors import MjnavError
from mjnav.eval.plots import band, plot_algorithms, plot_worlds, png_path, series


def fake_run(path, algo, rate, n=20, worlds=("tube_2", "room_5")):
    path.mkdir(parents=True)
    (path / "config.json").write_text(json.dumps({"algo": algo, "success_target": 0.995}))
    lines = []
    for i in range(n):
        r = {"update": i + 1, "agent_steps": 1000 * (i + 1), "episode/goal_rate": rate(i)}
        for j, w in enumerate(worlds):
            r[f"world/{w}/goal_rate"] = min(1.0, rate(i) + 0.1 * j)
        r["success/mean_over_worlds"] = np.mean([r[f"world/{w}/goal_rate"] for w in worlds])
        lines.append(json.dumps(r))
    (path / "progress.jsonl").write_text("\n".join(lines) + "\n{cut by a cra")
    return path


def test_series_smoothing_and_band():
    recs = [{"agent_steps": s, "v": v} for s, v in [(1, 0.0), (2, 1.0), (3, 1.0), (4, 0.0)]]
    x, y = series(recs, "v", smooth=2)
    np.testing.assert_allclose(y, [0.0, 0.5, 1.0, 0.5])
    a = (np.array([0.0, 10.0]), np.array([0.0, 1.0]))
    b = (np.array([0.0, 5.0]), np.array([1.0, 1.0]))  # shorter run: the grid ends at 5
    grid, mean, lo, hi = band([a, b], points=6)
    assert grid[-1] == 5.0
    np.testing.assert_allclose(lo, np.linspace(0, 0.5, 6))
    np.testing.assert_allclose(hi, 1.0)
    np.testing.assert_allclose(mean, (lo + hi) / 2)


def test_plot_algorithms_groups_seeds(tmp_path):
    runs = [
        fake_run(tmp_path / "ppo0", "ppo", lambda i: i / 20),
        fake_run(tmp_path / "ppo1", "ppo", lambda i: i / 25),
        fake_run(tmp_path / "a2c0", "a2c", lambda i: i / 15),
        fake_run(tmp_path / "ddqn0", "ddqn", lambda i: 0.0),
    ]
    out = tmp_path / "fig3.png"
    counts = plot_algorithms(runs, out)
    assert counts == {"ppo": 2, "a2c": 1, "ddqn": 1}
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape[0] > 200 and img.std() > 10  # drawn, not blank


def test_plot_worlds(tmp_path):
    run = fake_run(tmp_path / "known", "ppo", lambda i: i / 20)
    labels = plot_worlds(run, tmp_path / "w.png")
    assert labels == ["room_5", "tube_2"] and (tmp_path / "w.png").stat().st_size > 5000


def test_bad_runs_are_named(tmp_path):
    with pytest.raises(MjnavError, match="config.json: not found"):
        plot_worlds(tmp_path / "missing", tmp_path / "x.png")
    run = fake_run(tmp_path / "r", "ppo", lambda i: 0.5, worlds=())
    with pytest.raises(MjnavError, match="no per-world success"):
        plot_worlds(run, tmp_path / "x.png")
    with pytest.raises(MjnavError, match="no 'loss/x'"):
        plot_algorithms([run], tmp_path / "x.png", key="loss/x")


def test_unknown_metric_lists_the_curve_metrics(tmp_path):
    run = fake_run(tmp_path / "r", "ppo", lambda i: 0.5, worlds=("tube_2",))
    with pytest.raises(MjnavError, match="no 'nosuch' in the curve; its metrics: ") as e:
        plot_algorithms([run], tmp_path / "x.png", key="nosuch")
    msg = str(e.value)
    assert "episode/goal_rate" in msg and "world/tube_2/goal_rate" in msg
    assert "agent_steps," not in msg  # the x axis is not a metric


def test_plot_path_without_suffix_is_the_png_written(tmp_path, capsys):
    from mjnav.cli import main

    assert png_path(tmp_path / "p7") == tmp_path / "p7.png"
    assert png_path(tmp_path / "p7.svg") == tmp_path / "p7.svg"
    run = fake_run(tmp_path / "r", "ppo", lambda i: i / 20)
    assert main(["plot", "worlds", str(run), "-o", str(tmp_path / "p7")]) == 0
    assert f"wrote {tmp_path / 'p7.png'} " in capsys.readouterr().out
    assert (tmp_path / "p7.png").is_file() and not (tmp_path / "p7").exists()
