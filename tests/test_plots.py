"""Learning-curve plots: grouping by algorithm, seed bands, per-world curves, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from mjnav.errors import MjnavError
from mjnav.eval.plots import band, plot_algorithms, plot_worlds, png_path, series


def fake_run(path, algo, rate, n=20, worlds=("tube_2", "room_5"), seed=None):
    path.mkdir(parents=True)
    cfg = {"algo": algo, "success_target": 0.995}
    if seed is not None:
        cfg["seed"] = seed
    (path / "config.json").write_text(json.dumps(cfg))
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
    groups = plot_algorithms(runs, out)
    assert {k: g.runs for k, g in groups.items()} == {"ppo": 2, "a2c": 1, "ddqn": 1}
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


def test_plot_algos_counts_distinct_seeds_and_says_where_curves_stop(tmp_path, capsys):
    # Issue 24: three PPO runs all of seed 0 were labelled "PPO (3 seeds)", and every curve was cut
    # at the shortest run's end without a word.
    from mjnav.cli import main
    from mjnav.eval.plots import algo_groups

    same = [
        fake_run(tmp_path / f"p{i}", "ppo", lambda i: i / 40, n=n, seed=0)
        for i, n in enumerate((20, 30, 40))
    ]
    two = [fake_run(tmp_path / f"a{i}", "a2c", lambda i: 0.1, seed=s) for i, s in enumerate((0, 1))]
    mixed = [
        fake_run(tmp_path / f"d{i}", "ddqn", lambda i: 0.0, seed=s) for i, s in enumerate((3, 3, 4))
    ]
    groups = algo_groups([*same, *two, *mixed])
    assert groups["ppo"].seed_text() == "3 runs, seed 0"
    assert groups["a2c"].seed_text() == "2 seeds"
    assert groups["ddqn"].seed_text() == "3 runs, 2 distinct seeds (3, 4)"
    note = groups["ppo"].note()
    assert "mean and band up to 20,000 agent-steps (the shortest run's end)" in note
    assert "to its own end (up to 40,000)" in note
    assert "mean and band" not in groups["a2c"].note()  # same lengths: nothing cut
    out = tmp_path / "fig3.png"
    assert main(["plot", "algos", *map(str, same + two), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "PPO: 3 runs, seed 0; mean and band up to 20,000" in text and "A2C: 2 seeds" in text
    # The runs beyond the common end are drawn: the right part of the plot is not empty.
    img = np.asarray(Image.open(out).convert("RGB")).astype(int)
    blue = (img[..., 2] - img[..., 0] > 60) & (img[..., 2] - img[..., 1] > 30)
    cols = np.nonzero(blue.any(0))[0]
    assert cols.max() > img.shape[1] * 0.8


def test_plot_worlds_draws_the_adaptive_mix_shares(tmp_path):
    from PIL import Image

    plain = fake_run(tmp_path / "fixed", "ppo", lambda i: i / 20)
    mixed = fake_run(tmp_path / "adaptive", "ppo", lambda i: i / 20)
    lines = (mixed / "progress.jsonl").read_text().splitlines()[:-1]
    recs = [json.loads(x) for x in lines]
    for i, r in enumerate(recs):
        r["world/tube_2/share"], r["world/room_5/share"] = 0.3 - i / 100, 0.7 + i / 100
    (mixed / "progress.jsonl").write_text("\n".join(json.dumps(r) for r in recs) + "\n")
    plot_worlds(plain, tmp_path / "f.png")
    plot_worlds(mixed, tmp_path / "a.png")
    one, two = Image.open(tmp_path / "f.png").size, Image.open(tmp_path / "a.png").size
    assert one[0] == two[0] and two[1] > 1.5 * one[1]  # a second panel: the shares
