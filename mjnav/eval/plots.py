"""Learning-curve plots from run directories (``progress.jsonl``), as PNG.

* :func:`plot_algorithms`: the paper's Figure 3, success rate over agent-steps for PPO, A2C and DDQN,
  each algorithm's runs interpolated onto one step grid up to its shortest run's end, mean line and
  min-max band, longer runs drawn on alone; the legend counts distinct seeds.
* :func:`plot_worlds`: one run's per-world success rate over training (``world/<label>/goal_rate``).

Matplotlib runs with the non-interactive Agg backend, so plotting works headless.
"""

from __future__ import annotations

import dataclasses
import json
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mjnav.errors import MjnavError, plural

ALGO_COLORS = {"a2c": "tab:red", "ppo": "tab:blue", "ddqn": "tab:green"}  # as the paper's Figure 3


def read_curve(run: str | Path) -> tuple[dict[str, Any], list[dict[str, float]]]:
    """(config, records) of a run directory; a clear error names a missing or empty file."""
    run = Path(run)
    cfg_file, curve_file = run / "config.json", run / "progress.jsonl"
    for f in (cfg_file, curve_file):
        if not f.is_file():
            raise MjnavError(f"{f}: not found (is {run} a training run directory?)")
    try:
        cfg = json.loads(cfg_file.read_text())
    except json.JSONDecodeError as e:
        raise MjnavError(f"{cfg_file}: not valid JSON ({e})") from None
    recs = []
    for line in curve_file.read_text().splitlines():
        try:
            recs.append(json.loads(line))
        except json.JSONDecodeError:
            continue  # a line cut by a crash
    if not recs:
        raise MjnavError(f"{curve_file}: no records")
    return cfg, recs


def curve_keys(records: Sequence[dict[str, float]]) -> list[str]:
    """The metrics a curve has (every numeric key beside ``agent_steps``), sorted."""
    keys = {k for r in records for k, v in r.items() if isinstance(v, int | float)}
    return sorted(keys - {"agent_steps"})


def png_path(out: str | Path) -> Path:
    """Where a plot of ``out`` is written: ``out`` itself, or ``out.png`` when it has no suffix
    (what matplotlib would write), so the command can say the real path."""
    out = Path(out)
    return out if out.suffix else out.with_name(out.name + ".png")


