"""Stage 1, worlds: the world schema, procedural worlds, ROS maps, occupancy grids and A*.

Nothing here imports MuJoCo or JAX; a world is plain data that the ``sim`` stage turns into a scene.
"""

from mjnav.worlds.resolve import get_world, list_worlds
from mjnav.worlds.schema import Box, Circle, Group, World, load_world_file, world_from_dict

__all__ = [
    "Box",
    "Circle",
    "Group",
    "World",
    "get_world",
    "list_worlds",
    "load_world_file",
    "world_from_dict",
]
