"""One schema for every JSON file the CLI writes (``docs/json.md``): a ``schema`` field naming the
kind and its version (``mjnav.eval/1``), names shared across commands (``world``, ``num_agents``,
``num_worlds``, ``episodes``, ``rates``, ``rate_ci95``), outcomes as words.

:func:`stamp` puts the ``schema`` field first; :func:`check` lists what a loaded file does not hold
of its schema. A file may hold more than its schema lists (fields are added within a version: a
reader ignores what it does not know); a field renamed or removed is a new version.
"""

from __future__ import annotations

from typing import Any

from mjnav.sim.env import OUTCOME_NAMES

VERSION = 1

# The outcome of an agent-episode, as a word (``per_episode.outcome``; ``rates`` has these and
# ``collision``, world + robot).
OUTCOMES = tuple(OUTCOME_NAMES.values())
RATES = (*OUTCOMES, "collision")

# The fields each kind requires, with their JSON types (beyond these a file may hold more).
_NUMBER = (int, float)
_ROW = {
    "world": str,
    "num_agents": int,
    "episodes": int,
    "rates": dict,
    "rate_ci95": dict,
}
REQUIRED: dict[str, dict[str, Any]] = {
    "mjnav.eval": {**_ROW, "num_worlds": int, "steps": int, "max_steps": int, "policy": str},
    "mjnav.transfer": {"policy": str, "rows": list},
    "mjnav.bench": {"world": str, "num_agents": int, "num_worlds": int, "steps": int},
    "mjnav.bench-train": {"agent_steps_per_s": _NUMBER, "compile_s": _NUMBER},
    "mjnav.cost": {"flops_per_agent_step": _NUMBER, "bytes_per_agent_step": _NUMBER},
}
TRANSFER_ROW = {**_ROW, "setting": str, "wall_s": _NUMBER}
PER_EPISODE = ("outcome", "duration_s", "travelled_m", "shortest_m", "path_ratio")


def stamp(kind: str, data: dict[str, Any]) -> dict[str, Any]:
    """``data`` with ``"schema": "<kind>/<VERSION>"`` first (a kind of :data:`REQUIRED`)."""
    if kind not in REQUIRED:
        raise ValueError(f"unknown JSON kind {kind!r} (one of {', '.join(REQUIRED)})")
    return {"schema": f"{kind}/{VERSION}", **{k: v for k, v in data.items() if k != "schema"}}


def _fields(d: dict[str, Any], want: dict[str, Any], where: str) -> list[str]:
    """What ``d`` lacks of ``want``'s fields, or holds with another type."""
    problems = []
    for key, kind in want.items():
        if key not in d:
            problems.append(f"{where}{key}: missing")
        elif not isinstance(d[key], kind) or isinstance(d[key], bool):
            problems.append(f"{where}{key}: expected {getattr(kind, '__name__', 'a number')}")
    return problems


def _rates(d: dict[str, Any], where: str) -> list[str]:
    """``rates`` and ``rate_ci95`` keyed by outcome words, rates in [0, 1] or null."""
    problems = []
    for key in d.get("rates", {}):
        if key not in RATES:
            problems.append(f"{where}rates.{key}: not an outcome ({', '.join(RATES)})")
    for key, pair in d.get("rate_ci95", {}).items():
        if key not in RATES or not (isinstance(pair, list) and len(pair) == 2):
            problems.append(f"{where}rate_ci95.{key}: expected [low, high] of an outcome")
    return problems


def _per_episode(d: dict[str, Any]) -> list[str]:
    """``per_episode``: equal-length arrays, outcomes as words."""
    per = d.get("per_episode")
    if per is None:
        return []
    missing = [f"per_episode.{k}: missing" for k in PER_EPISODE if k not in per]
    lengths = {len(v) for v in per.values() if isinstance(v, list)}
    if len(lengths) > 1:
        missing.append("per_episode: arrays of different lengths")
    bad = [o for o in per.get("outcome", []) if o not in OUTCOMES]
    if bad:
        missing.append(f"per_episode.outcome: {bad[0]!r} is not one of {', '.join(OUTCOMES)}")
    return missing


def check(d: Any) -> list[str]:
    """What ``d`` (a loaded JSON file) does not hold of its schema; empty when it conforms."""
    if not isinstance(d, dict) or not isinstance(d.get("schema"), str):
        return ["schema: missing (every mjnav JSON file names its schema, e.g. mjnav.eval/1)"]
    kind, _, version = d["schema"].partition("/")
    if kind not in REQUIRED or version != str(VERSION):
        return [f"schema: unknown {d['schema']!r} (known: {', '.join(REQUIRED)}, version 1)"]
    problems = _fields(d, REQUIRED[kind], "") + _rates(d, "") + _per_episode(d)
    for i, row in enumerate(d.get("rows", []) if kind == "mjnav.transfer" else []):
        problems += _fields(row, TRANSFER_ROW, f"rows[{i}].") + _rates(row, f"rows[{i}].")
    return problems


__all__ = ["OUTCOMES", "PER_EPISODE", "RATES", "REQUIRED", "VERSION", "check", "stamp"]
