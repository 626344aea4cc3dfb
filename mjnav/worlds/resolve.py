"""The one world-name resolver: shipped names, world files, ROS maps and ``procgen-<seed>`` names.

A ROS ``map_server`` map YAML is recognised by its fields (``image``, ``resolution``, ``origin``,
``occupied_thresh``/``free_thresh``, ...) and imported with :func:`mjnav.worlds.ros_map.load_ros_map`.
Its import options follow the path after an ``@``, as comma-separated ``key=value`` pairs:
``map.yaml@nodes=24,agents=12,seed=3``. ``@``, ``,`` and ``=`` mean nothing to a shell and no colon
is used, so the spec composes with the ``NAME[:AGENTS[:INSTANCES]]`` entries of ``train --worlds``
(``map.yaml@nodes=24:12:64``).
"""

from __future__ import annotations

import re
from pathlib import Path

from mjnav.errors import WorldError
from mjnav.files import describe_file
from mjnav.paths import WORLDS_DIR
from mjnav.worlds.procgen import generate_from_name
from mjnav.worlds.ros_map import is_ros_map, load_ros_map
from mjnav.worlds.schema import World, read_yaml, world_from_dict

WORLD_SUFFIXES = (".yaml", ".yml", ".json")

# Import options of a ROS map: name -> (keyword of load_ros_map, smallest value, meaning).
MAP_OPTIONS: dict[str, tuple[str, int, str]] = {
    "nodes": ("num_nodes", 2, "start/goal nodes to sample"),
    "agents": ("agents", 1, "the world's default agent count"),
    "seed": ("seed", 0, "seed of the node sampling"),
}
_OPTIONS_RE = re.compile(r"^[A-Za-z_]\w*=[^,=@]*(,[A-Za-z_]\w*=[^,=@]*)*$")
_MAX_SEED = 2**32


def list_worlds() -> list[str]:
    """Names of the shipped worlds (``mjnav/data/worlds``, also ``assets/worlds``)."""
    return sorted(p.stem for p in WORLDS_DIR.glob("*.yaml"))


def _exists(path: Path) -> bool:
    """``path.exists()``, False for names the OS refuses (too long, NUL bytes)."""
    try:
        return path.exists()
    except (OSError, ValueError):
        return False


def _bad_options(tail: str) -> str:
    """What is wrong with an option string that is not ``key=value`` pairs, in the user's words."""
    example = "e.g. map.yaml@nodes=24,agents=8,seed=3"
    if not tail:
        problem = "nothing follows the @"
    else:
        items = tail.split(",")
        bad = next((i for i in items if not re.fullmatch(r"[A-Za-z_]\w*=[^,=@]*", i)), tail)
        if bad == "":
            problem = "an empty option (two commas in a row, or a comma at an end)"
        elif "=" not in bad:
            problem = f"option {bad!r} has no value"
        else:
            problem = f"option {bad!r} is not key=value"
    return (
        f"bad map options {tail!r}: {problem}; options are key=value pairs separated by commas "
        f"({example}; keys: {', '.join(MAP_OPTIONS)})"
    )


def split_options(text: str) -> tuple[str, dict[str, str]]:
    """``"map.yaml@nodes=24,seed=3"`` -> ``("map.yaml", {"nodes": "24", "seed": "3"})``.

    Text that names an existing file, or whose part after the last ``@`` is not ``key=value``
    pairs and whose part before it is no file, is returned whole (a folder may have an ``@`` in
    its name).

    Raises:
      WorldError: the part before the last ``@`` is an existing file and the part after it is not
        ``key=value`` pairs (``map.yaml@garbage``, ``map.yaml@agents=2,,nodes=8``), or a key is
        given twice.
    """
    head, sep, tail = text.rpartition("@")
    if not sep or not head or _exists(Path(text)):
        return text, {}
    if not _OPTIONS_RE.match(tail):
        if _exists(Path(head)) and Path(head).is_file():
            raise WorldError(text, "", _bad_options(tail))
        if Path(head).suffix in WORLD_SUFFIXES:  # a map path with options, but no such file
            raise WorldError(head, "", "no such file")
        return text, {}
    options: dict[str, str] = {}
    for item in tail.split(","):
        key, _, value = item.partition("=")
        if key in options:
            raise WorldError(text, "", f"map option {key!r} is given twice")
        options[key] = value
    return head, options