def series(
    records: Sequence[dict[str, float]], key: str, smooth: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """(agent-steps, values) of ``key``, with a trailing moving average over ``smooth`` records.

    Raises:
      MjnavError: the curve has no ``key`` (the message lists the metrics it has).
    """
    pts = [(r["agent_steps"], r[key]) for r in records if key in r and "agent_steps" in r]
    if not pts:
        have = curve_keys(records)
        raise MjnavError(
            f"no {key!r} in the curve; its metrics: {', '.join(have) if have else 'none'}"
        )
    x, y = (np.asarray(v, dtype=float) for v in zip(*pts, strict=True))
    if smooth > 1:
        c = np.cumsum(np.insert(y, 0, 0.0))
        n = np.minimum(np.arange(1, len(y) + 1), smooth)
        y = (c[1:] - c[np.arange(1, len(y) + 1) - n]) / n
    return x, y


def band(
    curves: Sequence[tuple[np.ndarray, np.ndarray]], points: int = 200
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Seeds on a common grid up to the shortest run: (x, mean, min, max)."""
    end = min(float(x[-1]) for x, _ in curves)
    start = max(float(x[0]) for x, _ in curves)
    grid = np.linspace(start, end, points) if end > start else np.asarray([end])
    ys = np.stack([np.interp(grid, x, y) for x, y in curves])
    return grid, ys.mean(0), ys.min(0), ys.max(0)


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@dataclasses.dataclass
class AlgoGroup:
    """The runs of one algorithm in a Figure 3 plot.

    Attributes:
      algo: the algorithm (``ppo``, ``a2c``, ``ddqn``).
      seeds: each run's seed (``None`` where its config has none).
      curves: each run's ``(agent-steps, values)``.
    """

    algo: str
    seeds: list[int | None]
    curves: list[tuple[np.ndarray, np.ndarray]]

    @property
    def runs(self) -> int:
        """How many runs."""
        return len(self.curves)

    def seed_text(self) -> str:
        """``3 seeds``, or what the runs share: ``3 runs, seed 0``, ``3 runs, 2 seeds (0, 1)``."""
        known = sorted({s for s in self.seeds if s is not None})
        unknown = sum(s is None for s in self.seeds)
        if len(known) == self.runs:
            return plural(self.runs, "seed")
        listed = ", ".join(map(str, known)) + (", unknown" if unknown else "")
        if len(known) + (unknown > 0) <= 1:
            return f"{plural(self.runs, 'run')}, seed {listed or 'unknown'}"
        return f"{plural(self.runs, 'run')}, {len(known)} distinct seeds ({listed})"

    def common_end(self) -> float:
        """Agent-steps up to which every run has data (where the mean and band end)."""
        return min(float(x[-1]) for x, _ in self.curves)

    def longest_end(self) -> float:
        """Agent-steps where the longest run ends."""
        return max(float(x[-1]) for x, _ in self.curves)

    def note(self) -> str:
        """What the figure and the command say of this group: seeds and where the mean stops."""
        text = f"{self.algo.upper()}: {self.seed_text()}"
        if self.runs > 1 and self.longest_end() > self.common_end():
            text += (
                f"; mean and band up to {self.common_end():,.0f} agent-steps (the shortest run's "
                f"end), each run drawn alone to its own end (up to {self.longest_end():,.0f})"
            )
        return text


def algo_groups(
    runs: Sequence[str | Path], key: str = "episode/goal_rate", smooth: int = 5
) -> dict[str, AlgoGroup]:
    """The runs grouped by their config's algorithm, with their seeds and curves of ``key``."""
    groups: dict[str, AlgoGroup] = {}
    for run in runs:
        cfg, recs = read_curve(run)
        algo = str(cfg.get("algo", "ppo"))
        group = groups.setdefault(algo, AlgoGroup(algo, [], []))
        seed = cfg.get("seed")
        group.seeds.append(seed if isinstance(seed, int) and not isinstance(seed, bool) else None)
        group.curves.append(series(recs, key, smooth))
    return groups


def _draw_group(ax: Any, group: AlgoGroup) -> None:
    """One algorithm: mean line and min-max band over the common range, then each run that goes
    further as a thin line of the same colour to its own end."""
    x, mean, lo, hi = band(group.curves)
    color = ALGO_COLORS.get(group.algo)
    ax.plot(x, mean, color=color, label=f"{group.algo.upper()} ({group.seed_text()})")
    if group.runs > 1:
        ax.fill_between(x, lo, hi, color=color, alpha=0.2, linewidth=0)
    end = group.common_end()
    for rx, ry in group.curves:
        if group.runs > 1 and rx[-1] > end:
            beyond = rx >= end
            ax.plot(rx[beyond], ry[beyond], color=color, linewidth=0.8, alpha=0.6)


def plot_algorithms(
    runs: Sequence[str | Path],
    out: str | Path,
    key: str = "episode/goal_rate",
    smooth: int = 5,
    title: str | None = None,
) -> dict[str, AlgoGroup]:
    """Figure 3: ``key`` over agent-steps per algorithm (mean and min-max over its runs).

    The legend counts distinct seeds (runs that share one say so). Mean and band cover the range
    every run of the algorithm has; a longer run goes on alone as a thin line, and the figure's
    footnote says where and why the mean stops. Returns the groups (see :meth:`AlgoGroup.note`).
    Written to :func:`png_path` of ``out``.
    """
    groups = algo_groups(runs, key, smooth)
    plt = _figure()
    fig, ax = plt.subplots(figsize=(7, 4.4), dpi=120)
    for _, group in sorted(groups.items()):
        _draw_group(ax, group)
    ax.set_xlabel("agent-steps")
    ax.set_ylabel(key.split("/")[-1].replace("_", " "))
    if key.endswith("_rate"):
        ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title or "Training algorithms (mean, min-max over runs)")
    cut = [g.note() for _, g in sorted(groups.items()) if "mean and band up to" in g.note()]
    if cut:
        fig.text(0.01, 0.01, "\n".join(cut), fontsize=6, va="bottom", wrap=True)
        fig.tight_layout(rect=(0, 0.04 * len(cut) + 0.02, 1, 1))
    else:
        fig.tight_layout()
    out = png_path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return groups


def world_words(label: str) -> str:
    """A curve's world label in words: ``tube_2`` -> ``tube, 2 robots``, ``procgen-3-2_2`` ->
    ``procgen seed 3, 2 robots``, ``example@nodes=8_2`` -> ``example.yaml, 8 nodes, 2 robots``."""
    name, _, agents = label.rpartition("_")
    if not name or not agents.isdigit():
        return label
    robots = plural(int(agents), "robot")
    if m := re.fullmatch(r"procgen-(\d+)(?:-\d+)?", name):
        return f"procgen seed {m.group(1)}, {robots}"
    base, _, options = name.partition("@")
    if not options:
        return f"{name}, {robots}"
    words = {"nodes": "nodes", "seed": "seed"}
    parts = []
    for item in options.split(","):
        key, _, value = item.partition("=")
        if key == "nodes":
            parts.append(plural(int(value), "node") if value.isdigit() else item)
        elif key in words:
            parts.append(f"{words[key]} {value}")
    return ", ".join([f"{base}.yaml", *parts, robots])


def plot_worlds(run: str | Path, out: str | Path, smooth: int = 1) -> list[str]:
    """Success per trained world over training (the windowed ``world/<label>/goal_rate``).

    Also draws ``success/mean_over_worlds`` (the stopping criterion) and the run's target if set,
    and, for a run of the adaptive world mix, each world's share of the live agent-steps
    (``world/<label>/share``) in a second panel. Returns the world labels drawn. Written to
    :func:`png_path` of ``out``.
    """
    cfg, recs = read_curve(run)
    labels = sorted(
        {k.split("/")[1] for r in recs for k in r if k.startswith("world/") and k.endswith("_rate")}
    )
    if not labels:
        raise MjnavError(f"{run}: the curve has no per-world success (world/<name>/goal_rate)")
    plt = _figure()
    shares = any(f"world/{label}/share" in r for r in recs for label in labels)
    if shares:
        fig, (ax, ax_share) = plt.subplots(
            2, 1, figsize=(10, 7.5), dpi=120, sharex=True, height_ratios=(3, 2)
        )
    else:
        fig, ax = plt.subplots(figsize=(10, 4.5), dpi=120)
    cmap = plt.get_cmap("tab20")
    for i, label in enumerate(labels):
        x, y = series(recs, f"world/{label}/goal_rate", smooth)
        ax.plot(x, y, color=cmap(i % 20), label=world_words(label), linewidth=1.2)
    if any("success/mean_over_worlds" in r for r in recs):
        x, y = series(recs, "success/mean_over_worlds", smooth)
        ax.plot(x, y, color="black", linewidth=2.2, label="mean over worlds")
    if cfg.get("success_target"):
        ax.axhline(cfg["success_target"], color="black", linestyle="--", linewidth=0.8)
    if shares:
        for i, label in enumerate(labels):
            x, y = series(recs, f"world/{label}/share", smooth)
            ax_share.plot(x, y, color=cmap(i % 20), linewidth=1.2)
        ax_share.set_ylabel("share of live agent-steps")
        ax_share.set_xlabel("agent-steps (every agent slot of the batch)")
        ax_share.set_ylim(bottom=0.0)
        ax_share.grid(alpha=0.3)
    else:
        ax.set_xlabel("agent-steps")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    # Beside the axes, never over the curves (near y = 0 a world that has not learned yet sits).
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    ax.set_title(f"Success per world: {Path(run).name} ({cfg.get('algo', 'ppo').upper()})")
    fig.tight_layout()
    out = png_path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return labels


__all__ = [
    "AlgoGroup",
    "algo_groups",
    "band",
    "curve_keys",
    "plot_algorithms",
    "plot_worlds",
    "png_path",
    "world_words",
    "read_curve",
    "series",
]
