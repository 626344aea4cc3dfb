"""Check that the README's demo figure is what the demo prints (issue 31 §3).

    python train/check_readme_demo.py [DEMO_OUTPUT]

DEMO_OUTPUT is what ``mjnav demo`` printed (default: docs/demo.md, the output the README quotes);
``make check-demo`` runs the demo and passes its output. Exits 1, naming each difference, when the
README's sentence ("reaches R % goal [low, high] against S % for the scripted baseline (N and M
agent-episodes)") differs from the table's trained and scripted rows.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SENTENCE = re.compile(
    r"reaches ([\d.]+) % goal\s+\[([\d.]+), ([\d.]+)\] against ([\d.]+) % for the scripted\s+"
    r"baseline \((\d+) and (\d+) agent-episodes\)"
)
ROW = re.compile(
    r"^\| \S+ \((trained|scripted)\) \| \d+ \| (\d+) \| ([\d.]+) % \[([\d.]+), ([\d.]+)\]"
)


def readme_figure(text: str) -> dict[str, str]:
    """The README's demo sentence as its numbers."""
    m = SENTENCE.search(" ".join(text.split()))
    if m is None:
        raise SystemExit("README.md: no demo sentence ('reaches R % goal [low, high] against ...')")
    keys = ("goal", "low", "high", "scripted_goal", "episodes", "scripted_episodes")
    return dict(zip(keys, m.groups(), strict=True))


def demo_figure(text: str) -> dict[str, str]:
    """The same numbers from the demo's table, rates to one decimal as the README writes them."""
    rows = {m.group(1): m.groups()[1:] for line in text.splitlines() if (m := ROW.match(line))}
    if set(rows) != {"trained", "scripted"}:
        raise SystemExit("demo output: no trained and scripted rows in its table")
    (n, goal, low, high), (sn, sgoal, _, _) = rows["trained"], rows["scripted"]
    return {
        "goal": f"{float(goal):.1f}",
        "low": low,
        "high": high,
        "scripted_goal": f"{float(sgoal):.1f}",
        "episodes": n,
        "scripted_episodes": sn,
    }


def differences(readme: str, demo: str) -> list[str]:
    """What the README says that the demo's output does not."""
    want, got = readme_figure(readme), demo_figure(demo)
    return [f"{k}: README {want[k]}, demo {got[k]}" for k in want if want[k] != got[k]]


def main(argv: list[str]) -> int:
    source = Path(argv[0]) if argv else ROOT / "docs" / "demo.md"
    diff = differences((ROOT / "README.md").read_text(), source.read_text())
    for line in diff:
        print(f"README.md vs {source}: {line}")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
