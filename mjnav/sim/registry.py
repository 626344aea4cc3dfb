"""Registry of environments, in the style of mujoco_playground: every shipped world is an environment.

``load(name, num_agents=None, config_overrides=None)`` builds the environment of a registered world;
``ALL_ENVS`` lists them and ``agent_counts(name)`` gives the agent counts each world is meant for.
"""

from __future__ import annotations

from typing import Any

from mjnav.errors import WorldError
from mjnav.sim.env import NavEnv, default_config
from mjnav.worlds import get_world, list_worlds

ALL_ENVS: tuple[str, ...] = tuple(list_worlds())


def agent_counts(name: str) -> tuple[int, ...]:
    """The agent counts of a registered world (the paper's rows; the first is the default)."""
    return get_world(name).agent_counts


def load(
    name: str, num_agents: int | None = None, config_overrides: dict[str, Any] | None = None
) -> NavEnv:
    """Build the environment of the registered world ``name``."""
    if name not in list_worlds() and not name.startswith("procgen"):
        raise WorldError(name, "<name>", f"unknown world (known: {', '.join(list_worlds())})")
    return NavEnv(name, num_agents, config_overrides=config_overrides)


def get_default_config(name: str) -> Any:
    """The default configuration of every registered environment (they share one)."""
    del name
    return default_config()
