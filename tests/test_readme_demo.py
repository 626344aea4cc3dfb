"""The README's demo figure is the demo's own output (issue 31 §3): README.md quotes
docs/demo.md, the table ``mjnav demo`` printed, and ``make check-demo`` compares a new run."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _check():
    spec = importlib.util.spec_from_file_location("check", ROOT / "train" / "check_readme_demo.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_readme_quotes_the_demo_output():
    check = _check()
    readme, demo = (ROOT / "README.md").read_text(), (ROOT / "docs" / "demo.md").read_text()
    assert check.differences(readme, demo) == []


def test_a_drifted_figure_is_named():
    check = _check()
    readme = (ROOT / "README.md").read_text().replace("88.2 % goal", "91.3 % goal")
    demo = (ROOT / "docs" / "demo.md").read_text()
    assert check.differences(readme, demo) == ["goal: README 91.3, demo 88.2"]
