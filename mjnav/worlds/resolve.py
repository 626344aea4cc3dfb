"""The one world-name resolver: shipped names, world files, ROS maps and ``procgen-<seed>`` names."""

from __future__ import annotations

from pathlib import Path

from mjnav.errors import WorldError
from mjnav.paths import WORLDS_DIR
from mjnav.worlds.procgen import generate_from_name
from mjnav.worlds.schema import World, load_world_file


def list_worlds() -> list[str]:
    """Names of the shipped worlds (``mjnav/data/worlds``, also ``assets/worlds``)."""
    return sorted(p.stem for p in WORLDS_DIR.glob("*.yaml"))


def get_world(world: str | Path | World) -> World:
    """Resolve a world given as a registered name, a file path, a ``procgen-...`` name or a ``World``."""
    if isinstance(world, World):
        return world
    text = str(world)
    path = Path(text)
    if path.suffix in (".yaml", ".yml", ".json") or path.is_file():
        return load_world_file(path)
    candidate = WORLDS_DIR / f"{text}.yaml"
    if candidate.is_file():
        return load_world_file(candidate)
    if text.startswith("procgen"):
        return generate_from_name(text)
    raise WorldError(text, "<name>", f"unknown world (known: {', '.join(list_worlds())})")


__all__ = ["get_world", "list_worlds"]