def map_options(spec: str, options: dict[str, str]) -> dict[str, int]:
    """Check ROS-map import options and turn them into :func:`load_ros_map` keywords."""
    out: dict[str, int] = {}
    for key, value in options.items():
        if key not in MAP_OPTIONS:
            known = ", ".join(f"{k} ({m[2]})" for k, m in MAP_OPTIONS.items())
            raise WorldError(spec, "", f"unknown map option {key!r} (known: {known})")
        keyword, low, _ = MAP_OPTIONS[key]
        try:
            number = int(value)
        except ValueError:
            number = None
        high = _MAX_SEED if key == "seed" else None
        if number is None or number < low or (high is not None and number >= high):
            bound = f"an integer >= {low}" + (" and < 2**32" if high else "")
            raise WorldError(spec, key, f"expected {bound}, got {value!r}")
        out[keyword] = number
    return out


def load_world_or_map(path: str | Path, options: dict[str, str] | None = None) -> World:
    """Load a world file, or import a ROS ``map_server`` map YAML (detected by its fields).

    Args:
      path: the YAML or JSON file.
      options: map import options (``nodes``, ``agents``, ``seed``) as strings; only for maps.

    Raises:
      WorldError: the file is missing or invalid, or options were given for a world file.
    """
    path = Path(path)
    data = read_yaml(path)
    spec = str(path) + ("@" + ",".join(f"{k}={v}" for k, v in options.items()) if options else "")
    if is_ros_map(data):
        kwargs = map_options(spec, options or {})
        name = path.stem + (spec[len(str(path)) :] if options else "")
        return load_ros_map(path, name=name, **kwargs)
    if options:
        raise WorldError(
            spec,
            "",
            "@key=value options are for ROS map_server maps; this is a world file (it has no "
            "image/resolution fields)",
        )
    return world_from_dict(data, source=str(path))


def get_world(world: str | Path | World) -> World:
    """Resolve a world given as a registered name, a file path, a ``procgen-...`` name or a ``World``.

    A file may be a world file or a ROS ``map_server`` map YAML, the latter with optional import
    options after an ``@`` (``map.yaml@nodes=24,agents=12,seed=3``).
    """
    if isinstance(world, World):
        return world
    text = str(world)
    target, options = split_options(text)
    path = Path(target)
    if path.suffix.lower() in WORLD_SUFFIXES:
        return load_world_or_map(path, options)
    if options:
        raise WorldError(text, "", "@key=value options follow a ROS map's .yaml path")
    candidate = WORLDS_DIR / f"{text}.yaml"
    if candidate.is_file():
        return load_world_or_map(candidate)
    if text.startswith("procgen"):
        return generate_from_name(text)
    if _exists(path) and path.is_file() and describe_file(path):  # an image: say so, with the fix
        read_yaml(path)
    if _exists(path):  # read nothing that is not a world file (never echo another file's text)
        kind = "a folder" if path.is_dir() else f"a {path.suffix} file" if path.suffix else "a file"
        raise WorldError(
            text,
            "",
            f"is {kind}, not a world file (a world file ends in .yaml, .yml or .json; or pass a "
            "world name, procgen-<seed> or a ROS map's .yaml)",
        )
    raise WorldError(
        text,
        "",
        f"unknown world (known: {', '.join(list_worlds())}; also procgen-<seed>[-<agents>], "
        "a world file or a ROS map YAML)",
    )


__all__ = ["get_world", "list_worlds", "load_world_or_map", "split_options"]
