"""The learning comparison of train/compare_levers.sh, as a table and a figure.

    python train/levers_table.py RUNS_DIR [--every 20000] [--plot docs/img/levers.png]

Runs are ``RUNS_DIR/<lever>-s<seed>``. For each lever and each milestone of agent-steps, the table
gives the windowed success of the trained worlds (``success/mean_over_worlds`` and each world's
``goal_rate`` of the first update at or past the milestone), as the mean over the lever's seeds with
each seed's value beside it. The figure draws each lever's mean over seeds against agent-steps.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

WORLDS = ("tube_2", "room_5")
KEYS = ("success/mean_over_worlds", *(f"world/{w}/goal_rate" for w in WORLDS))


def read_runs(root: Path) -> dict[str, dict[int, list[dict]]]:
    """``{lever: {seed: curve}}`` of every run folder with a curve (a line cut by a crash skipped)."""
    from mjnav.learn.runs import read_curve

    runs: dict[str, dict[int, list[dict]]] = defaultdict(dict)
    for run in sorted(root.glob("*-s*")):
        curve = read_curve(run / "progress.jsonl")
        if curve:
            lever, seed = run.name.rsplit("-s", 1)
            runs[lever][int(seed)] = curve
    return dict(runs)


def at(curve: list[dict], steps: int) -> dict | None:
    """The first record at or past ``steps`` agent-steps (None: the run stopped before)."""
    return next((r for r in curve if r["agent_steps"] >= steps), None)


def table(runs: dict[str, dict[int, list[dict]]], every: int) -> str:
    """Markdown rows: lever, agent-steps, then mean [per seed] of each key."""
    end = max(r["agent_steps"] for seeds in runs.values() for c in seeds.values() for r in c)
    heads = ["lever", "agent-steps", "seeds", "mean success", *(f"{w} goal rate" for w in WORLDS)]
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for lever, seeds in runs.items():
        for m in range(every, end + 1, every):
            recs = {s: at(c, m) for s, c in sorted(seeds.items())}
            recs = {s: r for s, r in recs.items() if r is not None}
            if not recs:
                continue
            cells = []
            for key in KEYS:
                vals = [recs[s][key] for s in recs]
                each = ", ".join(f"{v:.2f}" for v in vals)
                cells.append(f"{sum(vals) / len(vals):.2f} [{each}]")
            row = [lever, f"{m:,}", ", ".join(str(s) for s in recs), *cells]
            lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def plot(runs: dict[str, dict[int, list[dict]]], out: Path) -> None:
    """Each lever's mean success over its seeds (thin lines: each seed) against agent-steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mjnav.eval.plots import band, series

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for k, (lever, seeds) in enumerate(runs.items()):
        curves = [series(c, KEYS[0]) for c in seeds.values()]
        for x, y in curves:
            ax.plot(x, y, color=f"C{k}", lw=0.6)
        x, mean, _, _ = band(curves)  # on a common grid up to the shortest seed
        ax.plot(x, mean, color=f"C{k}", lw=2, label=f"{lever} ({len(seeds)} seeds)")
    ax.set_xlabel("agent-steps")
    ax.set_ylabel("windowed success, mean over tube and room")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", type=Path, help="the folder train/compare_levers.sh wrote")
    p.add_argument("--every", type=int, default=20_000, help="agent-steps between table rows")
    p.add_argument("--plot", type=Path, help="also draw the curves into this PNG")
    args = p.parse_args(argv)
    if args.every <= 0:
        print(f"levers_table: --every must be positive, got {args.every}", file=sys.stderr)
        return 2
    runs = read_runs(args.runs)
    if not runs:
        print(f"levers_table: no runs with a progress.jsonl under {args.runs}", file=sys.stderr)
        return 2
    print(table(runs, args.every))
    if args.plot:
        plot(runs, args.plot)
        print(f"figure: {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
